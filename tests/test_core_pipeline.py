"""The method on arrays (meshfilters.core): the same labels and heights as the
filter chain, importable without pymeshlab, and the pieces the stages share."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pymeshlab
import pytest

import meshfilters
from meshfilters import meshset as mds, synthetic
from meshfilters.core import (BoundaryOptions, CoarseOptions, FitOptions, RefineOptions, ReliefOptions, extract_relief,
                              signed_heights)
from meshfilters.core.background import fit_background, outward_orientation, patch_heights, shared_fitter
from meshfilters.core.coarse import region_sign
from meshfilters.core.neighbours import near_mask, neighbourhood_scale
from meshfilters.core.topology import components_touching
from meshfilters.core.robust import robust_location_scale, robust_sigma
from meshfilters.core.topology import vertex_adjacency
from meshfilters.errors import FitError, InputError, ParameterError
from meshfilters.evaluate import segmentation_scores

CHAIN = ["meshing_repair_spike_vertices", "compute_selection_by_relief_coarse_per_vertex", "compute_texcoord_by_relief_plane_per_vertex",
         "generate_relief_background_bspline", "compute_scalar_by_relief_height_per_vertex",
         "compute_selection_by_relief_svm_per_vertex", "compute_selection_by_relief_step_per_vertex"]


def _grid(n=60, size=10.0, seed=0):
    """A jittered n x n grid on [0, size]^2 (z = 0) and its triangles."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n), indexing="ij")
    xy = np.column_stack([x.ravel(), y.ravel()]) + rng.uniform(-0.2, 0.2, (n * n, 2)) * size / n
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    faces = np.concatenate([np.column_stack([a, a + n, a + 1]), np.column_stack([a + 1, a + n, a + n + 1])])
    return np.column_stack([xy, np.zeros(n * n)]), faces


@pytest.fixture(scope="module")
def scan():
    return synthetic.make_scan("plane", "figure", 40_000, 0.08, 5)


def test_array_pipeline_equals_the_filter_chain(scan):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=scan.vertices, face_matrix=scan.faces), "scan")
    for name in CHAIN:
        meshfilters.apply_filter(ms, name)
    res = extract_relief(scan.vertices, scan.faces, mds.normals(ms))
    coarse, sign = mds.coarse_region(ms, "test")
    np.testing.assert_array_equal(res.label, mds.get_scalar(ms, mds.LABEL) > 0.5)
    # the chain passes the background through a MeshLab layer: heights agree to rounding
    np.testing.assert_allclose(res.height, mds.get_quality(ms), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.coarse, coarse)
    assert res.sign == sign == 1
    np.testing.assert_array_equal(res.patch, mds.get_scalar(ms, mds.PATCH) > 0.5)
    # foot parameters are tangential, where a layer's rounding of the control points moves a Newton
    # foot point most (a 1e-9 of the patch is 1e-7 mm)
    np.testing.assert_allclose(res.foot_uv[:, 0], mds.get_scalar(ms, mds.FOOT_U), rtol=0, atol=1e-9)
    # and the result is a relief segmentation worth the name
    s = segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])
    assert s["iou"] > 0.9
    assert set(res.seconds) == {"spikes", "coarse", "parametrisation", "fit", "heights", "refine", "boundary"}


def test_pipeline_is_deterministic_and_boundary_optional(scan):
    opts = ReliefOptions(refine=RefineOptions(max_rounds=2), boundary=None)
    a = extract_relief(scan.vertices, scan.faces, options=opts)
    b = extract_relief(scan.vertices, scan.faces, options=opts)
    np.testing.assert_array_equal(a.label, b.label)
    np.testing.assert_array_equal(a.height, b.height)
    assert a.boundary is None and "boundary" not in a.seconds
    np.testing.assert_array_equal(a.label, a.refinement.label)


def test_given_coarse_region_of_an_engraved_relief():
    scan = synthetic.make_scan("plane", "figure", 30_000, 0.08, 2, engraved=True)
    rel = scan.truth["label"] == 1
    coarse = near_mask(scan.vertices, rel, 1.0)
    res = extract_relief(scan.vertices, scan.faces, coarse=coarse)
    assert res.sign == -1 and res.coarse_report is None
    assert np.median(res.height[rel & (scan.truth["height"] < -0.3)]) < -0.3
    assert segmentation_scores(res.label, rel, scan.truth["hidden"])["iou"] > 0.9


def test_core_runs_without_pymeshlab(tmp_path):
    """meshfilters.core imports and runs with pymeshlab unimportable; the filter
    layer then says what is missing."""
    root = Path(__file__).resolve().parent.parent
    prog = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(root)!r})
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] == 'pymeshlab':
                    raise ModuleNotFoundError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        import meshfilters
        from meshfilters import synthetic
        from meshfilters.core import extract_relief
        s = synthetic.make_scan('plane', 'figure', 8000, 0.05, 1)
        r = extract_relief(s.vertices, s.faces)
        assert r.label.any() and 'pymeshlab' not in sys.modules
        try:
            meshfilters.filter_list()
        except ImportError as e:
            assert 'pip install pymeshlab' in str(e)
        else:
            raise SystemExit('filter_list worked without pymeshlab')
        print('ok')
    """)
    out = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


# ------------------------------------------------------------- shared pieces
def test_robust_sigma_is_the_gaussian_sigma_and_ignores_outliers():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 0.5, 200_000)
    x[:20_000] += 50.0  # 10 % outliers (a relief among background heights)
    med, s = robust_location_scale(x)
    assert abs(med - 3.0) < 0.1 and abs(s - 0.5) < 0.1
    assert robust_sigma(rng.normal(0, 2.0, 100_000)) == pytest.approx(2.0, rel=0.02)


def test_region_sign_of_raised_and_engraved_bumps_on_a_curved_background():
    V, _ = _grid(80, 40.0)
    r2 = (V[:, 0] - 20) ** 2 + (V[:, 1] - 20) ** 2
    bump = r2 < 36.0
    base = 0.01 * (V[:, 0] - 20) ** 2          # a trough the bump sits in
    for s in (1, -1):
        P = V.copy()
        P[:, 2] = base + s * 0.5 * bump
        assert region_sign(P, np.array([0, 0, 1.0]), bump) == s
        assert region_sign(P * [1, 1, -1], np.array([0, 0, -1.0]), bump) == s   # the hint gives "out"
    with pytest.raises(FitError):
        region_sign(V, np.array([0, 0, 1.0]), np.ones(len(V), bool))


def test_signed_heights_point_out_of_the_material():
    V, _ = _grid(30, 10.0)
    uv = np.clip(V[:, :2] / 10.0, 0.0, 1.0)
    V[:, :2] = 10.0 * uv
    surf, summary = fit_background(V, uv, np.ones(len(V), bool), FitOptions(6, 6, mode="as_given"))
    assert summary.eps_B < 1e-9 and summary.n_points == len(V)
    P = V + np.array([0, 0, 0.3])
    up = signed_heights(surf, P, uv, np.array([0, 0, 1.0]))
    down = signed_heights(surf, P, uv, np.tile([0, 0, -1.0], (len(P), 1)))
    np.testing.assert_allclose(up.height, 0.3, atol=1e-9)
    np.testing.assert_allclose(down.height, -0.3, atol=1e-9)
    assert up.orientation == -down.orientation
    assert outward_orientation(np.tile([0, 0, 1.0], (3, 1)), np.array([0, 0.1, -1.0])) == -1.0


def test_heights_run_on_past_the_patch_over_the_tangent_plane_within_the_measured_range():
    V, _ = _grid(40, 10.0)
    V[:, 2] = 0.1 * V[:, 0] + 0.02 * np.sin(7 * V[:, 1])  # a tilted plane with 0.02 of waviness
    uv = (V[:, :2] - 2.5) / 5.0  # the patch is the middle quarter; beyond it uv leaves [0, 1]
    patch = np.all((uv >= 0) & (uv <= 1), axis=1)
    surf, _ = fit_background(V, uv, patch, FitOptions(6, 6, mode="as_given"))
    N = np.tile([0, 0, 1.0], (len(V), 1))
    h, foot_uv, hp = patch_heights(surf, V, uv, patch, N)
    out = ~patch
    assert 0.5 < out.mean() < 0.9
    # the extension is the tangent plane at the border: a plane stays the plane, so outside heights are
    # the waviness again (no jump to 0 at the border) and never leave the measured range
    assert not np.any(h[out] == 0)
    assert 0.5 * np.abs(h[patch]).mean() < np.abs(h[out]).mean() < 2.0 * np.abs(h[patch]).mean()
    np.testing.assert_array_equal(foot_uv[out], uv[out])
    raised = V + np.array([0, 0, 5.0]) * out[:, None]  # far off the background: bounded by the patch's heights
    h2, _, _ = patch_heights(surf, raised, uv, patch, N)
    assert h2[out].max() == pytest.approx(h[patch].max())


def test_fitter_is_built_once_per_control_net():
    assert shared_fitter(8, 8, "thin_plate") is shared_fitter(8, 8, "thin_plate")
    assert shared_fitter(8, 8, "third") is not shared_fitter(8, 8, "thin_plate")


def test_near_mask_grows_by_the_distance():
    V, _ = _grid(41, 40.0, seed=1)
    V[:, :2] = np.round(V[:, :2])                 # an exact 1 mm lattice
    seed = (V[:, 0] == 20) & (V[:, 1] == 20)
    grown = near_mask(V, seed, 3.0)
    d = np.hypot(V[:, 0] - 20, V[:, 1] - 20)
    np.testing.assert_array_equal(grown, d < 3.0)
    np.testing.assert_array_equal(near_mask(V, seed, 0.0), seed)
    assert not near_mask(V, np.zeros(len(V), bool), 5.0).any()
    assert neighbourhood_scale(V) == pytest.approx(2.0, abs=0.3)  # 16th neighbour of a unit lattice


def test_components_touching_keeps_regions_that_meet_the_coarse_region():
    V, F = _grid(30, 30.0)
    A = vertex_adjacency(F, len(V))
    left = (V[:, 0] < 8) & (V[:, 1] < 8)
    right = (V[:, 0] > 20) & (V[:, 1] > 20)
    region = np.hypot(V[:, 0] - 4, V[:, 1] - 4) < 2
    np.testing.assert_array_equal(components_touching(left | right, region, A), left)


@pytest.mark.parametrize("make", [lambda: FitOptions(3, 16), lambda: FitOptions(tension="elastic"),
                                  lambda: RefineOptions(features="xyz"), lambda: RefineOptions(max_rounds=0),
                                  lambda: RefineOptions(C=0.0), lambda: RefineOptions(tol=2.0),
                                  lambda: BoundaryOptions(profiles=("bevel",)), lambda: BoundaryOptions(profiles=()),
                                  lambda: BoundaryOptions(reach=-1.0)])
def test_options_refuse_what_cannot_run(make):
    with pytest.raises(ParameterError):
        make()


@pytest.mark.parametrize("args, needle", [
    (lambda s: (s.vertices, np.zeros((0, 3), int)), "point cloud"),
    (lambda s: (s.vertices[:, :2], s.faces), "points must be an .n, 3. float array"),
    (lambda s: (s.vertices, s.faces + len(s.vertices)), "indices into vertices"),
])
def test_bad_arrays_are_one_clear_error(scan, args, needle):
    with pytest.raises(InputError, match=needle):
        extract_relief(*args(scan))
    with pytest.raises(InputError, match="coarse must be"):
        extract_relief(scan.vertices, scan.faces, coarse=np.ones(5, bool))


def test_no_relief_is_said_at_the_coarse_stage():
    V, F = _grid(80, 40.0)
    V[:, 2] = np.random.default_rng(0).normal(0, 0.05, len(V))
    with pytest.raises(FitError, match="^coarse stage: the automatic coarse segmentation found no relief"):
        extract_relief(V, F)


def test_a_0_1_coarse_region_of_an_engraved_relief_is_read_as_engraved():
    """relief_coarse written as 0/1 (before the sign was stored, or by hand)
    cannot say the relief is engraved; the heights do."""
    scan = synthetic.make_scan("plane", "figure", 30_000, 0.08, 2, engraved=True)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=scan.vertices, face_matrix=scan.faces), "scan")
    meshfilters.apply_filter(ms, CHAIN[0])
    meshfilters.apply_filter(ms, CHAIN[1])
    mask, sign = mds.coarse_region(ms, "test")
    assert sign == -1
    mds.set_scalar(ms, mds.COARSE, mask.astype(float))          # the old 0/1 form
    for name in CHAIN[2:6]:
        meshfilters.apply_filter(ms, name)
    label = mds.get_scalar(ms, mds.LABEL) > 0.5
    assert segmentation_scores(label, scan.truth["label"] == 1, scan.truth["hidden"])["iou"] > 0.9


def test_given_region_takes_the_sign_from_the_options():
    scan = synthetic.make_scan("plane", "figure", 20_000, 0.08, 3)
    region = near_mask(scan.vertices, scan.truth["label"] == 1, 1.0)
    res = extract_relief(scan.vertices, scan.faces, coarse=region,
                         options=ReliefOptions(coarse=CoarseOptions(sign="raised"), boundary=None))
    assert res.sign == 1 and res.refinement.sign == 1


# ------------------------------------------------------ robustness (issue 9)
def test_the_coarse_region_keeps_a_wide_holes_field_and_covers_a_narrow_one():
    """In the final region a coin's rim round the scan and a letter's wide
    counter keep their field beyond the margin as background (the first fit's
    data); a hole no wider than twice the margin is covered by it.  The first
    pass fills the counter and still keeps the field the rim encloses."""
    from meshfilters.core.coarse import _regions_from_heights

    g = np.arange(0.0, 100.0, 0.5)
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    x, y = xy[:, 0] - 50.0, xy[:, 1] - 50.0
    r, box = np.hypot(x, y), np.maximum(np.abs(x), np.abs(y))
    data = r <= 48
    relief = (r > 44) | ((box < 16) & (box > 10)) | ((np.hypot(x - 30, y) < 5) & (np.hypot(x - 30, y) > 1.5))
    hs = np.where(relief, 1.0, 0.0)[data]
    mask, _ = _regions_from_heights(xy[data], hs, 0.5, 0.5, 2.0, 0.0, 0.5, fill=False)  # the final region
    at = dict(zip(map(tuple, xy[data]), mask))
    assert not at[(50.0, 50.0)] and not at[(50.0, 57.0)]  # the counter's field, 6-7 mm from the letter
    assert at[(50.0, 59.5)]                               # within the margin of the letter
    assert not at[(50.0, 80.0)] and not at[(20.0, 50.0)]  # the field the rim encloses
    assert at[(80.0, 50.0)]                               # the 3 mm hole is covered by the 2 mm margin
    assert mask[relief[data]].all()
    # the first pass fills the counter, but not the field the rim encloses
    filled, _ = _regions_from_heights(xy[data], hs, 0.5, 0.5, 2.0, 0.0, 0.5)
    at = dict(zip(map(tuple, xy[data]), filled))
    assert at[(50.0, 50.0)] and not at[(50.0, 80.0)] and not at[(20.0, 50.0)]


def test_no_background_found_is_a_clear_error_not_a_hand_on(scan):
    """A coarse region that leaves (nearly) nothing to fit stops with what was
    found and what the user can do, instead of handing everything on."""
    from meshfilters.core import CoarseOptions

    with pytest.raises(FitError, match=r"relief over 9\d\.\d% of the scan .* give the coarse region yourself"):
        extract_relief(scan.vertices, scan.faces, options=ReliefOptions(coarse=CoarseOptions(threshold=1e-4)))


def test_a_given_region_without_relief_says_what_to_do_not_only_that_the_strips_are_empty():
    """A coarse region of bare field (a noiseless plane): its relief height is 0,
    the SVM's strips are empty, and the error says what that means."""
    scan = synthetic.make_scan("plane", "figure", 20_000, 0.0, 0)
    V, truth = scan.vertices, scan.truth["label"] == 1
    corner = V[:, :2].min(axis=0) + 15.0  # 15 mm in from the scan's corner, far from the figure
    field = (np.linalg.norm(V[:, :2] - corner, axis=1) < 8.0) & ~truth
    with pytest.raises(FitError, match="holds no relief of its sign; give the coarse region yourself"):
        extract_relief(V, scan.faces, options=ReliefOptions(coarse=CoarseOptions(sign="raised")), coarse=field)


def test_no_background_found_is_one_line_from_the_command(tmp_path, capsys):
    from meshfilters.cli import main

    src = tmp_path / "scan.ply"
    assert main(["synth", str(src), "--vertices", "20000", "--background", "plane"]) == 0
    out = tmp_path / "out.ply"
    code = main(["run", "relief", str(src), str(out), "--quiet",
                 "--set", "compute_selection_by_relief_coarse_per_vertex.threshold=0.0001"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1
    assert err.startswith("meshfilters: error: script 'relief.mlx', filter 7 'Relief: Coarse Segmentation': ")
    assert "compute_selection_by_relief_coarse_per_vertex: the automatic coarse segmentation found relief" in err


@pytest.mark.parametrize("flank, family", [("bevel", "ramp"), ("quarter_round", "quarter_round"),
                                           ("smoothstep_wide", "smoothstep")])
def test_the_boundary_follows_flanks_other_than_the_generators_default(flank, family):
    """Figure on a plane, 100k vertices, with a 1.2 mm bevel, a quarter-round
    edge and a 1.2 mm smoothstep: the step stage picks the flank's family and
    is at least as good as the SVM's own boundary.  Measured (seed 0): bevel
    0.979 / 0.977 (SVM 0.950 / 0.982), quarter round 0.989 / 0.990 (0.971 /
    0.942), wide smoothstep 0.982 / 0.974 (0.926 / 0.991)."""
    scan = synthetic.make_scan("plane", "figure", 100_000, 0.08, 0, flank=flank)
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    step = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    svm = segmentation_scores(res.refinement.label, t["label"] == 1, t["hidden"])
    assert res.boundary.fit is not None and res.boundary.fit.profile == family
    assert step["iou"] >= svm["iou"] - 0.005 and step["iou"] >= 0.97
    assert step["hidden_recall"] >= 0.95


@pytest.mark.parametrize("aspect", [3.0, 1 / 3])
def test_a_line_scanners_rows_are_segmented_like_an_even_sampling(aspect):
    """The figure on a plane sampled in nearly straight lines three times as
    far apart as the samples along them (60k vertices), the lines along s or
    along t: the step stage still places the boundary, above the SVM's own.
    Measured (seed 0): lines along s 0.982 / 0.989 (SVM 0.954 / 1.000), along
    t 0.978 / 0.965 (0.949 / 0.997); the even grid 0.980 / 0.974."""
    scan = synthetic.make_scan("plane", "figure", 60_000, 0.08, 0, aspect=aspect)
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    step = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    svm = segmentation_scores(res.refinement.label, t["label"] == 1, t["hidden"])
    assert res.boundary.fit is not None
    assert step["iou"] >= max(svm["iou"] + 0.01, 0.97) and step["hidden_recall"] >= 0.95


@pytest.mark.parametrize("background, seed", [("cylinder", 0), ("plane", 3)])
def test_lettering_narrower_than_its_wide_flanks_is_still_a_step(background, seed):
    """2 mm strokes under a 1.2 mm smoothstep never reach their top, so the
    fitted plateau sits above the amplitude read on the rise (1.41 here).  With
    the old 1.3 bound these were refused as no step and kept the SVM's labels
    (IoU 0.790 / 0.796 at 60k); placed at the foot: 0.930 / 0.956."""
    scan = synthetic.make_scan(background, "lettering", 60_000, 0.08, seed, flank="smoothstep_wide")
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    step = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    svm = segmentation_scores(res.refinement.label, t["label"] == 1, t["hidden"])
    assert res.boundary.fit is not None and res.boundary.fit.profile == "smoothstep"
    assert step["iou"] >= max(svm["iou"] + 0.08, 0.92) and step["hidden_recall"] >= 0.95


def test_a_gentle_bas_relief_keeps_the_svms_boundary_rather_than_eat_its_holes():
    """A bas-relief with no plateau on a dome (100k) fits a wide step whose foot
    would swallow two thirds of the holes and pockets (IoU 0.900, hidden recall
    0.678 before the guard); the SVM's labels are kept (0.854 / 0.999)."""
    scan = synthetic.make_scan("dome", "figure", 100_000, 0.08, 0, flank="bas_relief")
    res = extract_relief(scan.vertices, scan.faces)
    assert res.boundary.fit is None and "holes and pockets" in res.boundary.reason
    assert not (res.label & ~res.refinement.label).any()  # kept, less specks in the noise
    assert (res.label != res.refinement.label).mean() < 0.002
    assert segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])["hidden_recall"] >= 0.95


@pytest.mark.parametrize("background", ["plane", "cylinder"])
def test_a_relief_lower_than_the_vertex_spacing_still_has_training_strips(background):
    """A 0.05 mm figure (noise 0.005) at a 0.45-0.51 mm spacing (40k): strips
    3.3 relief heights wide held no vertex and the refine stage stopped; at
    least 3.3 spacings wide: IoU 0.966 / 0.966, hidden recall 0.99."""
    scan = synthetic.make_scan(background, "figure", 40_000, 0.005, 0, relief_height=0.05)
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    s = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    assert res.refinement.strip_width >= 2 * scan.meta["mean_spacing_mm"]
    assert s["iou"] >= 0.94 and s["hidden_recall"] >= 0.95


def test_a_height_map_in_pixels_with_z_in_millimetres_is_segmented():
    """x and y pixel indices (30 per mm), z in millimetres: the coin's 0.25 mm
    relief is a tenth of a pixel spacing tall (it stopped on empty strips);
    IoU 0.964 at 40k (0.969 with z in micrometre depth counts)."""
    scan = synthetic.make_coin(40_000, 0.01, 0, units="pixel", counts_per_mm=1.0)
    res = extract_relief(scan.vertices, scan.faces)
    s = segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])
    assert s["iou"] >= 0.95
