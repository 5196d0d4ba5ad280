"""Unit tests of ``meshfilters.core.svm`` against cases whose answer is known
analytically (distances to a circle, percentiles of an arithmetic sequence,
means of linear fields, variances of averaged noise, a classifier whose
threshold follows from the data's symmetry)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from meshfilters.core.svm import (FEATURE_SETS, MinMaxScaler11, build_features, distance_to_boundary, predict,
                                  relief_height_estimate, smoothed, train_and_classify)
from meshfilters.core.topology import vertex_adjacency
from meshfilters.errors import FitError


def grid(n: int, spacing: float = 1.0, jitter: float = 0.0, seed: int = 0):
    """An n x n grid of vertices (index i * n + j at (i, j) * spacing, optionally
    jittered by up to ``jitter`` spacings), z = 0, split into two triangles a cell.
    Returns (points (n*n, 3), faces (2 (n-1)^2, 3))."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    xy = np.column_stack([i.ravel(), j.ravel()]).astype(np.float64)
    if jitter:
        xy += np.random.default_rng(seed).uniform(-jitter, jitter, xy.shape)
    a = (i[:-1, :-1] * n + j[:-1, :-1]).ravel()
    faces = np.concatenate([np.column_stack([a, a + n, a + n + 1]), np.column_stack([a, a + n + 1, a + 1])])
    return np.column_stack([xy * spacing, np.zeros(n * n)]), faces


def lattice_count(radius: float) -> int:
    """Number of integer points (a, b) with a^2 + b^2 <= radius^2 (radius in spacings)."""
    r = int(np.ceil(radius))
    a, b = np.mgrid[-r:r + 1, -r:r + 1]
    return int(np.count_nonzero(a * a + b * b <= radius * radius))


# ------------------------------------------------------------ distance_to_boundary
@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_distance_to_boundary_of_a_disc_is_the_distance_to_the_circle(jitter):
    """Boundary vertices are the ends of edges crossing the circle, so each lies
    within one edge length L of it, and every point of the circle lies within L of
    one: the distance to the nearest boundary vertex is | |p - c| - R | +- L."""
    n, h = 61, 0.05
    P, F = grid(n, h, jitter, seed=1)
    c = P[:, :2].mean(axis=0)
    R = 0.9
    r = np.linalg.norm(P[:, :2] - c, axis=1)
    mask = r <= R
    d = distance_to_boundary(P, mask, vertex_adjacency(F, P.shape[0]))
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    L = np.linalg.norm(P[edges[:, 0]] - P[edges[:, 1]], axis=1).max()
    analytic = np.abs(r - R)
    assert d.shape == (n * n,)
    assert np.all(np.abs(d - analytic) <= L + 1e-9)
    if not jitter:
        # a vertex closer to the circle than ~h/2 has a neighbour (one lies within 45
        # degrees of any direction) across it: it is a boundary vertex, distance 0
        near = analytic < 0.25 * h
        assert near.sum() > 20 and np.all(d[near] == 0.0)


def test_distance_to_boundary_without_boundary_is_infinite():
    P, F = grid(6)
    A = vertex_adjacency(F, P.shape[0])
    assert np.all(np.isinf(distance_to_boundary(P, np.ones(36, bool), A)))
    assert np.all(np.isinf(distance_to_boundary(P, np.zeros(36, bool), A)))


# ------------------------------------------------------------ relief_height_estimate
def test_relief_height_estimate_is_the_90th_percentile_inside():
    # inside: 0, 1, ..., 100 in shuffled order -> 90th percentile exactly 90;
    # the outside (huge values) must not count
    rng = np.random.default_rng(3)
    h = np.concatenate([rng.permutation(101).astype(float), np.full(50, 1e6)])
    coarse = np.concatenate([np.ones(101, bool), np.zeros(50, bool)])
    perm = rng.permutation(h.size)
    assert relief_height_estimate(h[perm], coarse[perm]) == pytest.approx(90.0, abs=1e-12)


def test_relief_height_estimate_of_an_empty_region_is_a_fit_error():
    with pytest.raises(FitError):
        relief_height_estimate(np.arange(10.0), np.zeros(10, bool))


# ------------------------------------------------------------ smoothed
def test_smoothed_keeps_a_constant():
    P, _ = grid(20, 0.1, 0.3, seed=2)
    out = smoothed(np.full(P.shape[0], 3.25), P, 0.25)
    np.testing.assert_allclose(out, 3.25, rtol=0, atol=1e-12)


def test_smoothed_keeps_a_linear_field_where_the_ball_is_symmetric():
    """On a regular grid the ball around an interior point holds pairs of points
    symmetric about it: the (centre-weighted) mean of a linear field is its value."""
    n, h, radius = 30, 0.5, 2.05 * 0.5
    P, _ = grid(n, h)
    f = 2.0 * P[:, 0] - 0.7 * P[:, 1] + 5.0
    out = smoothed(f, P, radius)
    x, y = P[:, 0], P[:, 1]
    hi = (n - 1) * h
    interior = (x >= radius) & (x <= hi - radius) & (y >= radius) & (y <= hi - radius)
    np.testing.assert_allclose(out[interior], f[interior], rtol=0, atol=1e-9)
    # at the edge the ball is one-sided, so the mean moves (the test can tell)
    corner = (x == 0) & (y == 0)
    assert abs(out[corner][0] - f[corner][0]) > 0.1


def test_smoothed_weights_the_centre_twice():
    """Impulse response on a regular grid: the ball of radius 2.05 holds k = 12
    other points, so the impulse's own value becomes 2 / (k + 2), each point of
    the ball around it gets 1 / (k + 2), points beyond get nothing."""
    n = 15
    P, _ = grid(n)
    c = 7 * n + 7
    v = np.zeros(n * n)
    v[c] = 1.0
    out = smoothed(v, P, 2.05)
    k = lattice_count(2.05) - 1
    assert k == 12
    dist = np.linalg.norm(P - P[c], axis=1)
    assert out[c] == pytest.approx(2.0 / (k + 2))
    np.testing.assert_allclose(out[(dist > 0) & (dist <= 2.05)], 1.0 / (k + 2))
    assert np.all(out[dist > 2.05] == 0.0)


@pytest.mark.parametrize("radius", [3.05, 5.05])
def test_smoothed_noise_variance_falls_as_one_over_the_ball_size(radius):
    """Unit white noise, k other points in the ball, the centre weighted 2:
    variance (4 + k) / (k + 2)^2, about 1/k."""
    n = 140
    P, _ = grid(n)
    k = lattice_count(radius) - 1
    expected = (4.0 + k) / (k + 2.0) ** 2
    tree = cKDTree(P)
    x, y = P[:, 0], P[:, 1]
    interior = (x >= radius) & (x <= n - 1 - radius) & (y >= radius) & (y <= n - 1 - radius)
    rng = np.random.default_rng(4)
    var = np.mean([smoothed(rng.standard_normal(P.shape[0]), P, radius, tree)[interior].var() for _ in range(3)])
    assert var == pytest.approx(expected, rel=0.1)
    assert var * k == pytest.approx(1.0, rel=0.25)


# ------------------------------------------------------------ build_features
def test_build_features_columns_and_scales():
    rng = np.random.default_rng(5)
    m = 7
    uv = rng.uniform(size=(m, 2))
    h, l, hs = rng.normal(size=(3, m))
    height, w = 0.5, 3.0
    X = build_features(("hs", "u", "l", "v", "h"), uv, h, l, hs, height, w)
    assert X.shape == (m, 5)
    np.testing.assert_allclose(X[:, 0], 2.0 * hs)
    np.testing.assert_allclose(X[:, 1], 3.0 * uv[:, 0])
    np.testing.assert_allclose(X[:, 2], 2.0 * l)
    np.testing.assert_allclose(X[:, 3], 3.0 * uv[:, 1])
    np.testing.assert_allclose(X[:, 4], 2.0 * h)
    # a relief of exactly the relief height spans [0, 1]
    top = build_features(("h",), uv, np.linspace(0, height, m), None, None, height, w)
    assert top.min() == 0.0 and top.max() == pytest.approx(1.0)


@pytest.mark.parametrize("names", FEATURE_SETS)
def test_build_features_every_named_set_has_one_column_a_name(names):
    names = tuple(names.split(","))
    m = 4
    X = build_features(names, np.ones((m, 2)), np.ones(m), np.ones(m), np.ones(m), 1.0, 1.0)
    assert X.shape == (m, len(names))


def test_build_features_unknown_name_is_a_fit_error():
    with pytest.raises(FitError):
        build_features(("h", "curvature"), np.zeros((3, 2)), np.zeros(3), None, None, 1.0, 1.0)


# ------------------------------------------------------------ MinMaxScaler11
def test_minmax_scaler_maps_the_robust_ends_to_plus_minus_one():
    # linspace(0, 1, 1001): the 0.5 / 99.5 percentiles are exactly 0.005 / 0.995
    t = np.linspace(0.0, 1.0, 1001)
    X = np.column_stack([t, 10.0 * t[::-1] - 3.0, np.full_like(t, 7.0)])
    sc = MinMaxScaler11().fit(X)
    probe = np.array([[0.005, -2.95, 7.0], [0.995, 6.95, 7.0], [0.5, 2.0, 7.0]])
    out = sc.transform(probe)
    np.testing.assert_allclose(out[:, :2], [[-1, -1], [1, 1], [0, 0]], atol=1e-12)
    # unclipped outside the training range: 0 and 1 lie 0.005 / 0.99 * 2 beyond
    np.testing.assert_allclose(sc.transform(X[[0, -1]])[:, 0], [-1 - 0.01 / 0.99, 1 + 0.01 / 0.99], atol=1e-12)
    # a constant feature does not divide by zero
    assert np.all(np.isfinite(out[:, 2]))
    # 99 % of the training data fall in [-1, 1]
    T = sc.transform(X)[:, :2]
    assert np.mean(np.abs(T) <= 1 + 1e-12) == pytest.approx(0.99, abs=0.002)


# ------------------------------------------------------------ train_and_classify
def raised_disc(n=60, R=12.0, margin=3.0, sigma=0.05, seed=6):
    """A plane with a disc of height 1 (radius R) at the centre of an n x n unit
    grid; the coarse region is the disc grown by ``margin``.  Returns
    (X (n*n, 1) height feature, disc (n*n,) bool, coarse, dist to the coarse
    boundary (analytic), r)."""
    P, _ = grid(n, 1.0, 0.3, seed)
    r = np.linalg.norm(P[:, :2] - (n - 1) / 2.0, axis=1)
    disc = r <= R
    h = disc.astype(float) + np.random.default_rng(seed).normal(0.0, sigma, r.size)
    return h[:, None], disc, r <= R + margin, np.abs(r - (R + margin)), r


def test_train_and_classify_recovers_a_raised_disc():
    """Relief strip: 3..8 inside the coarse boundary (inside the disc); background
    strip: 0..5 outside.  The coarse region's margin ring (coarse, but flat) must
    come out background, the disc relief, and only candidates are labelled."""
    X, disc, coarse, dist, r = raised_disc()
    cand = r < 26.0
    res = train_and_classify(X, coarse, dist, strip_width=5.0, candidates=cand, inner_offset=3.0)
    assert np.array_equal(res.label[cand], disc[cand])
    assert not res.label[~cand].any()
    ring = coarse & ~disc
    assert ring.sum() > 200 and not res.label[ring].any()
    # training points: from the two strips, labelled by their side
    ti = res.train_index
    assert np.all(cand[ti])
    assert np.array_equal(res.train_label.astype(bool), coarse[ti])
    assert np.all((dist[ti] > 3.0) & (dist[ti] <= 8.0) | ~coarse[ti])
    assert np.all((dist[ti] <= 5.0) | coarse[ti])
    assert np.all(disc[ti] == coarse[ti])  # relief strip lies in the disc, background strip off it
    assert res.strip_width == 5.0 and res.n_support >= 2


def test_train_and_classify_threshold_is_midway_between_the_classes():
    """Classes at h = 0 and h = 1 with the same noise and count: by symmetry the
    decision threshold lies half way.  Probe rows with h sweeping [0, 1], outside
    both strips, are labelled below / above it."""
    X, _, coarse, dist, r = raised_disc(sigma=0.1)
    probes = np.linspace(0.0, 1.0, 201)
    Xp = np.concatenate([X, probes[:, None]])
    coarse_p = np.concatenate([coarse, np.zeros(probes.size, bool)])
    dist_p = np.concatenate([dist, np.full(probes.size, 100.0)])
    cand = np.concatenate([r < 26.0, np.ones(probes.size, bool)])
    res = train_and_classify(Xp, coarse_p, dist_p, 5.0, cand, inner_offset=3.0, max_train=400)
    assert res.train_index.max() < X.shape[0]  # probes are not trained on
    assert res.train_index.size == 400  # a balanced subset of max_train
    assert res.train_label.sum() == 200
    lab = res.label[X.shape[0]:]
    t = probes[np.argmax(lab)]
    assert not lab[0] and lab[-1]
    assert np.array_equal(lab, probes >= t)  # one threshold
    assert 0.35 < t < 0.65


def test_train_and_classify_too_small_strips_is_a_fit_error():
    X, _, coarse, dist, r = raised_disc()
    with pytest.raises(FitError):  # strips narrower than the vertex spacing: few vertices
        train_and_classify(X, coarse, dist, 0.02, np.ones(X.shape[0], bool), inner_offset=3.0)
    with pytest.raises(FitError):  # no background-side strip among the candidates
        train_and_classify(X, coarse, dist, 5.0, coarse, inner_offset=3.0)


# ------------------------------------------------------------ predict
def test_predict_grid_shortcut_equals_svc_predict_exactly():
    """One feature, more than 4 x 4096 rows: the interpolated shortcut must give
    the same labels as svc.predict on every row, including rows packed right at
    the zero crossings of the decision function and at the ends of the range."""
    from sklearn.svm import SVC

    rng = np.random.default_rng(7)
    xt = rng.uniform(-1, 1, 600)
    yt = (np.sin(7 * xt) > 0).astype(np.int8)
    flip = rng.random(600) < 0.05  # some label noise for an irregular decision function
    yt[flip] = 1 - yt[flip]
    svc = SVC(C=10.0, kernel="rbf", gamma=20.0).fit(xt[:, None], yt)
    dense = np.linspace(-1.5, 1.5, 200_001)
    f = svc.decision_function(dense[:, None])
    roots = dense[np.flatnonzero(np.diff(np.sign(f)) != 0)]
    assert roots.size >= 4  # several sign changes
    near = (roots[:, None] + rng.normal(0, 1e-6, (roots.size, 2000))).ravel()
    x = np.concatenate([rng.uniform(-1.5, 1.5, 30_000), near, [-1.5, 1.5]])
    X = x[:, None]
    out = predict(svc, X)
    assert X.shape[0] > 4 * 4096
    assert out.dtype == bool
    ref = svc.predict(X) > 0
    assert 0.2 < ref.mean() < 0.8
    assert np.array_equal(out, ref)
