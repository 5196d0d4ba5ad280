"""The ``meshfilters`` command, run in a subprocess (``python -m meshfilters.cli``)."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymeshlab
from PIL import Image
import pytest

import meshfilters
from meshfilters import mlx
from meshfilters.colors import label_from_colors
from meshfilters.io import read_ply_vertex_properties

REPO = Path(__file__).resolve().parent.parent
SELECTED = 32  # vcg::tri::Mesh vertex flag bit "selected"


def cli_env() -> dict:
    """This process's environment with the repository first on PYTHONPATH.  A
    child needs the same environment to write the same bytes: OpenBLAS picks
    its kernels by OPENBLAS_CORETYPE, and other kernels round differently."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def cli(*args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "meshfilters.cli", *map(str, args)], cwd=cwd, env=cli_env(),
                          capture_output=True, text=True, timeout=timeout)


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def assert_one_line_error(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr
    lines = r.stderr.strip("\n").splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("meshfilters: error:"), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    """``meshfilters synth`` of a 20k-vertex figure on a plane (run once per module)."""
    d = tmp_path_factory.mktemp("synth")
    r = cli("synth", "scan.ply", "--vertices", 20000, "--relief", "figure", "--background", "plane", cwd=d)
    return d, r


@pytest.fixture(scope="module")
def scan(synth):
    d, r = synth
    assert r.returncode == 0, r.stderr
    return d / "scan.ply", d / "scan.truth.npz"


@pytest.fixture(scope="module")
def relief_run(scan, tmp_path_factory):
    d = tmp_path_factory.mktemp("relief")
    src = scan[0]
    before = sha(src)
    r = cli("run", "relief", src, d / "out.ply", "--quiet", "--export", d / "export", cwd=d)
    return r, d / "out.ply", src, before


# ------------------------------------------------------------------ list / info
def test_list_prints_every_filter(tmp_path):
    r = cli("list", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    names = [line.split()[0] for line in r.stdout.splitlines() if line.strip()]
    shipped = [f for f in meshfilters.filter_list() if meshfilters.registry.get(f).func.__module__.startswith("meshfilters.")]
    assert sorted(names) == shipped
    for name in shipped:
        assert meshfilters.registry.get(name).display_name in r.stdout


def test_info_prints_parameters(tmp_path):
    r = cli("info", "generate_relief_background_bspline", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    spec = meshfilters.registry.get("generate_relief_background_bspline")
    assert spec.display_name in r.stdout
    for p in spec.params:
        assert f"{p.name} : {p.kind}" in r.stdout
        assert p.allowed() in r.stdout
    for k in spec.returns:
        assert k in r.stdout


def test_info_unknown_filter(tmp_path):
    r = cli("info", "no_such_filter", cwd=tmp_path)
    assert_one_line_error(r, "no_such_filter")
    assert r.stdout == ""


# ------------------------------------------------------------------ synth
def test_synth_writes_scan_and_truth(synth):
    d, r = synth
    assert r.returncode == 0, r.stderr
    assert (d / "scan.ply").is_file() and (d / "scan.truth.npz").is_file()
    props = read_ply_vertex_properties(d / "scan.ply")
    n = len(props["x"])
    assert 19000 <= n <= 21000
    truth = np.load(d / "scan.truth.npz")
    assert truth["label"].shape == (n,)
    assert 0 < truth["label"].sum() < n
    assert str(n) in r.stdout


# ------------------------------------------------------------------ run relief
def test_run_relief_exports_load_with_standard_tools(relief_run):
    """--export writes every file; each loads with Pillow, plyfile, pymeshlab
    or json, and the PNG's levels give back the TIFF's heights."""
    from plyfile import PlyData

    from meshfilters.export import FILES

    r, out, _, _ = relief_run
    assert r.returncode == 0, r.stderr
    d = out.parent / "export"
    assert sorted(p.name for p in d.iterdir()) == sorted(FILES)  # no temporary file left
    meta = json.loads((d / "heightmap.json").read_text())
    tif = np.array(Image.open(d / "heightmap.tif"))
    png = np.array(Image.open(d / "heightmap.png"))
    assert tif.dtype == np.float32 and png.dtype == np.uint16 and tif.shape == png.shape == (meta["rows"], meta["cols"])
    ok = np.isfinite(tif)
    assert 0.5 < ok.mean() < 1.0 and np.array_equal(png > 0, ok)
    back = meta["png"]["offset"] + meta["png"]["scale"] * (png[ok].astype(float) - 1)
    assert np.abs(back - tif[ok]).max() <= meta["png"]["scale"]
    assert 0.5 < np.nanmax(tif) < 1.5  # the figure stands 1 mm over the plane
    relief = PlyData.read(str(d / "relief.ply"))
    flat = PlyData.read(str(d / "relief_flat.ply"))
    q = np.asarray(relief["vertex"]["quality"])
    assert len(relief["face"]) > 1000 and np.median(q) > 0.5
    np.testing.assert_allclose(np.asarray(flat["vertex"]["z"]), q, atol=1e-6)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(d / "background.ply"))
    assert ms.current_mesh().face_number() > 1000
    assert len(PlyData.read(str(d / "background_net.ply"))["vertex"]) == np.prod(meta["background"]["control_net"])
    report = json.loads((d / "report.json").read_text())
    assert report["relief_vertices"] > 0 and report["heightmap"] == meta
    with Image.open(d / "report.png") as im:
        assert im.format == "PNG" and im.width > 800
    project = pymeshlab.MeshSet()
    project.load_project(str(d / "project.mlp"))  # the saved scan, the relief, the background
    assert [project.mesh(i).label() for i in range(3)] == ["scan", "relief", "background"]
    assert project.mesh_number() == 3 and project.mesh(0).vertex_number() == len(read_ply_vertex_properties(out)["quality"])


def test_apply_puts_the_exported_relief_onto_a_cylinder(relief_run):
    """The exported flattened relief wrapped round a cylinder of radius 20:
    every vertex at 20 + its height from the axis, the border seated on it."""
    from plyfile import PlyData

    r, out, _, _ = relief_run
    d = out.parent
    r = cli("apply", d / "export" / "relief_flat.ply", d / "on_cyl.ply", "--base", "cylinder", "--radius", 20,
            "--origin", "0,0,20", cwd=d)
    assert r.returncode == 0, r.stderr
    v = PlyData.read(str(d / "on_cyl.ply"))["vertex"]
    P = np.column_stack([v["x"], v["y"], v["z"]]).astype(float)
    np.testing.assert_allclose(np.hypot(P[:, 0], P[:, 2]), 20.0 + np.asarray(v["quality"]), atol=1e-4)
    assert (np.asarray(v["quality"]) == 0).sum() > 50  # the border
    r = cli("apply", d / "export" / "relief_flat.ply", d / "bad.ply", "--base", "cylinder", cwd=d)
    assert_one_line_error(r, "radius > 0")
    assert not (d / "bad.ply").exists()


def test_apply_puts_the_exported_relief_onto_a_parametrised_mesh(relief_run, tmp_path):
    """--base mesh: a plane mesh whose wedge (u, v) are its (x, y) / 40 + 0.5, saved with them as
    MeshLab does; the relief lands at its own (x, y) (the chart's scale found from the areas), its
    heights along the plane's normal; a mesh without (u, v) is one clear line."""
    from plyfile import PlyData

    r, out, _, _ = relief_run
    assert r.returncode == 0, r.stderr
    d = out.parent
    g = np.linspace(-60.0, 60.0, 81)
    X, Y = np.meshgrid(g, g, indexing="ij")
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    i, j = np.meshgrid(np.arange(80), np.arange(80), indexing="ij")
    a = (i * 81 + j).ravel()
    F = np.concatenate([np.column_stack([a, a + 81, a + 1]), np.column_stack([a + 1, a + 81, a + 82])]).astype(np.int32)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=P, face_matrix=F, w_tex_coords_matrix=(P[F.ravel(), :2] / 120.0 + 0.5)))
    ms.save_current_mesh(str(tmp_path / "base.ply"), save_wedge_texcoord=True)
    r = cli("apply", d / "export" / "relief_flat.ply", tmp_path / "on.ply", "--base", "mesh",
            "--base-mesh", tmp_path / "base.ply", "--uv-origin", "0.5,0.5", cwd=d)
    assert r.returncode == 0, r.stderr
    v = PlyData.read(str(tmp_path / "on.ply"))["vertex"]
    flat = PlyData.read(str(d / "export" / "relief_flat.ply"))["vertex"]
    np.testing.assert_allclose(np.column_stack([v["x"], v["y"]]), np.column_stack([flat["x"], flat["y"]]), atol=1e-4)
    np.testing.assert_allclose(v["z"], v["quality"], atol=1e-6)
    r = cli("apply", d / "export" / "relief_flat.ply", tmp_path / "bad.ply", "--base", "mesh",
            "--base-mesh", d / "export" / "background.ply", cwd=d)
    assert_one_line_error(r, "has no texture coordinates")
    assert not (tmp_path / "bad.ply").exists()


def test_run_relief_output(relief_run):
    r, out, src, before = relief_run
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # --quiet: no stage reports
    props = read_ply_vertex_properties(out)
    for name in ("quality", "relief_label", "red", "green", "blue", "input_vertex"):
        assert name in props, (name, sorted(props))
    label = props["relief_label"]
    assert set(np.unique(label)) == {0.0, 1.0}
    # no selection flags: MeshLab would draw the relief red over the height colours; the colours carry the label
    assert "flags" not in props
    assert np.all(np.isfinite(props["quality"]))
    rgb = np.column_stack([props["red"], props["green"], props["blue"]])
    assert len(np.unique(rgb, axis=0)) > 10
    np.testing.assert_array_equal(label_from_colors(rgb), label > 0.5)


def test_the_label_survives_a_meshlab_resave_in_the_colours(relief_run, tmp_path):
    """MeshLab (and pymeshlab, the same vcg code) drops our PLY properties on a re-save; the label is
    still there in the colours, and MeshLab's own Conditional Vertex Selection 'r != b' gets it back."""
    r, out, _, _ = relief_run
    assert r.returncode == 0, r.stderr
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(out))
    ms.save_current_mesh(str(tmp_path / "resaved.ply"))
    props = read_ply_vertex_properties(tmp_path / "resaved.ply")
    assert "relief_label" not in props
    again = pymeshlab.MeshSet()
    again.load_new_mesh(str(tmp_path / "resaved.ply"))
    again.compute_selection_by_condition_per_vertex(condselect="r != b")
    label = read_ply_vertex_properties(out)["relief_label"] > 0.5
    np.testing.assert_array_equal(again.current_mesh().vertex_selection_array(), label)
    q = again.current_mesh().vertex_scalar_array()  # quality too: no spike of exact zeros outside the patch
    assert np.count_nonzero(q == 0) < 0.001 * q.size


def test_run_relief_leaves_input_unchanged(relief_run):
    r, out, src, before = relief_run
    assert r.returncode == 0, r.stderr
    assert sha(src) == before
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".meshfilters-")]


def test_run_relief_label_matches_truth(relief_run, scan):
    r, out, _, _ = relief_run
    assert r.returncode == 0, r.stderr
    props = read_ply_vertex_properties(out)
    idx = props["input_vertex"].astype(np.int64)
    truth = np.load(scan[1])["label"][idx] == 1
    pred = props["relief_label"] > 0.5
    iou = (pred & truth).sum() / (pred | truth).sum()
    assert iou > 0.8, iou


# ------------------------------------------------------------------ run relief_from_quality
def test_run_relief_from_quality(scan, tmp_path):
    import pymeshlab
    from plyfile import PlyData

    ply = PlyData.read(str(scan[0]))
    V = np.column_stack([ply["vertex"][c] for c in "xyz"]).astype(np.float64)
    F = np.vstack(ply["face"]["vertex_indices"]).astype(np.int32)
    outer = np.load(scan[1])["outer"].astype(bool)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F), "scan")
    ms.current_mesh().add_vertex_custom_scalar_attribute(outer.astype(np.float64), "outer")
    ms.compute_scalar_by_function_per_vertex(q="outer")
    q = ms.current_mesh().vertex_scalar_array()
    np.testing.assert_array_equal(q > 0.5, outer)
    inp = tmp_path / "quality.ply"
    ms.save_current_mesh(str(inp), binary=True, save_vertex_quality=True)
    before = sha(inp)

    r = cli("run", "relief_from_quality", inp, "out.ply", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sha(inp) == before
    # without --quiet: one report per stage, with its time
    for stage in ("Conditional Vertex Selection", "Relief: Coarse Segmentation",
                  "Relief: Fit Background B-Spline", "Relief: SVM Segmentation Refinement"):
        line = next((ln for ln in r.stderr.splitlines() if ln.startswith(stage)), None)
        assert line is not None, (stage, r.stderr)
        assert line.rstrip().endswith(" s") and float(line.split()[-2]) >= 0
    assert "Traceback" not in r.stderr

    props = read_ply_vertex_properties(tmp_path / "out.ply")
    idx = props["input_vertex"].astype(np.int64)
    truth = np.load(scan[1])["label"][idx] == 1
    pred = props["relief_label"] > 0.5
    iou = (pred & truth).sum() / (pred | truth).sum()
    assert iou > 0.8, iou


# ------------------------------------------------------------------ a mixed script written by us
MIXED_NAMES = ["meshing_remove_duplicate_vertices", "compute_selection_by_condition_per_vertex",
               "compute_scalar_by_planarity_per_vertex", "compute_color_by_relief_height_per_vertex"]


@pytest.fixture(scope="module")
def mixed_script(tmp_path_factory):
    d = tmp_path_factory.mktemp("mixed")
    fn = d / "mixed.mlx"
    mlx.write_script([
        mlx.builtin_step("meshing_remove_duplicate_vertices"),
        mlx.builtin_step("compute_selection_by_condition_per_vertex", condselect="z > 0"),
        ("compute_scalar_by_planarity_per_vertex", {"rings": 1, "to_quality": True}),
        ("compute_color_by_relief_height_per_vertex", {}),
    ], fn)
    return fn


def test_mixed_script_reads_back(mixed_script):
    s = mlx.read_script(mixed_script)
    assert len(s) == 4
    assert s.steps[0].display_name == mlx.builtin_display_name(MIXED_NAMES[0])
    assert s.steps[1].display_name == mlx.builtin_display_name(MIXED_NAMES[1])
    assert s.steps[2].display_name == meshfilters.registry.get(MIXED_NAMES[2]).display_name
    assert s.steps[3].display_name == meshfilters.registry.get(MIXED_NAMES[3]).display_name
    assert [a["name"] for a in s.steps[1].params] and s.steps[1].params[0]["value"] == "z > 0"
    assert s.steps[2].param_attrs("rings")["value"] == "1"
    assert s.steps[2].param_attrs("to_quality")["value"] == "true"


def test_color_filter_needs_quality(tmp_path, scan):
    """Without a quality the colour step fails with a one-line error (so the script sets it first)."""
    fn = tmp_path / "noquality.mlx"
    mlx.write_script([("compute_scalar_by_planarity_per_vertex", {"rings": 1}),
                      ("compute_color_by_relief_height_per_vertex", {})], fn)
    r = cli("run", fn, scan[0], "out.ply", "--quiet", cwd=tmp_path)
    assert_one_line_error(r, "Relief: Colorize by Height and Label")
    assert not (tmp_path / "out.ply").exists()


@pytest.mark.parametrize("extra", [[], ["--set", "compute_scalar_by_planarity_per_vertex.rings=2"]],
                         ids=["as-written", "set-rings-2"])
def test_mixed_script_from_cli(mixed_script, scan, tmp_path, extra):
    r = cli("run", mixed_script, scan[0], "out.ply", *extra, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for step in mlx.read_script(mixed_script):
        assert step.display_name in r.stderr
    props = read_ply_vertex_properties(tmp_path / "out.ply")
    for name in ("red", "green", "blue", "quality", "relief_planarity", "flags"):
        assert name in props, (name, sorted(props))
    rgb = np.column_stack([props["red"], props["green"], props["blue"]])
    assert len(np.unique(rgb, axis=0)) > 10
    np.testing.assert_allclose(props["quality"], props["relief_planarity"])
    sel = (props["flags"].astype(np.int64) & SELECTED) != 0
    np.testing.assert_array_equal(sel, props["z"] > 0)


def test_set_changes_planarity(mixed_script, scan, tmp_path):
    a = cli("run", mixed_script, scan[0], "a.ply", "--quiet", cwd=tmp_path)
    b = cli("run", mixed_script, scan[0], "b.ply", "--quiet",
            "--set", "compute_scalar_by_planarity_per_vertex.rings=2", cwd=tmp_path)
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    pa = read_ply_vertex_properties(tmp_path / "a.ply")["relief_planarity"]
    pb = read_ply_vertex_properties(tmp_path / "b.ply")["relief_planarity"]
    assert pa.shape == pb.shape and not np.allclose(pa, pb)


# ------------------------------------------------------------------ errors
def test_error_missing_input(tmp_path):
    r = cli("run", "relief", "missing.ply", "out.ply", cwd=tmp_path)
    assert_one_line_error(r, "missing.ply")
    assert not (tmp_path / "out.ply").exists()


def test_error_input_not_a_mesh(tmp_path):
    (tmp_path / "bad.ply").write_text("this is not a mesh\n")
    r = cli("run", "relief", "bad.ply", "out.ply", cwd=tmp_path)
    assert_one_line_error(r, "bad.ply")
    assert not (tmp_path / "out.ply").exists()


def test_error_output_is_input(scan, tmp_path):
    inp = tmp_path / "scan.ply"
    inp.write_bytes(scan[0].read_bytes())
    before = sha(inp)
    r = cli("run", "relief", "scan.ply", "scan.ply", cwd=tmp_path)
    assert_one_line_error(r, "--overwrite")
    assert sha(inp) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scan.ply"]


def test_error_unknown_bundled_script(scan, tmp_path):
    r = cli("run", "relif", scan[0], "out.ply", "--quiet", cwd=tmp_path)
    line = assert_one_line_error(r, "relif")
    assert "relief" in line  # lists / suggests the bundled scripts
    assert not (tmp_path / "out.ply").exists()


def test_error_set_bad_value(scan, tmp_path):
    r = cli("run", "relief", scan[0], "out.ply", "--set", "generate_relief_background_bspline.gamma=-1",
            "--quiet", cwd=tmp_path)
    line = assert_one_line_error(r, "The 'gamma' parameter of generate_relief_background_bspline must be a float "
                                    "in the range [0.0, inf). Got")
    assert "-1" in line
    assert not (tmp_path / "out.ply").exists()


def test_error_set_unknown_param(scan, tmp_path):
    r = cli("run", "relief", scan[0], "out.ply", "--set", "generate_relief_background_bspline.gama=0.1",
            "--quiet", cwd=tmp_path)
    assert_one_line_error(r, "generate_relief_background_bspline", "'gama'", "Did you mean", "'gamma'")
    assert not (tmp_path / "out.ply").exists()


def test_error_set_malformed(scan, tmp_path):
    r = cli("run", "relief", scan[0], "out.ply", "--set", "gamma", cwd=tmp_path)
    assert_one_line_error(r, "FILTER.PARAM=VALUE")
    assert not (tmp_path / "out.ply").exists()


def test_error_script_unknown_filter(scan, tmp_path):
    fn = tmp_path / "bad.mlx"
    fn.write_text("<!DOCTYPE FilterScript>\n<FilterScript>\n"
                  ' <filter name="Remove Duplicate Vertices"/>\n'
                  ' <filter name="Relief: No Such Filter"/>\n'
                  "</FilterScript>\n")
    r = cli("run", fn, scan[0], "out.ply", "--quiet", cwd=tmp_path)
    line = assert_one_line_error(r, "Relief: No Such Filter", "filter 2")
    assert "unknown filter" in line
    assert not (tmp_path / "out.ply").exists()


@pytest.mark.parametrize("args", [
    ["relif", "{scan}", "out.ply"],
    ["relief", "{scan}", "out.ply", "--set", "generate_relief_background_bspline.gamma=-1"],
], ids=["unknown-bundled-script", "set-bad-value"])
def test_error_is_the_only_stderr_line_without_quiet(scan, tmp_path, args):
    """Script and --set errors are found before any work, so even without --quiet the
    error is the ONE line on stderr (no 'load ...' stage report before it)."""
    r = cli("run", *[a.format(scan=scan[0]) for a in args], cwd=tmp_path)
    assert_one_line_error(r)
    assert not (tmp_path / "out.ply").exists()


def test_error_output_directory_missing(scan, tmp_path):
    r = cli("run", "relief", scan[0], tmp_path / "nodir" / "out.ply", "--quiet", cwd=tmp_path)
    assert_one_line_error(r, "nodir")
    assert not (tmp_path / "nodir").exists()


def test_error_export_into_a_file_before_any_work(scan, tmp_path):
    (tmp_path / "taken").write_text("not a folder")
    r = cli("run", "relief", scan[0], tmp_path / "out.ply", "--export", tmp_path / "taken", cwd=tmp_path)
    assert_one_line_error(r, "--export", "not a folder")
    assert not (tmp_path / "out.ply").exists()


def test_meshlab_part_of_the_relief_script(tmp_path):
    r = cli("meshlab-part", "relief", "ml.mlx", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "left out 8 meshfilters filters" in r.stdout
    steps = mlx.read_script(tmp_path / "ml.mlx").steps
    assert len(steps) == 5 and not any(mlx.is_ours(s) for s in steps)
    assert_one_line_error(cli("meshlab-part", "relief", "ml.txt", cwd=tmp_path), ".mlx")


def test_error_usage_one_line(tmp_path):
    r = cli("run", "relief", cwd=tmp_path)
    assert_one_line_error(r)


def test_synth_noise_model_option(tmp_path):
    for model in ("isotropic", "correlated"):
        r = cli("synth", f"{model}.ply", "--vertices", 2000, "--noise-model", model, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert (tmp_path / f"{model}.ply").is_file()
    r = cli("synth", "bad.ply", "--vertices", 2000, "--noise-model", "uniform", cwd=tmp_path)
    assert_one_line_error(r, "--noise-model", "normal, isotropic, correlated", "uniform")
    assert not (tmp_path / "bad.ply").exists()


def _synth_meta(path):
    import json

    with np.load(path) as z:
        return json.loads(str(z["meta"][()])), z["label"].mean()


def test_synth_flank_and_coverage(tmp_path):
    r = cli("synth", "plaque.ply", "--vertices", 3000, "--relief", "plaque", "--coverage", 0.7, "--flank", "bevel",
            "--noise", 0, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    meta, share = _synth_meta(tmp_path / "plaque.truth.npz")
    assert meta["flank"] == "bevel" and meta["coverage"] == 0.7 and meta["noise"] == 0.0
    assert abs(share - 0.7) < 0.05


def test_synth_cut(tmp_path):
    r = cli("synth", "cut.ply", "--vertices", 3000, "--background", "plane", "--cut", "0.5,1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    meta, share = _synth_meta(tmp_path / "cut.truth.npz")
    assert meta["cut"] == [0.5, 1.0] and share > 0


def test_synth_rim(tmp_path):
    r = cli("synth", "tray.ply", "--vertices", 3000, "--background", "turned_up", "--rim", "4,20", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    meta, share = _synth_meta(tmp_path / "tray.truth.npz")
    assert (meta["turned_up_rise"], meta["turned_up_width"]) == (4.0, 20.0) and share > 0


def test_synth_coin_pixel_units(tmp_path):
    r = cli("synth", "coin.ply", "--coin", "--units", "pixel", "--tilt", 8, "--bowl", 0.2, "--vertices", 3000,
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    meta, share = _synth_meta(tmp_path / "coin.truth.npz")
    assert meta["kind"] == "coin" and meta["units"] == "pixel" and meta["tilt_deg"] == 8 and meta["bowl_mm"] == 0.2
    assert meta["noise"] == 0.01 and 0.4 < share < 0.65
    props = read_ply_vertex_properties(tmp_path / "coin.ply")
    assert props["x"].min() >= 0 and props["x"].max() > 500  # pixel indices


def test_synth_relief_height_and_depth_counts(tmp_path):
    """``--relief-height`` sets make_scan's relief; ``--counts-per-mm 1`` a pixel coin whose z is in mm."""
    r = cli("synth", "low.ply", "--background", "plane", "--relief-height", 0.05, "--vertices", 3000, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    meta, _ = _synth_meta(tmp_path / "low.truth.npz")
    assert meta["relief_height"] == 0.05
    assert 0.04 < np.load(tmp_path / "low.truth.npz")["height"].max() <= 0.05 + 1e-9
    r = cli("synth", "coin.ply", "--coin", "--units", "pixel", "--counts-per-mm", 1, "--vertices", 3000, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    meta, _ = _synth_meta(tmp_path / "coin.truth.npz")
    assert meta["counts_per_mm"] == 1.0
    z = read_ply_vertex_properties(tmp_path / "coin.ply")["z"]
    assert np.ptp(z) < 5.0  # millimetres: a 25 mm coin tilted 5 degrees rises about 2.2 mm


@pytest.mark.parametrize("args, needles", [
    (("--relief-height", "0"), ("relief_height", "> 0")),
    (("--coin", "--relief-height", "1"), ("--relief-height", "--coin")),
    (("--counts-per-mm", "1"), ("--counts-per-mm", "--coin")),
    (("--coin", "--counts-per-mm", "1"), ("--counts-per-mm", "--units pixel")),
    (("--flank", "steep"), ("--flank", "bas_relief", "steep")),
    (("--tilt", "3"), ("--tilt", "--coin")),
    (("--coin", "--relief", "figure"), ("--relief", "--coin")),
    (("--coin", "--tilt", "12"), ("tilt", "10")),
    (("--coin", "--units", "inch"), ("--units", "pixel", "inch")),
    (("--coverage", "0.95"), ("coverage", "figure")),
    (("--cut", "half"), ("--cut", "half")),
    (("--cut", "0.5,1,1"), ("cut", "share")),
    (("--coin", "--cut", "0.5"), ("--cut", "--coin")),
    (("--background", "turned_up", "--rim", "steep"), ("--rim", "steep")),
    (("--background", "turned_up", "--rim", "4"), ("rim", "rise, width")),
    (("--background", "plane", "--rim", "4,20"), ("rim", "turned_up")),
    (("--coin", "--rim", "4,20"), ("--rim", "--coin")),
])
def test_synth_new_options_bad_values(tmp_path, args, needles):
    r = cli("synth", "bad.ply", "--vertices", 2000, *args, cwd=tmp_path)
    assert_one_line_error(r, *needles)
    assert not (tmp_path / "bad.ply").exists()
