"""Backgrounds that wrap round an axis (meshfilters.core.unroll): a label 220
degrees round a R 30 mm bottle, segmented on the unrolled copy, by the core and
by the filter chain alike."""
import json

import numpy as np
import pymeshlab
import pytest

import meshfilters  # noqa: F401  (binds the filters as MeshSet methods)
from meshfilters import meshset as mds
from meshfilters import synthetic
from meshfilters.core.bspline import foot_points
from meshfilters.core.pipeline import extract_relief
from meshfilters.core.topology import vertex_normals
from meshfilters.core.pipeline import cylinder_for_coarse
from meshfilters.core.unroll import cylinder, unrolling
from meshfilters.evaluate import segmentation_scores
from meshfilters.script import run_script


@pytest.fixture(scope="module")
def bottle():
    return synthetic.make_scan("bottle", "label", 60_000, 0.08, 0)


@pytest.fixture(scope="module")
def bottle_result(bottle):
    return extract_relief(bottle.vertices, bottle.faces)


def test_the_bottle_is_unrolled_round_its_own_axis(bottle):
    roll = unrolling(bottle.vertices, vertex_normals(bottle.vertices, bottle.faces))
    assert roll is not None
    assert abs(abs(roll.axis[1]) - 1.0) < 1e-3  # the generator's axis is y
    assert roll.radius == pytest.approx(30.0, abs=0.05)  # fitted without the label standing on a third of it
    W = roll.to_working(bottle.vertices)
    np.testing.assert_allclose(roll.from_working(W), bottle.vertices, rtol=0, atol=1e-10)
    # unrolled, the background is nearly a plane and the label's heights are radial
    B = roll.to_working(bottle.truth["background_point"])
    assert np.ptp(B[:, 2]) < 0.1
    assert np.ptp(W[:, 0]) == pytest.approx(30.0 * np.radians(280.0), rel=0.01)  # arc length round the axis


def test_a_dense_bottle_is_unrolled_whatever_its_vertex_normals_noise():
    """Under the same scanner noise a denser scan has noisier vertex normals:
    at 250k vertices the bottle's own normals spread off the plane across the
    axis by more than a cylinder's may (and it was not unrolled, IoU 0.00 at
    400k); the tests read the surface's normals at a fixed sampling instead."""
    from meshfilters.core.unroll import AXIS_SPREAD

    s = synthetic.make_scan("bottle", "figure", 250_000, 0.08, 0)
    N = vertex_normals(s.vertices, s.faces)
    assert np.linalg.eigvalsh(N.T @ N / N.shape[0])[0] > AXIS_SPREAD  # the vertices' own normals would refuse it
    roll = unrolling(s.vertices, N)
    assert roll is not None and roll.radius == pytest.approx(30.0, abs=0.05)


@pytest.mark.parametrize("background", ["plane", "cylinder", "dome", "turned_up"])
def test_backgrounds_a_plane_sees_whole_are_not_unrolled(background):
    s = synthetic.make_scan(background, "figure", 20_000, 0.08, 0)
    assert unrolling(s.vertices, vertex_normals(s.vertices, s.faces)) is None


def test_a_label_220_degrees_round_a_bottle_is_one_relief(bottle, bottle_result):
    """The issue's targets: IoU >= 0.92, hidden-background recall >= 0.9 and
    eps_I <= 0.02 (measured at 60k: 0.992 / 0.997 / 0.004; at 100k 0.994 /
    0.982 / 0.004).  Before the unrolled copy: IoU 0.28."""
    r, t = bottle_result, bottle.truth
    assert r.unrolled is not None
    s = segmentation_scores(r.label, t["label"] == 1, t["hidden"])
    assert s["iou"] >= 0.95 and s["hidden_recall"] >= 0.9
    B = r.unrolled.to_working(t["background_point"])
    ign = r.coarse & r.patch
    assert foot_points(r.surface, B[ign], r.foot_uv[ign]).distance.mean() <= 0.01
    raised = r.label & (t["height"] > 0.3)
    assert np.median(np.abs(r.height[raised] - t["height"][raised])) < 0.08  # heights radial, in mm


def test_the_filter_chain_unrolls_the_bottle_as_the_core_does(bottle):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=bottle.vertices, face_matrix=bottle.faces), "scan")
    run_script(ms, "relief")
    r = extract_relief(bottle.vertices, bottle.faces, mds.normals(ms))
    np.testing.assert_array_equal(r.label, mds.get_scalar(ms, mds.LABEL) > 0.5)
    np.testing.assert_allclose(r.height, mds.get_quality(ms), rtol=0, atol=1e-9)
    # the background layer is drawn round the scan, in its coordinates
    bg = np.array(ms.mesh(mds.find_layer(ms, mds.BACKGROUND_LAYER)).vertex_matrix())
    radial = np.linalg.norm(bg[:, [0, 2]], axis=1)
    assert np.abs(radial - 30.0).max() < 0.2


def test_the_exports_of_a_bottle_lie_round_it_and_flatten_the_label(bottle, bottle_result, tmp_path):
    """The background mesh is in the scan's coordinates, round the bottle; the
    flattened relief measures the label along the bottle (115 x 36 mm of arc)."""
    from plyfile import PlyData

    from meshfilters.export import Extracted, export

    export(Extracted.from_result(bottle.vertices, bottle.faces, bottle_result), str(tmp_path))
    folder = next(p for p in tmp_path.rglob("background.ply")).parent
    bg = PlyData.read(str(folder / "background.ply"))["vertex"]
    assert np.abs(np.hypot(bg["x"], bg["z"]) - 30.0).max() < 0.2
    flat = PlyData.read(str(folder / "relief_flat.ply"))["vertex"]
    assert np.ptp(flat["x"]) == pytest.approx(115.0, abs=1.5)
    assert np.ptp(flat["y"]) == pytest.approx(36.0, abs=1.0)
    meta = json.loads((folder / "heightmap.json").read_text())
    assert meta["background"]["unrolled"]["radius"] == pytest.approx(30.0, abs=0.05)


def _ribbed_plate(n_x=400, n_y=320, pitch=2.5):
    """A 100 x 80 mm plate with 40 parallel ribs 1 mm high and vertical walls
    (a quarter of its normals turn 90 degrees from the view, all across one axis)."""
    x, y = np.meshgrid(np.linspace(0, 100, n_x), np.linspace(0, 80, n_y), indexing="ij")
    P = np.column_stack([x.ravel(), y.ravel(), np.where((x % pitch) < pitch / 2, 1.0, 0.0).ravel()])
    i, j = np.meshgrid(np.arange(n_x - 1), np.arange(n_y - 1), indexing="ij")
    a = (i * n_y + j).ravel()
    F = np.concatenate([np.column_stack([a, a + n_y, a + 1]), np.column_stack([a + 1, a + n_y, a + n_y + 1])])
    return P, F


def test_a_plate_with_parallel_walls_is_not_a_cylinder():
    """Its walls pass the normals' tests (found in review: it was unrolled round a
    R 149 mm 'cylinder' over 37 degrees, which bent the plate); the data must span
    MIN_ARC_DEG round the axis."""
    P, F = _ribbed_plate()
    assert unrolling(P, vertex_normals(P, F)) is None


def test_a_ring_closed_all_round_is_not_cut():
    rng = np.random.default_rng(0)
    a, y = rng.uniform(-np.pi, np.pi, 20_000), rng.uniform(0, 50, 20_000)
    P = np.column_stack([30 * np.sin(a), y, 30 * np.cos(a)])
    N = np.column_stack([np.sin(a), np.zeros_like(a), np.cos(a)])
    assert unrolling(P, N) is None


@pytest.mark.parametrize("background, relief, unrolled", [
    ("plane", "figure", False), ("plane", "plaque", False), ("dome", "figure", False), ("turned_up", "figure", False),
    ("cylinder", "figure", True), ("cylinder", "plaque", True)])
def test_the_coarse_stage_reads_a_cylinder_unrolled_and_nothing_else(background, relief, unrolled):
    """One cubic span cannot follow the R 50 cylinder's 100 degrees within the
    noise; a plane's normals meet anywhere and a dome's turn round every axis."""
    s = synthetic.make_scan(background, relief, 20_000, 0.08, 0, **({"coverage": 0.7} if relief == "plaque" else {}))
    assert (cylinder_for_coarse(s.vertices, vertex_normals(s.vertices, s.faces)) is not None) == unrolled


@pytest.mark.parametrize("units, tilt, bowl", [("mm", 8.0, 0.0), ("mm", 10.0, 1.5), ("pixel", 5.0, 1.0)])
def test_a_coin_on_a_bowl_is_not_a_cylinder(units, tilt, bowl):
    c = synthetic.make_coin(20_000, noise=0.005, seed=0, units=units, tilt_deg=tilt, bowl=bowl)
    assert cylinder(c.vertices, vertex_normals(c.vertices, c.faces)) is None


def test_the_axis_is_where_the_normals_meet_under_a_plaque_over_most_of_the_arc():
    """A circle through the points of a plaque over 70 % of the R 50 cylinder
    came out at R 47.7, 3.1 mm off the axis; the normals of the plaque's top
    pass through the axis as the field's do."""
    s = synthetic.make_scan("cylinder", "plaque", 20_000, 0.08, 0, coverage=0.7)
    roll = cylinder(s.vertices, vertex_normals(s.vertices, s.faces))
    assert abs(roll.axis[1]) > 0.999                        # the generator's axis is y
    assert np.hypot(roll.centre[0], roll.centre[2]) < 1.5   # and passes through the origin


def test_exactly_parallel_normals_meet_nowhere():
    """A CAD plane's normals are parallel to the last digit: no axis, no error."""
    from meshfilters.core.unroll import _centre_from_normals
    xy = np.column_stack([np.linspace(0.0, 10.0, 50), np.zeros(50)])
    assert _centre_from_normals(xy, np.tile([0.0, 1.0], (50, 1))) is None
