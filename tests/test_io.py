"""PLY headers are checked against the file before anything is allocated for them."""
from __future__ import annotations

import subprocess
import sys

import pymeshlab
import pytest

from meshfilters import synthetic
from meshfilters.errors import InputError
from meshfilters.io import check_ply_header, load_mesh


@pytest.fixture(scope="module")
def plys(tmp_path_factory):
    """A small scan saved by pymeshlab as binary and as ASCII PLY."""
    d = tmp_path_factory.mktemp("ply")
    scan = synthetic.make_scan("plane", "figure", 3000, 0.05, 0)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=scan.vertices, face_matrix=scan.faces))
    out = {}
    for kind, binary in (("binary", True), ("ascii", False)):
        out[kind] = d / f"{kind}.ply"
        ms.save_current_mesh(str(out[kind]), binary=binary)
    return out


def _with_vertex_count(src, dst, count):
    data = src.read_bytes()
    i = data.index(b"element vertex ")
    j = data.index(b"\n", i)
    dst.write_bytes(data[:i] + b"element vertex " + str(count).encode() + data[j:])
    return dst


@pytest.mark.parametrize("kind", ["binary", "ascii"])
def test_valid_files_pass_and_load(plys, kind):
    check_ply_header(str(plys[kind]))
    ms = pymeshlab.MeshSet()
    load_mesh(ms, str(plys[kind]))
    assert ms.current_mesh().vertex_number() > 2000


@pytest.mark.parametrize("kind", ["binary", "ascii"])
def test_a_huge_vertex_count_is_refused_before_loading(plys, kind, tmp_path):
    bad = _with_vertex_count(plys[kind], tmp_path / "huge.ply", 4_000_000_000)
    with pytest.raises(InputError, match=r"declares 4000000000 'vertex' elements.*truncated or its header is corrupt"):
        load_mesh(pymeshlab.MeshSet(), str(bad))


def test_a_truncated_binary_file_is_refused(plys, tmp_path):
    data = plys["binary"].read_bytes()
    cut = tmp_path / "cut.ply"
    cut.write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError, match="only .* bytes follow the header"):
        load_mesh(pymeshlab.MeshSet(), str(cut))


@pytest.mark.parametrize("header, why", [
    (b"ply\nformat binary_little_endian 1.0\nelement vertex lots\nend_header\n", "whole count"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quaternion x\nend_header\n1\n", "known type"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "no end_header"),
])
def test_a_malformed_header_is_one_clear_error(tmp_path, header, why):
    p = tmp_path / "bad.ply"
    p.write_bytes(header)
    with pytest.raises(InputError, match=f"is not a valid PLY file: .*{why}"):
        check_ply_header(str(p))


def test_the_command_prints_one_line_for_a_huge_header(plys, tmp_path):
    bad = _with_vertex_count(plys["binary"], tmp_path / "huge.ply", 4_000_000_000)
    r = subprocess.run([sys.executable, "-m", "meshfilters.cli", "run", "relief", str(bad), str(tmp_path / "o.ply")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and not (tmp_path / "o.ply").exists()
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("meshfilters: error: input file") and "Traceback" not in r.stderr


def test_a_scan_too_big_for_the_memory_is_refused_in_one_line(plys, tmp_path):
    from meshfilters.resources import check_memory, peak_bytes

    assert 0.3e9 < peak_bytes(100_000) < 0.5e9 and 2.2e9 < peak_bytes(2_000_000) < 2.8e9   # measured 0.38 and 2.38 GB
    check_memory(100_000, "scan", available=8e9)
    with pytest.raises(InputError, match=r"scan has 20000000 vertices; .* needs about 26\.8 GB .* 8\.0 GB are available"):
        check_memory(20_000_000, "scan", available=8e9)


def test_the_command_checks_memory_before_loading(plys, tmp_path):
    # a header count the file can hold (ASCII: two bytes a value) but the machine cannot
    n = 10**9                              # needs about 1.9 TB
    p = tmp_path / "big.ply"
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nend_header\n" % n)
    with open(p, "r+b") as fh:             # a sparse file: no disk is used
        fh.truncate(2 * n + 100)
    r = subprocess.run([sys.executable, "-m", "meshfilters.cli", "run", "relief", str(p), str(tmp_path / "o.ply")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and not (tmp_path / "o.ply").exists()
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "needs about" in err[0] and "are available" in err[0]
