"""Metric neighbourhoods shared by the stages: the scan's own length scale and
masks grown by a distance (KD-trees, no mesh graph)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .threads import chunk_threads, each_chunk, query_workers


def fixed_subset(population, k: int, seed: int = 0) -> np.ndarray:
    """At most ``k`` of ``population`` (an index array, or n for 0..n-1): all
    of them, or a fixed-seed random subset, sorted.  The stages that decide
    something on a subset of a large scan draw it here."""
    idx = np.arange(population) if np.ndim(population) == 0 else np.asarray(population)
    if idx.size <= k:
        return idx
    return np.sort(np.random.default_rng(seed).choice(idx, k, replace=False))


#: Neighbours counted by :func:`neighbourhood_scale`: the ball holding ~15
#: neighbours, enough to average the noise of a height by about 1/4.
SCALE_NEIGHBOURS = 16

#: Vertices sampled by :func:`neighbourhood_scale` (a median of 5000 distances
#: is stable to about 1 %).
SCALE_SAMPLE = 5000


def neighbourhood_scale(points: np.ndarray, k: int = SCALE_NEIGHBOURS, sample: int = SCALE_SAMPLE, seed: int = 0,
                        tree: cKDTree | None = None) -> float:
    """Median distance from a vertex to its ``k``-th nearest neighbour
    (points (n, 3); a random sample of ``sample`` vertices).  Unlike edge
    lengths it is not inflated by the noise on dense scans."""
    n = points.shape[0]
    if n < 2:
        return 0.0
    tree = tree or cKDTree(points)
    rng = np.random.default_rng(seed)
    idx = rng.choice(n, min(n, sample), replace=False)
    d, _ = tree.query(points[idx], k=[min(k, n)])
    return float(np.median(d))


def scan_size(points: np.ndarray, tree: cKDTree | None = None, seed: int = 0) -> float:
    """The square root of the area the scan covers, from its sampling alone: the
    ball of radius r (:func:`neighbourhood_scale`) holds k neighbours, so the
    n vertices cover about n pi r^2 / k.  A length in the scan's own units, for
    what the scan's shape sets (a gap the smoothing must not bridge)."""
    n = points.shape[0]
    r = neighbourhood_scale(points, seed=seed, tree=tree)
    return float(r * np.sqrt(np.pi * n / SCALE_NEIGHBOURS))


def mean_spacing(size: float, n: int) -> float:
    """The mean vertex spacing of ``n`` vertices over a scan of ``size``
    (:func:`scan_size`): the side of the square each one covers."""
    return float(size / np.sqrt(max(n, 1)))


#: A relief height used as a length (a safety margin, a training strip, a
#: reach) is at most this share of the scan's size: a height is a length only
#: where z and (x, y) are in the same units, which a height map's depth counts
#: and pixels are not.  Well above the reliefs' own proportions (0.76 mm
#: reliefs on 100 x 80 mm scans, 0.25 mm on a 25 mm coin: about 1 %; 3.3 x
#: that for the strips; a 1.5 mm box on a 40 mm plate: 4 %).  A taller relief
#: is read as a depth map in other units first (:data:`DEPTH_TARGET_SHARE`).
LENGTH_SHARE = 0.05

#: The largest share of the scan's size a relief's height (the 99.5th
#: percentile over a stiff field, rim included) is taken to be: a taller
#: relief is read as a depth map whose z is in other units than x and y, and
#: its working copy is flattened along z to this share (:func:`depth_factor`).
#: One value for the detection and the target, so the working copy does not
#: jump as a scan's z units cross a threshold: every depth map of a relief
#: taller than this gives the same working copy.  Reliefs in one unit sit
#: below it (0.76 mm on 100 x 80 mm scans, 0.25 mm on a 25 mm coin: about
#: 1 %) or are flattened a little (a 1.5 mm box on a 40 mm plate: 4 %).
DEPTH_TARGET_SHARE = 0.015


def capped_length(length: float, size: float) -> float:
    """``length`` (from a relief height), at most :data:`LENGTH_SHARE` x ``size``."""
    return float(min(length, LENGTH_SHARE * size))


def depth_factor(height: float, size: float) -> float:
    """How many times a relief of ``height`` on a scan of ``size`` is taken to
    be exaggerated along z: 1 up to :data:`DEPTH_TARGET_SHARE` of the size;
    above it the factor that brings it there (continuous in the height)."""
    if size > 0 and height > DEPTH_TARGET_SHARE * size:
        return float(height / (DEPTH_TARGET_SHARE * size))
    return 1.0


#: A relief height used as a length (a training strip's unit) is at least this
#: many mean vertex spacings: strips a few relief heights wide held no vertex
#: where the relief is lower than the sampling is fine (a 0.05 mm relief at a
#: 0.28 mm spacing; a height map in pixels whose z is in millimetres, its
#: 0.25 mm coin a tenth of a 3-pixel spacing tall), and the refine stage
#: stopped.  One spacing, not more: the 30k coins' 0.14-0.28 mm reliefs at
#: 0.128 mm keep their strips (a floor of 2 moved 8 of 18 random coins by
#: -0.014 to +0.035 IoU).
MIN_LENGTH_SPACINGS = 1.0

#: A relief height under this share of the scan's size is none: a float32
#: PLY's coordinates round off at 6e-8 of their size, and a bare field read
#: without noise has heights of that order (or the estimate's 1e-12 floor).
NO_HEIGHT_SHARE = 1e-6


def relief_length(height: float, size: float, spacing: float = 0.0) -> float:
    """A relief ``height`` used as a length, in the units of x and y
    (:func:`depth_factor`): at most :data:`DEPTH_TARGET_SHARE` x ``size``,
    at least :data:`MIN_LENGTH_SPACINGS` x the vertex ``spacing``; none
    (0: no strips, and the refine stage says so) for no relief, a height
    under :data:`NO_HEIGHT_SHARE` of the size."""
    if not height > NO_HEIGHT_SHARE * size:
        return 0.0
    return max(capped_length(height / depth_factor(height, size), size), MIN_LENGTH_SPACINGS * spacing)


def near_mask(points: np.ndarray, mask: np.ndarray, radius: float) -> np.ndarray:
    """``mask`` (n,) grown by ``radius``: the points (n, 3) within ``radius`` of
    a masked point (the mask itself when ``radius`` <= 0)."""
    mask = np.asarray(mask, dtype=bool)
    if radius <= 0 or not mask.any():
        return mask.copy()
    rest = np.flatnonzero(~mask)
    d, _ = cKDTree(points[mask]).query(points[rest], k=1, distance_upper_bound=radius, workers=query_workers())
    out = mask.copy()
    out[rest] = np.isfinite(d)
    return out


def local_linear(values: np.ndarray, points: np.ndarray, coords: np.ndarray, index: np.ndarray, radius: float,
                 tree: cKDTree, k: int, usable: np.ndarray | None = None) -> np.ndarray:
    """Local-linear smoothing of ``values`` at the vertices ``index`` (m,):
    :func:`local_linear_at` their own positions and coordinates."""
    index = np.asarray(index)
    return local_linear_at(values, coords, points[index], coords[index], radius, tree, k, usable)


#: Queries a local-linear smoothing solves at a time, and the neighbour rows
#: (queries x k) it holds at most, over all its threads: 20,000 x 200, the
#: largest neighbourhood of the per-vertex smoothings, a few hundred MB of
#: work space.  Wider
#: neighbourhoods (the boundary's curvature correction) take fewer queries.
LOCAL_LINEAR_CHUNK = 20_000
LOCAL_LINEAR_WORK = 4_000_000


def local_linear_at(values: np.ndarray, coords: np.ndarray, at_points: np.ndarray, at_coords: np.ndarray,
                    radius: float, tree: cKDTree, k: int, usable: np.ndarray | None = None,
                    bounded: bool = False) -> np.ndarray:
    """Local-linear smoothing of ``values`` (n,) evaluated at ``at_points``.

    ``tree`` is built on the n positions the neighbours and the Gaussian
    weights ``exp(-2 (r / radius)^2)`` are taken in (``at_points`` (m, d)
    are in the same space);  coords : (n, 2) local surface coordinates the
    plane ``a + b . (x - x_q)`` is fitted over, ``at_coords`` (m, 2) the
    query's (any smooth parametrisation: only the intercept is returned,
    which is invariant to a local affine change);  k : most neighbours
    (within 1.5 radius);  usable : (n,) bool, neighbours allowed (all if
    None);  bounded : each value is clipped to its neighbours' range (a query
    at the edge of the data, where the plane would extrapolate).  Returns
    (m,) float, NaN where fewer than 3 usable neighbours or a degenerate
    neighbourhood.
    """
    m = at_points.shape[0]
    out = np.full(m, np.nan)
    k = int(min(k, tree.n))

    def smooth(part):
        out[part] = _local_linear_chunk(values, coords, at_points[part], at_coords[part], radius, tree, k,
                                        usable, bounded)

    # the work space is shared by the threads (the results do not depend on the chunks)
    each_chunk(smooth, m, max(1, min(LOCAL_LINEAR_CHUNK, LOCAL_LINEAR_WORK // (max(k, 1) * chunk_threads()))))
    return out


def _weighted_moments(w: np.ndarray, px: np.ndarray, py: np.ndarray, v: np.ndarray):
    """The normal equations (A (c, 3, 3), b (c, 3)) of the weighted plane fits
    ``v ~ a + b_x px + b_y py`` of c neighbourhoods (each argument (c, k)),
    from their nine weighted sums: the (c, k, 3) design array and its
    three-operand products took three quarters of a smoothing's time."""
    wx, wy = w * px, w * py
    s = [x.sum(axis=1) for x in (w, wx, wy, wx * px, wx * py, wy * py, w * v, wx * v, wy * v)]
    A = np.stack([s[0], s[1], s[2], s[1], s[3], s[4], s[2], s[4], s[5]], axis=1).reshape(-1, 3, 3)
    return A, np.stack(s[6:], axis=1)


def _local_linear_chunk(values, coords, q, qc, radius, tree, k, usable, bounded) -> np.ndarray:
    """:func:`local_linear_at` of one chunk of queries q (c, d), qc (c, 2)."""
    d, nb = tree.query(q, k=k, distance_upper_bound=1.5 * radius, workers=query_workers())
    if d.ndim == 1:
        d, nb = d[:, None], nb[:, None]
    ok = np.isfinite(d)
    nb = np.where(ok, nb, 0)
    if usable is not None:
        ok &= usable[nb]
    w = np.where(ok, np.exp(-2.0 * (np.where(ok, d, 0.0) / radius) ** 2), 0.0)
    A, b = _weighted_moments(w, coords[:, 0][nb] - qc[:, :1], coords[:, 1][nb] - qc[:, 1:], values[nb])
    # a tiny ridge on the slope keeps collinear neighbourhoods solvable
    scale = np.einsum("nii->n", A[:, 1:, 1:])[:, None, None] + 1e-30
    A[:, 1:, 1:] += 1e-9 * scale * np.eye(2)
    good = ok.sum(axis=1) >= 3
    sol = np.full((q.shape[0], 3), np.nan)
    if good.any():
        sol[good] = np.linalg.solve(A[good], b[good][..., None])[..., 0]
    if bounded:
        vals = values[nb]
        sol[:, 0] = np.clip(sol[:, 0], np.where(ok, vals, np.inf).min(axis=1), np.where(ok, vals, -np.inf).max(axis=1))
    return sol[:, 0]
