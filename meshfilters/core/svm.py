"""SVM refinement of the relief segmentation (paper Sec. 4.2).

Training data come from strips on both sides of the coarse boundary, of width
just over 3x the relief height, labelled by their side; the classifier is
LIBSVM's RBF C-SVC (scikit-learn's SVC) on scaled per-vertex features; every
vertex of the patch is then classified, training points included.

Features (the swappable piece, chosen by name):

``u``, ``v``  foot-point parameters (scaled by ``uv_weight``)
``h``         signed height times the relief sign (raised = positive)
``l``         planarity (signed distance to the neighbourhood plane)
``hs``        height averaged over a small metric neighbourhood (noise / sqrt(k))
"""
from __future__ import annotations

import importlib
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import FitError
from .threads import query_workers

FEATURE_SETS = ("h", "h,l", "h,hs", "hs", "hs,l", "h,hs,l", "u,v,h,l", "u,v,h")

#: Most training vertices (a class-balanced random subset of the strips):
#: LIBSVM's training time grows about quadratically, and the README's
#: ablation saw no gain above a few thousand.
MAX_TRAIN = 4000


def start_import() -> None:
    """Start importing scikit-learn (0.6-0.7 s, most of it scipy.stats) on a
    background thread, unless it is imported already.  The SVM stage calls
    this before its KD-tree and sparse work, which runs in C without the
    interpreter lock: the import then costs 0.2 s of the stage instead of
    0.7 s.  (Earlier, beside numpy-heavy Python, it only moved the time.)
    :func:`train_and_classify`'s own import waits for it, or raises its error."""
    if "sklearn.svm" not in sys.modules:
        threading.Thread(target=_import_sklearn, name="import sklearn", daemon=True).start()


def _import_sklearn() -> None:
    try:
        importlib.import_module("sklearn.svm")
    except Exception:  # the main thread's own import reports it
        pass


@dataclass
class SVMResult:
    """label : (n,) bool relief;  train_index : (k,) vertex indices used for
    training, train_label : (k,) their strip side;  n_support : support vectors;
    strip_width : width of each strip (mesh units);  seconds_train / _predict."""

    label: np.ndarray
    train_index: np.ndarray
    train_label: np.ndarray
    n_support: int
    strip_width: float
    seconds_train: float
    seconds_predict: float


def distance_to_boundary(points: np.ndarray, mask: np.ndarray, adjacency, limit: float = np.inf) -> np.ndarray:
    """Euclidean distance of every vertex to the nearest boundary vertex of ``mask``
    (a vertex of the mask with a neighbour outside it, or vice versa); inf
    beyond ``limit`` (the search stops there: the strips need only the near ones).

    points : (n, 3), mask : (n,) bool, adjacency : (n, n) sparse.  Returns (n,).
    """
    m = mask.astype(np.int8)
    A = adjacency.tocsr()
    # number of neighbours on the other side
    other = np.asarray(A @ (1 - m)).ravel() * m + np.asarray(A @ m).ravel() * (1 - m)
    bnd = np.flatnonzero(other > 0)
    if bnd.size == 0:
        return np.full(points.shape[0], np.inf)
    d, _ = cKDTree(points[bnd]).query(points, k=1, distance_upper_bound=limit, workers=query_workers())
    return d


def relief_height_estimate(h_signed: np.ndarray, coarse: np.ndarray) -> float:
    """Typical relief height: the 90th percentile of the (sign-corrected) height
    inside the coarse region."""
    inside = h_signed[coarse]
    if inside.size == 0:
        raise FitError("the coarse region is empty: nothing to train the relief class on")
    return float(max(np.percentile(inside, 90), 1e-12))


@dataclass(frozen=True)
class Balls:
    """The balls of one radius round every point: the neighbour pairs
    ``i < j`` (int32) within the radius of each other and the number of
    neighbours of each point (itself not counted)."""

    i: np.ndarray
    j: np.ndarray
    count: np.ndarray

    def sums(self, values: np.ndarray) -> np.ndarray:
        """Sum of ``values`` (n,) over each point's neighbours."""
        n = self.count.size
        return (np.bincount(self.i, weights=values[self.j], minlength=n)
                + np.bincount(self.j, weights=values[self.i], minlength=n))


def ball_neighbours(points: np.ndarray, radius: float, tree: cKDTree | None = None) -> Balls:
    """The :class:`Balls` of ``radius`` round the points (n, 3): found once by
    the KD-tree (each pair once: 1.7 s for a 2M scan, where the symmetric
    distance matrix took 4.3 s) and reused by every :func:`smoothed` of the
    same points."""
    tree = tree or cKDTree(points)
    pairs = tree.query_pairs(radius, output_type="ndarray").astype(np.int32, copy=False)
    i, j = pairs[:, 0], pairs[:, 1]
    n = points.shape[0]
    return Balls(i, j, np.bincount(i, minlength=n) + np.bincount(j, minlength=n))


def smoothed(values: np.ndarray, points: np.ndarray, radius: float, tree: cKDTree | None = None,
             ball: Balls | None = None) -> np.ndarray:
    """Centre-weighted mean of ``values`` over the ball of ``radius`` around
    each point: the point itself counts twice, each other point in the ball
    once (the weighting every benchmark in the README was measured with).
    values : (n,) -> (n,).  ``ball`` : :func:`ball_neighbours` of the points
    and radius, when the caller has it (the SVM rounds smooth new heights over
    the same balls)."""
    ball = ball_neighbours(points, radius, tree) if ball is None else ball
    values = np.asarray(values, dtype=np.float64)
    return (2.0 * values + ball.sums(values)) / (2.0 + ball.count)


def build_features(names: tuple[str, ...], uv: np.ndarray, h_signed: np.ndarray, planarity: np.ndarray | None,
                   h_smooth: np.ndarray | None, height: float, uv_weight: float) -> np.ndarray:
    """Stack the named features, each on a scale where the relief spans ~[0, 1]:
    heights and planarity divided by the relief height, (u, v) by ``1/uv_weight``.

    Returns (n, len(names)) float.
    """
    cols = []
    for nm in names:
        if nm == "u":
            cols.append(uv[:, 0] * uv_weight)
        elif nm == "v":
            cols.append(uv[:, 1] * uv_weight)
        elif nm == "h":
            cols.append(h_signed / height)
        elif nm == "hs":
            cols.append(h_smooth / height)
        elif nm == "l":
            cols.append(planarity / height)
        else:
            raise FitError(f"unknown SVM feature '{nm}'")
    return np.column_stack(cols)


class MinMaxScaler11:
    """LIBSVM's svm-scale: each feature linearly to [-1, 1] over the training
    data (robust ends: 0.5 and 99.5 percentiles), applied unclipped to all data."""

    def fit(self, X):
        lo = np.percentile(X, 0.5, axis=0)
        hi = np.percentile(X, 99.5, axis=0)
        self.lo_ = lo
        self.span_ = np.where(hi - lo > 1e-12, hi - lo, 1.0)
        return self

    def transform(self, X):
        return 2.0 * (X - self.lo_) / self.span_ - 1.0


def train_and_classify(X: np.ndarray, coarse: np.ndarray, dist: np.ndarray, strip_width: float,
                       candidates: np.ndarray, C: float = 1.0, kernel_gamma: float = 0.0,
                       max_train: int = MAX_TRAIN, seed: int = 0, chunk: int = 50_000,
                       inner_offset: float = 0.0) -> SVMResult:
    """Train an RBF SVC on the two strips and classify ``candidates``.

    X : (n, d) features;  coarse : (n,) bool;  dist : (n,) distance to the coarse
    boundary;  candidates : (n,) bool vertices to classify (the patch).
    inner_offset : the relief-side strip starts this far inside the coarse
    boundary (the coarse region's safety margin is background, not relief).
    kernel_gamma = 0 means LIBSVM's default 1 / d.  The training set is a
    class-balanced random subset of at most ``max_train`` strip vertices.
    """
    from sklearn.svm import SVC

    pos = np.flatnonzero(candidates & coarse & (dist > inner_offset) & (dist <= inner_offset + strip_width))
    neg = np.flatnonzero(candidates & ~coarse & (dist <= strip_width))
    if pos.size < 10 or neg.size < 10:
        raise FitError(f"the training strips are too small ({pos.size} relief-side and {neg.size} background-side vertices)")
    rng = np.random.default_rng(seed)
    half = max_train // 2
    pos = rng.choice(pos, min(half, pos.size), replace=False)
    neg = rng.choice(neg, min(half, neg.size), replace=False)
    idx = np.sort(np.concatenate([pos, neg]))
    y = coarse[idx].astype(np.int8)
    scaler = MinMaxScaler11().fit(X[idx])
    g = kernel_gamma if kernel_gamma > 0 else 1.0 / X.shape[1]
    t0 = time.perf_counter()
    svc = SVC(C=C, kernel="rbf", gamma=g, random_state=seed, cache_size=500)
    svc.fit(scaler.transform(X[idx]), y)
    t1 = time.perf_counter()
    label = np.zeros(X.shape[0], dtype=bool)
    cand = np.flatnonzero(candidates)
    Xc = scaler.transform(X[cand])
    label[cand] = predict(svc, Xc, chunk)
    t2 = time.perf_counter()
    return SVMResult(label, idx, y, int(svc.n_support_.sum()), strip_width, t1 - t0, t2 - t1)


def predict(svc, X: np.ndarray, chunk: int = 50_000, grid: int = 4096) -> np.ndarray:
    """``svc.predict(X) > 0`` for every row, fast for one feature.

    With one feature the decision function f is a smooth function of a
    scalar: it is evaluated on ``grid`` sorted nodes spanning the data and
    interpolated; only rows whose interpolated |f| is within the largest change
    of f between neighbouring nodes (where the sign could differ) are
    evaluated exactly.  The result equals direct prediction.  More features:
    direct prediction in chunks.
    """
    if X.shape[1] == 1 and X.shape[0] > 4 * grid:
        x = X[:, 0]
        nodes = np.linspace(x.min(), x.max(), grid)
        f = svc.decision_function(nodes[:, None])
        fi = np.interp(x, nodes, f)
        tol = 2.0 * np.abs(np.diff(f)).max() + 1e-12
        out = fi > 0
        unsure = np.flatnonzero(np.abs(fi) <= tol)
        for lo in range(0, unsure.size, chunk):
            part = unsure[lo:lo + chunk]
            out[part] = svc.decision_function(X[part]) > 0
        return out
    out = np.empty(X.shape[0], dtype=bool)
    for lo in range(0, X.shape[0], chunk):
        out[lo:lo + chunk] = svc.predict(X[lo:lo + chunk]) > 0
    return out
