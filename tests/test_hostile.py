"""The bad-input trials of the reliability issue that the CLI and I/O tests do
not already hold, each through the command as a user runs it: a one-line
error naming the file and what was expected, no traceback, no output file;
two runs byte-identical; Ctrl-C half-way leaves the old output as it was.

Already elsewhere: a missing or non-mesh input, output = input, unknown
scripts and filters, bad / unknown / malformed ``--set``, a missing output
folder (test_cli.py); truncated and huge-count PLY headers and the memory
guard (test_io.py); malformed ``.mlx`` and entity bombs (test_mlx.py)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from test_cli import REPO, assert_one_line_error, cli, sha

PNG = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x06\x00\x00\x00\x1f\x15\xc4\x89"


def _ascii_ply(path, V, F=()):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x", "property float y",
             "property float z", f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(repr(float(c)) for c in v) for v in V] + [f"3 {a} {b} {c}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")


def _binary_ply(path, V, F):
    from plyfile import PlyData, PlyElement

    v = np.empty(len(V), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    v["x"], v["y"], v["z"] = np.asarray(V, dtype=np.float32).T
    f = np.empty(len(F), dtype=[("vertex_indices", "i4", (3,))])
    f["vertex_indices"] = F
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")]).write(str(path))


def _grid(n=30):
    g = np.linspace(0.0, 10.0, n)
    x, y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    V = np.column_stack([x, y, np.zeros_like(x)])
    i = np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]
    F = np.concatenate([np.column_stack([i.ravel(), i.ravel() + n, i.ravel() + 1]),
                        np.column_stack([i.ravel() + 1, i.ravel() + n, i.ravel() + n + 1])])
    return V, F


def _bad_files(d):
    """name -> (writer, words the error must hold)."""
    V, F = _grid()
    line = np.column_stack([np.arange(50.0), 2 * np.arange(50.0), np.zeros(50)])
    return {
        "empty.ply": (lambda p: p.write_bytes(b""), ("empty",)),
        "picture.ply": (lambda p: p.write_bytes(PNG), ("picture.ply",)),
        "cloud.ply": (lambda p: _ascii_ply(p, V), ("cloud.ply",)),
        "collinear.ply": (lambda p: _ascii_ply(p, line, [(k, k + 1, k + 2) for k in range(48)]), ("collinear.ply",)),
        "triangle.ply": (lambda p: _ascii_ply(p, V[:3], [(0, 1, 2)]), ("triangle.ply",)),
    }


@pytest.mark.parametrize("name", ["empty.ply", "picture.ply", "cloud.ply", "collinear.ply", "triangle.ply"])
def test_a_bad_scan_is_one_line_and_leaves_no_output(tmp_path, name):
    write, needles = _bad_files(tmp_path)[name]
    write(tmp_path / name)
    before = sha(tmp_path / name)
    r = cli("run", "relief", name, "out.ply", "--quiet", cwd=tmp_path)
    assert_one_line_error(r, *needles)
    assert not (tmp_path / "out.ply").exists()
    assert sha(tmp_path / name) == before  # the input is never modified
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temporary file left either


def test_nan_vertices_are_dropped_and_said(tmp_path):
    """MeshLab's reader drops vertices with NaN coordinates (a depth map's
    missing pixels): the run goes on and says how many it lost."""
    from meshfilters import synthetic

    scan = synthetic.make_scan("plane", "figure", 20000, 0.08, 0)
    V = scan.vertices.copy()
    V[[3, 50], 2] = np.nan
    _binary_ply(tmp_path / "holes.ply", V, scan.faces)
    r = cli("run", "relief", "holes.ply", "out.ply", cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"2 of its {len(V)} vertices were dropped on reading (NaN coordinates)" in r.stderr


BOMB = ("<?xml version=\"1.0\"?>\n<!DOCTYPE lolz [<!ENTITY lol \"lol\">"
        "<!ENTITY lol2 \"&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;\">]>\n"
        "<FilterScript><filter name=\"&lol2;\"/></FilterScript>\n")


@pytest.mark.parametrize("text, needles", [
    ("<FilterScript><filter name='Relief: Coarse Segmentation'>\n", ("broken.mlx",)),
    (BOMB, ("broken.mlx", "entit")),
])
def test_a_malformed_or_hostile_script_is_one_line(tmp_path, text, needles):
    V, F = _grid()
    _ascii_ply(tmp_path / "plate.ply", V, F)
    (tmp_path / "broken.mlx").write_text(text)
    r = cli("run", "broken.mlx", "plate.ply", "out.ply", cwd=tmp_path)
    assert_one_line_error(r, *needles)
    assert not (tmp_path / "out.ply").exists()


def test_an_out_of_range_parameter_is_one_line(tmp_path):
    V, F = _grid()
    _ascii_ply(tmp_path / "plate.ply", V, F)
    r = cli("run", "relief", "plate.ply", "out.ply", "--set", "generate_relief_background_bspline.n_u=2",
            cwd=tmp_path)
    assert_one_line_error(r, "n_u")


@pytest.fixture(scope="module")
def medium_scan(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    r = cli("synth", "scan.ply", "--vertices", 8000, "--background", "plane", cwd=d)
    assert r.returncode == 0, r.stderr
    return d


def test_two_runs_are_byte_identical(medium_scan):
    d = medium_scan
    for out in ("a.ply", "b.ply"):
        r = cli("run", "relief", "scan.ply", out, "--quiet", cwd=d, timeout=300)
        assert r.returncode == 0, r.stderr
    assert sha(d / "a.ply") == sha(d / "b.ply")


def test_ctrl_c_half_way_leaves_the_old_output(medium_scan, tmp_path):
    """SIGINT during the pipeline: exit 130, one line, the old output as it was, no temporary file."""
    old = tmp_path / "out.ply"
    old.write_bytes(b"the previous result\n")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "meshfilters.cli", "run", "relief", str(medium_scan / "scan.ply"),
                          str(old)], cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        line = p.stderr.readline()  # stage reports: interrupt once the pipeline has started
        if "Relief: Coarse Segmentation" in line:
            break
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert old.read_bytes() == b"the previous result\n"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["out.ply"]
