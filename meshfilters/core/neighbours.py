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


def near_mask(points: np.ndarray, mask: np.ndarray, radius: float, query: np.ndarray | None = None) -> np.ndarray:
    """Which of ``query`` (m, 3; default ``points``) lie within ``radius`` of a
    ``mask`` point of ``points`` (n, 3).  With the default query and ``radius``
    <= 0 this is the mask itself: ``mask`` grown by ``radius``."""
    mask = np.asarray(mask, dtype=bool)
    q = points if query is None else query
    if radius <= 0 or not mask.any():
        return mask.copy() if query is None else np.zeros(q.shape[0], dtype=bool)
    d, _ = cKDTree(points[mask]).query(q, k=1, distance_upper_bound=radius)
    return np.isfinite(d)
