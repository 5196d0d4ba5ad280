"""Metric neighbourhoods shared by the stages: the scan's own length scale and
masks grown by a distance (KD-trees, no mesh graph)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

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


def relief_length(height: float, size: float) -> float:
    """A relief ``height`` used as a length, in the units of x and y
    (:func:`depth_factor`): at most :data:`DEPTH_TARGET_SHARE` x ``size``."""
    return capped_length(height / depth_factor(height, size), size)


def near_mask(points: np.ndarray, mask: np.ndarray, radius: float) -> np.ndarray:
    """``mask`` (n,) grown by ``radius``: the points (n, 3) within ``radius`` of
    a masked point (the mask itself when ``radius`` <= 0)."""
    mask = np.asarray(mask, dtype=bool)
    if radius <= 0 or not mask.any():
        return mask.copy()
    d, _ = cKDTree(points[mask]).query(points, k=1, distance_upper_bound=radius)
    return np.isfinite(d)
