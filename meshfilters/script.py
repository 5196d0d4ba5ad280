"""Running filter scripts (.mlx) and plain Python chains on a pymeshlab MeshSet.

A script may mix MeshLab built-ins and our filters, so it cannot be handed to
pymeshlab whole (pymeshlab fails at the first filter it does not know, after
running the ones before it).  :func:`run_script` therefore

1. reads the script safely (:func:`meshfilters.mlx.read_script`);
2. checks **everything before running anything**: every filter is a built-in
   (exact MeshLab display name) or ours; our Params are parsed and validated;
   built-in Param names are checked against pymeshlab's; overrides are resolved
   and validated;
3. runs the steps in order: our filters in Python (``spec(ms, **values)``), each
   built-in as a one-filter temporary .mlx (its original Param XML, override values
   substituted in ``value``) through ``ms.load_filter_script`` +
   ``ms.apply_filter_script``.  One filter per temporary script (rather than one per
   run of consecutive built-ins) costs nothing measurable and lets every error and
   every progress report name the exact step.

pymeshlab's filter-script history is left as it was found: ``load_filter_script``
replaces it, so it is saved first and restored afterwards, and a temporary script is
never left loaded (a later ``ms.apply_filter_script()`` does not re-apply a step).
"""
from __future__ import annotations

import contextlib
import difflib
import math
import numbers
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pymeshlab

from . import mlx, registry
from .errors import InputError, MeshfiltersError, ParameterError, ScriptError, UnknownFilterError

__all__ = ["run_script", "run_chain", "save_chain_as_script", "bundled_scripts", "load_script"]

Progress = Callable[[str, float], None]


# ---------------------------------------------------------------- bundled scripts
def _bundled_dir():
    """The folder of bundled scripts: the package ``meshfilters.meshlab_scripts``
    when installed, else ``<repo>/meshlab_scripts`` of a source checkout."""
    try:
        from importlib.resources import files

        folder = files("meshfilters.meshlab_scripts")
        if folder.is_dir():
            return folder
    except (ImportError, TypeError, ValueError, OSError):
        pass
    folder = Path(__file__).resolve().parent.parent / "meshlab_scripts"
    return folder if folder.is_dir() else None


def bundled_scripts() -> dict[str, Any]:
    """Bundled scripts, name (file name without ``.mlx``) -> resource, sorted by name."""
    folder = _bundled_dir()
    if folder is None:
        return {}
    found = {}
    for entry in folder.iterdir():
        if entry.name.endswith(".mlx") and entry.is_file():
            found[entry.name[:-4]] = entry
    return dict(sorted(found.items()))


def load_script(path_or_bundled_name) -> mlx.Script:
    """Read a script given as a .mlx path, the name of a bundled script, or XML text.

    Raises
    ------
    ScriptError
        Unknown bundled name (the message lists the bundled scripts), missing file,
        or any reading error of :func:`meshfilters.mlx.read_script`.
    """
    arg = path_or_bundled_name
    if isinstance(arg, (bytes, bytearray)) or (isinstance(arg, str) and arg.lstrip().startswith("<")):
        return mlx.read_script(arg)
    if isinstance(arg, os.PathLike):
        return mlx.read_script(arg)
    if not isinstance(arg, str):
        raise ScriptError(f"a script must be a .mlx path or a bundled script name, got {type(arg).__name__}")
    if os.path.exists(arg) or os.sep in arg or "/" in arg:
        return mlx.read_script(arg)
    bundled = bundled_scripts()
    name = arg[:-4] if arg.endswith(".mlx") else arg
    if name in bundled:
        return mlx.read_script(bundled[name].read_bytes(), source=f"{name}.mlx")
    listing = ", ".join(bundled) or "(none)"
    if arg.endswith(".mlx"):
        raise ScriptError(f"script '{arg}': no such file, and no bundled script of that name "
                          f"(bundled scripts: {listing})")
    close = difflib.get_close_matches(name, list(bundled), n=3, cutoff=0.6)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise ScriptError(f"unknown bundled script '{arg}'.{hint} Bundled scripts: {listing} "
                      f"(or give the path of a .mlx file)")


# ---------------------------------------------------------------- planning
@dataclass
class _Step:
    step: mlx.ScriptStep
    where: str                       # "script 'x.mlx', filter 3 'Name'"
    spec: registry.FilterSpec | None = None       # ours
    values: dict[str, Any] = field(default_factory=dict)
    python_name: str | None = None   # built-in
    params: list[dict[str, str]] = field(default_factory=list)
    deferred: dict[str, float] = field(default_factory=dict)  # Param name -> percentage

    @property
    def ours(self) -> bool:
        return self.spec is not None


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _plan(script: mlx.Script, overrides: dict | None) -> list[_Step]:
    label = script.source
    unknown_builtin = [s.display_name for s in script.steps if not registry.has(s.display_name)]
    resolved = mlx.resolve_builtin_names(unknown_builtin) if unknown_builtin else {}
    plan: list[_Step] = []
    for s in script.steps:
        where = f"script '{label}', filter {s.position} '{s.display_name}'"
        if registry.has(s.display_name):
            plan.append(_plan_ours(s, where))
            continue
        py = resolved.get(s.display_name)
        if py is None:
            raise ScriptError(f"script '{label}', filter {s.position}: unknown filter "
                              f"'{s.display_name}'.{mlx._hint(s.display_name)}")
        known = mlx.builtin_parameter_names(py)
        if known is not None:
            for attrs in s.params:
                if mlx.python_param_name(attrs["name"]) not in known:
                    close = difflib.get_close_matches(attrs["name"].lower(), list(known), n=3, cutoff=0.5)
                    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
                    raise ParameterError(f"{where}: {py} has no parameter '{attrs['name']}'.{hint} "
                                         f"Its parameters are: {', '.join(known) or '(none)'}.")
        for attrs in s.params:
            _check_builtin_value(attrs, py, where)
        plan.append(_Step(s, where, python_name=py, params=[dict(a) for a in s.params]))
    if overrides:
        _apply_overrides(plan, overrides, label)
    for p in plan:
        if p.ours:
            try:
                p.values = p.spec.resolve(p.values)
            except ParameterError as exc:
                raise ParameterError(f"{p.where}: {exc}") from None
    return plan


def _plan_ours(s: mlx.ScriptStep, where: str) -> _Step:
    spec = registry.get(s.display_name)
    values: dict[str, Any] = {}
    for attrs in s.params:
        try:
            param = spec.param(attrs["name"])
            values[param.name] = param.from_mlx_attrs(spec.name, attrs)
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
    return _Step(s, where, spec=spec, values=values)


def _apply_overrides(plan: list[_Step], overrides: dict, label: str) -> None:
    if not isinstance(overrides, dict):
        raise ScriptError(f"script '{label}': overrides must be a dict mapping 'filter.param' to a value, "
                          f"got {type(overrides).__name__}")
    for key, value in overrides.items():
        if not isinstance(key, str) or "." not in key.strip(".") or key.endswith("."):
            raise ScriptError(f"script '{label}': override {key!r} must be written 'filter.param'")
        fname, pname = key.rsplit(".", 1)
        fname, pname = fname.strip(), pname.strip()
        where = f"script '{label}': override '{key}'"
        if registry.has(fname):
            spec = registry.get(fname)
            targets = [p for p in plan if p.ours and p.spec.name == spec.name]
        elif mlx.is_builtin_python_name(fname):
            targets = [p for p in plan if not p.ours and p.python_name == fname]
        else:
            targets = [p for p in plan if not p.ours and p.step.display_name == fname]
            if not targets:
                raise ScriptError(f"{where}: unknown filter '{fname}'.{mlx._hint(fname)}")
        if not targets:
            present = ", ".join(dict.fromkeys(p.spec.name if p.ours else p.python_name for p in plan))
            raise ScriptError(f"{where}: the script has no '{fname}' filter (its filters: {present or 'none'})")
        for p in targets:
            if p.ours:
                try:
                    param = p.spec.param(pname)
                    p.values[param.name] = (param.parse_text(p.spec.name, value) if isinstance(value, str)
                                            else param.validate(p.spec.name, value))
                except ParameterError as exc:
                    raise ParameterError(f"{where}: {exc}") from None
            else:
                _override_builtin(p, pname, value, where)


def _override_builtin(p: _Step, pname: str, value: Any, where: str) -> None:
    low = pname.lower()
    attrs = next((a for a in p.params if a["name"].lower() == low or mlx.python_param_name(a["name"]) == low),
                 None)
    if attrs is None:
        known = mlx.builtin_parameter_names(p.python_name)
        if known is not None and low not in known:
            close = difflib.get_close_matches(low, list(known), n=3, cutoff=0.5)
            hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise ParameterError(f"{where}: {p.python_name} has no parameter '{pname}'.{hint} "
                                 f"Its parameters are: {', '.join(known) or '(none)'}.")
        raise ScriptError(f"{where}: filter {p.step.position} '{p.step.display_name}' has no Param "
                          f"'{pname}' in the script to override (add the Param to the script)")
    text, perc = _builtin_value_text(attrs, value, p.python_name, where)
    attrs["value"] = text
    if perc is None:
        p.deferred.pop(attrs["name"], None)
    else:
        p.deferred[attrs["name"]] = perc


_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


def _builtin_value_text(attrs: dict[str, str], value: Any, python_name: str,
                        where: str) -> tuple[str, float | None]:
    """MeshLab ``value`` text for an override of a built-in Param; for a percentage of a
    RichAbsPerc also the percentage (converted when the step runs)."""
    kind = attrs.get("type", "")
    name = attrs["name"]

    def bad(allowed: str) -> ParameterError:
        shown = value.tolist() if isinstance(value, np.ndarray) else value
        return ParameterError(f"{where}: the '{name}' parameter of {python_name} must be {allowed}. "
                              f"Got {shown!r} instead.")

    def number(integer: bool = False) -> float:
        if isinstance(value, (bool, np.bool_)):
            raise bad("an int" if integer else "a float")
        if isinstance(value, numbers.Real):
            v = float(value)
        elif isinstance(value, str):
            try:
                v = float(value.strip())
            except ValueError:
                raise bad("an int" if integer else "a float") from None
        else:
            raise bad("an int" if integer else "a float")
        if not math.isfinite(v) or (integer and not v.is_integer()):
            raise bad("an int" if integer else "a finite float")
        return v

    if kind == "RichBool":
        if isinstance(value, (bool, np.bool_)):
            return ("true" if value else "false"), None
        if isinstance(value, str) and value.strip().lower() in _TRUE + _FALSE:
            return ("true" if value.strip().lower() in _TRUE else "false"), None
        raise bad("a bool")
    if kind in ("RichInt", "RichMesh"):
        return str(int(number(integer=True))), None
    if kind in ("RichFloat", "RichDynamicFloat"):
        v = number()
        if kind == "RichDynamicFloat":
            try:
                lo, hi = float(attrs["min"]), float(attrs["max"])
            except (KeyError, ValueError):
                lo, hi = -math.inf, math.inf
            if not lo <= v <= hi:
                raise bad(f"a float in the range [{lo:g}, {hi:g}]")
        return repr(v), None
    if kind == "RichAbsPerc":
        if isinstance(value, pymeshlab.PercentageValue):
            perc = float(value.value())
        elif isinstance(value, pymeshlab.PureValue):
            return repr(float(value.value())), None
        elif isinstance(value, str) and value.strip().endswith("%"):
            try:
                perc = float(value.strip()[:-1])
            except ValueError:
                raise bad("a length (a float, pymeshlab.PureValue, pymeshlab.PercentageValue or 'P%')") from None
        else:
            try:
                return repr(number()), None
            except ParameterError:
                raise bad("a length (a float, pymeshlab.PureValue, pymeshlab.PercentageValue or 'P%')") from None
        if not math.isfinite(perc) or perc < 0:
            raise bad("a percentage >= 0")
        return attrs.get("value", "0"), perc
    if kind == "RichEnum":
        try:
            card = int(attrs.get("enum_cardinality", "0"))
        except ValueError:
            card = 0
        choices = [attrs.get(f"enum_val{i}", "") for i in range(card)]
        allowed = "a str among {" + ", ".join(repr(c) for c in choices) + "} or its index"
        if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
            if 0 <= int(value) < card:
                return str(int(value)), None
            raise bad(allowed)
        if isinstance(value, str):
            t = value.strip()
            for i, c in enumerate(choices):
                if t == c:
                    return str(i), None
            for i, c in enumerate(choices):
                if t.lower() == c.lower():
                    return str(i), None
            if t.isdigit() and int(t) < card:
                return t, None
        raise bad(allowed)
    if kind in ("RichString", "RichOpenFile", "RichSaveFile", "RichFileOpen", "RichFileSave"):
        if isinstance(value, str):
            return value, None
        if isinstance(value, os.PathLike):
            return os.fspath(value), None
        raise bad("a str")
    raise ScriptError(f"{where}: overriding a {kind or 'untyped'} Param ('{name}') is not supported; "
                      f"edit the script instead")


_CHECKED_KINDS = ("RichBool", "RichInt", "RichMesh", "RichFloat", "RichDynamicFloat", "RichAbsPerc", "RichEnum")


def _check_builtin_value(attrs: dict[str, str], python_name: str, where: str) -> None:
    """A built-in Param's ``value`` must parse as its MeshLab type (pymeshlab would
    silently read a bad number as 0)."""
    if attrs.get("type") in _CHECKED_KINDS and "value" in attrs:
        _builtin_value_text(attrs, attrs["value"], python_name, where)


# ---------------------------------------------------------------- execution
@contextlib.contextmanager
def _filtered_stderr():
    """Drop pymeshlab's "Reading filter with name ..." chatter that ``load_filter_script``
    prints on the C-level stderr; anything else printed there is passed on."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", errors="replace")
            rest = [line for line in text.splitlines()
                    if line.strip() and line.strip() != "FilterScript"
                    and not line.startswith("Reading filter with name")]
            if rest:
                sys.stderr.write("\n".join(rest) + "\n")


def _history_snapshot(ms: pymeshlab.MeshSet, folder: str) -> str | None:
    fn = os.path.join(folder, "history.mlx")
    try:
        ms.save_filter_script(fn)
        script = mlx.read_script(fn)
    except (pymeshlab.PyMeshLabException, MeshfiltersError, OSError):
        return None
    return fn if script.steps else None


def _restore_history(ms: pymeshlab.MeshSet, snapshot: str | None) -> None:
    ms.clear_filter_script()
    if snapshot is not None:
        with _filtered_stderr():
            ms.load_filter_script(snapshot)


def _run_builtin(ms: pymeshlab.MeshSet, p: _Step, folder: str) -> dict:
    if ms.mesh_number() == 0 and not p.python_name.startswith("create_"):
        # pymeshlab's script runner segfaults on an empty MeshSet for most filters
        raise InputError(f"{p.where}: the MeshSet holds no mesh")
    params = [dict(a) for a in p.params]
    if p.deferred:
        diag = ms.current_mesh().bounding_box().diagonal()
        for attrs in params:
            if attrs["name"] in p.deferred:
                attrs["value"] = repr(p.deferred[attrs["name"]] / 100.0 * diag)
    fn = os.path.join(folder, f"step{p.step.position}.mlx")
    mlx.write_script([mlx.ScriptStep(p.step.display_name, params)], fn)
    try:
        with _filtered_stderr():
            ms.load_filter_script(fn)
        ms.apply_filter_script()
    except pymeshlab.PyMeshLabException as exc:
        raise ScriptError(f"{p.where}: {_one_line(exc)}") from None
    finally:
        ms.clear_filter_script()
    return {}


def _run_ours(ms: pymeshlab.MeshSet, spec: registry.FilterSpec, values: dict, where: str) -> dict:
    try:
        return spec(ms, **values)
    except MeshfiltersError as exc:
        raise type(exc)(f"{where}: {exc}") from exc
    except pymeshlab.PyMeshLabException as exc:
        raise ScriptError(f"{where}: {_one_line(exc)}") from exc


def _check_meshset(ms) -> None:
    if not isinstance(ms, pymeshlab.MeshSet):
        raise InputError(f"expected a pymeshlab.MeshSet, got {type(ms).__name__}")


def run_script(ms: pymeshlab.MeshSet, path_or_bundled_name, overrides: dict | None = None,
               progress: Progress | None = None) -> list[dict]:
    """Run a MeshLab filter script that may mix built-ins and our filters.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
        Changed in place.
    path_or_bundled_name : str or os.PathLike
        A .mlx path, or the name of a bundled script (``meshfilters/meshlab_scripts/NAME.mlx``;
        see :func:`bundled_scripts`).
    overrides : dict, optional
        ``{"filter.param": value}``.  ``filter`` is our python or display name, or a
        built-in python name (or its exact display name); ``param`` is the python name
        (for built-ins: MeshLab's Param name, case-insensitive).  ``value`` is typed, or a
        string parsed like the command line (``Param.parse_text``); for a built-in
        RichAbsPerc it may be a ``pymeshlab.PercentageValue`` / ``'5%'`` (of the current
        mesh's bounding-box diagonal when the step runs) or an absolute length.  It
        applies to every occurrence of that filter in the script.
    progress : callable, optional
        ``progress(stage_name, seconds)`` is called after each step with the step's
        display name and its duration.

    Returns
    -------
    list of dict
        One per step: our filters' result dicts; ``{}`` for built-ins (pymeshlab's script
        runner returns nothing).

    Raises
    ------
    ScriptError
        Unreadable or unsafe script, unknown filter (before anything runs), override
        naming a filter that is not in the script, pymeshlab failing on a step.
    ParameterError
        Unknown parameter or invalid value (in the script or an override), before
        anything runs.
    InputError
        ``ms`` is not a MeshSet, or holds no mesh when a built-in must run.
    """
    _check_meshset(ms)
    script = load_script(path_or_bundled_name)
    plan = _plan(script, overrides)
    results: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="meshfilters-run-") as folder:
        snapshot = _history_snapshot(ms, folder)
        try:
            for p in plan:
                t0 = time.perf_counter()
                if p.ours:
                    res = _run_ours(ms, p.spec, p.values, p.where)
                else:
                    res = _run_builtin(ms, p, folder)
                results.append(res)
                if progress is not None:
                    progress(p.step.display_name, time.perf_counter() - t0)
        finally:
            _restore_history(ms, snapshot)
    return results


# ---------------------------------------------------------------- chains
def _chain_items(chain: Iterable) -> list[tuple[int, str, dict]]:
    items = []
    for pos, item in enumerate(chain, start=1):
        if isinstance(item, str):
            name, params = item, {}
        elif isinstance(item, (tuple, list)) and 1 <= len(item) <= 2 and isinstance(item[0], str):
            name = item[0]
            params = item[1] if len(item) == 2 and item[1] is not None else {}
            if not isinstance(params, dict):
                raise ScriptError(f"chain step {pos} '{name}': params must be a dict, got {type(params).__name__}")
        else:
            raise ScriptError(f"chain step {pos}: expected (filter_name, params_dict), got {item!r}")
        items.append((pos, name, dict(params)))
    return items


def _chain_hint(name: str) -> str:
    pool = list(registry.all_filters()) + sorted(mlx._filter_set())
    close = difflib.get_close_matches(name, pool, n=3, cutoff=0.6)
    if not close:
        close = mlx.suggest_filters(name)
    return f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""


def run_chain(ms: pymeshlab.MeshSet, chain: Iterable, progress: Progress | None = None) -> list[dict]:
    """Run a plain Python chain of filters.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
        Changed in place.
    chain : iterable of (str, dict)
        ``(filter_name, params)``: ours (python or display name) or a pymeshlab built-in
        python name (applied as ``ms.apply_filter(name, **params)``, so
        ``pymeshlab.PercentageValue`` etc. are passed through).
    progress : callable, optional
        ``progress(filter_name, seconds)`` after each step.

    Returns
    -------
    list of dict
        One per step: the filter's result dict (``{}`` when a built-in returns none).

    Raises
    ------
    UnknownFilterError
        A name is neither ours nor a built-in (checked for every step before any runs).
    ParameterError
        An invalid parameter of ours, or an unknown parameter name of a built-in
        (checked before any step runs).
    ScriptError
        pymeshlab fails on a built-in step.
    """
    _check_meshset(ms)
    plan = []
    for pos, name, params in _chain_items(chain):
        where = f"chain step {pos} '{name}'"
        if registry.has(name):
            spec = registry.get(name)
            try:
                values = spec.resolve(params)
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
            plan.append((where, name, spec, values))
        elif mlx.is_builtin_python_name(name):
            known = mlx.builtin_parameter_names(name)
            if known is not None:
                for key in params:
                    if key not in known:
                        close = difflib.get_close_matches(key, list(known), n=3, cutoff=0.5)
                        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
                        raise ParameterError(f"{where}: {name} has no parameter '{key}'.{hint} "
                                             f"Its parameters are: {', '.join(known) or '(none)'}.")
            plan.append((where, name, None, params))
        else:
            raise UnknownFilterError(f"chain step {pos}: unknown filter '{name}'.{_chain_hint(name)}")
    results = []
    for where, name, spec, values in plan:
        t0 = time.perf_counter()
        if spec is not None:
            res = _run_ours(ms, spec, values, where)
        else:
            try:
                res = ms.apply_filter(name, **values)
            except pymeshlab.PyMeshLabException as exc:
                raise ScriptError(f"{where}: {_one_line(exc)}") from None
            res = dict(res) if res else {}
        results.append(res)
        if progress is not None:
            progress(name, time.perf_counter() - t0)
    return results


def save_chain_as_script(chain: Iterable, path, probe_mesh=None) -> None:
    """Write a Python chain as a .mlx script (runnable with :func:`run_script`).

    Parameters
    ----------
    chain : iterable of (str, dict)
        As for :func:`run_chain`.
    path : str or os.PathLike
        Destination (written atomically).
    probe_mesh : pymeshlab.Mesh or MeshSet, optional
        Mesh on which built-ins are probed by :func:`meshfilters.mlx.builtin_step`
        (matters for percentages, which MeshLab stores as absolute lengths).

    Raises
    ------
    UnknownFilterError, ParameterError
        Unknown filter name or invalid parameters (nothing is written).
    """
    steps = []
    for pos, name, params in _chain_items(chain):
        where = f"chain step {pos} '{name}'"
        if registry.has(name):
            try:
                steps.append(mlx.our_step(name, params))
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
        elif mlx.is_builtin_python_name(name):
            try:
                steps.append(mlx.builtin_step(name, probe_mesh=probe_mesh, **params))
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
        else:
            raise UnknownFilterError(f"chain step {pos}: unknown filter '{name}'.{_chain_hint(name)}")
    mlx.write_script(steps, path)
