"""The relief flattened and as a height map: lengths measured along the fitted
background, not along its parameters (the paper's future work).

The background ``S`` is sampled on a grid of its parameter square and
flattened as-rigid-as-possible (:func:`flattening`: the local/global
iterations of Liu et al. 2008, cotangent weights, started from the lengths
along the parameter lines).  A developable background (a plane, a cylinder,
a cone) is flattened without distortion whatever its parametrisation's
lines; a doubly curved one (a dome) has its unavoidable stretch spread
evenly.  A vertex's flattened position is its foot point's, looked up in the
grid (bilinear), and its height is kept as z.

Everything is a pure function of arrays; :mod:`meshfilters.export` writes
the files.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import FitError
from .bspline import BSplineSurface, grid_faces
from .neighbours import local_linear_at, scan_size

#: Samples per parameter direction of the flattening grid: bilinear lookup
#: between samples is within ~0.005 mm of the map on the R 50 cylinder's
#: 100 mm patch (the map's second derivative is largest at the patch's sides).
FLAT_SAMPLES = 129

#: Local/global rounds of the flattening: from the parameter lines' lengths the
#: energy settles in a few rounds on a developable background.
FLAT_ROUNDS = 12

#: A pixel of the height map further than this many pixels (or vertex
#: spacings, whichever is larger) from every vertex has no data (NaN): the
#: scan's border and its holes stay empty instead of being bridged.
EMPTY_DISTANCE = 1.5

#: Radius of the height map's local-linear smoothing, in vertex spacings (the
#: Gaussian's sigma is half of it).  A pixel averages only vertices of its own
#: label, so the relief's heights are not smoothed into the background's
#: across the step's foot, and a wider radius pays: mean error at the relief's
#: pixels on the R 50 cylinder 0.0295 mm at 100k and 0.0375 mm at 40k with
#: 2 spacings, against 0.0318 / 0.0379 mm for the best label-blind radius
#: (1.5; 0.044 mm linearly interpolated at 100k).
SMOOTHING_SPACINGS = 2.0

#: Neighbours of a pixel's fit at most: the ball of 1.5 radii holds about 28
#: at the default radius.
SMOOTHING_NEIGHBOURS = 48


@dataclass(frozen=True)
class Flattening:
    """The background's flattened grid: ``x[i, j], y[i, j]`` the plane position
    of ``S(t[i], t[j])`` (origin at the patch's centre, x along the u-lines
    there)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def __call__(self, uv: np.ndarray) -> np.ndarray:
        """(m, 2) parameters in [0, 1]^2 -> (m, 2) plane positions (x, y)."""
        from scipy.interpolate import RegularGridInterpolator

        uv = np.clip(np.asarray(uv, dtype=np.float64).reshape(-1, 2), 0.0, 1.0)
        return np.column_stack([RegularGridInterpolator((self.t, self.t), tab)(uv) for tab in (self.x, self.y)])


def _line_lengths(P: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(r, r, 2) lengths along the parameter lines of the grid ``P`` (r, r, 3)
    from the centre lines: the start of the flattening."""
    from scipy.integrate import cumulative_trapezoid  # lazy: only the exports need it
    du = np.linalg.norm(np.gradient(P, t, axis=0), axis=2)
    dv = np.linalg.norm(np.gradient(P, t, axis=1), axis=2)
    x = cumulative_trapezoid(du, t, axis=0, initial=0.0)
    y = cumulative_trapezoid(dv, t, axis=1, initial=0.0)
    mid = t.size // 2
    return np.stack([x - x[mid:mid + 1, :], y - y[:, mid:mid + 1]], axis=-1)


def _triangle_frames(P: np.ndarray, F: np.ndarray):
    """Each triangle's vertices in an isometric 2-D frame of its own, (f, 3, 2),
    and the cotangent of each corner's angle, (f, 3)."""
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    e1, e2 = b - a, c - a
    l1 = np.linalg.norm(e1, axis=1)
    ex = e1 / l1[:, None]
    x2 = np.einsum("ij,ij->i", e2, ex)
    y2 = np.linalg.norm(e2 - x2[:, None] * ex, axis=1)
    Q = np.zeros((F.shape[0], 3, 2))
    Q[:, 1, 0], Q[:, 2, 0], Q[:, 2, 1] = l1, x2, y2
    cot = np.empty((F.shape[0], 3))
    for k in range(3):  # the corner k, between the edges to the other two
        u, w = Q[:, (k + 1) % 3] - Q[:, k], Q[:, (k + 2) % 3] - Q[:, k]
        cot[:, k] = np.einsum("ij,ij->i", u, w) / np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])
    return Q, cot


def _closest_rotations(J: np.ndarray) -> np.ndarray:
    """(f, 2, 2) rotations closest to ``J`` (f, 2, 2) (polar decomposition)."""
    U, _, Vt = np.linalg.svd(J)
    R = U @ Vt
    flip = np.linalg.det(R) < 0
    U[flip, :, 1] *= -1.0
    R[flip] = U[flip] @ Vt[flip]
    return R


def flattening(surface: BSplineSurface, samples: int = FLAT_SAMPLES, rounds: int = FLAT_ROUNDS) -> Flattening:
    """The as-rigid-as-possible flattening of ``surface`` (see the module)."""
    from scipy.sparse.linalg import splu
    t = np.linspace(0.0, 1.0, samples)
    uu, vv = np.meshgrid(t, t, indexing="ij")
    P = surface.evaluate(np.column_stack([uu.ravel(), vv.ravel()])).reshape(samples, samples, 3)
    X = _line_lengths(P, t).reshape(-1, 2)
    F = grid_faces(samples, samples)
    Q, cot = _triangle_frames(P.reshape(-1, 3), F)
    n = X.shape[0]
    # half-edge (i, j) opposite corner k, weight cot_k / 2
    ii = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    jj = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    dq = np.concatenate([Q[:, 1] - Q[:, 2], Q[:, 2] - Q[:, 0], Q[:, 0] - Q[:, 1]])  # q_i - q_j
    tri = np.tile(np.arange(F.shape[0]), 3)
    L = sp.coo_matrix((np.concatenate([w, w, -w, -w]), (np.concatenate([ii, jj, ii, jj]),
                                                        np.concatenate([ii, jj, jj, ii]))), shape=(n, n)).tocsc()
    pin = (samples // 2) * samples + samples // 2  # the centre stays at the origin
    free = np.setdiff1d(np.arange(n), [pin])
    solve = splu(L[free][:, free].tocsc())
    for _ in range(rounds):
        du = X[ii] - X[jj]
        J = np.zeros((F.shape[0], 2, 2))
        np.add.at(J, tri, w[:, None, None] * du[:, :, None] * dq[:, None, :])
        R = _closest_rotations(J)
        rhs = np.zeros((n, 2))
        r = w[:, None] * np.einsum("fab,fb->fa", R[tri], dq)
        np.add.at(rhs, ii, r)
        np.add.at(rhs, jj, -r)
        X = np.zeros((n, 2))
        X[free] = np.column_stack([solve.solve(rhs[free, 0]), solve.solve(rhs[free, 1])])
    X = X.reshape(samples, samples, 2)
    mid = samples // 2
    d = X[mid + 1, mid] - X[mid - 1, mid]  # the u-line's direction at the centre becomes +x
    c, s = d / np.linalg.norm(d)
    rot = np.array([[c, s], [-s, c]])
    X = X @ rot.T
    return Flattening(t, X[..., 0], X[..., 1])


def flatten(surface: BSplineSurface, points: np.ndarray, foot_uv: np.ndarray, height: np.ndarray,
            flat: Flattening | None = None) -> np.ndarray:
    """The vertices flattened onto z = 0: (x, y) the lengths of their foot
    points along the background, z their signed height (positive on the side
    the heights are, so a raised relief is raised here too).  The footprint
    is seen from that side and turned as the scan is seen from it
    (:func:`as_seen`): lettering reads as on the scan, the right way up.
    points (n, 3), foot_uv (n, 2), height (n,) -> (n, 3)."""
    flat = flat or flattening(surface)
    h = np.asarray(height, dtype=np.float64)
    xy = flat(foot_uv)
    D = surface.derivatives(foot_uv, 1)  # the feet and their S_u x S_v, once for both turns
    n = np.cross(D[1, 0], D[0, 1])
    side = handedness(points, D[0, 0], n, h)
    if side < 0:
        xy[:, 1] = -xy[:, 1]
    unit = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return np.column_stack([as_seen(xy, points, side * unit.mean(axis=0)), h])


def as_seen(xy: np.ndarray, points: np.ndarray, outward: np.ndarray) -> np.ndarray:
    """``xy`` (m, 2) turned about the origin to match the scan ``points`` as
    seen along ``outward`` (their mean outward normal, any length), with the
    scan's x axis to the right (its y axis where x is along the normal): the
    best rotation, no mirror."""
    n = outward / np.linalg.norm(outward)
    axis = np.eye(3)[0] if abs(n[0]) < 0.9 else np.eye(3)[1]
    e1 = axis - (axis @ n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    d = np.asarray(points, dtype=np.float64) - points.mean(axis=0)
    target = np.column_stack([d @ e1, d @ e2])
    M = (xy - xy.mean(axis=0)).T @ (target - target.mean(axis=0))
    ang = np.arctan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1])  # the rotation maximising sum <R a, b>
    c, s = np.cos(ang), np.sin(ang)
    return xy @ np.array([[c, s], [-s, c]])


def handedness(points: np.ndarray, feet: np.ndarray, normals: np.ndarray, height: np.ndarray) -> int:
    """+1 if ``normals`` (S_u x S_v at the ``feet``) point to the side of
    positive heights, else -1 (from the offsets of the points from their
    feet, weighted by the heights)."""
    off = np.einsum("ij,ij->i", np.asarray(points, dtype=np.float64) - feet, normals)
    return 1 if float(np.dot(off, height)) >= 0 else -1


@dataclass(frozen=True)
class HeightMap:
    """The offset field on a regular grid of the flattened plane.

    image : (rows, cols) float32, the height at each pixel centre (NaN where
    there is no data); row r, column c is at ``x = origin[0] + (c + 1/2)
    pixel``, ``y = origin[1] + (rows - r - 1/2) pixel`` (row 0 on top, y up,
    as an image is viewed);  label : (rows, cols) bool relief at the pixel
    (nearest vertex's label), False where there is no data."""

    image: np.ndarray
    label: np.ndarray
    pixel: float
    origin: tuple[float, float]

    def centres(self) -> np.ndarray:
        """(rows, cols, 2) x, y of every pixel centre."""
        return pixel_centres(self.image.shape, self.pixel, self.origin)


def pixel_centres(shape: tuple[int, int], pixel: float, origin: tuple[float, float]) -> np.ndarray:
    """(rows, cols, 2) x, y of the pixel centres of a grid (see :class:`HeightMap`)."""
    rows, cols = shape
    x = origin[0] + (np.arange(cols) + 0.5) * pixel
    y = origin[1] + (rows - np.arange(rows) - 0.5) * pixel
    X, Y = np.meshgrid(x, y)
    return np.stack([X, Y], axis=-1)


def vertex_spacing(xy: np.ndarray) -> float:
    """Typical distance between neighbouring points of a 2-D sampling (m, 2):
    the size they cover (:func:`~meshfilters.core.neighbours.scan_size`) over
    the square root of their number."""
    return scan_size(np.column_stack([xy, np.zeros(len(xy))])) / float(np.sqrt(len(xy)))


def _smoothed(h, xy, q, q_label, label, radius, tree) -> np.ndarray:
    """Local-linear heights at the pixels ``q`` from the vertices of each
    pixel's own label (``q_label``, ``label``), from every vertex where that
    leaves too few."""
    out = np.full(q.shape[0], np.nan)
    for side in (True, False):
        sel = np.flatnonzero(q_label == side)
        out[sel] = local_linear_at(h, xy, q[sel], q[sel], radius, tree, SMOOTHING_NEIGHBOURS, usable=label == side,
                                   bounded=True)
    few = np.flatnonzero(~np.isfinite(out))
    out[few] = local_linear_at(h, xy, q[few], q[few], radius, tree, SMOOTHING_NEIGHBOURS, bounded=True)
    return out


def height_map(flat: np.ndarray, label: np.ndarray, pixel: float = 0.0, smoothing: float = SMOOTHING_SPACINGS,
               max_pixels: int = 50_000_000) -> HeightMap:
    """Resample the flattened vertices (n, 3; :func:`flatten`) on a regular
    grid.  The label at a pixel is the nearest vertex's, the height the
    local-linear fit of the heights of the vertices of that label within
    ``smoothing`` vertex spacings (Gaussian weights; all labels where one has
    too few; 0: linear interpolation of the Delaunay triangles).  ``pixel`` =
    0: the vertex spacing."""
    from scipy.interpolate import LinearNDInterpolator
    flat = np.asarray(flat, dtype=np.float64)
    if flat.shape[0] < 3:
        raise FitError(f"a height map needs at least 3 vertices on the background, got {flat.shape[0]}")
    xy, h = flat[:, :2], flat[:, 2]
    spacing = vertex_spacing(xy)
    pixel = float(pixel) if pixel > 0 else spacing
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    cols, rows = (int(np.ceil(s / pixel)) + 1 for s in hi - lo)
    if rows * cols > max_pixels:
        raise FitError(f"a {cols} x {rows} height map (pixel {pixel:.4g}) is over {max_pixels} pixels; "
                       "choose a larger pixel")
    origin = (float(lo[0] - pixel / 2), float(lo[1] - pixel / 2))
    q = pixel_centres((rows, cols), pixel, origin).reshape(-1, 2)
    tree = cKDTree(xy)
    dist, nearest = tree.query(q)
    near = dist <= EMPTY_DISTANCE * max(pixel, spacing)
    label = np.asarray(label, bool)
    lab = np.zeros(q.shape[0], bool)
    lab[near] = label[nearest[near]]
    img = np.full(q.shape[0], np.nan)
    if smoothing > 0:
        img[near] = _smoothed(h, xy, q[near], lab[near], label, smoothing * spacing, tree)
    else:
        img[near] = LinearNDInterpolator(xy, h)(q[near])
    lab &= np.isfinite(img)  # no label where there is no height
    return HeightMap(img.reshape(rows, cols).astype(np.float32), lab.reshape(rows, cols), pixel, origin)
