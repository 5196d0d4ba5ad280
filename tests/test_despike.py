"""The spike repair (meshfilters.core.despike): outlier vertices found and put
back, and nothing else of a scan moved -- ridges, step edges, smooth caps."""
import numpy as np
import pytest

from meshfilters import synthetic
from meshfilters.core.despike import find_spikes
from meshfilters.errors import ParameterError

NOISE = 0.01


def _grid(n=80, seed=0, noise=NOISE):
    """A jittered n x n grid of unit spacing on a tilted plane, with noise."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    xy = np.column_stack([x.ravel(), y.ravel()]) + rng.uniform(-0.25, 0.25, (n * n, 2))
    z = 0.2 * xy[:, 0] - 0.1 * xy[:, 1] + rng.normal(0.0, noise, n * n)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    faces = np.concatenate([np.column_stack([a, a + n, a + 1]), np.column_stack([a + 1, a + n, a + n + 1])])
    return np.column_stack([xy, z]), faces


def test_isolated_spikes_are_found_and_put_back_on_the_surface():
    P, F = _grid()
    n = 80
    # every 7th vertex of every 7th row, off the border: no two spikes are neighbours
    ij = np.array([(i, j) for i in range(3, n - 3, 7) for j in range(3, n - 3, 7)])
    idx = ij[:, 0] * n + ij[:, 1]
    amp = np.where(np.arange(idx.size) % 2 == 0, 1.0, -0.5)  # up and down, 100 and 50 noise sigmas
    Q = P.copy()
    Q[idx, 2] += amp
    rep = find_spikes(Q, F)
    expected = np.zeros(len(P), bool)
    expected[idx] = True
    np.testing.assert_array_equal(rep.spike, expected)
    assert NOISE < rep.sigma < 1.5 * NOISE  # the planarity's noise: the vertex's and its ring plane's
    fixed = rep.applied(Q)
    # back on the plane to within the noise, at its neighbours' centroid
    assert np.abs(fixed[idx, 2] - (0.2 * fixed[idx, 0] - 0.1 * fixed[idx, 1])).max() < 4 * NOISE
    assert np.abs(fixed[idx, :2] - Q[idx, :2]).max() < 0.5  # inside its ring: the jitter's own offset at most


def test_lines_ridges_and_steps_are_not_spikes():
    P, F = _grid()
    n = 80
    x = P[:, 0]
    line = P.copy()
    line[np.arange(n) * n + 40, 2] += 1.0           # a raised line one vertex wide
    roof = P.copy()
    roof[:, 2] += 3.0 * np.maximum(0.0, 10.0 - np.abs(x - 40.0)) / 10.0  # a sharp ridge along the grid
    step = P.copy()
    step[:, 2] += np.where(np.hypot(x - 40.0, P[:, 1] - 40.0) < 15.0, 2.0, 0.0)  # a wall under one spacing
    cap = P.copy()
    cap[:, 2] += np.sqrt(np.maximum(0.0, 30.0**2 - (x - 40.0) ** 2 - (P[:, 1] - 40.0) ** 2))  # a half sphere
    for name, Q in (("line", line), ("roof", roof), ("step", step), ("cap", cap)):
        assert find_spikes(Q, F).count == 0, name


@pytest.mark.parametrize("make", [
    lambda: synthetic.make_scan("plane", "figure", 30_000, 0.08, 2),
    lambda: synthetic.make_scan("cylinder", "lettering", 30_000, 0.08, 2),
    lambda: synthetic.make_scan("plane", "figure", 30_000, 0.08, 2, flank="wall"),
    lambda: synthetic.make_coin(30_000, 0.005, 2),
], ids=["figure", "cylinder", "wall", "coin"])
def test_a_clean_scan_has_no_spikes(make):
    scan = make()
    assert find_spikes(scan.vertices, scan.faces).count == 0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), True, "8"])
def test_the_threshold_must_be_a_positive_number(bad):
    P, F = _grid(10)
    with pytest.raises(ParameterError, match="threshold must be a positive number"):
        find_spikes(P, F, bad)


def test_two_spikes_side_by_side_are_a_pair_and_three_are_left():
    P, F = _grid()
    n = 80
    pair = np.array([20 * n + 20, 20 * n + 21])            # neighbours along the grid's rows
    trio = np.array([50 * n + 50, 50 * n + 51, 51 * n + 50])  # three that share a triangle
    Q = P.copy()
    Q[pair, 2] += 1.0
    Q[trio, 2] += 1.0
    rep = find_spikes(Q, F)
    np.testing.assert_array_equal(np.flatnonzero(rep.spike), pair)
    assert np.abs(rep.position[:, 2] - (0.2 * rep.position[:, 0] - 0.1 * rep.position[:, 1])).max() < 4 * NOISE


def _spiked_grid():
    P, F = _grid(40)
    Q = P.copy()
    idx = np.array([10 * 40 + 10, 20 * 40 + 25, 30 * 40 + 12])
    Q[idx, 2] += 1.0
    return Q, F, idx


def test_the_filter_repairs_the_spikes_in_place():
    import pymeshlab

    import meshfilters

    from meshfilters import meshset as mds
    from meshfilters.core.topology import vertex_adjacency

    Q, F, idx = _spiked_grid()
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=Q, face_matrix=F), "scan")
    given = np.random.default_rng(0).normal(size=Q.shape)  # normals of the scan's own, not the faces'
    given /= np.linalg.norm(given, axis=1)[:, None]
    mds.set_normals(ms, given)
    out = meshfilters.apply_filter(ms, "meshing_repair_spike_vertices", select=True)
    rep = find_spikes(Q, F)
    assert out["spikes"] == 3 and out["noise_sigma"] == rep.sigma
    np.testing.assert_array_equal(ms.current_mesh().vertex_matrix(), rep.applied(Q))
    np.testing.assert_array_equal(np.flatnonzero(ms.current_mesh().vertex_selection_array()), idx)
    assert ms.current_mesh().face_number() == len(F)
    # the normals round the moved vertices are the repaired faces', every other the scan's own
    near = rep.spike | (vertex_adjacency(F, len(Q)) @ rep.spike.astype(int) > 0)
    N = mds.normals(ms)
    np.testing.assert_allclose(N[~near], given[~near], atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", N[near], given[near]) < 0.999)


def test_the_filter_refuses_a_threshold_out_of_range():
    import pymeshlab

    import meshfilters
    from meshfilters.errors import ParameterError as FilterParameterError

    Q, F, _ = _spiked_grid()
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=Q, face_matrix=F), "scan")
    with pytest.raises(FilterParameterError, match="threshold"):
        meshfilters.apply_filter(ms, "meshing_repair_spike_vertices", threshold=1.0)
    np.testing.assert_array_equal(ms.current_mesh().vertex_matrix(), Q)


def test_spikes_on_a_coin_cost_the_segmentation_less_once_repaired():
    """A 40k coin in mm with 1 % of its vertices thrown 0.5 mm out (100 noise
    sigmas): the repair finds 370 of the 395 (pairs included) and moves
    nothing else; the relief's IoU is 0.980 repaired, 0.959 as given (0.981
    on the clean coin)."""
    from meshfilters.core import ReliefOptions, extract_relief
    from meshfilters.evaluate import segmentation_scores

    scan = synthetic.with_spikes(synthetic.make_coin(40_000, 0.005, 3), 0.01, 0.5, seed=1)
    truth = scan.truth["label"] == 1

    def iou(res):
        return segmentation_scores(res.label, truth, scan.truth["hidden"])["iou"]

    repaired = extract_relief(scan.vertices, scan.faces)
    given = extract_relief(scan.vertices, scan.faces, options=ReliefOptions(spikes=None))
    found = repaired.spikes.spike
    assert (found & scan.truth["spike"]).sum() > 0.9 * scan.truth["spike"].sum()
    assert not (found & ~scan.truth["spike"]).any()
    assert iou(repaired) > 0.975
    assert iou(given) < iou(repaired) - 0.01


def test_the_array_pipeline_and_the_chain_agree_on_a_spiked_scan():
    """The filter repairs the MeshSet's scan as extract_relief repairs its
    copy: the same labels and heights, and the exports of the result take the
    repaired vertices."""
    import pymeshlab

    import meshfilters
    from meshfilters import meshset as mds
    from meshfilters.core import extract_relief
    from meshfilters.export import Extracted

    scan = synthetic.with_spikes(synthetic.make_scan("plane", "figure", 30_000, 0.08, 5), 0.003, 2.0, seed=1)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=scan.vertices, face_matrix=scan.faces), "scan")
    given = mds.normals(ms)
    meshfilters.run_chain(ms, [(name, {}) for name in (
        "meshing_repair_spike_vertices", "compute_selection_by_relief_coarse_per_vertex",
        "compute_texcoord_by_relief_plane_per_vertex", "generate_relief_background_bspline",
        "compute_scalar_by_relief_height_per_vertex", "compute_selection_by_relief_svm_per_vertex",
        "compute_selection_by_relief_step_per_vertex")])
    res = extract_relief(scan.vertices, scan.faces, given)
    assert res.spikes.count > 0.9 * scan.truth["spike"].sum()
    np.testing.assert_array_equal(ms.current_mesh().vertex_matrix(), res.scan_points(scan.vertices))
    np.testing.assert_array_equal(res.label, mds.get_scalar(ms, mds.LABEL) > 0.5)
    np.testing.assert_allclose(res.height, mds.get_quality(ms), rtol=0, atol=1e-12)
    ex = Extracted.from_result(scan.vertices, scan.faces, res)
    np.testing.assert_array_equal(ex.vertices, res.scan_points(scan.vertices))
    assert not np.array_equal(ex.vertices, scan.vertices)
