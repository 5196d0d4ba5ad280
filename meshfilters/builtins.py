"""MeshLab's built-in filters: the catalogue of their display names and parameters.

A MeshLab filter script names a built-in by its *display* name (``Remove Isolated pieces
(wrt Diameter)``), pymeshlab by its python name
(``meshing_remove_connected_component_by_diameter``), with lower-cased parameter names.
pymeshlab has no table from one to the other, so this package ships one.

The catalogue
-------------
``builtin_filters.json`` (package data) holds, for every built-in of one pymeshlab
version, its exact display name (``null`` when it could not be learned) and its
parameters: pymeshlab's python name, MeshLab's Param name and Rich type (the last two
``null`` when unknown).  It is made by::

    python -m meshfilters.builtins --write     # after upgrading pymeshlab
    python -m meshfilters.builtins --check     # differences from the installed pymeshlab

which applies each built-in with its defaults to throwaway meshes (a sphere with vertex
and face quality, colour and selection, a grid, two spheres, a point cloud; each attempt
in a forked child with a time limit, so a filter that crashes or hangs costs nothing) and
reads back what ``save_filter_script`` writes.  Filters that save, load, export or upload
are never applied.  A built-in that runs on none of the throwaway meshes (it needs a
texture, a raster, a GPU, ...) has no display name in the catalogue.

At run time nothing is applied or forked
----------------------------------------
A display name is a built-in's if the catalogue says so.  Otherwise *the rule* decides:
the display name is lower-cased, space, ``/`` and ``-`` become ``_``, the characters
``().,'":+`` are removed, and the result is mapped through pymeshlab's ``keys.txt`` (old
name -> new name).  Its result must be an installed built-in whose exact display name the
catalogue does not know: the rule ignores case and punctuation, pymeshlab's script runner
does not, so when the catalogue was made for the installed pymeshlab a display name that
differs from the catalogued one is not that filter's.  With another pymeshlab version
(display names may have changed) the rule alone decides for names not in the catalogue,
and a built-in the catalogue lacks takes its parameter names from
``MeshSet.filter_parameter_values`` on a small sphere (in-process, well under a
millisecond a filter).
"""
from __future__ import annotations

import argparse
import functools
import json
import keyword
import os
import select
import signal
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import pymeshlab

__all__ = [
    "CATALOGUE_PATH", "BuiltinParam", "Builtin", "installed", "is_builtin", "python_name",
    "display_name", "parameter_names", "python_param_name", "rule_name", "name_forms",
    "catalogue_note", "learn", "probe", "build_catalogue", "write_catalogue", "main",
]

CATALOGUE_PATH = Path(__file__).with_name("builtin_filters.json")
GENERATED_BY = "python -m meshfilters.builtins --write"
# most built-ins take well under 1 s on the 162-vertex probe sphere; the slowest that
# finishes (Volumetric Sampling, with its defaults) takes about 21 s
PROBE_SECONDS = 30.0
# filters that write files or upload are never applied to learn their display name
NEVER_APPLIED = ("sketchfab", "nxs_", "save_", "load_", "export", "snapshot")
# throwaway meshes tried in turn until the filter runs on one
PROBE_MESHES = ("sphere", "grid", "two_spheres", "points")


# ---------------------------------------------------------------- records
@dataclass(frozen=True)
class BuiltinParam:
    """One parameter of a built-in: pymeshlab's python name, MeshLab's Param name and
    Rich type (``None`` when the filter never ran while the catalogue was made)."""

    python: str
    meshlab: str | None = None
    rich_type: str | None = None


@dataclass(frozen=True)
class Builtin:
    """A catalogued built-in: python name, exact display name (or None) and parameters
    (None when pymeshlab could not list them)."""

    python_name: str
    display_name: str | None
    params: tuple[BuiltinParam, ...] | None


@dataclass
class _Catalogue:
    version: str
    filters: dict[str, Builtin]
    by_display: dict[str, str]


_CATALOGUE: _Catalogue | None = None
_INSTALLED: frozenset[str] | None = None
_KEYS: dict[str, str] | None = None
_LIVE_PARAMS: dict[str, tuple[str, ...] | None] = {}
_LEARNED: dict[str, str] = {}  # display name -> python name, seen in pymeshlab's own output


def _record(name: str, rec: dict) -> Builtin:
    params = rec.get("params")
    return Builtin(name, rec.get("display"),
                   None if params is None else tuple(BuiltinParam(*p) for p in params))


def _load(path: Path = CATALOGUE_PATH) -> _Catalogue:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        filters = {name: _record(name, rec) for name, rec in data["filters"].items()}
        version = str(data["pymeshlab"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        filters, version = {}, "none"  # no catalogue: the rule decides for every name
    by_display = {b.display_name: name for name, b in filters.items() if b.display_name}
    return _Catalogue(version, filters, by_display)


def _catalogue() -> _Catalogue:
    global _CATALOGUE
    if _CATALOGUE is None:
        _CATALOGUE = _load()
    return _CATALOGUE


@functools.lru_cache(maxsize=None)
def pymeshlab_version() -> str:
    """The installed pymeshlab's version (``'unknown'`` without package metadata)."""
    try:
        from importlib.metadata import version

        return version("pymeshlab")
    except Exception:  # pragma: no cover - metadata missing
        return "unknown"


def _same_version() -> bool:
    return _catalogue().version == pymeshlab_version()


def catalogue_note() -> str:
    """``''``, or a sentence saying the catalogue was made for another pymeshlab."""
    if _same_version():
        return ""
    return (f" (the catalogue of MeshLab built-ins was made for pymeshlab {_catalogue().version}, "
            f"this is {pymeshlab_version()}: '{GENERATED_BY}' remakes it)")


# ---------------------------------------------------------------- names
def installed() -> frozenset[str]:
    """Python names of the installed built-ins (``pymeshlab.filter_list()``)."""
    global _INSTALLED
    if _INSTALLED is None:
        _INSTALLED = frozenset(pymeshlab.filter_list())
    return _INSTALLED


def is_builtin(name: str) -> bool:
    """True if ``name`` is the python name of an installed built-in."""
    return name in installed()


def _keys() -> dict[str, str]:
    """pymeshlab's ``keys.txt``: old (display-derived) name -> current python name."""
    global _KEYS
    if _KEYS is None:
        keys: dict[str, str] = {}
        path = Path(pymeshlab.__file__).resolve().parent / "keys.txt"
        try:
            for line in path.read_text(encoding="utf-8").splitlines():
                parts = line.split()
                if len(parts) == 2:
                    keys[parts[0]] = parts[1]
        except OSError:
            pass
        _KEYS = keys
    return _KEYS


def rule_name(name: str) -> str:
    """The rule's form of a display name: lower case, space ``/`` ``-`` -> ``_``, no ``().,'":+``."""
    s = name.lower()
    for ch in " /-":
        s = s.replace(ch, "_")
    for ch in "().,'\":+":
        s = s.replace(ch, "")
    return s


def python_name(display: str) -> str | None:
    """pymeshlab's python name of the built-in whose exact display name is ``display``
    (e.g. ``'Remove Isolated pieces (wrt Diameter)'``), or None (see the module notes)."""
    cat = _catalogue()
    for table in (cat.by_display, _LEARNED):
        if table.get(display) in installed():
            return table[display]
    cand = rule_name(display)
    cand = _keys().get(cand, cand)
    if cand not in installed():
        return None
    known = cat.filters.get(cand)
    if known is not None and known.display_name is not None and _same_version():
        return None  # the rule ignores case and punctuation, pymeshlab's script runner does not
    return cand


def display_name(python: str) -> str | None:
    """MeshLab's exact display name of the built-in ``python``, or None if unknown."""
    if python not in installed():
        return None
    for disp, name in _LEARNED.items():
        if name == python:
            return disp
    known = _catalogue().filters.get(python)
    return known.display_name if known is not None else None


def learn(python: str, display: str) -> None:
    """Record a display name read from pymeshlab's own output (``mlx.builtin_step``)."""
    if python in installed():
        _LEARNED[display] = python


def python_param_name(meshlab_name: str) -> str:
    """pymeshlab's python name of a MeshLab Param: lower case, ``_`` appended to a
    Python keyword (``lambda`` -> ``lambda_``, as for Taubin Smooth)."""
    s = meshlab_name.lower()
    return s + "_" if keyword.iskeyword(s) else s


def parameter_names(python: str) -> tuple[str, ...] | None:
    """pymeshlab's python parameter names of the built-in ``python``, or None if unknown."""
    if python not in installed():
        return None
    known = _catalogue().filters.get(python)
    if known is not None and known.params is not None and _same_version():
        return tuple(p.python for p in known.params)
    if python not in _LIVE_PARAMS:
        _LIVE_PARAMS[python] = _live_parameter_names(python)
    return _LIVE_PARAMS[python]


def _live_parameter_names(python: str) -> tuple[str, ...] | None:
    ms = _probe_meshset("sphere")  # filter_parameter_values segfaults on an empty MeshSet
    try:
        return tuple(ms.filter_parameter_values(python))
    except pymeshlab.PyMeshLabException:
        return None


def name_forms() -> list[tuple[str, str, str | None]]:
    """``(form, python name, display name or None)`` for every installed built-in, where
    ``form`` is compared with the rule form of a misspelt name: the python name, its
    ``keys.txt`` old names and the rule form of its display name."""
    out = []
    for py in sorted(installed()):
        out.append((py, py, display_name(py)))
    for old, new in _keys().items():
        if new in installed():
            out.append((old, new, display_name(new)))
    for disp, py in list(_catalogue().by_display.items()) + list(_LEARNED.items()):
        if py in installed():
            out.append((rule_name(disp), py, disp))
    return out


# ---------------------------------------------------------------- making the catalogue
def _probe_meshset(kind: str) -> pymeshlab.MeshSet:
    """A throwaway MeshSet on which built-ins are applied (``kind`` in PROBE_MESHES)."""
    ms = pymeshlab.MeshSet()
    if kind == "grid":
        ms.create_grid(numvertx=6, numverty=6)
    elif kind == "points":
        ms.create_sphere(subdiv=2)
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=ms.current_mesh().vertex_matrix(),
                                   v_normals_matrix=ms.current_mesh().vertex_normal_matrix()), "points")
    else:
        ms.create_sphere(subdiv=2)
        if kind == "two_spheres":
            ms.create_sphere(subdiv=2, radius=0.9)
    ms.compute_scalar_by_function_per_vertex(q="x")
    ms.compute_color_by_function_per_vertex()
    if ms.current_mesh().face_number():
        ms.compute_scalar_by_function_per_face(q="x0")
        ms.compute_color_by_function_per_face()
    ms.compute_selection_by_condition_per_vertex(condselect="x > 0")
    if ms.current_mesh().face_number():
        ms.compute_selection_transfer_vertex_to_face()
    ms.clear_filter_script()
    return ms


def _apply_and_read(name: str, kind: str, folder: str, report) -> None:
    """In the probe child: ``report`` the parameter names, then apply ``name`` and
    ``report`` again with what pymeshlab writes for it."""
    ms = _probe_meshset(kind)
    rec: dict[str, Any] = {"params": None, "display": None, "mlx": None}
    try:
        rec["params"] = list(ms.filter_parameter_values(name))
    except pymeshlab.PyMeshLabException:
        pass
    report(rec)  # kept even if applying the filter crashes or hangs
    if any(word in name for word in NEVER_APPLIED):
        return
    ms.clear_filter_script()
    try:
        ms.apply_filter(name)
    except pymeshlab.PyMeshLabException:
        return  # it needs what this throwaway mesh lacks
    fn = os.path.join(folder, "probe.mlx")
    ms.save_filter_script(fn)
    filters = list(ET.parse(fn).getroot())  # pymeshlab's own output, in our temporary folder
    if len(filters) == 1:
        rec["display"] = filters[0].get("name")
        rec["mlx"] = [[p.get("name"), p.get("type")] for p in filters[0]]
        report(rec)


def _child(name: str, kind: str, w: int) -> None:
    """The forked child: one JSON line on ``w`` per report, then exit (never returns)."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
        os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
        with tempfile.TemporaryDirectory(prefix="meshfilters-probe-") as folder:
            os.chdir(folder)  # whatever a filter writes lands here
            _apply_and_read(name, kind, folder, lambda rec: os.write(w, json.dumps(rec).encode() + b"\n"))
    finally:
        os._exit(0)


def _in_child(name: str, kind: str) -> tuple[dict | None, bool]:
    """:func:`_apply_and_read` in a forked child, killed after PROBE_SECONDS: its last
    report (None if it reported nothing) and whether it was killed."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        _child(name, kind, w)
    os.close(w)
    chunks, killed = [], False
    while True:
        ready, _, _ = select.select([r], [], [], PROBE_SECONDS)
        if not ready:
            os.kill(pid, signal.SIGKILL)
            killed = True
            break
        chunk = os.read(r, 65536)
        if not chunk:
            break
        chunks.append(chunk)
    os.close(r)
    os.waitpid(pid, 0)
    lines = [line for line in b"".join(chunks).split(b"\n") if line.strip()]
    try:
        rec = json.loads(lines[-1]) if lines else None
    except ValueError:  # a report cut short by a kill: take the one before
        rec = json.loads(lines[-2]) if len(lines) > 1 else None
    return (rec if isinstance(rec, dict) else None), killed


def probe(name: str) -> dict:
    """The catalogue record of the installed built-in ``name``, learned by applying it:
    ``{"display": str or None, "params": [[python, meshlab, rich_type], ...] or None}``."""
    params = display = mlx_params = None
    for kind in PROBE_MESHES:
        rec, killed = _in_child(name, kind)
        if rec is not None:
            params = params if params is not None else rec["params"]
            if rec["display"]:
                display, mlx_params = rec["display"], rec["mlx"]
                break
        if killed:
            break  # what hangs on one throwaway mesh hangs on the others
    if params is None:
        return {"display": display, "params": None}
    meshlab = {python_param_name(n): (n, t) for n, t in (mlx_params or [])}
    return {"display": display,
            "params": [[p, *meshlab.get(p, (None, None))] for p in params]}


def build_catalogue(names: Iterable[str] | None = None, progress=None) -> dict:
    """The catalogue (as written to JSON) of ``names`` (default: every installed built-in)."""
    if not hasattr(os, "fork"):
        raise RuntimeError("making the catalogue needs os.fork (Linux or macOS)")
    filters = {}
    for name in sorted(installed() if names is None else names):
        filters[name] = probe(name)
        if progress is not None:
            progress(name, filters[name])
    return {"generated_by": GENERATED_BY, "pymeshlab": pymeshlab_version(), "filters": filters}


def catalogue_text(data: dict) -> str:
    """JSON text of a catalogue, one filter a line (so a pymeshlab upgrade diffs readably)."""
    lines = [f" {json.dumps(k)}: {json.dumps(data[k])}," for k in sorted(data) if k != "filters"]
    rows = [f"  {json.dumps(k)}: {json.dumps(v, sort_keys=True)}" for k, v in sorted(data["filters"].items())]
    return "{\n" + "\n".join(lines) + '\n "filters": {\n' + ",\n".join(rows) + "\n }\n}\n"


def write_catalogue(path: Path = CATALOGUE_PATH, progress=None) -> dict:
    """Make the catalogue of the installed pymeshlab and write it to ``path`` (atomically)."""
    from .atomic import atomic_path

    data = build_catalogue(progress=progress)
    with atomic_path(path, suffix=".tmp") as tmp:
        Path(tmp).write_text(catalogue_text(data), encoding="utf-8")
    global _CATALOGUE
    _CATALOGUE = None
    return data


def _differences(data: dict) -> list[str]:
    shipped = _load().filters
    made = {name: _record(name, rec) for name, rec in data["filters"].items()}
    out = [f"{n}: not in the shipped catalogue" for n in sorted(set(made) - set(shipped))]
    out += [f"{n}: no longer installed" for n in sorted(set(shipped) - set(made))]
    out += [f"{n}: shipped {shipped[n]} != installed {made[n]}"
            for n in sorted(set(made) & set(shipped)) if made[n] != shipped[n]]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m meshfilters.builtins",
                                     description="Make or check the catalogue of MeshLab's built-in filters.")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", action="store_true", help=f"probe every built-in, write {CATALOGUE_PATH.name}")
    group.add_argument("--check", action="store_true", help="probe every built-in, list differences")
    a = parser.parse_args(argv)

    def report(name, rec):
        print(f"{name:64s} {rec['display'] or '-'}", file=sys.stderr)

    if a.write:
        data = write_catalogue(progress=report)
        known = sum(1 for r in data["filters"].values() if r["display"])
        print(f"wrote {CATALOGUE_PATH}: {len(data['filters'])} built-ins, {known} with a display name")
        return 0
    diffs = _differences(build_catalogue(progress=report))
    print("\n".join(diffs) or "the catalogue matches the installed pymeshlab")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
