"""Exports (issue 11): the flattening keeps lengths along the background, the
height map holds the true heights, and the files load with standard tools."""
from __future__ import annotations

import numpy as np
import pymeshlab
import pytest
from scipy.interpolate import LinearNDInterpolator

from meshfilters import synthetic
from meshfilters.colors import height_colors, label_from_colors
from meshfilters.core import extract_relief
from meshfilters.core.apply import (Base, UVBase, apply_onto_mesh, apply_relief, chart_orientation, height_map_mesh,
                                    seat_border, uv_scale)
from meshfilters.core.bspline import BSplineSurface
from meshfilters.core.flatten import flatten, flattening, height_map
from meshfilters.errors import InputError, ParameterError
from meshfilters.export import FILES, Extracted, export


def rigid_fit(A: np.ndarray, B: np.ndarray):
    """The rotation (or reflection) R and centres that map A (m, 2) onto B best:
    B ~ (A - ca) @ R + cb.  Returns (R, ca, cb)."""
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    return U @ Vt, ca, cb


@pytest.fixture(scope="module")
def cylinder():
    scan = synthetic.make_scan("cylinder", "figure", 40_000, 0.08, 0)
    return scan, extract_relief(scan.vertices, scan.faces)


@pytest.fixture(scope="module")
def flat(cylinder):
    scan, res = cylinder
    pv = res.patch
    return pv, flatten(res.surface, scan.vertices[pv], res.foot_uv[pv], res.height[pv])


def test_the_flattened_cylinder_keeps_arc_lengths(cylinder, flat):
    """The plane parametrisation's lines are oblique to the R 50 cylinder's
    rulings; the flattening is still its development: positions match the
    exact arc-length coordinates up to a rotation (no mirror), and the
    relief's extents are kept (measured 0.01 %; the target is 2 %)."""
    scan, res = cylinder
    pv, F = flat
    st, relief = scan.truth["st"][pv], scan.truth["label"][pv] == 1
    R, ca, cb = rigid_fit(F[:, :2], st)
    assert np.linalg.det(R) > 0
    moved = (F[:, :2] - ca) @ R + cb
    assert np.abs(moved - st).max(axis=1).mean() < 0.01  # mm, over a 100 x 120 mm patch
    for k in range(2):
        assert np.ptp(moved[relief, k]) == pytest.approx(np.ptp(st[relief, k]), rel=0.005)
    np.testing.assert_array_equal(F[:, 2], res.height[pv])


def test_the_height_map_holds_the_true_heights(cylinder, flat):
    """Mean error at the relief's pixels: 0.038 mm at 40k vertices (0.030 at
    150k, 0.032 at 100k; the 0.08 mm scanner noise averaged by the smoothing)."""
    scan, res = cylinder
    pv, F = flat
    hm = height_map(F, res.label[pv])
    R, ca, cb = rigid_fit(F[:, :2], scan.truth["st"][pv])
    q = hm.centres().reshape(-1, 2)
    truth = LinearNDInterpolator(scan.truth["st"], scan.truth["height"])((q - ca) @ R + cb)
    img, lab = hm.image.reshape(-1).astype(float), hm.label.reshape(-1)
    m = lab & np.isfinite(img) & np.isfinite(truth)
    assert m.sum() > 2000
    assert np.abs(img[m] - truth[m]).mean() < 0.045
    assert np.isnan(img).any()  # outside the scan: no data, not a bridge


def test_a_mirrored_parametrisation_gives_the_same_footprint(cylinder):
    """u reversed (S_u x S_v pointing into the cylinder): the footprint is not
    mirrored -- lettering still reads as on the scan."""
    scan, res = cylinder
    pv = res.patch
    a = flatten(res.surface, scan.vertices[pv], res.foot_uv[pv], res.height[pv])
    s = res.surface
    mirrored = BSplineSurface(s.control[::-1].copy(), s.degree)
    uv = res.foot_uv[pv].copy()
    uv[:, 0] = 1.0 - uv[:, 0]
    b = flatten(mirrored, scan.vertices[pv], uv, res.height[pv])
    # the same footprint the same way round (the grid's diagonals run the other way: 0.13 um apart)
    np.testing.assert_allclose(b, a, atol=1e-3)


def test_a_stretched_plane_flattens_to_itself():
    """A plane parametrised unevenly (control points bunched towards one side)
    flattens to its own coordinates up to a rigid motion."""
    g = np.linspace(0.0, 1.0, 8)
    x = 60.0 * g ** 2
    y = 40.0 * g
    X, Y = np.meshgrid(x, y, indexing="ij")
    C = np.stack([X + 0.3 * Y, Y, 0.0 * X], axis=-1)  # sheared and stretched
    surf = BSplineSurface(C, 3)
    fl = flattening(surf)
    uv = np.random.default_rng(0).uniform(0, 1, (500, 2))
    P = surf.evaluate(uv)
    got = fl(uv)
    R, ca, cb = rigid_fit(got, P[:, :2])
    assert np.abs((got - ca) @ R + cb - P[:, :2]).max() < 0.01


def test_export_of_nothing_measured_is_a_clear_error(cylinder, tmp_path):
    scan, res = cylinder
    ex = Extracted.from_result(scan.vertices, scan.faces, res)
    ex.patch = np.zeros_like(ex.patch)
    with pytest.raises(InputError, match="no vertex is on the measured background patch"):
        export(ex, str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def test_the_array_pipeline_exports_every_file(cylinder, tmp_path):
    scan, res = cylinder
    meta = export(Extracted.from_result(scan.vertices, scan.faces, res), str(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(FILES)
    assert meta["png"]["scale"] > 0 and meta["pixel"] > 0


def test_a_relief_taken_off_a_cylinder_goes_back_onto_it(cylinder, flat):
    """Extracted from the R 50 cylinder, put onto a plane and from there back
    onto the same cylinder: the relief's vertices come back where they were
    (mean 0.012 mm, 99 % within 0.029 mm at 40k; the target is 0.05 mm
    mean).  The flattened plane is placed on the cylinder by its best rigid
    motion onto the exact arc-length coordinates (where on the cylinder it
    goes is the user's to say)."""
    scan, res = cylinder
    pv, F = flat
    rel = res.label[pv]
    on_plane = apply_relief(F[rel], Base("plane", [0, 0, 0], [1, 0, 0], [0, 1, 0]))
    np.testing.assert_allclose(on_plane, F[rel], atol=1e-12)
    R, ca, cb = rigid_fit(on_plane[:, :2], scan.truth["st"][pv][rel])
    placed = np.column_stack([(on_plane[:, :2] - ca) @ R + cb, on_plane[:, 2]])
    back = apply_relief(placed, Base("cylinder", [0, 0, 50.0], [1, 0, 0], [0, 1, 0], 50.0))
    err = np.linalg.norm(back - scan.vertices[pv][rel], axis=1)
    assert err.mean() < 0.02 and np.quantile(err, 0.99) < 0.1


def cylinder_mesh(R=50.0, half_angle=1.0, half_length=40.0, n=(600, 160), L=100.0):
    """A triangulated R cylinder patch round the y axis and its (u, v) = (arc length, y) / L + 0.5."""
    th, y = np.meshgrid(np.linspace(-half_angle, half_angle, n[0]), np.linspace(-half_length, half_length, n[1]),
                        indexing="ij")
    th, y = th.ravel(), y.ravel()
    P = np.column_stack([R * np.sin(th), y, R * np.cos(th)])
    N = np.column_stack([np.sin(th), np.zeros_like(th), np.cos(th)])
    i, j = np.meshgrid(np.arange(n[0] - 1), np.arange(n[1] - 1), indexing="ij")
    a = (i * n[1] + j).ravel()
    faces = np.concatenate([np.column_stack([a, a + n[1], a + 1]), np.column_stack([a + 1, a + n[1], a + n[1] + 1])])
    uv = np.column_stack([R * th, y]) / L + 0.5
    return P, faces, uv[faces], N


def test_a_relief_goes_onto_a_mesh_through_its_uv_parametrisation(cylinder, flat):
    """A mesh of the R 50 cylinder with (u, v) = arc length / 100: the relief lands where the exact
    cylinder puts it, to the triangulation's chord error."""
    _, res = cylinder
    pv, F = flat
    rel = F[res.label[pv]]
    P, faces, cuv, N = cylinder_mesh()
    exact = apply_relief(rel, Base("cylinder", [0, 0, 50.0], [1, 0, 0], [0, 1, 0], 50.0))
    on_mesh = apply_onto_mesh(rel, UVBase(P, faces, cuv, N, scale=100.0, uv_origin=np.array([0.5, 0.5])))
    assert np.abs(on_mesh - exact).max() < 2e-3
    assert uv_scale(P, faces, cuv) == pytest.approx(100.0, rel=1e-4)
    centred = apply_onto_mesh(rel, UVBase(P, faces, cuv, N))  # automatic scale, footprint centred on the chart
    mid = 0.5 * (rel[:, :2].min(axis=0) + rel[:, :2].max(axis=0))
    shifted = apply_relief(rel - np.r_[mid, 0.0], Base("cylinder", [0, 0, 50.0], [1, 0, 0], [0, 1, 0], 50.0))
    assert np.abs(centred - shifted).max() < 1e-2
    with pytest.raises(ParameterError, match="fall outside the base's"):
        apply_onto_mesh(rel, UVBase(P, faces, cuv, N, scale=1.0))
    with pytest.raises(ParameterError, match="zero area"):
        apply_onto_mesh(rel, UVBase(P, faces, np.zeros_like(cuv), N))
    mirrored = cuv * np.array([1.0, -1.0]) + np.array([0.0, 1.0])  # v runs the other way: read from behind
    assert chart_orientation(P, faces, cuv, N) == 1.0 and chart_orientation(P, faces, mirrored, N) == -1.0
    np.testing.assert_allclose(apply_onto_mesh(rel, UVBase(P, faces, mirrored, N, scale=100.0,
                                                          uv_origin=np.array([0.5, 0.5]))), exact, atol=2e-3)
    flat_uv = cuv.copy()
    flat_uv[: len(faces) // 2] = 0.0  # half the faces untextured (wedges at 0, 0): they hold no point
    with pytest.raises(ParameterError, match="fall outside the base's"):
        apply_onto_mesh(rel, UVBase(P, faces, flat_uv, N, scale=100.0, uv_origin=np.array([-3.0, -3.0])))


def test_a_height_map_becomes_a_mesh_seen_from_above_and_seated_on_its_border():
    img = np.array([[1.0, 2.0, np.nan], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0]], dtype=np.float32)
    V, Fc = height_map_mesh(img, 0.5, (10.0, 20.0))
    assert V.shape == (8, 3) and Fc.shape == (6, 3)  # the square with the NaN corner is left out
    np.testing.assert_allclose(V[0], [10.25, 21.25, 1.0])  # top-left pixel: top row, y up
    a, b, c = V[Fc[:, 0], :2], V[Fc[:, 1], :2], V[Fc[:, 2], :2]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    assert np.all(cross > 0)  # counter-clockwise seen from +z: normals up, on the relief's side
    assert np.all(seat_border(V, Fc)[:, 2] == 0)  # each of these 8 pixels is on the border
    V4, F4 = height_map_mesh(np.arange(16.0).reshape(4, 4), 1.0, (0.0, 0.0))
    seated = seat_border(V4, F4)[:, 2].reshape(4, 4)
    np.testing.assert_array_equal(seated[1:3, 1:3], [[5.0, 6.0], [9.0, 10.0]])  # the inside keeps its heights
    assert seated[0].tolist() == seated[:, 0].tolist() == [0.0] * 4


def test_a_base_says_what_is_wrong_with_it():
    with pytest.raises(ParameterError, match="perpendicular"):
        Base("plane", [0, 0, 0], [1, 0, 0], [1, 1, 0])
    with pytest.raises(ParameterError, match="radius > 0"):
        Base("cylinder", [0, 0, 0], [1, 0, 0], [0, 1, 0])
    with pytest.raises(ParameterError, match="base must be one of"):
        Base("sphere", [0, 0, 0], [1, 0, 0], [0, 1, 0])


def test_the_export_filter_in_a_meshset(meshset_from, tmp_path):
    """generate_relief_exports as a MeshSet method after the relief script
    (20k vertices): every file, the filter's result, and one-line errors for
    an empty folder name and for a mesh with no extraction on it."""
    from meshfilters.script import run_script

    scan = synthetic.make_scan("plane", "figure", 20_000, 0.08, 0)
    ms = meshset_from(scan.vertices, scan.faces)
    with pytest.raises(InputError, match="no 'relief_label' attribute"):
        ms.generate_relief_exports(directory=str(tmp_path / "early"))
    assert not (tmp_path / "early").exists()
    run_script(ms, "relief")
    with pytest.raises(InputError, match="directory is empty"):
        ms.generate_relief_exports()
    out = ms.generate_relief_exports(directory=str(tmp_path / "x"), pixel=0.5)
    assert out["pixel"] == 0.5 and out["rows"] > 100
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == sorted(FILES)

    # and back onto bases, as a filter: a cylinder placed by its frame, and a parametrised mesh
    from meshfilters.export import read_flat_relief

    src = str(tmp_path / "x" / "relief_flat.ply")
    flat = seat_border(*read_flat_relief(src))
    got = ms.generate_relief_on_base(source=src, base="cylinder", radius=30.0, frame="0 0 30; 1 0 0; 0 1 0")
    m = ms.current_mesh()
    assert m.label() == "relief_on_cylinder" and got == {"vertices": len(flat), "faces": m.face_number()}
    exact = apply_relief(flat, Base("cylinder", [0, 0, 30.0], [1, 0, 0], [0, 1, 0], 30.0))
    np.testing.assert_allclose(m.vertex_matrix(), exact, atol=1e-9)
    np.testing.assert_allclose(m.vertex_scalar_array(), flat[:, 2], atol=1e-6)
    P, faces, cuv, N = cylinder_mesh(R=30.0, half_angle=1.5)  # (u, v) = arc length / 100 + 0.5, as wedges
    base = pymeshlab.MeshSet()
    base.add_mesh(pymeshlab.Mesh(vertex_matrix=P, face_matrix=faces.astype(np.int32), v_normals_matrix=N,
                                 w_tex_coords_matrix=cuv.reshape(-1, 2)), "base")
    base.generate_relief_on_base(source=src, base="current_mesh", uv_scale=100.0, uv_origin="0.5 0.5")
    on = base.current_mesh()
    assert on.label() == "relief_on_mesh" and on.vertex_number() == len(flat)
    np.testing.assert_allclose(on.vertex_matrix(), exact, atol=2e-3)  # the same cylinder, as a mesh
    base.set_current_mesh(0)
    with pytest.raises(ParameterError, match="generate_relief_on_base: .* fall outside the base's"):
        base.generate_relief_on_base(source=src, base="current_mesh", uv_scale=100.0, uv_origin="5 0")
    with pytest.raises(InputError, match="generate_relief_on_base: the mesh 'scan' has no texture coordinates"):
        ms.set_current_mesh(0) or ms.generate_relief_on_base(source=src, base="current_mesh")
    with pytest.raises(InputError, match="generate_relief_on_base: .*nope.ply' is not a flattened relief"):
        ms.generate_relief_on_base(source=str(tmp_path / "nope.ply"))


def test_the_flattened_footprint_is_turned_as_the_scan_is_seen():
    """A plane z = 5 parametrised with u along -y and v along +x: the flattened
    points are the vertices' own (x, y) up to a shift -- turned back from the
    parameter lines to the scan's axes, not mirrored."""
    g = np.linspace(0.0, 1.0, 6)
    U, Vv = np.meshgrid(g, g, indexing="ij")
    C = np.stack([30.0 * Vv, -40.0 * U, np.full_like(U, 5.0)], axis=-1)
    surf = BSplineSurface(C, 3)
    uv = np.random.default_rng(1).uniform(0.05, 0.95, (400, 2))
    h = np.random.default_rng(2).uniform(0.0, 1.0, 400)
    P = surf.evaluate(uv) + h[:, None] * np.array([0.0, 0.0, 1.0])
    F = flatten(surf, P, uv, h)
    shift = (F[:, :2] - P[:, :2]).mean(axis=0)
    np.testing.assert_allclose(F[:, :2] - shift, P[:, :2], atol=5e-3)  # measured 1.4 um over 50 mm
    np.testing.assert_array_equal(F[:, 2], h)


def test_nan_heights_are_left_out_not_mirroring_the_export(cylinder, tmp_path):
    """A vertex with a NaN height (or foot point) is not measured: the export
    goes on without it and gives the same footprint."""
    scan, res = cylinder
    ex = Extracted.from_result(scan.vertices, scan.faces, res)
    ex.height = ex.height.copy()
    ex.height[np.flatnonzero(ex.patch & ex.label)[:5]] = np.nan
    meta = export(ex, str(tmp_path))
    ref = export(Extracted.from_result(scan.vertices, scan.faces, res), str(tmp_path / "ref"))
    # mirrored, the origin would move by the footprint's size; here within a pixel
    assert meta["origin"] == pytest.approx(ref["origin"], abs=ref["pixel"])
    assert abs(meta["rows"] - ref["rows"]) <= 1 and abs(meta["cols"] - ref["cols"]) <= 1


def test_the_export_modules_need_no_pymeshlab():
    """export, colors, jsonio and the flattening and re-application cores import
    with pymeshlab unavailable (the array pipeline exports without MeshLab)."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['pymeshlab'] = None\n"
            "import meshfilters.export, meshfilters.colors, meshfilters.jsonio\n"
            "import meshfilters.core.flatten, meshfilters.core.apply")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("colormap", ["coolwarm", "RdBu_r", "viridis", "turbo"])
def test_the_colours_carry_the_label(colormap):
    rng = np.random.default_rng(3)
    h = np.concatenate([rng.normal(0, 0.3, 5000), np.zeros(50), np.full(50, 9.0), np.full(50, -9.0)])
    label = rng.random(h.size) < 0.4
    rgb = height_colors(h, label, 1.0, colormap)
    assert rgb.min() >= 0 and rgb.max() <= 255 and np.array_equal(rgb, np.round(rgb))
    np.testing.assert_array_equal(label_from_colors(rgb), label)  # zero height too, where coolwarm is grey
    np.testing.assert_array_equal(label_from_colors(rgb / 255.0), label)
    bg = rgb[~label]
    assert np.all(bg[:, 0] == bg[:, 1]) and np.all(bg[:, 1] == bg[:, 2])
    assert len(np.unique(bg[:, 0])) > 5  # the background's own height structure stays visible


@pytest.mark.parametrize("duplicates", [False, True])
def test_set_colors_writes_every_vertex_exactly_and_leaves_no_layer(duplicates):
    """The fast path (a point cloud's colours transferred) and, where two
    vertices share a position and so one source point, the fallback."""
    from meshfilters import meshset as mds

    scan = synthetic.make_scan("plane", "lettering", 3000, 0.05, 0)
    V = scan.vertices.copy()
    if duplicates:
        V[1] = V[0]
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=scan.faces), "scan")
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V[:3]), "other")
    ms.set_current_mesh(0)
    rgb = np.random.default_rng(0).integers(0, 256, (V.shape[0], 3)).astype(float)
    rgb[1] = 255.0 - rgb[0]  # differs from vertex 0's
    mds.set_colors(ms, rgb)
    assert ms.current_mesh_id() == 0 and ms.mesh_number() == 2
    got = np.round(ms.current_mesh().vertex_color_matrix()[:, :3] * 255.0)
    np.testing.assert_array_equal(got, rgb)
    np.testing.assert_array_equal(ms.current_mesh().vertex_matrix(), V)
