"""Property-based tests (hypothesis) of the three readers of user files: the
PLY header check and loader, the ``.mlx`` reader (with the script's checks
before anything runs) and the ``.pp`` reader.

Random valid files round-trip; random mutations of valid files (bit flips,
truncation, duplicated or missing header lines, huge counts, wrong types)
either read or raise one of our errors (a one-line message), never any other
exception.  ``MESHFILTERS_FUZZ_EXAMPLES`` sets the cases per test (CI: 60;
``benchmarks/bench_fuzz.py``: 2000)."""
from __future__ import annotations

import io
import os
import tempfile

import numpy as np
import pymeshlab
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from meshfilters import mlx, registry  # noqa: E402
from meshfilters.errors import MeshfiltersError  # noqa: E402
from meshfilters.io import check_ply_header, load_mesh, read_pp  # noqa: E402
from meshfilters.script import _plan  # noqa: E402

EXAMPLES = int(os.environ.get("MESHFILTERS_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ------------------------------------------------------------------ valid files
@st.composite
def meshes(draw):
    """(vertices (n, 3) float32, faces (f, 3) int32) of a small valid mesh."""
    n = draw(st.integers(3, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    V = rng.normal(size=(n, 3)).astype(np.float32)
    F = np.array([rng.choice(n, 3, replace=False) for _ in range(draw(st.integers(1, 30)))], dtype=np.int32)
    return V, F


def ply_bytes(V, F, text: bool) -> bytes:
    from plyfile import PlyData, PlyElement

    v = np.empty(len(V), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    v["x"], v["y"], v["z"] = V.T
    f = np.empty(len(F), dtype=[("vertex_indices", "i4", (3,))])
    f["vertex_indices"] = F
    buf = io.BytesIO()
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")], text=text).write(buf)
    return buf.getvalue()


def pp_bytes(points) -> bytes:
    rows = "".join(f'  <point x="{x!r}" y="{y!r}" z="{z!r}" active="1" name="{i}"/>\n'
                   for i, (x, y, z) in enumerate(points))
    return f"<!DOCTYPE PickedPoints>\n<PickedPoints>\n{rows}</PickedPoints>\n".encode()


def _value(draw, param):
    """A random valid value of a declared parameter (its default for paths and points)."""
    if param.kind == "bool":
        return draw(st.booleans())
    if param.kind == "enum":
        return draw(st.sampled_from(param.choices))
    if param.kind in ("int", "float"):
        lo = param.low if param.low is not None else -1e3
        hi = param.high if param.high is not None else lo + 1e3
        if param.kind == "int":
            return draw(st.integers(int(np.ceil(lo)) + param.low_open, int(np.floor(hi)) - param.high_open))
        v = draw(st.floats(lo, hi, allow_nan=False, exclude_min=param.low_open, exclude_max=param.high_open))
        return float(v)
    return param.default


@st.composite
def scripts(draw):
    """Steps of our filters with random valid values: (names, values, .mlx text)."""
    specs = sorted(registry.all_filters().values(), key=lambda s: s.name)
    chosen = draw(st.lists(st.sampled_from(specs), min_size=1, max_size=4))
    values = [{p.name: _value(draw, p) for p in s.params} for s in chosen]
    steps = [mlx.our_step(s.name, v) for s, v in zip(chosen, values)]
    return [s.name for s in chosen], values, mlx.script_text(steps)


# ------------------------------------------------------------------ mutations
HEADER_EDITS = ("duplicate", "drop", "huge_count", "wrong_type", "negative_count")


@st.composite
def mutated(draw, data: bytes):
    """``data`` with one mutation: a bit flip, a truncation, or a header edit."""
    kind = draw(st.sampled_from(("flip", "truncate") + HEADER_EDITS))
    if kind == "flip":
        i = draw(st.integers(0, len(data) - 1))
        return data[:i] + bytes([data[i] ^ (1 << draw(st.integers(0, 7)))]) + data[i + 1:]
    if kind == "truncate":
        return data[:draw(st.integers(0, len(data) - 1))]
    end = data.find(b"end_header\n")
    head, body = (data[:end], data[end:]) if end > 0 else (data, b"")
    lines = head.split(b"\n")
    i = draw(st.integers(1, max(len(lines) - 1, 1))) if len(lines) > 1 else 0
    line = lines[i]
    if kind == "duplicate":
        lines.insert(i, line)
    elif kind == "drop":
        del lines[i]
    elif kind == "huge_count" and line.startswith(b"element"):
        lines[i] = b" ".join(line.split()[:2] + [str(draw(st.integers(2**31, 2**40))).encode()])
    elif kind == "negative_count" and line.startswith(b"element"):
        lines[i] = b" ".join(line.split()[:2] + [b"-3"])
    elif kind == "wrong_type" and line.startswith(b"property"):
        lines[i] = line.replace(b"float", b"quad").replace(b"int", b"bogus")
    return b"\n".join(lines) + body


def _write(data: bytes, suffix: str) -> str:
    fd, path = tempfile.mkstemp(suffix=suffix)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    return path


def _read_or_our_error(fn, data: bytes, suffix: str):
    """``fn(path)`` on ``data`` written to a file: its result, or None when it
    raised one of our errors with a one-line message; any other exception fails."""
    path = _write(data, suffix)
    try:
        return fn(path)
    except MeshfiltersError as e:
        assert "\n" not in str(e).strip(), str(e)
        return None
    finally:
        os.unlink(path)


def _load(path):
    ms = pymeshlab.MeshSet()
    load_mesh(ms, path)
    return ms.current_mesh().vertex_number(), ms.current_mesh().face_number()


# ------------------------------------------------------------------ PLY
@FUZZ
@given(mesh=meshes(), text=st.booleans())
def test_a_valid_ply_round_trips(mesh, text):
    V, F = mesh
    data = ply_bytes(V, F, text)
    assert _read_or_our_error(_load, data, ".ply") == (len(V), len(F))


@FUZZ
@given(data=st.data(), mesh=meshes(), text=st.booleans())
def test_a_mutated_ply_reads_or_is_refused_in_one_line(data, mesh, text):
    raw = data.draw(mutated(ply_bytes(*mesh, text)))
    _read_or_our_error(check_ply_header, raw, ".ply")
    _read_or_our_error(_load, raw, ".ply")


# ------------------------------------------------------------------ .mlx
@FUZZ
@given(script=scripts())
def test_a_valid_script_round_trips(script):
    names, values, text = script
    plan = _plan(mlx.read_script(text), None)
    assert [p.target.python_name for p in plan] == names
    for p, v in zip(plan, values):
        for k, want in v.items():
            if isinstance(want, np.ndarray):  # a 'points' parameter
                np.testing.assert_allclose(p.values[k], want, rtol=1e-9)
            else:
                assert p.values[k] == pytest.approx(want), k


@FUZZ
@given(data=st.data(), script=scripts())
def test_a_mutated_script_reads_or_is_refused_in_one_line(data, script):
    raw = data.draw(mutated(script[2].encode()))

    def read_and_check(path):
        return _plan(mlx.read_script(path), None)
    _read_or_our_error(read_and_check, raw, ".mlx")


# ------------------------------------------------------------------ .pp
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@FUZZ
@given(points=st.lists(st.tuples(finite, finite, finite), min_size=0, max_size=10))
def test_valid_picked_points_round_trip(points):
    got = _read_or_our_error(read_pp, pp_bytes(points), ".pp")
    np.testing.assert_array_equal(got, np.array(points, dtype=np.float64).reshape(-1, 3))


@FUZZ
@given(data=st.data(), points=st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=6))
def test_mutated_picked_points_read_or_are_refused_in_one_line(data, points):
    _read_or_our_error(read_pp, data.draw(mutated(pp_bytes(points))), ".pp")
