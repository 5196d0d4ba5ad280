"""Sampling of a background patch (jittered grid, locally Delaunay triangulation) and scanner noise."""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from ..errors import ParameterError

NOISE_MODELS = ("normal", "isotropic", "correlated")

#: ``correlated`` noise: white draws averaged by a Gaussian of this many mean
#: vertex spacings, as a height map interpolated from a scanner's samples,
#: filtered, or integrated from gradients (a photometric sensor's) has its
#: noise shared between neighbours.  At 1-2 spacings it looks like a fine
#: relief to every test that compares a vertex with its neighbours; the
#: GelSight plate's is correlated over tens of pixels.
CORRELATION_SPACINGS = 1.5
_CORRELATION_REACH = 3.0  # the Gaussian's cut, in its sigmas: the weights beyond are about 1 % of the centre's

_JITTER = 0.35  # uniform jitter in grid spacings; < 0.5 keeps every cell a simple (maybe non-convex) quad
_DENSITY_AMPLITUDE = 0.1  # per-axis; combined density factor ~0.83..1.23
_MIN_GRID = 4  # fewest samples along a side: the straight (unjittered) border rows still leave interior ones
_MIN_VERTICES = _MIN_GRID * _MIN_GRID
#: ``aspect``: the row spacing over the spacing along a row.  Line scanners
#: sample densely along a line and step between lines; 10 is a coarse step
#: (0.5 mm lines at 0.05 mm samples), and beyond it the rows hardly form a surface.
ASPECT_RANGE = (0.1, 10.0)


def _warp(x, sign):
    """Monotone map of [0, 1] onto itself with derivative 1 +- a cos(2 pi x)."""
    return x + sign * _DENSITY_AMPLITUDE / (2.0 * math.pi) * np.sin(2.0 * math.pi * x)


def check_aspect(aspect):
    """Raise ParameterError unless ``aspect`` lies in :data:`ASPECT_RANGE`."""
    lo, hi = ASPECT_RANGE
    if not lo <= aspect <= hi:
        raise ParameterError(f"aspect must be between {lo:g} and {hi:g} (rows over columns spacing), got {aspect!r}")


def _jittered_grid(domain, n_vertices, rng, aspect=1.0):
    """``(st, nx, ny)``: an ``ny x nx`` jittered, density-warped grid over
    ``domain``, row-major, its rows ``aspect`` times as far apart as its columns."""
    s0, s1, t0, t1 = domain
    w, h = s1 - s0, t1 - t0
    n_vertices = int(n_vertices)
    if n_vertices < _MIN_VERTICES:
        raise ParameterError(f"n_vertices must be at least {_MIN_VERTICES}")
    check_aspect(aspect)
    nx = max(_MIN_GRID, int(round(math.sqrt(n_vertices * w / h * aspect))))
    ny = max(_MIN_GRID, int(round(n_vertices / nx)))
    # the jitter is a share of the finer spacing on both axes: a line scanner's
    # lines stay about straight however far apart they are
    ju = rng.uniform(-_JITTER, _JITTER, size=(ny, nx)) * min(1.0, aspect)
    jv = rng.uniform(-_JITTER, _JITTER, size=(ny, nx)) * min(1.0, 1.0 / aspect)
    ju[:, 0] = ju[:, -1] = 0.0  # keep the patch boundary straight
    jv[0, :] = jv[-1, :] = 0.0
    x = (np.arange(nx)[None, :] + ju) / (nx - 1)
    y = (np.arange(ny)[:, None] + jv) / (ny - 1)
    st = np.empty((ny * nx, 2))
    st[:, 0] = (s0 + w * _warp(x, 1.0)).ravel()
    st[:, 1] = (t0 + h * _warp(y, -1.0)).ravel()
    return st, nx, ny


def _cross(o, p, q):
    """z of ``(p - o) x (q - o)`` per row."""
    return (p[:, 0] - o[:, 0]) * (q[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (q[:, 0] - o[:, 0])


def _split_along_bd(pa, pb, pc, pd):
    """Per cell ``a b c d`` (CCW): True to split along ``b-d``, False along ``a-c``.

    A reflex corner can only be split by the diagonal through it; a convex cell
    takes the Delaunay diagonal (``b-d`` when ``d`` is inside the circumcircle of
    ``a, b, c``).
    """
    reflex_a = _cross(pd, pa, pb) <= 0
    reflex_b = _cross(pa, pb, pc) <= 0
    reflex_c = _cross(pb, pc, pd) <= 0
    reflex_d = _cross(pc, pd, pa) <= 0
    ad, bd, cd = pa - pd, pb - pd, pc - pd
    incircle = (
        (ad * ad).sum(1) * (bd[:, 0] * cd[:, 1] - cd[:, 0] * bd[:, 1])
        + (bd * bd).sum(1) * (cd[:, 0] * ad[:, 1] - ad[:, 0] * cd[:, 1])
        + (cd * cd).sum(1) * (ad[:, 0] * bd[:, 1] - bd[:, 0] * ad[:, 1])
    )
    return reflex_b | reflex_d | (~(reflex_a | reflex_c) & (incircle > 0))


def _triangulate_grid(st, nx, ny):
    """Two counter-clockwise triangles per grid cell, int32 (f, 3)."""
    idx = np.arange(ny * nx, dtype=np.int64).reshape(ny, nx)
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    use_bd = _split_along_bd(st[a], st[b], st[c], st[d])
    faces = np.empty((2 * len(a), 3), dtype=np.int32)
    first, second = faces[0::2], faces[1::2]
    first[:, 0] = a
    first[:, 1] = b
    first[:, 2] = np.where(use_bd, d, c)
    second[:, 0] = np.where(use_bd, b, a)
    second[:, 1] = c
    second[:, 2] = d
    return faces


def sample_and_triangulate(domain, n_vertices, rng, aspect=1.0):
    """Jittered-grid samples of a rectangle and a locally Delaunay triangulation.

    Parameters
    ----------
    domain : tuple of float
        ``(s_min, s_max, t_min, t_max)``.
    n_vertices : int
        Requested number of samples (the result is within ~1%).
    rng : numpy.random.Generator
    aspect : float
        Row spacing over column spacing (:data:`ASPECT_RANGE`): 1 an even
        grid; 3 rows along ``s`` three times as far apart as the samples
        along them (a line scanner's lines); below 1 the lines run along ``t``.

    Returns
    -------
    st : ndarray, shape (n, 2)
    faces : ndarray, shape (f, 3), int32
        Counter-clockwise in ``(s, t)``.
    nx, ny : int
        Grid size.
    """
    st, nx, ny = _jittered_grid(domain, n_vertices, rng, aspect)
    return st, _triangulate_grid(st, nx, ny), nx, ny


def add_noise(clean, normals, noise, noise_model, rng):
    """Vertices ``clean`` (n, 3) plus Gaussian scanner noise of sigma ``noise`` (mm).

    ``normal``: depth noise, one draw per vertex along its background normal;
    ``isotropic``: an independent draw on each axis; ``correlated``: depth
    noise shared between neighbours (:func:`depth_draws`).  ``noise <= 0``: a copy.
    """
    if noise <= 0:
        return clean.copy()
    if noise_model == "isotropic":
        return clean + rng.normal(0.0, noise, size=clean.shape)
    return clean + noise * depth_draws(clean, noise_model, rng)[:, None] * normals


def depth_draws(points, noise_model, rng):
    """(n,) unit-variance depth noise at ``points`` (n, d): one normal draw per
    point, or for ``correlated`` those draws averaged by a Gaussian of
    :data:`CORRELATION_SPACINGS` median nearest-neighbour distances between
    the points as given (the clean surface points of a scan, a height map's
    plane coordinates), sparse over the pairs within its cut, each point's
    mean scaled back to unit variance (so the noise is as strong at the
    scan's border as inside).  The cut holds about 60 neighbours a point:
    about 4 kB of memory a point (0.57 GB at 150k points on a grid)."""
    n = len(points)
    white = rng.standard_normal(n)
    if noise_model != "correlated" or n < 2:
        return white
    tree = cKDTree(points)
    length = CORRELATION_SPACINGS * float(np.median(tree.query(points, k=2)[0][:, 1]))
    pairs = tree.query_pairs(_CORRELATION_REACH * length, output_type="ndarray")
    own = np.arange(n)
    i = np.concatenate([pairs[:, 0], pairs[:, 1], own])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], own])
    w = np.exp(-np.sum((points[i] - points[j]) ** 2, axis=1) / (2.0 * length * length))
    mix = sparse.csr_matrix((w, (i, j)), shape=(n, n))
    return (mix @ white) / np.sqrt(mix.multiply(mix).sum(axis=1).A1)
