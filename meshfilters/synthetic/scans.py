"""Assembly of a synthetic scan: sampling, background, relief, noise, truth and meta."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

from .backgrounds import background_domain, background_meta, background_surface, check_background
from .reliefs import STEP_WIDTH, check_relief, relief_fields, relief_meta
from .sampling import NOISE_MODELS, add_noise, sample_and_triangulate

_IGNORE_RADIUS_FRACTION = 0.175  # ignore polygon radius / the patch's smaller side: ~35% across
_STAR_CORNERS = (7, 10)  # the ignore polygon has 7-9 corners (integers' upper end excluded)
_STAR_ANGLE_JITTER = 0.3  # corner angles jittered by +-0.3 of the even angular spacing
_STAR_RADIUS_RANGE = (0.7, 1.3)  # corner radii, relative: irregular, yet still star-shaped
_POLYGON_DECIMALS = 6  # the polygon in the meta JSON, rounded to 1e-6 mm


@dataclass(frozen=True)
class SyntheticScan:
    """A synthetic scan and its exact truth.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3), float64
        Vertex positions in mm, with scanner noise added.
    faces : ndarray, shape (f, 3), int32
        Triangles, consistently oriented so that face normals point out of
        the surface (along the background's outward normal, the side the
        relief is raised towards).
    truth : dict of ndarray
        Per-vertex exact truth (computed from the noiseless construction):

        ``label`` (n,) int8
            1 inside the relief footprint (true height nonzero, including
            the boundary step), else 0.
        ``height`` (n,) float64
            Signed height above the background along its outward normal
            (negative on the relief when engraved); exactly 0 on background.
        ``background_point`` (n, 3) float64
            Noiseless foot point on the background surface.
        ``background_normal`` (n, 3) float64
            Outward unit normal of the background at the foot point.
        ``st`` (n, 2) float64
            Surface coordinates in mm (cylinder: ``s = R * theta``, ``t = y``;
            other backgrounds: the construction's ``x, y``).
        ``hidden`` (n,) bool
            Background vertices an outer contour of the relief would miss:
            internal holes, and pockets behind narrow mouths including the
            mouth channel.  See :func:`relief_fields` for the definition.
        ``outer`` (n,) bool
            Inside the relief's outer contour: ``label | hidden``.
        ``ignore`` (n,) bool
            :func:`make_background_test`: the irregular ignore polygon;
            :func:`make_scan`: equal to ``outer``.
    meta : dict
        JSON-able scalars/strings describing the construction.
    """

    vertices: np.ndarray
    faces: np.ndarray
    truth: dict
    meta: dict


def _check_arguments(background, relief, noise, noise_model):
    check_background(background)
    check_relief(relief)
    if noise < 0:
        raise ParameterError("noise must be >= 0")
    if noise_model not in NOISE_MODELS:
        raise ParameterError(f"noise_model must be one of {NOISE_MODELS}; got {noise_model!r}")


def _truth(rel, bp, bn, st):
    """The per-vertex truth dict of :class:`SyntheticScan` (``ignore`` = ``outer``)."""
    return {
        "label": rel["label"].astype(np.int8),
        "height": rel["height"],
        "background_point": bp,
        "background_normal": bn,
        "st": st,
        "hidden": rel["hidden"],
        "outer": rel["outer"],
        "ignore": rel["outer"].copy(),
    }


def _meta(kind, background, relief, engraved, noise, noise_model, seed, n_vertices, relief_height, st, faces,
          grid):
    """The JSON-able construction record of :class:`SyntheticScan`."""
    n = len(st)
    s0, s1, t0, t1 = background_domain(background)
    meta = {
        "kind": kind,
        "background": background,
        "relief": relief,
        "engraved": bool(engraved),
        "noise": float(noise),
        "noise_model": noise_model,
        "seed": int(seed),
        "n_vertices": int(n),
        "n_vertices_requested": int(n_vertices),
        "n_faces": int(len(faces)),
        "relief_height": float(relief_height),
        "step_width": float(STEP_WIDTH),
        "grid_nx": int(grid[0]),
        "grid_ny": int(grid[1]),
        "mean_spacing_mm": float(math.sqrt((s1 - s0) * (t1 - t0) / n)),
        "units": "mm",
    }
    meta.update(background_meta(background))
    meta.update(relief_meta(relief))
    return meta


def _build(background, relief, n_vertices, noise, seed, engraved, relief_height, kind, noise_model="normal"):
    """The scan, and the generator left for the ignore polygon of :func:`make_background_test`."""
    _check_arguments(background, relief, noise, noise_model)
    rng_grid, rng_noise, rng_poly = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    st, faces, nx, ny = sample_and_triangulate(background_domain(background), n_vertices, rng_grid)
    bp, bn = background_surface(background, st)
    rel = relief_fields(relief, st, relief_height=relief_height, engraved=engraved)
    vertices = add_noise(bp + rel["height"][:, None] * bn, bn, noise, noise_model, rng_noise)
    meta = _meta(kind, background, relief, engraved, noise, noise_model, seed, n_vertices, relief_height, st,
                 faces, (nx, ny))
    return SyntheticScan(vertices=vertices, faces=faces, truth=_truth(rel, bp, bn, st), meta=meta), rng_poly


def make_scan(background="cylinder", relief="figure", n_vertices=150_000, noise=0.08, seed=0, engraved=False,
              relief_height=1.0, noise_model="normal") -> SyntheticScan:
    """Build a synthetic relief scan with exact truth.

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`: ``plane`` (100 x 80 mm, tilted 4 deg
        about x and -3 deg about y), ``cylinder`` (R = 50 mm, axis y, 120 mm
        long, 100 deg span facing +z), ``dome`` (100 x 100 mm elliptic
        paraboloid, apex curvature radii 150 / 250 mm) or ``turned_up``
        (100 x 90 mm, flat centre, C2 rims rising 6 mm over the last 15 mm).
    relief : str
        One of :data:`RELIEFS`: ``figure`` (a waving person ~42 x 50 mm with
        3 holes of 2.5 / 3.5 / 3 mm and 2 pockets of 6 / 5.5 mm behind
        mouths 1.2 / 1.8 mm wide), ``lettering`` (the word "BOARD", 18 mm
        letters, 2 mm strokes, 6 counters) or ``none``.
    n_vertices : int
        Approximate number of vertices (within ~1%).
    noise : float
        Standard deviation (mm) of the Gaussian scanner noise; by default
        along the background normal (see ``noise_model``).
    seed : int
        Seed for the sampling jitter and the noise.
    engraved : bool
        Cut the relief into the surface (negative height) instead of raising it.
    relief_height : float
        Height scale of the relief (mm); the top varies in ~[0.35, 1.1] times this.
    noise_model : str
        ``normal`` (default): depth noise along the background normal;
        ``isotropic``: the same sigma on each axis (see the package notes).

    Returns
    -------
    SyntheticScan
        ``vertices`` (n, 3), ``faces`` (f, 3) int32, ``truth`` dict (see
        :class:`SyntheticScan`; ``ignore`` equals ``outer``) and ``meta``.
    """
    scan, _ = _build(background, relief, n_vertices, noise, seed, engraved, relief_height, "scan", noise_model)
    return scan


def _star_polygon(rng, radius):
    """A random star-shaped polygon about (0, 0), corners (k, 2) in angular order."""
    k = int(rng.integers(*_STAR_CORNERS))
    jitter = rng.uniform(-_STAR_ANGLE_JITTER, _STAR_ANGLE_JITTER, k)
    ang = (np.arange(k) + jitter) * (2.0 * math.pi / k) + rng.uniform(0, 2.0 * math.pi)
    rad = radius * rng.uniform(*_STAR_RADIUS_RANGE, k)
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def _inside_polygon(p, poly):
    """Crossing-number point-in-polygon test, vectorised over points (m, 2)."""
    inside = np.zeros(len(p), dtype=bool)
    x, y = p[:, 0], p[:, 1]
    for i in range(len(poly)):  # 7-9 edges
        (x0, y0), (x1, y1) = poly[i - 1], poly[i]
        crosses = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < xc)
    return inside


def make_background_test(background="cylinder", n_vertices=60_000, noise=0.0, seed=0,
                         noise_model="normal") -> SyntheticScan:
    """Plain background with an irregular "ignore area" (the paper's Fig. 2(a) test).

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`.
    n_vertices : int
        Approximate number of vertices.
    noise : float
        Standard deviation (mm) of the Gaussian scanner noise, as in :func:`make_scan`.
    seed : int
        Seed for jitter, noise and the polygon shape.
    noise_model : str
        ``normal`` or ``isotropic``, as in :func:`make_scan`.

    Returns
    -------
    SyntheticScan
        No relief (``label``, ``height``, ``hidden``, ``outer`` all zero);
        ``truth["ignore"]`` marks the vertices whose ``st`` lies inside a
        star-shaped polygon of 7-9 vertices centred on the patch, about 35%
        of the patch's smaller dimension across.  The polygon vertices are in
        ``meta["ignore_polygon_st"]`` (JSON string).
    """
    scan, rng_poly = _build(background, "none", n_vertices, noise, seed, False, 1.0, "background_test", noise_model)
    s0, s1, t0, t1 = background_domain(background)
    radius = _IGNORE_RADIUS_FRACTION * min(s1 - s0, t1 - t0)
    poly = _star_polygon(rng_poly, radius)
    scan.truth["ignore"] = _inside_polygon(scan.truth["st"], poly)
    scan.meta.update(
        ignore_n_vertices=int(len(poly)),
        ignore_radius_mm=float(radius),
        ignore_polygon_st=json.dumps(np.round(poly, _POLYGON_DECIMALS).tolist()),
    )
    return scan
