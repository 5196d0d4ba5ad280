"""Ground-truth tests of the background filters on a pymeshlab MeshSet
(paper Sec. 3 and 4.1): parametrisation, B-spline fit with an ignore area,
relief heights, the data model they leave behind, their errors, and the
automatic coarse segmentation that supplies the ignore area.

Accuracy measures (the paper's Fig. 3):

* eps_I: mean distance of the TRUE (noiseless) background points inside the
  ignore area to the fitted surface;
* eps_B: the same over the fitting region (patch minus ignore area).

Distances are foot-point distances, started from each vertex's parameters.
"""
import logging

import numpy as np
import pymeshlab
import pytest

import meshfilters
from meshfilters import meshset as mds
from meshfilters import synthetic
from meshfilters.core.bspline import BSplineFitter, foot_points
from meshfilters.core.choice import CANDIDATES, NET_CANDIDATES
from meshfilters.errors import FitError, InputError
from meshfilters.filters.background import FIT_NAME, HEIGHT_NAME, PARAM_NAME
from meshfilters.filters.coarse import NAME as COARSE_NAME, guessed_sign_note


# ------------------------------------------------------------------ helpers
def set_ignore(ms, mask, margin=0.0):
    """The ignore area as relief_coarse: select ``mask``, then the coarse
    filter from the selection, grown by ``margin`` mm, holes not filled."""
    mds.set_selection(ms, mask)
    return ms.compute_selection_by_relief_coarse_per_vertex(source="selection", margin=margin, fill_holes=False)


def run_background(ms, patch_mode, **fit):
    """Parametrise, fit (the automatic choice unless overridden) and compute heights."""
    par = ms.compute_texcoord_by_relief_plane_per_vertex(mode=patch_mode)
    rep = ms.generate_relief_background_bspline(**fit)
    hgt = ms.compute_scalar_by_relief_height_per_vertex()
    return par, rep, hgt


def attributes(ms):
    uv = np.column_stack([mds.get_scalar(ms, mds.U), mds.get_scalar(ms, mds.V)])
    patch = mds.get_scalar(ms, mds.PATCH) > 0.5
    ignore = mds.coarse_region(ms, "test")[0]
    return uv, patch, ignore


class Result:
    """A scan driven through the filters, with its truth-based measures."""

    def __init__(self, scan, ms):
        self.scan, self.ms = scan, ms
        self.surface, self.meta = mds.read_background(ms, "test")
        self.uv, self.patch, self.ignore = attributes(ms)
        fp = foot_points(self.surface, scan.truth["background_point"], self.uv)
        self.truth_converged = fp.converged
        self.dist = fp.distance
        in_i = self.patch & self.ignore
        in_b = self.patch & ~self.ignore
        self.eps_I = float(self.dist[in_i].mean())
        self.eps_B = float(self.dist[in_b].mean())
        self.height = np.array(ms.current_mesh().vertex_scalar_array(), dtype=np.float64)
        V = scan.vertices
        self.h_true_measured = np.einsum("ij,ij->i", V - scan.truth["background_point"], scan.truth["background_normal"])
        self.relief = (scan.truth["label"] == 1) & self.patch


def drive(scan, ignore, margin, mode, meshset_from, fit_mode="automatic"):
    ms = meshset_from(scan.vertices, scan.faces)
    set_ignore(ms, ignore, margin)
    run_background(ms, mode, mode=fit_mode)
    return Result(scan, ms)


# ------------------------------------------------------------ cylinder test
@pytest.fixture(scope="module")
def cylinder_clean(meshset_from):
    """The paper's cylinder (R 50, 120 long), 60k vertices, no noise, its
    irregular polygon as the ignore area; all data, the automatic fit."""
    scan = synthetic.make_background_test("cylinder", n_vertices=60_000, noise=0.0, seed=0)
    return drive(scan, scan.truth["ignore"], 0.0, "all_data", meshset_from)


@pytest.fixture(scope="module")
def cylinder_noisy(meshset_from):
    """The same with scanner noise sigma 0.08 mm, 150k vertices."""
    scan = synthetic.make_background_test("cylinder", n_vertices=150_000, noise=0.08, seed=0)
    return drive(scan, scan.truth["ignore"], 0.0, "all_data", meshset_from)


@pytest.fixture(scope="module")
def cylinder_noisy_paper(meshset_from):
    """The noisy cylinder with the paper's setting (16 x 16, gamma 1e-3, thin plate)."""
    scan = synthetic.make_background_test("cylinder", n_vertices=150_000, noise=0.08, seed=0)
    return drive(scan, scan.truth["ignore"], 0.0, "all_data", meshset_from, fit_mode="paper")


@pytest.mark.parametrize("case", ["cylinder_clean", "cylinder_noisy", "cylinder_noisy_paper"])
def test_cylinder_background_accuracy(case, request):
    r = request.getfixturevalue(case)
    # the ignore area is exactly the polygon: margin 0, no hole filling
    np.testing.assert_array_equal(r.ignore, r.scan.truth["ignore"])
    assert r.patch.mean() >= 0.99  # 'all_data': (nearly) every vertex in the rectangle
    assert r.meta.mode == "as_given"  # the layer records the setting in force, for the refits
    if case.endswith("paper"):
        assert (r.meta.n_u, r.meta.n_v, r.meta.gamma, r.meta.tension) == (16, 16, 1e-3, "thin_plate")
    else:
        assert r.meta.n_u in NET_CANDIDATES and (r.meta.tension, r.meta.gamma) in CANDIDATES
    assert r.truth_converged.all()
    assert r.eps_I <= 0.02
    assert r.eps_B <= 0.01


def test_automatic_fit_beats_the_papers_under_the_ignore_area(cylinder_noisy, cylinder_noisy_paper):
    """The held-out choice (third-derivative tension on the cylinder) halves
    the paper's error under the ignore area; the fitted points are no worse."""
    auto, paper = cylinder_noisy, cylinder_noisy_paper
    assert auto.meta.tension == "third"
    assert auto.eps_I <= 0.5 * paper.eps_I
    assert auto.eps_B <= paper.eps_B + 0.001


def test_fitted_background_reaches_the_scan_edges(cylinder_clean):
    """Noiseless data: every fitted point, edges included, lies on the surface
    (a surface stopping short of the scan's border would leave the edge
    vertices clamped onto it, tangentially far away)."""
    r = cylinder_clean
    fit = r.patch & ~r.ignore
    assert r.dist[fit].max() <= 0.05
    edge = np.abs(np.abs(r.scan.truth["st"][:, 0]) - 50.0 * np.radians(50.0)) < 1.0  # within 1 mm of a side
    assert edge[fit].sum() > 500
    assert r.dist[fit & edge].mean() <= 0.03


def test_cylinder_heights_are_noise_and_background_error_only(cylinder_noisy):
    """No relief: the heights are the scanner noise along the normal, so their
    mean is ~0 and their spread ~sigma."""
    r = cylinder_noisy
    inner = np.all((r.uv > 0.02) & (r.uv < 0.98), axis=1)  # clamped edge vertices carry tangential error
    h = r.height[inner]
    assert abs(h.mean()) < 0.005
    assert 0.075 < h.std() < 0.085
    np.testing.assert_allclose(np.abs(h - r.h_true_measured[inner]).mean(), 0.0, atol=0.02)


# ----------------------------------------------------- freeform backgrounds
@pytest.fixture(scope="module")
def dome_scan():
    """Dome (elliptic paraboloid) with the figure relief, 60k vertices, sigma 0.08."""
    return synthetic.make_scan("dome", "figure", n_vertices=60_000, noise=0.08, seed=1)


@pytest.fixture(scope="module")
def turned_up_scan():
    """Flat centre with rims turning up 6 mm, figure relief, 60k vertices, sigma 0.08."""
    return synthetic.make_scan("turned_up", "figure", n_vertices=60_000, noise=0.08, seed=1)


@pytest.fixture(scope="module")
def dome_given(dome_scan, meshset_from):
    """The dome driven with the relief's outer region grown by 1 mm as the ignore area."""
    return drive(dome_scan, dome_scan.truth["outer"], 1.0, "automatic", meshset_from)


@pytest.fixture(scope="module")
def turned_up_given(turned_up_scan, meshset_from):
    return drive(turned_up_scan, turned_up_scan.truth["outer"], 1.0, "automatic", meshset_from)


def drive_automatic(scan, meshset_from):
    """Automatic coarse segmentation as the ignore area, automatic rectangle."""
    ms = meshset_from(scan.vertices, scan.faces)
    ms.compute_selection_by_relief_coarse_per_vertex()
    run_background(ms, "automatic")
    return Result(scan, ms)


@pytest.fixture(scope="module")
def dome_automatic(dome_scan, meshset_from):
    return drive_automatic(dome_scan, meshset_from)


@pytest.fixture(scope="module")
def turned_up_automatic(turned_up_scan, meshset_from):
    return drive_automatic(turned_up_scan, meshset_from)


@pytest.mark.parametrize("case", ["dome_given", "turned_up_given", "dome_automatic", "turned_up_automatic"])
def test_freeform_background_accuracy_in_ignore_area(case, request):
    r = request.getfixturevalue(case)
    outer = r.scan.truth["outer"]
    assert r.ignore[r.scan.truth["label"] == 1].mean() >= 0.99  # the ignore area covers the relief
    assert r.patch[outer].all()  # and the automatic rectangle holds its outer region
    assert r.truth_converged[r.patch].all()
    assert r.eps_I <= 0.03


@pytest.mark.parametrize("case", ["dome_given", "turned_up_given"])
def test_relief_heights_match_truth_of_measured_vertices(case, request):
    r = request.getfixturevalue(case)
    err = np.abs(r.height - r.h_true_measured)[r.relief]
    assert r.relief.sum() > 3000
    assert err.mean() <= 0.03
    # raised relief: positive heights on the plateau (top >= 0.35 mm, noise 0.08 mm)
    plateau = r.relief & (r.scan.truth["height"] > 0.3)
    assert np.mean(r.height[plateau] > 0) >= 0.999


def test_relief_heights_on_a_noiseless_scan_match_true_heights(meshset_from):
    scan = synthetic.make_scan("dome", "figure", n_vertices=60_000, noise=0.0, seed=1)
    r = drive(scan, scan.truth["outer"], 1.0, "automatic", meshset_from)
    err = np.abs(r.height - scan.truth["height"])[r.relief]
    assert err.mean() <= 0.03
    # without noise the measured and the true height are the same thing
    np.testing.assert_allclose(r.h_true_measured, scan.truth["height"], rtol=0, atol=1e-9)
    assert r.eps_I <= 0.03


def test_engraved_relief_has_negative_heights(meshset_from):
    scan = synthetic.make_scan("dome", "figure", n_vertices=60_000, noise=0.08, seed=1, engraved=True)
    r = drive(scan, scan.truth["outer"], 1.0, "automatic", meshset_from)
    plateau = r.relief & (scan.truth["height"] < -0.3)
    assert plateau.sum() > 3000
    assert np.mean(r.height[plateau] < 0) >= 0.999
    assert np.abs(r.height - r.h_true_measured)[r.relief].mean() <= 0.03
    # the height filter reports the range: engraved reaches down to about -1.1 mm
    assert r.height[r.patch].min() < -0.8


# ---------------------------------------------------------------- data model
@pytest.fixture
def small_plane(meshset_from):
    """A 12k-vertex tilted plane with its polygon ignore area as relief_coarse,
    parametrised ('all_data'); returns (scan, MeshSet)."""
    scan = synthetic.make_background_test("plane", n_vertices=12_000, noise=0.05, seed=3)
    ms = meshset_from(scan.vertices, scan.faces)
    set_ignore(ms, scan.truth["ignore"])
    ms.compute_texcoord_by_relief_plane_per_vertex(mode="all_data")
    return scan, ms


def layer_labels(ms):
    """Labels of every layer, in id order (ids of deleted layers are skipped)."""
    labels, mid = [], 0
    while len(labels) < ms.mesh_number():
        if ms.mesh_id_exists(mid):
            labels.append(ms.mesh(mid).label())
        mid += 1
    return labels


def test_automatic_fit_reports_and_records_its_choice(small_plane):
    """The filter's report, the control-net layer and a direct core fit with
    the chosen setting agree; the choice beat (or matched) the paper's on the
    held-out background it was judged on."""
    scan, ms = small_plane
    rep = ms.generate_relief_background_bspline()
    assert rep["chosen"] and rep["choice_seconds"] > 0
    assert rep["held_out_error"] <= rep["paper_held_out_error"]
    surf, meta = mds.read_background(ms, "test")
    assert (meta.n_u, meta.n_v, meta.gamma, meta.tension) == (rep["n_u_used"], rep["n_v_used"], rep["gamma_used"],
                                                              rep["tension_used"])
    uv, patch, ignore = attributes(ms)
    fit = patch & ~ignore
    direct, _ = BSplineFitter(meta.n_u, meta.n_v, 3, meta.tension).fit(uv[fit], scan.vertices[fit], meta.gamma)
    np.testing.assert_allclose(surf.control, direct.control, rtol=0, atol=1e-12)


def test_a_gamma_given_without_as_given_is_refused_and_writes_nothing(small_plane):
    scan, ms = small_plane
    before = layer_labels(ms)
    with pytest.raises(FitError, match=f"^{FIT_NAME}: gamma=0.0001 would be ignored in mode 'automatic'"):
        ms.generate_relief_background_bspline(gamma=1e-4)
    assert layer_labels(ms) == before


def test_fit_writes_layers_and_keeps_the_scan_current(small_plane):
    scan, ms = small_plane
    scan_id = ms.current_mesh_id()
    rep = ms.generate_relief_background_bspline(mode="paper")
    labels = layer_labels(ms)
    assert len(labels) == 3
    assert labels[0] == "scan" and labels[1] == mds.BACKGROUND_LAYER
    assert labels[2].startswith(f"{mds.NET_LAYER} nu=16 nv=16 ")
    assert ms.current_mesh_id() == scan_id and ms.current_mesh().label() == "scan"
    assert ms.current_mesh().vertex_number() == len(scan.vertices)
    assert ms.mesh(mds.find_layer(ms, mds.BACKGROUND_LAYER)).vertex_number() == 96 * 96
    assert ms.mesh(mds.find_layer(ms, mds.NET_LAYER)).vertex_number() == 256
    # the reported numbers are those of the fitted points
    uv, patch, ignore = attributes(ms)
    fit = patch & ~ignore
    assert rep["n_points"] == int(fit.sum())
    assert rep["zero_weakness"] == 0
    # read_background rebuilds the surface a direct core fit gives
    surf, meta = mds.read_background(ms, "test")
    assert (meta.n_u, meta.n_v, meta.tension, meta.gamma) == (16, 16, "thin_plate", 1e-3)
    direct, _ = BSplineFitter(16, 16).fit(uv[fit], scan.vertices[fit], 1e-3)
    np.testing.assert_allclose(surf.control, direct.control, rtol=0, atol=1e-12)
    grid_v, _, _ = surf.grid(96)
    bg = np.array(ms.mesh(mds.find_layer(ms, mds.BACKGROUND_LAYER)).vertex_matrix())
    np.testing.assert_allclose(bg, grid_v, rtol=0, atol=1e-12)
    fp = foot_points(surf, scan.vertices[fit], uv[fit])
    assert rep["eps_B"] == pytest.approx(fp.distance.mean(), rel=1e-9)


def test_height_filter_writes_heights_into_quality(small_plane):
    scan, ms = small_plane
    ms.generate_relief_background_bspline()
    rep = ms.compute_scalar_by_relief_height_per_vertex()
    surf, _ = mds.read_background(ms, "test")
    uv, patch, _ = attributes(ms)
    V = scan.vertices
    fp = foot_points(surf, V, uv)
    orient = np.sign(np.mean(np.einsum("ij,ij->i", fp.normals, scan.truth["background_normal"])))
    h = orient * np.einsum("ij,ij->i", V - fp.points, fp.normals)
    q = np.array(ms.current_mesh().vertex_scalar_array())
    np.testing.assert_allclose(q[patch], h[patch], rtol=0, atol=1e-9)
    np.testing.assert_allclose(mds.get_scalar(ms, mds.FOOT_U)[patch], fp.uv[patch, 0], atol=1e-9)
    np.testing.assert_allclose(mds.get_scalar(ms, mds.FOOT_V)[patch], fp.uv[patch, 1], atol=1e-9)
    assert rep["patch_vertices"] == int(patch.sum()) and rep["converged"] == 1.0
    assert rep["h_min"] == pytest.approx(q[patch].min()) and rep["h_max"] == pytest.approx(q[patch].max())
    # a plane with noise 0.05: heights are the noise
    assert 0.045 < q[patch].std() < 0.055
    assert ms.current_mesh().label() == "scan"


def test_refit_replaces_the_layers(small_plane):
    _, ms = small_plane
    ms.generate_relief_background_bspline()
    first, _ = mds.read_background(ms, "test")
    ms.generate_relief_background_bspline(mode="as_given", n_u=12, gamma=1e-2, resolution=32)
    labels = layer_labels(ms)
    assert len(labels) == 3
    assert labels.count(mds.BACKGROUND_LAYER) == 1
    nets = [lab for lab in labels if lab.startswith(mds.NET_LAYER)]
    assert len(nets) == 1 and nets[0].startswith(f"{mds.NET_LAYER} nu=12 nv=16 ")
    assert ms.mesh(mds.find_layer(ms, mds.BACKGROUND_LAYER)).vertex_number() == 32 * 32
    assert ms.current_mesh().label() == "scan"
    second, meta = mds.read_background(ms, "test")
    assert second.shape == (12, 16) and first.shape[0] == first.shape[1] >= 16  # the automatic choice's square net
    assert meta.gamma == 1e-2 and meta.n_u == 12
    # and a third time: still one of each
    ms.generate_relief_background_bspline()
    assert len(layer_labels(ms)) == 3
    assert mds.read_background(ms, "test")[0].shape == first.shape


# -------------------------------------------------------------------- errors
def test_fit_before_parametrisation_names_the_missing_step(meshset_from):
    scan = synthetic.make_background_test("plane", n_vertices=2000, seed=0)
    ms = meshset_from(scan.vertices, scan.faces)
    with pytest.raises(InputError) as err:
        ms.generate_relief_background_bspline(ignore="none")
    msg = str(err.value)
    assert msg.startswith(FIT_NAME) and f"run {PARAM_NAME} first" in msg
    assert ms.mesh_number() == 1
    ms.compute_texcoord_by_relief_plane_per_vertex(mode="all_data", ignore="none")
    with pytest.raises(InputError, match=f"^{HEIGHT_NAME}: .*run {FIT_NAME} first"):
        ms.compute_scalar_by_relief_height_per_vertex()
    # the default ignore area is the coarse segmentation, which was never run
    with pytest.raises(InputError, match=f"^{FIT_NAME}: .*'relief_coarse'.*run {COARSE_NAME} first"):
        ms.generate_relief_background_bspline()


def test_gamma_zero_over_a_large_ignore_area_raises_and_writes_nothing(meshset_from):
    scan = synthetic.make_background_test("cylinder", n_vertices=20_000, seed=0)
    ms = meshset_from(scan.vertices, scan.faces)
    big = np.linalg.norm(scan.truth["st"], axis=1) < 30.0  # wider than a control point's support
    set_ignore(ms, big)
    ms.compute_texcoord_by_relief_plane_per_vertex(mode="all_data")
    with pytest.raises(FitError, match=f"^{FIT_NAME}: .*control points.*gamma"):
        ms.generate_relief_background_bspline(mode="as_given", gamma=0.0)
    assert ms.mesh_number() == 1
    assert mds.find_layer(ms, mds.BACKGROUND_LAYER) is None and mds.find_layer(ms, mds.NET_LAYER) is None
    assert ms.current_mesh().label() == "scan"
    # the same ignore area is bridged with tension
    rep = ms.generate_relief_background_bspline()
    assert rep["zero_weakness"] > 0 and ms.mesh_number() == 3


def test_dense_control_net_on_few_points_with_gamma_zero_raises(meshset_from):
    scan = synthetic.make_background_test("plane", n_vertices=600, seed=0)
    n = len(scan.vertices)
    ms = meshset_from(scan.vertices, scan.faces)
    ms.compute_texcoord_by_relief_plane_per_vertex(mode="all_data", ignore="none")
    with pytest.raises(FitError, match=f"^{FIT_NAME}: {n} points cannot determine 40x40 = 1600 control points with gamma = 0"):
        ms.generate_relief_background_bspline(mode="as_given", n_u=40, n_v=40, gamma=0.0, ignore="none")
    assert ms.mesh_number() == 1


@pytest.mark.parametrize("name", [PARAM_NAME, FIT_NAME, HEIGHT_NAME, COARSE_NAME])
def test_empty_meshset_is_an_input_error(name):
    ms = pymeshlab.MeshSet()
    with pytest.raises(InputError, match=f"^{name}: the MeshSet has no mesh"):
        meshfilters.apply_filter(ms, name)
    with pytest.raises(InputError, match=f"^{name}: the MeshSet has no mesh"):
        getattr(ms, name)()


# ---------------------------------------------------- automatic coarse area
@pytest.fixture(scope="module")
def cylinder_figure_scan():
    """Cylinder with the figure relief, 60k vertices, sigma 0.08."""
    return synthetic.make_scan("cylinder", "figure", n_vertices=60_000, noise=0.08, seed=1)


@pytest.fixture(scope="module")
def plane_lettering_scan():
    """Tilted plane with the lettering relief, 60k vertices, sigma 0.08."""
    return synthetic.make_scan("plane", "lettering", n_vertices=60_000, noise=0.08, seed=1)


@pytest.mark.parametrize("scan_fixture", ["cylinder_figure_scan", "dome_scan", "turned_up_scan", "plane_lettering_scan"])
def test_automatic_coarse_covers_the_outer_region(scan_fixture, request, meshset_from):
    scan = request.getfixturevalue(scan_fixture)
    ms = meshset_from(scan.vertices, scan.faces)
    rep = ms.compute_selection_by_relief_coarse_per_vertex()
    mask = mds.coarse_region(ms, "test")[0]
    np.testing.assert_array_equal(mds.get_selection(ms), mask)
    outer = scan.truth["outer"]
    assert mask[scan.truth["label"] == 1].mean() >= 0.99  # the relief, not its wide holes' field
    assert mask[~outer].mean() < 0.10
    assert rep["sign"] == 1 and not rep["sign_guessed"]  # a raised relief, read from the heights
    assert rep["noise"] == pytest.approx(0.08, rel=0.25)  # the scanner's sigma


@pytest.mark.parametrize("noise_model, guessed", [("correlated", True), ("normal", False)])
def test_a_sign_read_for_want_of_evidence_is_said(noise_model, guessed, meshset_from, monkeypatch):
    """A 20k coin with its 0.015 mm of noise shared between neighbours: its
    bust and legend lie in both readings of the field (neither is one level),
    so the raised sign is the default, and the filter says so and what to set;
    with white noise the same coin's heights decide it.  Given, a sign is no guess."""
    scan = synthetic.make_coin(20_000, noise=0.015, seed=1, sampling="grid", tilt_deg=5, noise_model=noise_model)
    ms = meshset_from(scan.vertices, scan.faces)
    records = []
    handler = logging.Handler(logging.INFO)
    handler.emit = records.append
    log = logging.getLogger("meshfilters")
    monkeypatch.setattr(log, "handlers", [handler])  # only ours: the CLI, run in-process by other tests, set its own
    monkeypatch.setattr(log, "propagate", False)
    level = log.level
    log.setLevel(logging.INFO)
    try:
        rep = ms.compute_selection_by_relief_coarse_per_vertex()
    finally:
        log.setLevel(level)
    assert rep["sign"] == 1 and rep["sign_guessed"] is guessed
    notes = [r.getMessage() for r in records if "did not tell the relief's sign" in r.getMessage()]
    assert notes == ([guessed_sign_note(1)] if guessed else [])
    assert not guessed or f"{COARSE_NAME}.relief_sign=engraved" in notes[0]
    assert not ms.compute_selection_by_relief_coarse_per_vertex(relief_sign="raised")["sign_guessed"]
