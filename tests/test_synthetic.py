"""Tests for meshfilters.synthetic: synthetic scans against their analytic construction."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from meshfilters import synthetic as syn
from meshfilters.errors import ParameterError
from meshfilters.synthetic.shapes import relief_bbox, top_field
from meshfilters.synthetic import (
    BACKGROUNDS,
    FLANKS,
    RELIEFS,
    SyntheticScan,
    load_truth,
    make_background_test,
    make_coin,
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
    if relief == "label" and background != "bottle":  # 115 mm of arc: made for the bottle
        with pytest.raises(ParameterError, match="does not fit on background"):
            make_scan(background, relief, n_vertices=n_req, seed=3)
        return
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
        "m.make_coin(2000, units='pixel'); "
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


@pytest.mark.parametrize("aspect", [3.0, 1 / 3, 10.0])
def test_aspect_spaces_the_rows_apart(aspect):
    """A line scanner's sampling: rows ``aspect`` times as far apart as the
    samples along them (below 1 the lines run along t), the vertex count and
    the truth's meaning as before."""
    scan = make_scan("plane", "lettering", n_vertices=N, seed=0, aspect=aspect)
    st, f = scan.truth["st"], scan.faces
    assert abs(len(st) - N) <= 0.02 * N
    e = np.concatenate([st[f[:, 1]] - st[f[:, 0]], st[f[:, 2]] - st[f[:, 1]], st[f[:, 0]] - st[f[:, 2]]])
    ratio = np.sqrt((e[:, 1] ** 2).mean() / (e[:, 0] ** 2).mean())  # 1.00 on the even grid
    assert ratio == pytest.approx(aspect, rel=0.15)
    assert scan.meta["aspect"] == aspect
    np.testing.assert_array_equal(scan.truth["label"] == 1, syn.relief_fields("lettering", st)["label"])


@pytest.mark.parametrize("aspect", [0.05, 11.0, 0.0, -3.0])
def test_an_aspect_out_of_range_is_refused(aspect):
    with pytest.raises(ValueError, match="aspect must be between 0.1 and 10"):
        make_scan("plane", "figure", n_vertices=1000, aspect=aspect)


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
    if background == "bottle":  # it wraps round: outward is away from the axis (y)
        p, _ = syn.background_surface(background, st)
        radial = p[:, [0, 2]] / np.linalg.norm(p[:, [0, 2]], axis=1)[:, None]
        np.testing.assert_allclose(np.einsum("ij,ij->i", nrm[:, [0, 2]], radial), 1.0, atol=1e-12)
    else:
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


@pytest.mark.parametrize("rise, width", [(4.0, 20.0), (3.0, 25.0), (12.0, 8.0)])
def test_a_tray_rim_rises_as_given(rise, width):
    """``rim=(rise, width)``: flat until ``width`` from the edge, ``rise`` at an edge's middle, twice
    that at a corner; the default is (6, 15) and the scan's meta records the rim."""
    s0, s1, t0, t1 = syn.background_domain("turned_up")
    st = np.array([[s1 - width - 0.01, 0.0], [s1, 0.0], [0.0, t0], [s0, t1], [0.0, 0.0]])
    z = syn.background_surface("turned_up", st, rim=(rise, width))[0][:, 2]
    np.testing.assert_allclose(z, [0.0, rise, rise, 2 * rise, 0.0], atol=1e-9)
    np.testing.assert_array_equal(syn.background_surface("turned_up", st, rim=(6.0, 15.0))[0],
                                  syn.background_surface("turned_up", st)[0])
    scan = make_scan("turned_up", "figure", n_vertices=5_000, noise=0.0, seed=0, rim=(rise, width))
    assert (scan.meta["turned_up_rise"], scan.meta["turned_up_width"]) == (rise, width)
    assert make_scan("turned_up", "figure", n_vertices=5_000, noise=0.0, seed=0).meta["turned_up_width"] == 15.0


@pytest.mark.parametrize("background, rim, message", [
    ("plane", (4.0, 20.0), "turned_up"), ("turned_up", (0.0, 20.0), "rise in"), ("turned_up", (4.0, 41.0), "width in"),
    ("turned_up", "steep", "rise, width"), ("turned_up", (4.0,), "rise, width"), ("turned_up", (np.nan, 5.0), "rise in")])
def test_a_bad_rim_is_refused(background, rim, message):
    with pytest.raises(ParameterError, match=message):
        make_scan(background, "figure", n_vertices=5_000, rim=rim)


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


def _neighbour_correlation(values, faces):
    """The correlation of ``values`` between the two ends of the mesh's edges."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.corrcoef(values[e[:, 0]], values[e[:, 1]])[0, 1]


@pytest.mark.parametrize("noise_model, shared", [("normal", (-0.05, 0.05)), ("correlated", (0.6, 0.95))])
def test_correlated_noise_is_shared_between_neighbours(noise_model, shared):
    """``correlated``: depth noise of the same sigma along the normal, but
    neighbours share much of it (a filtered height map); ``normal``: none."""
    scan = make_scan("cylinder", "figure", n_vertices=20_000, noise=0.08, seed=4, noise_model=noise_model)
    t = scan.truth
    resid = scan.vertices - (t["background_point"] + t["height"][:, None] * t["background_normal"])
    along = np.einsum("ij,ij->i", resid, t["background_normal"])
    assert along.std() == pytest.approx(0.08, rel=0.1)
    np.testing.assert_allclose(resid - along[:, None] * t["background_normal"], 0.0, atol=1e-12)
    assert shared[0] < _neighbour_correlation(along, scan.faces) < shared[1]
    coin = make_coin(8000, noise=0.01, seed=2, units="mm", sampling="grid", noise_model=noise_model)
    depth = coin.vertices[:, 2] - coin.truth["background_point"][:, 2] - coin.truth["height"] / coin.truth[
        "background_normal"][:, 2]
    assert shared[0] < _neighbour_correlation(depth, coin.faces) < shared[1]
    again = make_scan("cylinder", "figure", n_vertices=20_000, noise=0.08, seed=4, noise_model=noise_model)
    np.testing.assert_array_equal(scan.vertices, again.vertices)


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


# --------------------------------------------------------------------------- default output is unchanged
def _digest(scan):
    """Faces and boolean truth exactly, float arrays rounded to 1e-6 (robust to last-bit libm differences)."""
    import hashlib

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(scan.faces, dtype="<i4").tobytes())
    for k in ("label", "hidden", "outer", "ignore"):
        h.update(np.ascontiguousarray(scan.truth[k], dtype="u1").tobytes())
    for a in (scan.vertices, scan.truth["height"], scan.truth["background_point"], scan.truth["background_normal"],
              scan.truth["st"]):
        h.update(np.ascontiguousarray(np.round(a, 6) + 0.0, dtype="<f8").tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("background, relief, engraved, digest", [
    ("plane", "figure", False, "8a3c42183e1effcc"),  # computed with the generator before flanks existed
    ("cylinder", "lettering", True, "d9c9d88ac93056cf"),
])
def test_default_output_unchanged(background, relief, engraved, digest):
    scan = make_scan(background, relief, n_vertices=5000, seed=0, engraved=engraved)
    assert _digest(scan) == digest
    assert scan.meta["flank"] == "smoothstep" and scan.meta["step_width"] == 0.4


# --------------------------------------------------------------------------- flanks
def _analytic_flank(flank, d, H):
    """Each flank's height at depth d inside the footprint, full height H, written out independently."""
    if flank == "smoothstep":
        q = np.minimum(d / 0.4, 1.0)
        return H * (3 * q**2 - 2 * q**3)
    if flank == "smoothstep_wide":
        q = np.minimum(d / 1.2, 1.0)
        return H * (3 * q**2 - 2 * q**3)
    if flank == "bevel":
        return H * np.minimum(d / 1.2, 1.0)
    if flank == "quarter_round":
        return np.where(d < H, np.sqrt(np.clip(H**2 - (H - d) ** 2, 0, None)), H)
    if flank == "wall":
        return H * np.minimum(d / 0.02, 1.0)
    return H * (1.0 - np.exp(-d / 2.0))  # bas_relief


@pytest.fixture(scope="module")
def flank_scans():
    return {f: make_scan("plane", "figure", n_vertices=N, noise=0.0, seed=1, flank=f) for f in FLANKS}


@pytest.mark.parametrize("flank", FLANKS)
def test_flank_truth_heights_follow_the_formula(flank_scans, flank):
    scan = flank_scans[flank]
    t = scan.truth
    sdf = syn.relief_fields("figure", t["st"])["sdf"]
    lab = t["label"] == 1
    np.testing.assert_array_equal(lab, sdf < 0)  # the label is the footprint, whatever the flank
    assert np.all(t["height"][lab] > 0) and np.all(t["height"][~lab] == 0)
    H = top_field("figure", t["st"][lab])
    np.testing.assert_allclose(t["height"][lab], _analytic_flank(flank, -sdf[lab], H), rtol=1e-12, atol=1e-12)
    edge = lab & (sdf > -0.5)
    assert edge.sum() > 50  # vertices measured at the footprint's edge
    np.testing.assert_array_equal(scan.truth["st"], flank_scans["smoothstep"].truth["st"])  # same sampling
    np.testing.assert_allclose(scan.vertices, t["background_point"] + t["height"][:, None] * t["background_normal"],
                               atol=1e-9)
    assert scan.meta["flank"] == flank


def _ray_heights(flank, depths):
    """Heights along a ray leaving the plaque at v = 0 (its edge u = 30, sdf = u - 30), and the full height."""
    st = np.column_stack([30.0 - depths, np.zeros_like(depths)])
    f = syn.relief_fields("plaque", st, flank=flank)
    np.testing.assert_allclose(f["sdf"], -depths, atol=1e-12)
    return f["height"], top_field("plaque", st)


def test_flank_shapes_at_the_edge():
    d = np.array([1e-4, 0.01, 0.02, 0.1, 0.3, 0.6, 1.0, 1.2, 3.0, 5.0])
    h, H = {f: _ray_heights(f, d)[0] for f in FLANKS}, _ray_heights("bevel", d)[1]
    slope0 = {f: h[f][0] / d[0] for f in FLANKS}  # slope at the foot, in units of H / mm
    assert slope0["smoothstep"] / H[0] < 0.01 and slope0["smoothstep_wide"] / H[0] < 0.001  # tangent foot
    assert slope0["bevel"] / H[0] == pytest.approx(1 / 1.2, rel=1e-9)  # a constant slope ...
    np.testing.assert_allclose(h["bevel"][:7] / d[:7], H[:7] / 1.2, rtol=1e-9)
    assert h["bevel"][7] == pytest.approx(H[7])  # ... to the top, reached at 1.2 mm
    assert slope0["quarter_round"] > 50 * H[0]  # vertical at the foot
    assert h["quarter_round"][6] == pytest.approx(H[6], rel=1e-9)  # d = 1.0 > H: on top
    assert h["wall"][2] == pytest.approx(H[2]) and h["wall"][1] == pytest.approx(H[1] / 2)  # 0.02 mm rise
    assert slope0["bas_relief"] / H[0] == pytest.approx(0.5, rel=1e-3)  # gentle: H / 2 per mm
    assert 0.75 < h["bas_relief"][8] / H[8] < 0.8 and 0.9 < h["bas_relief"][9] / H[9] < 0.95  # no plateau
    for f in ("smoothstep", "smoothstep_wide", "bevel", "quarter_round", "wall"):
        assert h[f][-1] == pytest.approx(H[-1])
    assert FLANKS == ("smoothstep", "smoothstep_wide", "bevel", "quarter_round", "wall", "bas_relief")


def test_wall_is_narrower_than_a_vertex_spacing():
    assert make_scan("plane", "figure", n_vertices=2000, flank="wall").meta["step_width"] == 0.02
    for bg in BACKGROUNDS:  # even at the CLI's 5M vertices
        s0, s1, t0, t1 = syn.background_domain(bg)
        assert np.sqrt((s1 - s0) * (t1 - t0) / 5e6) > 0.02


def test_flank_engraved_and_unknown():
    a = make_scan("plane", "lettering", n_vertices=5000, noise=0.0, flank="quarter_round")
    b = make_scan("plane", "lettering", n_vertices=5000, noise=0.0, flank="quarter_round", engraved=True)
    np.testing.assert_array_equal(b.truth["height"], -a.truth["height"])
    with pytest.raises(ValueError, match="flank"):
        make_scan("plane", n_vertices=1000, flank="steep")


# --------------------------------------------------------------------------- coverage
def test_plaque_design():
    u, v, f = _raster("plaque")
    label, hidden = f["label"], f["hidden"]
    assert ndimage.label(hidden)[1] == 2
    iv, iu = np.nonzero(label)
    assert np.ptp(u[iu]) == pytest.approx(60, abs=0.1) and np.ptp(v[iv]) == pytest.approx(48, abs=0.1)
    assert label.sum() * 0.05**2 / (60 * 48) > 0.95


@pytest.mark.parametrize("relief, coverage", [("plaque", 0.7), ("plaque", 0.88), ("figure", 0.3)])
def test_coverage_crops_to_a_background_ring(relief, coverage):
    scan = make_scan("cylinder", relief, n_vertices=N, noise=0.0, seed=2, coverage=coverage)
    t, m = scan.truth, scan.meta
    share = t["label"].mean()
    assert share == pytest.approx(coverage, abs=0.03) and m["relief_vertex_share"] == share
    st = t["st"]
    box = relief_bbox(relief)
    ring = m["background_ring_mm"]
    assert m["coverage"] == coverage and ring >= 1.0
    assert st[:, 0].min() == pytest.approx(box[0] - ring) and st[:, 1].max() == pytest.approx(box[3] + ring)
    assert len(scan.vertices) == pytest.approx(N, rel=0.02)  # the requested density, on the crop
    # the background outside the relief is a ring of about that width at the border
    bg = (t["label"] == 0) & ~t["hidden"]
    to_border = np.minimum.reduce([st[:, 0] - st[:, 0].min(), st[:, 0].max() - st[:, 0],
                                   st[:, 1] - st[:, 1].min(), st[:, 1].max() - st[:, 1]])
    corner = 6.0 * (1 - 1 / np.sqrt(2)) * np.sqrt(2) if relief == "plaque" else 40.0  # the figure has its gaps
    assert to_border[bg].max() <= ring + corner + 1e-9
    assert bg.sum() > 0.05 * len(bg)


@pytest.mark.parametrize("cut", [0.5, (0.5, 1.0), (0.4, 0.6)])
def test_cut_ends_the_scan_inside_the_relief(cut):
    """``cut`` ends the patch at that share of the relief's box along u (and v):
    the relief reaches the scan's edge there, the rest of the patch is as it was."""
    scan = make_scan("plane", "figure", n_vertices=N, noise=0.0, seed=2, cut=cut)
    st, label = scan.truth["st"], scan.truth["label"] == 1
    cu, cv = (cut, None) if np.isscalar(cut) else cut
    u0, u1, v0, v1 = relief_bbox("figure")
    full = make_scan("plane", "figure", n_vertices=1000, noise=0.0, seed=2).truth["st"]
    assert st[:, 0].max() <= u0 + cu * (u1 - u0) + 1e-9 and st[:, 0].min() == pytest.approx(full[:, 0].min())
    assert st[:, 1].min() == pytest.approx(full[:, 1].min())
    top = full[:, 1].max() if cv is None else v0 + cv * (v1 - v0)
    assert st[:, 1].max() <= top + 1e-9 and st[:, 1].max() > top - 1.0
    edge = st[:, 0] > st[:, 0].max() - 1.0  # the relief reaches the cut edge
    assert label[edge].any() and label.any() and (~label).any()
    assert scan.meta["cut"] == ([cu] if cv is None else [cu, cv])
    json.dumps(scan.meta)
    assert len(scan.vertices) == pytest.approx(N, rel=0.02)


def test_cut_out_of_range():
    for bad in (0.0, 1.0, (0.5, 0.0), (0.5, 1.5), [0.5, 1.0, 1.0], "0.5", (None, 0.5), (0.5, None), ()):
        with pytest.raises(ValueError, match="cut must be"):
            make_scan("plane", "figure", n_vertices=1000, cut=bad)
    with pytest.raises(ValueError, match="no footprint"):  # the figure's box corner is field
        make_scan("plane", "figure", n_vertices=4000, cut=(0.1, 0.1))
    with pytest.raises(ValueError, match="cut needs a relief"):
        make_scan("plane", "none", n_vertices=1000, cut=0.5)


def test_coverage_out_of_range():
    with pytest.raises(ValueError, match=r"coverage must be in \[.*0\.3.*figure"):
        make_scan("plane", "figure", n_vertices=1000, coverage=0.7)
    with pytest.raises(ValueError, match="coverage"):
        make_scan("plane", "none", n_vertices=1000, coverage=0.5)
    with pytest.raises(ValueError, match="coverage"):
        make_scan("plane", "plaque", n_vertices=1000, coverage=0.0)


# --------------------------------------------------------------------------- coins
@pytest.fixture(scope="module")
def coin():
    return make_coin(40_000, noise=0.0, seed=2, tilt_deg=7.0)


def test_coin_is_a_disc_with_a_rim(coin):
    from meshfilters.synthetic.coin_design import COIN_RADIUS, RIM_HEIGHT, RIM_INNER

    t, m = coin.truth, coin.meta
    assert set(t) == set(TRUTH_KEYS) and m["units"] == "mm" and m["kind"] == "coin"
    assert len(coin.vertices) == pytest.approx(40_000, rel=0.03) and np.unique(coin.faces).size == len(coin.vertices)
    r = np.hypot(*t["st"].T)
    assert r.max() <= COIN_RADIUS and r.max() > COIN_RADIUS - 0.2  # no data outside the coin, up to its edge
    st, f = t["st"], coin.faces
    e1, e2 = st[f[:, 1]] - st[f[:, 0]], st[f[:, 2]] - st[f[:, 0]]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert area.min() > 0 and area.sum() == pytest.approx(np.pi * COIN_RADIUS**2, rel=0.02)  # a disc
    lab = t["label"] == 1
    rim = r > RIM_INNER + 0.3
    assert lab[rim].all() and np.allclose(t["height"][rim], RIM_HEIGHT)
    assert lab[r > RIM_INNER].all() and not lab[(r > RIM_INNER - 0.4) & (r < RIM_INNER)].any()
    np.testing.assert_allclose(coin.vertices, t["background_point"] + t["height"][:, None] * t["background_normal"],
                               atol=1e-12)
    # the field is a plane tilted by 7 deg (bowl 0), the relief rises along its normal
    np.testing.assert_allclose(np.degrees(np.arccos(t["background_normal"][:, 2])), 7.0, atol=1e-9)
    assert 0 < m["tilt_azimuth_deg"] < 360
    fn = _face_normals(coin.vertices, coin.faces)
    assert np.all(np.sum(fn * t["background_normal"][coin.faces].mean(axis=1), axis=1) > 0)


def test_coin_relief_shares_and_truth(coin):
    t, m = coin.truth, coin.meta
    lab = t["label"] == 1
    assert 0.45 < lab.mean() < 0.6 and m["relief_vertex_share"] == lab.mean()
    assert 0.3 <= m["portrait_vertex_share"] <= 0.5
    assert 0.12 < m["rim_vertex_share"] < 0.16 and 0.02 < m["lettering_vertex_share"] < 0.05
    assert m["relief_vertex_share"] == pytest.approx(
        m["rim_vertex_share"] + m["portrait_vertex_share"] + m["lettering_vertex_share"])
    assert np.all(t["height"][lab] > 0) and np.all(t["height"][~lab] == 0)
    assert t["height"].max() == pytest.approx(0.25)  # the rim is the highest part
    # the glyphs' counters are hidden background (19 of them); the field inside the rim is not
    assert t["hidden"].sum() > 30 and not np.any(t["hidden"] & lab) and m["relief_n_holes"] == 19
    np.testing.assert_array_equal(t["outer"], lab | t["hidden"])
    assert ((~lab) & ~t["hidden"]).mean() > 0.4


def test_coin_counters_on_raster():
    from meshfilters.synthetic.coin_design import DEFAULT_DESIGN
    from meshfilters.synthetic.reliefs import _relief_raster

    _, _, _, label, holes = _relief_raster(DEFAULT_DESIGN)
    assert ndimage.label(holes)[1] == 19


def test_coin_design_sets_the_parts():
    """A design's bust scale sets its share (30 / 50 % at the ends of its range), the rim its
    width and height; the legend stays clear of a wide rim, and its counters stay hidden."""
    from meshfilters.synthetic.coin_design import COIN_RADIUS, DESIGN_RANGES, CoinDesign, coin_parts

    lo, hi = DESIGN_RANGES["portrait_scale"]
    small = make_coin(20_000, noise=0.0, seed=2, design=CoinDesign(portrait_scale=lo, rim_width=0.5))
    wide = CoinDesign(portrait_scale=hi, rim_width=1.5, rim_height=0.4, portrait_height=0.1, letter_height=0.05)
    big = make_coin(20_000, noise=0.0, seed=2, design=wide)
    assert small.meta["portrait_vertex_share"] == pytest.approx(0.30, abs=0.02)
    assert big.meta["portrait_vertex_share"] == pytest.approx(0.50, abs=0.02)
    assert 0.70 < big.meta["relief_vertex_share"] < 0.78 and small.meta["relief_vertex_share"] < 0.45
    r = np.hypot(*big.truth["st"].T)
    parts = coin_parts(big.truth["st"], wide)
    assert np.allclose(big.truth["height"][r > COIN_RADIUS - 1.5 + 0.3], 0.4)  # the rim's top
    assert not np.any((parts["lettering"][0] < 0) & (r > COIN_RADIUS - 1.5 - 0.5))  # letters 0.5 mm clear of the rim
    assert big.truth["hidden"].sum() > 20 and not np.any(big.truth["hidden"] & (big.truth["label"] == 1))
    assert 0.1 * 0.9 < parts["portrait"][1].max() <= 0.1 * 1.1  # the bust's top, 0.4-1.1 x its scale
    assert parts["lettering"][1].max() == pytest.approx(0.05)
    assert big.meta["rim_width_mm"] == 1.5 and big.meta["portrait_scale"] == hi


def test_random_design_is_seeded_and_in_range():
    from meshfilters.synthetic.coin_design import DESIGN_RANGES

    a = syn.random_design(np.random.default_rng(3))
    b = syn.random_design(np.random.default_rng(3))
    c = syn.random_design(np.random.default_rng(4))
    assert a == b and a != c
    for k, (lo, hi) in DESIGN_RANGES.items():
        assert lo <= getattr(a, k) <= hi
    np.testing.assert_array_equal(make_coin(3000, seed=1, design=a).vertices, make_coin(3000, seed=1, design=b).vertices)


def test_coin_bowl_and_engraved():
    a = make_coin(5000, noise=0.0, seed=3, tilt_deg=0.0, bowl=0.3)
    z, r = a.truth["background_point"][:, 2], np.hypot(*a.truth["st"].T)
    np.testing.assert_allclose(z, 0.3 * (r / 12.5) ** 2, atol=1e-12)
    b = make_coin(5000, noise=0.0, seed=3, tilt_deg=0.0, bowl=0.3, engraved=True)
    np.testing.assert_array_equal(b.truth["height"], -a.truth["height"])
    np.testing.assert_array_equal(b.truth["label"], a.truth["label"])


@pytest.mark.parametrize("sampling", ["jittered", "grid"])
def test_a_coin_scan_may_reach_past_its_face_onto_its_side(sampling):
    """``side=(width, fall)``: the disc reaches past the 12.5 mm face, where
    the rim's top falls quadratically by ``fall`` at the outline; the side
    is labelled as the rim, and the face is the coin without it."""
    from meshfilters.synthetic.coin_design import COIN_RADIUS

    flat = dict(noise=0.0, tilt_deg=0.0, bowl=0.0, sampling=sampling)
    face = syn.make_coin(8000, **flat)
    coin = syn.make_coin(8000, side=(0.5, 1.5), **flat)
    r = np.hypot(*coin.truth["st"].T)
    side = r > COIN_RADIUS
    assert COIN_RADIUS + 0.4 < r.max() <= COIN_RADIUS + 0.5
    assert 0.05 < side.mean() < 0.1 and coin.truth["label"][side].all()
    rim_top = face.vertices[:, 2].max()
    fall = rim_top - coin.vertices[side, 2]
    np.testing.assert_allclose(fall, 1.5 * ((r[side] - COIN_RADIUS) / 0.5) ** 2, atol=1e-9)
    np.testing.assert_allclose(coin.truth["height"][side], rim_top - fall, atol=1e-9)
    assert coin.meta["side_fall_mm"] == 1.5
    for bad in [(2.0, 1.0), (0.5,), "wide", (0.5, -1.0)]:
        with pytest.raises(ParameterError, match="side"):
            syn.make_coin(8000, side=bad)


def test_coin_pixel_units_are_anisotropic():
    mm = make_coin(10_000, noise=0.0, seed=4, tilt_deg=0.0)
    px = make_coin(10_000, noise=0.0, seed=4, tilt_deg=0.0, units="pixel")
    assert px.meta["units"] == "pixel" and px.meta["pixels_per_mm"] == 30 and px.meta["counts_per_mm"] == 1000
    for k in ("label", "hidden", "outer"):
        np.testing.assert_array_equal(px.truth[k], mm.truth[k])
    np.testing.assert_array_equal(px.faces, mm.faces)
    v = px.vertices
    assert v[:, :2].min() >= 0 and np.ptp(v[:, 0]) == pytest.approx(25 * 30, rel=0.03)  # pixel indices
    np.testing.assert_allclose(np.diff(v, axis=0)[:, :2], 30 * np.diff(mm.vertices, axis=0)[:, :2], atol=1e-9)
    np.testing.assert_allclose(v[:, 2], 1000 * mm.vertices[:, 2], atol=1e-9)  # z in depth counts (um)
    # flat and untilted, the relief is along z: its height is in counts, the rim 250 counts over the field
    np.testing.assert_allclose(px.truth["height"], 1000 * mm.truth["height"], rtol=1e-12, atol=1e-9)
    assert px.truth["height"].max() == pytest.approx(250)
    np.testing.assert_allclose(px.truth["st"], 30 * mm.truth["st"])


def test_coin_pixel_truth_when_tilted():
    px = make_coin(10_000, noise=0.0, seed=4, tilt_deg=10.0, units="pixel")
    t = px.truth
    h = np.einsum("ij,ij->i", px.vertices - t["background_point"], t["background_normal"])
    np.testing.assert_allclose(h, t["height"], atol=1e-8)  # height: the offset along the scan-space normal
    np.testing.assert_allclose(np.linalg.norm(t["background_normal"], axis=1), 1.0)
    # the normal is the scaled field's: perpendicular to its tangents, in pixel / count units
    f = px.faces[(t["label"][px.faces] == 0).all(axis=1)]
    fn = _face_normals(t["background_point"], f)
    np.testing.assert_allclose(np.abs(np.sum(fn * t["background_normal"][f[:, 0]], axis=1)), 1.0, atol=1e-9)
    # a 10 deg tilt, steep in pixel / count units: 33 counts per pixel per mm/mm
    assert np.degrees(np.arccos(t["background_normal"][0, 2])) > 75


def test_coin_determinism_and_noise():
    a = make_coin(5000, seed=5)
    b = make_coin(5000, seed=5)
    c = make_coin(5000, seed=6)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    for k in TRUTH_KEYS:
        np.testing.assert_array_equal(a.truth[k], b.truth[k])
    assert a.meta == b.meta and a.meta["tilt_azimuth_deg"] != c.meta["tilt_azimuth_deg"]
    assert not np.array_equal(a.truth["st"], c.truth["st"])
    t = a.truth
    resid = a.vertices - t["background_point"] - t["height"][:, None] * t["background_normal"]
    along = np.einsum("ij,ij->i", resid, t["background_normal"])
    assert along.std() == pytest.approx(0.01, rel=0.1)
    assert np.abs(resid - along[:, None] * t["background_normal"]).max() < 1e-12
    json.dumps(a.meta)


def test_coin_height_map_grid():
    """sampling='grid': a height map's coin, every vertex on its pixel (whole pixel indices and
    depth counts in pixel units), the tilt and bowl in the depth, truth exact per pixel."""
    px = make_coin(8000, noise=0.01, seed=2, units="pixel", tilt_deg=8.0, bowl=0.5, sampling="grid")
    v = px.vertices
    assert px.meta["sampling"] == "grid" and abs(len(v) - 8000) < 0.03 * 8000
    np.testing.assert_array_equal(v, np.round(v))  # pixel indices and whole counts
    assert v[:, :2].min() >= 0 and np.all(np.isin(np.diff(np.unique(v[:, 0])), [1.0]))  # a regular grid
    assert np.unique(px.faces).size == len(v)  # every vertex in a triangle
    e = v[px.faces]
    area_z = np.cross(e[:, 1] - e[:, 0], e[:, 2] - e[:, 0])[:, 2]
    assert np.all(area_z == 1.0)  # half-pixel triangles, all facing +z
    mm = make_coin(8000, noise=0.0, seed=2, tilt_deg=8.0, bowl=0.5, sampling="grid")
    from meshfilters.synthetic.reliefs import coin_fields
    np.testing.assert_array_equal(mm.truth["label"], coin_fields(mm.vertices[:, :2])["label"])  # the pixel's truth
    h = np.einsum("ij,ij->i", mm.vertices - mm.truth["background_point"], mm.truth["background_normal"])
    np.testing.assert_allclose(h, mm.truth["height"], atol=1e-12)
    for k in ("label", "hidden"):
        np.testing.assert_array_equal(px.truth[k], mm.truth[k])
    with pytest.raises(ValueError, match="sampling"):
        make_coin(2000, sampling="hexagonal")


@pytest.mark.parametrize("kwargs, match", [(dict(units="inch"), "units"), (dict(tilt_deg=12), "tilt"),
                                           (dict(bowl=5.0), "bowl"), (dict(noise=-1), "noise"),
                                           (dict(design={"rim_width": 1.0}), "design"),
                                           (dict(design=syn.CoinDesign(rim_height=0.0)), "design"),
                                           (dict(design=syn.CoinDesign(rim_width=7.0)), "design")])
def test_coin_invalid_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_coin(2000, **kwargs)


def test_coin_save_roundtrip(tmp_path):
    scan = make_coin(3000, seed=1, units="pixel")
    _, truth_path = save_scan(scan, tmp_path / "coin.ply")
    truth = load_truth(truth_path)
    assert truth["meta"] == scan.meta
    for k in TRUTH_KEYS:
        np.testing.assert_array_equal(truth[k], scan.truth[k])


def test_with_spikes_throws_the_share_asked_and_marks_them():
    scan = syn.make_scan("plane", "figure", 20_000, 0.08, 1)
    s = syn.with_spikes(scan, 0.01, -2.0, seed=3)
    moved = np.any(s.vertices != scan.vertices, axis=1)
    np.testing.assert_array_equal(moved, s.truth["spike"])
    assert moved.sum() == round(0.01 * len(scan.vertices))
    off = np.einsum("ij,ij->i", s.vertices - scan.vertices, scan.truth["background_normal"])
    np.testing.assert_allclose(off[moved], -2.0)
    np.testing.assert_array_equal(s.truth["label"], scan.truth["label"])  # the truth is the surface's
    coin = syn.make_coin(20_000, 0.005, 1, units="pixel", sampling="grid")
    c = syn.with_spikes(coin, 0.001, 0.5, seed=3)
    dz = (c.vertices - coin.vertices)[c.truth["spike"]]
    np.testing.assert_allclose(dz[:, :2], 0.0)
    np.testing.assert_allclose(dz[:, 2], 0.5 * coin.meta["counts_per_mm"])  # a depth map's bad count


@pytest.mark.parametrize("kw", [dict(share=1.5), dict(height=float("inf")), dict(direction="sideways")])
def test_with_spikes_refuses_bad_arguments(kw):
    scan = syn.make_scan("plane", "figure", 5_000, 0.08, 1)
    args = dict(share=0.01, height=1.0)
    args.update(kw)
    with pytest.raises(ParameterError, match="with_spikes"):
        syn.with_spikes(scan, **args)
