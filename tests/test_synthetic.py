"""Tests for meshfilters.synthetic: synthetic scans against their analytic construction."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from meshfilters import synthetic as syn
from meshfilters.synthetic.shapes import relief_bbox
from meshfilters.synthetic import (
    BACKGROUNDS,
    RELIEFS,
    SyntheticScan,
    load_truth,
    make_background_test,
    make_scan,
    save_scan,
)

N = 20_000
TRUTH_KEYS = ("label", "height", "background_point", "background_normal", "st", "hidden", "outer", "ignore")


@pytest.fixture(scope="module")
def clean_scans():
    """Noiseless figure scans on every background."""
    return {bg: make_scan(bg, "figure", n_vertices=N, noise=0.0, seed=1) for bg in BACKGROUNDS}


def _raster(relief, dx=0.05, pad=2.0):
    lo = relief_bbox(relief)
    u = np.arange(lo[0] - pad, lo[1] + pad, dx)
    v = np.arange(lo[2] - pad, lo[3] + pad, dx)
    uu, vv = np.meshgrid(u, v)
    f = syn.relief_fields(relief, np.column_stack([uu.ravel(), vv.ravel()]))
    return u, v, {k: a.reshape(uu.shape) for k, a in f.items()}


def _face_normals(points, faces):
    fn = np.cross(points[faces[:, 1]] - points[faces[:, 0]], points[faces[:, 2]] - points[faces[:, 0]])
    return fn / np.linalg.norm(fn, axis=1)[:, None]


# --------------------------------------------------------------------------- structure
@pytest.mark.parametrize("background", BACKGROUNDS)
@pytest.mark.parametrize("relief", RELIEFS)
def test_builds_with_valid_structure(background, relief):
    n_req = 12_000
    scan = make_scan(background, relief, n_vertices=n_req, seed=3)
    assert isinstance(scan, SyntheticScan)
    n = len(scan.vertices)
    assert abs(n - n_req) <= 0.05 * n_req
    assert scan.vertices.shape == (n, 3) and scan.vertices.dtype == np.float64
    assert scan.faces.dtype == np.int32 and scan.faces.ndim == 2 and scan.faces.shape[1] == 3
    assert scan.faces.min() >= 0 and scan.faces.max() < n
    assert np.unique(scan.faces).size == n  # every vertex is used
    assert len(scan.faces) > 1.9 * n
    assert set(scan.truth) == set(TRUTH_KEYS)
    t = scan.truth
    assert t["label"].dtype == np.int8 and t["label"].shape == (n,)
    assert t["height"].dtype == np.float64 and t["height"].shape == (n,)
    assert t["background_point"].shape == (n, 3) and t["background_normal"].shape == (n, 3)
    assert t["st"].shape == (n, 2)
    for k in ("hidden", "outer", "ignore"):
        assert t[k].dtype == bool and t[k].shape == (n,)
    np.testing.assert_array_equal(t["ignore"], t["outer"])
    np.testing.assert_array_equal(t["outer"], (t["label"] == 1) | t["hidden"])
    assert not np.any(t["hidden"] & (t["label"] == 1))
    if relief == "none":
        assert not t["label"].any() and not t["outer"].any() and not np.any(t["height"])
    else:
        assert t["label"].sum() > 0.02 * n
    m = scan.meta
    json.dumps(m)  # JSON-able
    for key, val in dict(background=background, relief=relief, engraved=False, noise=0.08, seed=3,
                         n_vertices=n, relief_height=1.0, step_width=0.4).items():
        assert m[key] == val
    assert all(isinstance(v, (str, int, float, bool)) for v in m.values())


def test_invalid_arguments():
    with pytest.raises(ValueError):
        make_scan("torus", n_vertices=1000)
    with pytest.raises(ValueError):
        make_scan("plane", "castle", n_vertices=1000)
    with pytest.raises(ValueError):
        make_scan("plane", noise=-1.0, n_vertices=1000)


def test_module_is_pure_numpy_scipy():
    # import the module under a stub parent package, so the package __init__
    # (which imports pymeshlab) does not run but relative imports still resolve
    folder = os.path.dirname(os.path.dirname(os.path.abspath(syn.__file__)))  # the meshfilters folder
    code = (
        "import sys, types, importlib; "
        f"pkg = types.ModuleType('mfstub'); pkg.__path__ = [{folder!r}]; sys.modules['mfstub'] = pkg; "
        "m = importlib.import_module('mfstub.synthetic'); m.make_scan('plane', n_vertices=2000); "
        "sys.exit(int('pymeshlab' in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_triangulation_is_irregular_and_non_degenerate(clean_scans):
    scan = clean_scans["plane"]
    st, f = scan.truth["st"], scan.faces
    e1, e2 = st[f[:, 1]] - st[f[:, 0]], st[f[:, 2]] - st[f[:, 0]]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert area.min() > 0.02 * np.median(area)  # CCW in (s, t), no slivers
    # parameter domain covered exactly once
    s0, s1, t0, t1 = syn.background_domain("plane")
    assert area.sum() == pytest.approx((s1 - s0) * (t1 - t0), rel=1e-9)
    edges = np.linalg.norm(np.concatenate([e1, e2]), axis=1)
    assert edges.std() / edges.mean() > 0.15
    valence = np.bincount(f.ravel(), minlength=len(st))
    assert len(np.unique(valence)) >= 4  # not a regular grid
    # density varies smoothly across the patch (0.8-1.2 style factor)
    centre = st[f].mean(axis=1)
    block = (np.clip(((centre[:, 0] - s0) / (s1 - s0) * 5).astype(int), 0, 4) * 5
             + np.clip(((centre[:, 1] - t0) / (t1 - t0) * 5).astype(int), 0, 4))
    mean_area = np.bincount(block, weights=area, minlength=25) / np.bincount(block, minlength=25)
    assert 1.2 < mean_area.max() / mean_area.min() < 1.7


# --------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("background", BACKGROUNDS)
def test_noiseless_vertices_are_offset_background(clean_scans, background):
    scan = clean_scans[background]
    t = scan.truth
    expected = t["background_point"] + t["height"][:, None] * t["background_normal"]
    np.testing.assert_allclose(scan.vertices, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(t["background_normal"], axis=1), 1.0, atol=1e-12)
    # the foot point is exactly the background map of st
    p, nrm = syn.background_surface(background, t["st"])
    np.testing.assert_array_equal(p, t["background_point"])
    np.testing.assert_array_equal(nrm, t["background_normal"])


@pytest.mark.parametrize("background", BACKGROUNDS)
def test_normals_are_exact_and_outward(background):
    rng = np.random.default_rng(0)
    s0, s1, t0, t1 = syn.background_domain(background)
    st = np.column_stack([rng.uniform(s0, s1, 500), rng.uniform(t0, t1, 500)])
    eps = 1e-5
    ps = (syn.background_surface(background, st + [eps, 0])[0] - syn.background_surface(background, st - [eps, 0])[0])
    pt = (syn.background_surface(background, st + [0, eps])[0] - syn.background_surface(background, st - [0, eps])[0])
    fd = np.cross(ps, pt)
    fd /= np.linalg.norm(fd, axis=1)[:, None]
    _, nrm = syn.background_surface(background, st)
    np.testing.assert_allclose(nrm, fd, atol=1e-6)
    assert np.all(nrm[:, 2] > 0.3)  # patch faces +z


@pytest.mark.parametrize("background", BACKGROUNDS)
def test_faces_oriented_with_background_normal(clean_scans, background):
    scan = clean_scans[background]
    t = scan.truth
    bg_faces = scan.faces[np.all(t["label"][scan.faces] == 0, axis=1)]
    fn = _face_normals(scan.vertices, bg_faces)
    dots = np.sum(fn * t["background_normal"][bg_faces].mean(axis=1), axis=1)
    assert dots.mean() > 0.99 and dots.min() > 0.9
    # even on the steep relief step the faces are not flipped
    fn_all = _face_normals(scan.vertices, scan.faces)
    assert np.all(np.sum(fn_all * t["background_normal"][scan.faces].mean(axis=1), axis=1) > 0)


def test_cylinder_geometry(clean_scans):
    t = clean_scans["cylinder"].truth
    bp, bn, st = t["background_point"], t["background_normal"], t["st"]
    np.testing.assert_allclose(np.hypot(bp[:, 0], bp[:, 2]), 50.0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(st[:, 0], 50.0 * np.arctan2(bp[:, 0], bp[:, 2]), atol=1e-10)
    np.testing.assert_array_equal(st[:, 1], bp[:, 1])
    radial = bp.copy()
    radial[:, 1] = 0.0
    np.testing.assert_allclose(bn, radial / 50.0, atol=1e-12)
    theta = np.degrees(np.arctan2(bp[:, 0], bp[:, 2]))
    assert theta.min() == pytest.approx(-50.0) and theta.max() == pytest.approx(50.0)
    assert bp[:, 1].min() == pytest.approx(-60.0) and bp[:, 1].max() == pytest.approx(60.0)


def test_other_backgrounds_shape(clean_scans):
    # plane: flat but not axis aligned
    t = clean_scans["plane"].truth
    n0 = t["background_normal"][0]
    np.testing.assert_allclose(t["background_normal"], np.broadcast_to(n0, t["background_normal"].shape), atol=1e-15)
    assert 0.99 < n0[2] < 0.9995 and abs(n0[0]) > 0.02 and abs(n0[1]) > 0.02
    np.testing.assert_allclose((t["background_point"] @ n0), 0.0, atol=1e-9)
    # dome: st = x, y; doubly curved with different curvatures, sag of a few mm
    t = clean_scans["dome"].truth
    np.testing.assert_array_equal(t["st"], t["background_point"][:, :2])
    z = t["background_point"][:, 2]
    assert z.max() <= 0 and 5.0 < -z.min() < 20.0
    sx = np.abs(t["st"][:, 1]) < 2
    sy = np.abs(t["st"][:, 0]) < 2
    zx = np.polyfit(t["st"][sx, 0], z[sx], 2)[0]
    zy = np.polyfit(t["st"][sy, 1], z[sy], 2)[0]
    assert zx < zy < 0 and zx / zy > 1.3
    # turned_up: flat in the middle, rising 5-8 mm at the edges
    t = clean_scans["turned_up"].truth
    st, z = t["st"], t["background_point"][:, 2]
    middle = (np.abs(st[:, 0]) < 34) & (np.abs(st[:, 1]) < 29)
    assert np.all(z[middle] == 0)
    edge = (np.abs(st[:, 0]) > 49.5) & (np.abs(st[:, 1]) < 29)
    assert np.all((z[edge] > 5.0) & (z[edge] <= 8.0))
    # z is non-decreasing in |x| along the middle band
    band = np.abs(st[:, 1]) < 29
    order = np.argsort(np.abs(st[band, 0]))
    assert np.all(np.diff(z[band][order]) >= 0)


def test_turned_up_is_c2():
    # second derivative continuous across the start of the rim
    h = 1e-3
    u = np.array([35.0 - 2 * h, 35.0 - h, 35.0, 35.0 + h, 35.0 + 2 * h])
    z = syn.background_surface("turned_up", np.column_stack([u, np.zeros(5)]))[0][:, 2]
    d2 = np.diff(z, 2) / h**2
    assert np.all(np.abs(d2) < 1e-2)


# --------------------------------------------------------------------------- relief truth
@pytest.mark.parametrize("relief", ["figure", "lettering"])
def test_height_and_label(relief):
    scan = make_scan("dome", relief, n_vertices=30_000, noise=0.0, seed=2)
    t = scan.truth
    lab = t["label"] == 1
    assert np.all(t["height"][~lab] == 0.0)
    assert np.all(t["height"][lab] > 0.0)
    sdf = syn.relief_fields(relief, t["st"])["sdf"]
    np.testing.assert_array_equal(lab, sdf < 0)
    plateau = sdf <= -syn.STEP_WIDTH
    assert plateau.sum() > 0.5 * lab.sum()
    assert t["height"][plateau].min() >= 0.2
    assert 0.8 <= t["height"].max() <= 1.5
    # the top is sculpted, not flat
    assert t["height"][plateau].std() > 0.05
    # engraved and height scale
    eng = make_scan("dome", relief, n_vertices=30_000, noise=0.0, seed=2, engraved=True, relief_height=2.5)
    np.testing.assert_array_equal(eng.truth["label"], t["label"])
    np.testing.assert_allclose(eng.truth["height"], -2.5 * t["height"], rtol=1e-12, atol=0)
    assert np.all(eng.truth["height"][lab] < 0)
    assert eng.meta["engraved"] is True and eng.meta["relief_height"] == 2.5
    expected = eng.truth["background_point"] + eng.truth["height"][:, None] * eng.truth["background_normal"]
    np.testing.assert_allclose(eng.vertices, expected, atol=1e-9)


def test_step_profile():
    # along a ray leaving the torso at mid-height the height rises over 0.4 mm
    u = np.linspace(8.5 + 0.2, 8.5 - 1.0, 121)
    st = np.column_stack([u, np.full_like(u, -1.0)])
    f = syn.relief_fields("figure", st)
    np.testing.assert_allclose(f["sdf"], u - 8.5, atol=1e-12)
    assert np.all(f["height"][u >= 8.5] == 0)
    assert np.all(np.diff(f["height"]) >= -1e-12)
    top = f["height"][u <= 8.5 - 0.4]
    assert top.min() > 0.5
    mid = f["height"][np.argmin(np.abs(u - (8.5 - 0.2)))]
    assert 0.3 * top[0] < mid < 0.7 * top[0]


def test_hidden_and_outer_on_scan(clean_scans):
    for bg, scan in clean_scans.items():
        t = scan.truth
        assert t["hidden"].sum() > 50
        assert np.all(t["label"][t["hidden"]] == 0)
        assert np.all(t["outer"][t["hidden"]])
        assert np.all(t["height"][t["hidden"]] == 0)


def test_figure_holes_and_pockets_on_raster():
    u, v, f = _raster("figure")
    label, hidden, outer = f["label"], f["hidden"], f["outer"]
    _, n_hidden = ndimage.label(hidden)
    assert n_hidden == 5  # 3 holes + 2 pockets
    # fill_holes alone only finds the 3 internal holes: the pockets are open
    _, n_filled = ndimage.label(ndimage.binary_fill_holes(label) & ~label)
    assert n_filled == 3
    # the outer region is simply connected and closes the pockets
    np.testing.assert_array_equal(ndimage.binary_fill_holes(outer), outer)
    assert ndimage.label(outer)[1] == 1
    # extent 40-50 mm
    iv, iu = np.nonzero(label)
    assert 40 <= u[iu].max() - u[iu].min() <= 50.5
    assert 40 <= v[iv].max() - v[iv].min() <= 50.5
    # mouth widths: vertical cross sections of the two channels
    dx = u[1] - u[0]
    for u_cut, v_c, width in [(7.5, 2.5, 1.2), (-7.5, -4.5, 1.8)]:
        col = np.argmin(np.abs(u - u_cut))
        rows = np.abs(v - v_c) < 3
        run = hidden[rows, col]
        assert label[rows, col][~run].all()  # channel is walled by relief on both sides
        assert run.sum() * dx == pytest.approx(width, abs=2 * dx)
    meta = make_scan("plane", "figure", n_vertices=10_000).meta
    assert meta["relief_n_holes"] == 3 and meta["relief_n_pockets"] == 2
    assert meta["relief_pocket_mouth_widths_mm"] == "1.2,1.8"


def test_lettering_counters_on_raster():
    u, v, f = _raster("lettering")
    label, hidden = f["label"], f["hidden"]
    _, n_hidden = ndimage.label(hidden)
    assert n_hidden == 6  # B(2) O A R D
    np.testing.assert_array_equal(hidden, ndimage.binary_fill_holes(label) & ~label)
    iv, iu = np.nonzero(label)
    assert 15 <= v[iv].max() - v[iv].min() <= 20
    assert (-f["sdf"][label]).max() == pytest.approx(1.0, abs=0.05)  # 2 mm strokes
    meta = make_scan("plane", "lettering", n_vertices=10_000).meta
    assert meta["relief_n_holes"] == 6


def test_lettering_hidden_on_scan_matches_connectivity():
    scan = make_scan("plane", "lettering", n_vertices=40_000, noise=0.0, seed=5)
    t = scan.truth
    assert t["hidden"].sum() > 100
    # no hidden vertex is adjacent (via a mesh edge) to a background vertex outside the outer contour
    f = scan.faces
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    bg_out = (t["label"] == 0) & ~t["hidden"]
    assert not np.any(t["hidden"][edges[:, 0]] & bg_out[edges[:, 1]])


# --------------------------------------------------------------------------- noise, determinism
def test_noise_sigma_depth_model():
    """Default noise: sigma along the background normal, nothing tangential."""
    scan = make_scan("cylinder", "figure", n_vertices=20_000, noise=0.08, seed=4)
    t = scan.truth
    clean = t["background_point"] + t["height"][:, None] * t["background_normal"]
    resid = scan.vertices - clean
    along = np.einsum("ij,ij->i", resid, t["background_normal"])
    assert abs(along.mean()) < 0.005
    assert along.std() == pytest.approx(0.08, rel=0.05)
    tangential = resid - along[:, None] * t["background_normal"]
    assert np.abs(tangential).max() < 1e-12
    assert scan.meta["noise_model"] == "normal"


def test_noise_sigma_isotropic_model():
    scan = make_scan("cylinder", "figure", n_vertices=20_000, noise=0.08, seed=4, noise_model="isotropic")
    t = scan.truth
    clean = t["background_point"] + t["height"][:, None] * t["background_normal"]
    resid = scan.vertices - clean
    assert abs(resid.mean()) < 0.005
    np.testing.assert_allclose(resid.std(axis=0), 0.08, rtol=0.05)
    assert scan.meta["noise_model"] == "isotropic"


def test_unknown_noise_model_is_refused():
    with pytest.raises(ValueError, match="noise_model"):
        make_scan("plane", n_vertices=1000, noise_model="gaussian")


def test_determinism():
    a = make_scan("turned_up", "lettering", n_vertices=10_000, seed=7)
    b = make_scan("turned_up", "lettering", n_vertices=10_000, seed=7)
    c = make_scan("turned_up", "lettering", n_vertices=10_000, seed=8)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    for k in TRUTH_KEYS:
        np.testing.assert_array_equal(a.truth[k], b.truth[k])
    assert a.meta == b.meta
    assert not np.array_equal(a.truth["st"], c.truth["st"])


# --------------------------------------------------------------------------- background test
@pytest.mark.parametrize("background", BACKGROUNDS)
def test_background_test_ignore_polygon(background):
    scan = make_background_test(background, n_vertices=15_000, seed=11)
    t, m = scan.truth, scan.meta
    assert m["noise"] == 0.0 and m["relief"] == "none"
    np.testing.assert_array_equal(scan.vertices, t["background_point"])
    assert not t["label"].any() and not t["hidden"].any() and not t["outer"].any()
    assert np.all(t["height"] == 0)
    poly = np.array(json.loads(m["ignore_polygon_st"]))
    assert 7 <= len(poly) <= 9 and m["ignore_n_vertices"] == len(poly)
    # star-shaped about the centre: vertices sorted by angle around (0, 0)
    ang = np.unwrap(np.arctan2(poly[:, 1], poly[:, 0]))
    assert np.all(np.diff(ang) > 0) and ang[-1] - ang[0] < 2 * np.pi
    ign = t["ignore"]
    st = t["st"][ign]
    s0, s1, t0, t1 = syn.background_domain(background)
    width = min(s1 - s0, t1 - t0)
    across = max(np.ptp(st[:, 0]), np.ptp(st[:, 1]))
    assert 0.28 * width <= across <= 0.5 * width
    assert np.all(np.abs(st.mean(axis=0)) < 0.1 * width)  # centred
    # the ignore area contains the centre and is irregular (not a disc)
    r = np.hypot(*t["st"].T)
    assert ign[np.argmin(r)]
    rad = np.hypot(*st.T)
    assert rad.max() / np.hypot(*t["st"][~ign].T).min() > 1.1


def test_background_test_orientation_and_seed():
    scan = make_background_test("dome", n_vertices=10_000)
    fn = _face_normals(scan.vertices, scan.faces)
    assert np.sum(fn * scan.truth["background_normal"][scan.faces].mean(axis=1), axis=1).mean() > 0.99
    other = make_background_test("dome", n_vertices=10_000, seed=1)
    assert other.meta["ignore_polygon_st"] != scan.meta["ignore_polygon_st"]


# --------------------------------------------------------------------------- I/O
def test_save_and_load_roundtrip(tmp_path):
    plyfile = pytest.importorskip("plyfile")
    scan = make_scan("cylinder", "figure", n_vertices=10_000, seed=9)
    ply_path, truth_path = save_scan(scan, tmp_path / "scan.ply")
    assert ply_path == str(tmp_path / "scan.ply")
    assert truth_path == str(tmp_path / "scan.truth.npz")
    assert sorted(os.listdir(tmp_path)) == ["scan.ply", "scan.truth.npz"]  # no temp files left

    ply = plyfile.PlyData.read(ply_path)
    assert not ply.text
    v = ply["vertex"]
    assert v["x"].dtype == np.float64
    np.testing.assert_array_equal(np.column_stack([v["x"], v["y"], v["z"]]), scan.vertices)
    faces = np.vstack(ply["face"]["vertex_indices"])
    np.testing.assert_array_equal(faces, scan.faces)

    truth = load_truth(truth_path)
    assert truth["meta"] == scan.meta
    for k in TRUTH_KEYS:
        np.testing.assert_array_equal(truth[k], scan.truth[k])
        assert truth[k].dtype == scan.truth[k].dtype

    # explicit truth path, overwrite in place
    p2, t2 = save_scan(scan, tmp_path / "scan.ply", tmp_path / "other.npz")
    assert t2 == str(tmp_path / "other.npz") and os.path.exists(t2)


def test_ply_readable_by_pymeshlab(tmp_path):
    pymeshlab = pytest.importorskip("pymeshlab")
    scan = make_scan("plane", "lettering", n_vertices=10_000, seed=2)
    ply_path, _ = save_scan(scan, tmp_path / "letters.ply")
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(ply_path)
    mesh = ms.current_mesh()
    assert mesh.vertex_number() == len(scan.vertices)
    assert mesh.face_number() == len(scan.faces)
    np.testing.assert_allclose(mesh.vertex_matrix(), scan.vertices, atol=1e-6)
