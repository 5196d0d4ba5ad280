"""Running filter scripts (.mlx) and plain Python chains on a pymeshlab MeshSet.

A script may mix MeshLab built-ins and our filters, so it cannot be handed to
pymeshlab whole (pymeshlab fails at the first filter it does not know, after
running the ones before it).  :func:`run_script` therefore

1. reads the script safely (:func:`meshfilters.mlx.read_script`);
2. checks **everything before running anything** (:func:`_plan`): every filter is
   a built-in (exact MeshLab display name) or ours (:func:`meshfilters.mlx.resolve_filter`);
   our Params are parsed and validated; built-in Param names are checked against the
   catalogue of :mod:`meshfilters.builtins` and their values against their Rich type
   (:func:`meshfilters.params.mlx_param`); overrides are resolved and validated;
3. runs the steps in order: our filters in Python (``spec(ms, **values)``), each
   built-in as a one-filter temporary .mlx (its original Param XML, checked values
   written back in ``value``) through ``ms.load_filter_script`` +
   ``ms.apply_filter_script``.  One filter per temporary script (rather than one per
   run of consecutive built-ins) costs nothing measurable and lets every error and
   every progress report name the exact step.

pymeshlab's filter-script history is left as it was found: ``load_filter_script``
replaces it, so it is saved first and restored afterwards, and a temporary script is
never left loaded (a later ``ms.apply_filter_script()`` does not re-apply a step).
"""
from __future__ import annotations

import contextlib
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

from . import builtins, mlx, params, registry
from .errors import InputError, MeshfiltersError, ParameterError, ScriptError, did_you_mean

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
    raise ScriptError(f"unknown bundled script '{arg}'.{did_you_mean(name, bundled)} Bundled scripts: {listing} "
                      f"(or give the path of a .mlx file)")


# ---------------------------------------------------------------- planning
@dataclass
class _Step:
    """One step to run, checked: ours with validated ``values``; a built-in of a script
    with its Param attributes (``params``); a built-in of a chain with pymeshlab
    keyword arguments (``values``, ``params`` None)."""

    target: mlx.Target
    where: str                       # "script 'x.mlx', filter 3 'Name'" / "chain step 2 'name'"
    label: str                       # reported to progress: the script's display name, the chain's name
    position: int
    values: dict[str, Any] = field(default_factory=dict)
    params: list[dict[str, str]] | None = None
    deferred: dict[str, float] = field(default_factory=dict)  # Param name -> percentage of the diagonal

    def fail(self, exc: Exception, kind: type[MeshfiltersError] = ParameterError) -> MeshfiltersError:
        """``exc``'s message, prefixed with where this step was read."""
        return kind(f"{self.where}: {_one_line(exc)}")


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _plan(script: mlx.Script, overrides: dict | None) -> list[_Step]:
    """Every step of ``script`` with ``overrides`` applied, checked before anything runs."""
    plan = [_plan_script_step(s, script.source) for s in script.steps]
    if overrides:
        _apply_overrides(plan, overrides, script.source)
    for p in plan:
        if p.target.ours:
            try:
                p.values = p.target.spec.resolve(p.values)
            except ParameterError as exc:
                raise p.fail(exc) from None
    return plan


def _plan_script_step(s: mlx.ScriptStep, label: str) -> _Step:
    target = mlx.resolve_filter(s.display_name, f"script '{label}', filter {s.position}", by="display",
                                error=ScriptError)
    p = _Step(target, f"script '{label}', filter {s.position} '{s.display_name}'", s.display_name, s.position,
              params=None if target.ours else [dict(a) for a in s.params])
    for attrs in s.params:
        try:
            if target.ours:
                param = target.spec.param(attrs["name"])
                p.values[param.name] = param.from_mlx_attrs(target.python_name, attrs)
            else:
                _check_builtin_param(target.python_name, attrs["name"], builtins.python_param_name(attrs["name"]))
        except ParameterError as exc:
            raise p.fail(exc) from None
    for attrs in p.params or ():
        if "value" in attrs and params.mlx_param(attrs) is not None:
            _set_builtin_value(p, attrs, attrs["value"], p.where)
    return p


def _check_builtin_param(python_name: str, name: str, python: str) -> None:
    """``name`` (in pymeshlab's spelling ``python``) must be a parameter of the built-in,
    when its parameter names are known."""
    known = builtins.parameter_names(python_name)
    if known is not None and python not in known:
        raise registry.unknown_parameter(python_name, name, known, compared=name.lower())


def _set_builtin_value(p: _Step, attrs: dict[str, str], value: Any, where: str) -> None:
    """Write ``value`` (read at ``where``) into the built-in Param ``attrs`` of step ``p``
    as MeshLab text, checked against its Rich type (pymeshlab would silently read a bad
    number as 0)."""
    try:
        text, percentage = _builtin_value_text(attrs, value, p.target.python_name)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    attrs["value"] = text
    if percentage is None:
        p.deferred.pop(attrs["name"], None)
    else:
        p.deferred[attrs["name"]] = percentage


# a RichAbsPerc given as a percentage of the bounding-box diagonal
_PERCENTAGE = params.Param("percentage", "float", 0.0, "", low=0.0, high=math.inf, high_open=True,
                           allowed_words="a percentage >= 0")


def _builtin_value_text(attrs: dict[str, str], value: Any, python_name: str) -> tuple[str, float | None]:
    """MeshLab ``value`` text of ``value`` for the built-in Param ``attrs`` (declared by
    :func:`meshfilters.params.mlx_param`); for a percentage of a RichAbsPerc, the
    current value and the percentage (made a length of the mesh when the step runs)."""
    param = params.mlx_param(attrs)
    if attrs.get("type") == "RichAbsPerc":
        if isinstance(value, pymeshlab.PureValue):
            value = float(value.value())
        percentage = _percentage(value)
        if percentage is not None:
            return attrs.get("value", "0"), _PERCENTAGE.validate(python_name, percentage)
    if param.kind == "enum":
        value = _enum_choice(param, value)
    return param.to_mlx_value(param.check(python_name, value)), None


def _percentage(value: Any) -> Any:
    """The percentage of a ``pymeshlab.PercentageValue`` or ``'P%'`` (the text itself if
    P is no number), else None."""
    if isinstance(value, pymeshlab.PercentageValue):
        return float(value.value())
    if isinstance(value, str) and value.strip().endswith("%"):
        try:
            return float(value.strip()[:-1])
        except ValueError:
            return value
    return None


def _enum_choice(param: params.Param, value: Any) -> Any:
    """MeshLab enums also take the index of a choice, and a choice in any case."""
    if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
        return param.choices[int(value)] if 0 <= int(value) < len(param.choices) else value
    if isinstance(value, str) and value.strip() not in param.choices:
        return next((c for c in param.choices if c.lower() == value.strip().lower()), value)
    return value


def _apply_overrides(plan: list[_Step], overrides: dict, label: str) -> None:
    if not isinstance(overrides, dict):
        raise ScriptError(f"script '{label}': overrides must be a dict mapping 'filter.param' to a value, "
                          f"got {type(overrides).__name__}")
    for key, value in overrides.items():
        if not isinstance(key, str) or "." not in key.strip(".") or key.endswith("."):
            raise ScriptError(f"script '{label}': override {key!r} must be written 'filter.param'")
        fname, pname = (part.strip() for part in key.rsplit(".", 1))
        where = f"script '{label}': override '{key}'"
        target = mlx.resolve_filter(fname, where, by="any", error=ScriptError)
        steps = [p for p in plan if p.target.python_name == target.python_name]
        if not steps:
            present = ", ".join(dict.fromkeys(p.target.python_name for p in plan))
            raise ScriptError(f"{where}: the script has no '{fname}' filter (its filters: {present or 'none'})")
        for p in steps:
            _override(p, pname, value, where)


def _override(p: _Step, pname: str, value: Any, where: str) -> None:
    """Set ``pname`` of step ``p`` to ``value`` (an override named by ``where``)."""
    python = builtins.python_param_name(pname)
    try:
        if p.target.ours:
            param = p.target.spec.param(pname)
            p.values[param.name] = param.check(p.target.python_name, value)
            return
        _check_builtin_param(p.target.python_name, pname, python)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    attrs = next((a for a in p.params if builtins.python_param_name(a["name"]) == python), None)
    if attrs is None:
        raise ScriptError(f"{where}: filter {p.position} '{p.label}' has no Param '{pname}' in the script to "
                          f"override (add the Param to the script)")
    if params.mlx_param(attrs) is None:
        raise ScriptError(f"{where}: overriding a {attrs.get('type') or 'untyped'} Param ('{attrs['name']}') "
                          f"is not supported; edit the script instead")
    _set_builtin_value(p, attrs, value, where)


def _plan_chain(chain: Iterable) -> list[_Step]:
    """Every step of a Python chain, checked before anything runs."""
    plan = []
    for pos, item in enumerate(chain, start=1):
        name, values = mlx.chain_item(item, f"chain step {pos}")
        target = mlx.resolve_filter(name, f"chain step {pos}")
        p = _Step(target, f"chain step {pos} '{name}'", name, pos)
        try:
            if target.ours:
                p.values = target.spec.resolve(values)
            else:
                for key in values:
                    _check_builtin_param(target.python_name, key, key)
                p.values = values
        except ParameterError as exc:
            raise p.fail(exc) from None
        plan.append(p)
    return plan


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


def _run_step(ms: pymeshlab.MeshSet, p: _Step, folder: str) -> dict:
    """Run one checked step; its result dict (``{}`` when a built-in returns none)."""
    try:
        if p.target.ours:
            return p.target.spec(ms, **p.values)
        if p.params is None:  # a chain's built-in
            return dict(ms.apply_filter(p.target.python_name, **p.values) or {})
        return _run_builtin_script(ms, p, folder)
    except MeshfiltersError as exc:
        raise type(exc)(f"{p.where}: {exc}") from exc
    except pymeshlab.PyMeshLabException as exc:
        raise p.fail(exc, ScriptError) from None


def _run_builtin_script(ms: pymeshlab.MeshSet, p: _Step, folder: str) -> dict:
    """A script's built-in, as a one-filter temporary script (its Params as checked)."""
    if ms.mesh_number() == 0 and not p.target.python_name.startswith("create_"):
        # pymeshlab's script runner segfaults on an empty MeshSet for most filters
        raise InputError("the MeshSet holds no mesh")
    attrs_list = [dict(a) for a in p.params]
    if p.deferred:
        diag = ms.current_mesh().bounding_box().diagonal()
        for attrs in attrs_list:
            if attrs["name"] in p.deferred:
                attrs["value"] = repr(p.deferred[attrs["name"]] / 100.0 * diag)
    fn = os.path.join(folder, f"step{p.position}.mlx")
    mlx.write_script([mlx.ScriptStep(p.label, attrs_list)], fn)
    try:
        with _filtered_stderr():
            ms.load_filter_script(fn)
        ms.apply_filter_script()
    finally:
        ms.clear_filter_script()
    return {}


def _check_meshset(ms) -> None:
    if not isinstance(ms, pymeshlab.MeshSet):
        raise InputError(f"expected a pymeshlab.MeshSet, got {type(ms).__name__}")


def _execute(ms: pymeshlab.MeshSet, plan: list[_Step], progress: Progress | None,
             keep_history: bool) -> list[dict]:
    """Run a checked plan; with ``keep_history`` pymeshlab's filter-script history is
    left as it was found."""
    results: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="meshfilters-run-") as folder:
        snapshot = _history_snapshot(ms, folder) if keep_history else None
        try:
            for p in plan:
                t0 = time.perf_counter()
                results.append(_run_step(ms, p, folder))
                if progress is not None:
                    progress(p.label, time.perf_counter() - t0)
        finally:
            if keep_history:
                _restore_history(ms, snapshot)
    return results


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
    plan = _plan(load_script(path_or_bundled_name), overrides)
    return _execute(ms, plan, progress, keep_history=True)


# ---------------------------------------------------------------- chains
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
    return _execute(ms, _plan_chain(chain), progress, keep_history=False)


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
    mlx.write_script(mlx.chain_steps(chain, "chain step", probe_mesh), path)
