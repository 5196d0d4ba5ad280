"""MeshLab FilterScript (.mlx) files: safe reading, writing, and built-in filter names.

A MeshLab filter script is an XML file::

    <!DOCTYPE FilterScript>
    <FilterScript>
     <filter name="Remove Duplicate Vertices"/>
     <filter name="Conditional Vertex Selection">
      <Param name="condSelect" value="x &gt; 0" type="RichString" .../>
     </filter>
     <filter name="Relief: Per Vertex Planarity">
      <Param name="rings" value="2" type="RichInt" .../>
     </filter>
    </FilterScript>

``filter@name`` is a *display* name: MeshLab's for its built-in filters
(:func:`builtin_python_name` maps it to pymeshlab's python name) or ours
(``registry.has(display_name)``).

Recognising built-in display names
----------------------------------
pymeshlab offers no table from display names to python names, so it is built here:

1. *The rule.*  The display name is lower-cased, space, ``/`` and ``-`` become ``_``,
   the characters ``().,'":+`` are removed, and the result is mapped through
   pymeshlab's ``keys.txt`` (old name -> new name).  Checked by applying every one of
   the 281 built-ins of pymeshlab 2025.7 to a small sphere and reading the display
   names that ``save_filter_script`` writes: for the 201 filters that ran, the rule
   gives the right python name for 189 and never the name of a *different* filter.
   It misses 12: nine whose python name is no ``keys.txt`` target (``Alpha Wrap``,
   ``Cubic stylization``, ``Per Face Normal Function``, ... and ``Re-Orient all faces
   coherently``, which ``keys.txt`` maps to the misspelt
   ``meshing_re_orient_faces_coherentely``), and three whose display name changed
   after ``keys.txt`` was written (``Compute Ambient occlusion``, ``Compute
   Shape-Diameter Function``, ``Compute Obscurance``).
2. *The probe.*  The rule is also many-to-one (it ignores case and punctuation, but
   pymeshlab's script runner looks filters up by their exact display name).  So the
   exact display name of a built-in is learned by applying it, with its defaults, to
   a throwaway mesh in a separate process (crash-isolated: one fork per filter, 5 s
   limit; filters that save, export or upload are never applied) and reading what
   ``save_filter_script`` writes.  A display name the rule resolves is accepted only
   if it is that filter's exact display name.  For one it does not resolve, the
   probed filters are the built-ins that are no ``keys.txt`` target and the 8
   built-ins most similar to it (difflib); this finds all 12 exceptions above.
   Results (display name and pymeshlab's parameter names) are cached in memory and
   in ``$MESHFILTERS_CACHE_DIR`` (default ``~/.cache/meshfilters``; empty disables
   the file), keyed by pymeshlab version.  A built-in that cannot run on the
   throwaway mesh (needs a texture, a second mesh, a GPU, ...) has no known exact
   display name: the rule alone decides for it.  A cold probe costs about 0.3-1 s,
   once per filter.

Parsing is done with :mod:`defusedxml`: entity declarations (billion-laughs bombs,
external entities) are refused, files over 10 MB are refused, and MeshLab's own
``<!DOCTYPE FilterScript>`` is accepted.
"""
from __future__ import annotations

import difflib
import json
import keyword
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import defusedxml
import defusedxml.ElementTree as DET
import pymeshlab

from . import registry
from .atomic import atomic_path
from .errors import ParameterError, ScriptError, UnknownFilterError

__all__ = [
    "MAX_SCRIPT_BYTES", "ScriptStep", "Script", "read_script", "write_script", "script_text",
    "builtin_python_name", "builtin_display_name", "builtin_parameter_names", "python_param_name",
    "is_builtin_python_name", "resolve_builtin_names", "suggest_filters", "our_step",
    "our_step_to_xml", "builtin_step", "step_to_xml",
]

MAX_SCRIPT_BYTES = 10 * 1024 * 1024

_DOCTYPE = "<!DOCTYPE FilterScript>"


# ---------------------------------------------------------------- data classes
@dataclass
class ScriptStep:
    """One ``<filter>`` of a script.

    Parameters
    ----------
    display_name : str
        ``filter@name``: MeshLab's display name of a built-in, or our display name.
    params : list of dict of str to str
        The raw attributes of each ``<Param>`` child, in document order.
    position : int
        1-based index of the filter in its script (0 when not read from a script).
    """

    display_name: str
    params: list[dict[str, str]] = field(default_factory=list)
    position: int = 0

    def param_attrs(self, name: str) -> dict[str, str] | None:
        """The attributes of the Param called ``name`` (exact), or None."""
        for attrs in self.params:
            if attrs.get("name") == name:
                return attrs
        return None


@dataclass
class Script:
    """A parsed filter script.

    Parameters
    ----------
    steps : list of ScriptStep
        The filters, in order.
    source : str
        What the script was read from (a path, a bundled name, or ``'<string>'``);
        used in every error message.
    """

    steps: list[ScriptStep]
    source: str

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self):
        return iter(self.steps)


# ---------------------------------------------------------------- reading
def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def read_script(path_or_text, *, source: str | None = None) -> Script:
    """Parse a MeshLab filter script safely.

    Parameters
    ----------
    path_or_text : str, os.PathLike or bytes
        A path to a .mlx file, or the XML itself (a str starting with ``'<'``, or bytes).
    source : str, optional
        Name used for the script in error messages (default: the path, or ``'<string>'``).

    Returns
    -------
    Script

    Raises
    ------
    ScriptError
        Missing or unreadable file, file over 10 MB, malformed XML (with line and
        column), entity declarations, wrong root element, or a child that is not a
        ``<filter name="...">`` holding ``<Param name="...">`` elements.
    """
    if isinstance(path_or_text, (bytes, bytearray)):
        data: bytes | str = bytes(path_or_text)
        label = source or "<string>"
    elif isinstance(path_or_text, str) and path_or_text.lstrip().startswith("<"):
        data = path_or_text
        label = source or "<string>"
    else:
        try:
            path = os.fspath(path_or_text)
        except TypeError:
            raise ScriptError(
                f"a script must be a path or XML text, got {type(path_or_text).__name__}") from None
        label = source or str(path)
        if not os.path.exists(path):
            raise ScriptError(f"script '{label}': no such file")
        if os.path.isdir(path):
            raise ScriptError(f"script '{label}': is a directory, not a .mlx file")
        size = os.path.getsize(path)
        if size > MAX_SCRIPT_BYTES:
            raise ScriptError(f"script '{label}': refused: the file is {size} bytes, "
                              f"over the {MAX_SCRIPT_BYTES // (1024 * 1024)} MB limit for filter scripts")
        try:
            with open(path, "rb") as fh:
                data = fh.read(MAX_SCRIPT_BYTES + 1)
        except OSError as exc:
            raise ScriptError(f"script '{label}': cannot be read: {_one_line(exc.strerror or exc)}") from None
    size = len(data.encode("utf-8")) if isinstance(data, str) else len(data)
    if size > MAX_SCRIPT_BYTES:
        raise ScriptError(f"script '{label}': refused: the script is over the "
                          f"{MAX_SCRIPT_BYTES // (1024 * 1024)} MB limit for filter scripts")
    root = _parse_xml(data, label)
    return Script(_steps_from_root(root, label), label)


def _parse_xml(data: bytes | str, label: str) -> ET.Element:
    try:
        return DET.fromstring(data, forbid_dtd=False, forbid_entities=True, forbid_external=True)
    except defusedxml.EntitiesForbidden as exc:
        where = f" pointing to '{exc.sysid}'" if getattr(exc, "sysid", None) else ""
        raise ScriptError(f"script '{label}': refused: the XML declares entities (entity "
                          f"'{exc.name}'{where}); MeshLab filter scripts never do") from None
    except defusedxml.ExternalReferenceForbidden as exc:
        raise ScriptError(f"script '{label}': refused: the XML references an external resource "
                          f"'{exc.sysid}'") from None
    except defusedxml.DefusedXmlException as exc:  # any other refusal by defusedxml
        raise ScriptError(f"script '{label}': refused: {_one_line(exc)}") from None
    except ET.ParseError as exc:
        line, col = getattr(exc, "position", (None, None))
        msg = _one_line(exc)
        if line is not None and "line" not in msg:
            msg += f": line {line}, column {col}"
        raise ScriptError(f"script '{label}': malformed XML: {msg}") from None


def _steps_from_root(root: ET.Element, label: str) -> list[ScriptStep]:
    if root.tag != "FilterScript":
        raise ScriptError(f"script '{label}': the root element is <{root.tag}>, expected <FilterScript>")
    steps = []
    for pos, elem in enumerate(root, start=1):
        if elem.tag == "xmlfilter":
            raise ScriptError(f"script '{label}', filter {pos}: <xmlfilter> (the MeshLab 1.3 format) is not "
                              f"supported; re-save the script with a current MeshLab")
        if elem.tag != "filter":
            raise ScriptError(f"script '{label}', filter {pos}: unexpected element <{elem.tag}>, "
                              f"expected <filter name=\"...\">")
        name = elem.get("name")
        if not name or not name.strip():
            raise ScriptError(f"script '{label}', filter {pos}: <filter> has no name attribute")
        params: list[dict[str, str]] = []
        seen: set[str] = set()
        for p in elem:
            if p.tag != "Param":
                raise ScriptError(f"script '{label}', filter {pos} '{name}': unexpected element <{p.tag}>, "
                                  f"expected <Param>")
            attrs = dict(p.attrib)
            pname = attrs.get("name")
            if not pname:
                raise ScriptError(f"script '{label}', filter {pos} '{name}': a <Param> has no name attribute")
            if pname in seen:
                raise ScriptError(f"script '{label}', filter {pos} '{name}': Param '{pname}' is given twice")
            seen.add(pname)
            params.append(attrs)
        steps.append(ScriptStep(name, params, pos))
    return steps


# ---------------------------------------------------------------- writing
def step_to_xml(step: ScriptStep) -> ET.Element:
    """The ``<filter>`` element of ``step`` (its Param attributes unchanged)."""
    elem = ET.Element("filter", {"name": step.display_name})
    for attrs in step.params:
        ET.SubElement(elem, "Param", {str(k): str(v) for k, v in attrs.items()})
    return elem


def our_step(name: str, values: dict[str, Any] | None = None) -> ScriptStep:
    """A :class:`ScriptStep` for our filter ``name`` (python or display name).

    Missing values take their defaults; every value is validated.
    """
    spec = registry.get(name)
    resolved = spec.resolve(dict(values or {}))
    return ScriptStep(spec.display_name, [p.to_mlx_attrs(resolved[p.name]) for p in spec.params])


def our_step_to_xml(spec: registry.FilterSpec, values: dict[str, Any] | None = None) -> ET.Element:
    """The ``<filter>`` element for our filter ``spec`` with ``values``.

    Parameters
    ----------
    spec : FilterSpec
        Our filter (``registry.get(name)``).
    values : dict, optional
        Parameter values (python names); missing ones take their defaults.

    Returns
    -------
    xml.etree.ElementTree.Element
        ``<filter name="DISPLAY NAME">`` with one ``<Param>`` per declared parameter,
        written by :meth:`Param.to_mlx_attrs`.
    """
    resolved = spec.resolve(dict(values or {}))
    elem = ET.Element("filter", {"name": spec.display_name})
    for p in spec.params:
        ET.SubElement(elem, "Param", p.to_mlx_attrs(resolved[p.name]))
    return elem


def _steps_to_root(steps: Iterable) -> ET.Element:
    root = ET.Element("FilterScript")
    for pos, item in enumerate(steps, start=1):
        if isinstance(item, ScriptStep):
            root.append(step_to_xml(item))
        elif isinstance(item, ET.Element) and item.tag == "filter":
            root.append(item)
        elif isinstance(item, (tuple, list)) and 1 <= len(item) <= 2 and isinstance(item[0], str):
            name = item[0]
            values = dict(item[1]) if len(item) == 2 and item[1] is not None else {}
            if registry.has(name):
                try:
                    root.append(our_step_to_xml(registry.get(name), values))
                except ParameterError as exc:
                    raise ParameterError(f"step {pos} '{name}': {exc}") from None
            elif is_builtin_python_name(name):
                root.append(step_to_xml(builtin_step(name, **values)))
            else:
                raise UnknownFilterError(f"step {pos}: unknown filter '{name}'.{_hint(name)}")
        else:
            raise ScriptError(f"step {pos}: expected a ScriptStep or a (filter_name, params) tuple, "
                              f"got {type(item).__name__}")
    return root


def script_text(steps: Iterable) -> str:
    """The .mlx text of ``steps`` (see :func:`write_script`)."""
    root = _steps_to_root(steps)
    ET.indent(root, space=" ")
    return _DOCTYPE + "\n" + ET.tostring(root, encoding="unicode") + "\n"


def write_script(steps: Iterable, path) -> None:
    """Write a MeshLab filter script.

    Parameters
    ----------
    steps : iterable
        Each item is a :class:`ScriptStep` (written as is), a ``<filter>`` Element, or a
        ``(filter_name, params_dict)`` tuple: ``filter_name`` is ours (python or
        display name; written with :func:`our_step_to_xml`) or a pymeshlab built-in
        python name (written with :func:`builtin_step`, so with MeshLab's own Params;
        see its caveat on absolute/percentage values).
    path : str or os.PathLike
        Destination; written atomically (temporary file in the same folder, then
        ``os.replace``).

    Notes
    -----
    The file starts with ``<!DOCTYPE FilterScript>`` and uses one-space indentation,
    as MeshLab writes it.  A script holding our filters runs with
    :func:`meshfilters.run_script`, not in the MeshLab GUI.
    """
    text = script_text(steps)
    with atomic_path(path, suffix=".tmp") as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


# ---------------------------------------------------------------- built-in names
_FILTERS: frozenset[str] | None = None
_KEYS: dict[str, str] | None = None


def _filter_set() -> frozenset[str]:
    global _FILTERS
    if _FILTERS is None:
        _FILTERS = frozenset(pymeshlab.filter_list())
    return _FILTERS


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


def _rule_name(display_name: str) -> str:
    s = display_name.lower()
    for ch in " /-":
        s = s.replace(ch, "_")
    for ch in "().,'\":+":
        s = s.replace(ch, "")
    return s


def _rule_python_name(display_name: str) -> str:
    s = _rule_name(display_name)
    return _keys().get(s, s)


def is_builtin_python_name(name: str) -> bool:
    """True if ``name`` is in ``pymeshlab.filter_list()``."""
    return name in _filter_set()


def python_param_name(meshlab_name: str) -> str:
    """pymeshlab's python name of a MeshLab Param: lower case, ``_`` appended to a
    Python keyword (``lambda`` -> ``lambda_``, as for Taubin Smooth)."""
    s = meshlab_name.lower()
    return s + "_" if keyword.iskeyword(s) else s


# probe records: python name -> {"display": str | None, "params": [str] | None}
_PROBED: dict[str, dict[str, Any]] = {}
_UNSAVED: set[str] = set()  # probed in a probe run that failed: not written to the cache file
_CACHE_LOADED = False
_SPECIALS_PROBED = False
_PROBE_TIMEOUT = 5.0  # seconds per filter
_NO_PROBE_WORDS = ("sketchfab", "nxs_", "save_", "load_", "export", "snapshot")

_PROBE_PROGRAM = r'''
import json, os, select, signal, sys, tempfile
import xml.etree.ElementTree as ET
import pymeshlab

names = json.loads(sys.stdin.read())
timeout = float(sys.argv[1])
no_apply = tuple(json.loads(sys.argv[2]))
work = tempfile.mkdtemp(prefix="meshfilters-probe-")
os.chdir(work)

def setup(name):
    ms = pymeshlab.MeshSet()
    if "parametrization" in name or "texcoord" in name:
        ms.create_grid(numvertx=6, numverty=6)
    else:
        ms.create_sphere(subdiv=2)
    ms.compute_scalar_by_function_per_vertex(q="x")
    ms.compute_color_by_function_per_vertex()
    ms.compute_selection_by_condition_per_vertex(condselect="x > 0")
    ms.compute_selection_transfer_vertex_to_face()
    ms.clear_filter_script()
    return ms

def probe(name):
    rec = {"display": None, "params": None}
    ms = setup(name)
    try:
        rec["params"] = sorted(ms.filter_parameter_values(name))
    except Exception:
        pass
    if any(w in name for w in no_apply):
        return rec
    ms.clear_filter_script()
    try:
        ms.apply_filter(name)
    except Exception:
        return rec
    fn = os.path.join(work, "probe.mlx")
    ms.save_filter_script(fn)
    got = [f.get("name") for f in ET.parse(fn).getroot()]
    if len(got) == 1:
        rec["display"] = got[0]
    return rec

out = {}
for name in names:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
            data = json.dumps(probe(name)).encode()
        except BaseException:
            data = b"null"
        os.write(w, data)
        os._exit(0)
    os.close(w)
    chunks = []
    while True:
        ready, _, _ = select.select([r], [], [], timeout)
        if not ready:
            os.kill(pid, signal.SIGKILL)
            break
        chunk = os.read(r, 65536)
        if not chunk:
            break
        chunks.append(chunk)
    os.close(r)
    os.waitpid(pid, 0)
    try:
        rec = json.loads(b"".join(chunks).decode()) if chunks else None
    except ValueError:
        rec = None
    out[name] = rec if isinstance(rec, dict) else {"display": None, "params": None}
sys.stdout.write("\nMESHFILTERS_PROBE " + json.dumps(out) + "\n")
'''


def _pymeshlab_version() -> str:
    try:
        from importlib.metadata import version

        return version("pymeshlab")
    except Exception:  # pragma: no cover - metadata missing
        return "unknown"


def _cache_file() -> Path | None:
    base = os.environ.get("MESHFILTERS_CACHE_DIR")
    if base is None:
        xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "meshfilters")
    if not base:
        return None
    safe = "".join(c if c.isalnum() or c in ".-_" else "_" for c in _pymeshlab_version())
    return Path(base) / f"builtin-filters-pymeshlab-{safe}-{len(_filter_set())}.json"


def _load_cache() -> None:
    global _CACHE_LOADED, _SPECIALS_PROBED
    if _CACHE_LOADED:
        return
    _CACHE_LOADED = True
    path = _cache_file()
    if path is None or not path.is_file():
        return
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    recs = data.get("filters", {}) if isinstance(data, dict) else {}
    for name, rec in recs.items():
        if name in _filter_set() and isinstance(rec, dict) and name not in _PROBED:
            _PROBED[name] = {"display": rec.get("display"), "params": rec.get("params")}
    _SPECIALS_PROBED = bool(data.get("specials_probed")) if isinstance(data, dict) else False


def _save_cache() -> None:
    path = _cache_file()
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".cache-", dir=str(path.parent))
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            done = _SPECIALS_PROBED and not (_UNSAVED & _specials())
            json.dump({"pymeshlab": _pymeshlab_version(), "specials_probed": done,
                       "filters": {k: v for k, v in _PROBED.items() if k not in _UNSAVED}},
                      fh, indent=0, sort_keys=True)
        os.replace(tmp, path)
    except OSError:
        pass  # the cache is an optimisation only


def _probe(python_names: Iterable[str]) -> None:
    """Probe (once) the exact display name and parameter names of built-ins."""
    _load_cache()
    todo = sorted({n for n in python_names if n in _filter_set() and n not in _PROBED})
    if not todo:
        return
    results: dict[str, Any] = {}
    for _attempt in range(2):  # a probe process can fail under load: try twice
        if results or not hasattr(os, "fork"):
            break
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _PROBE_PROGRAM, str(_PROBE_TIMEOUT), json.dumps(list(_NO_PROBE_WORDS))],
                input=json.dumps(todo), capture_output=True, text=True,
                timeout=30 + (_PROBE_TIMEOUT + 1) * len(todo))
            for line in proc.stdout.splitlines():
                if line.startswith("MESHFILTERS_PROBE "):
                    results = json.loads(line[len("MESHFILTERS_PROBE "):])
        except (OSError, subprocess.SubprocessError, ValueError):
            results = {}
    if not results and len(todo) > 1:
        # one filter can take the whole probe process down: probe them one by one
        for n in todo:
            _probe([n])
        return
    if not results:
        # the probe process itself failed: remember it for this session only
        for n in todo:
            _PROBED[n] = {"display": None, "params": None}
            _UNSAVED.add(n)
        return
    for n in todo:
        rec = results.get(n)
        _PROBED[n] = rec if isinstance(rec, dict) else {"display": None, "params": None}
    _save_cache()


def _probe_specials() -> None:
    """Probe the built-ins whose python name the rule cannot produce (not a keys.txt target)."""
    global _SPECIALS_PROBED
    _load_cache()
    if _SPECIALS_PROBED:
        return
    _SPECIALS_PROBED = True
    _probe(_specials())
    _save_cache()


def _specials() -> set[str]:
    return set(_filter_set() - set(_keys().values()))


def _learn(python_name: str, display_name: str) -> None:
    """Record a display name seen in pymeshlab's own output (builtin_step).

    Only a complete record (display and parameter names) goes into _PROBED: a
    display-only entry there would stop the parameter probe from ever running
    for that filter, and unknown built-in Params would then pass unchecked.
    """
    rec = _PROBED.get(python_name)
    if rec is not None and rec.get("params") is not None:
        rec["display"] = display_name
        return
    _probe([python_name])
    rec = _PROBED.get(python_name)
    if rec is None or rec.get("params") is None:
        _PROBED[python_name] = {"display": display_name, "params": None}
        _UNSAVED.add(python_name)
    else:
        rec["display"] = display_name


def _exact_map() -> dict[str, str]:
    return {rec["display"]: name for name, rec in _PROBED.items() if rec.get("display")}


def _similar_builtins(name: str, n: int, cutoff: float) -> list[str]:
    """Python names of the built-ins whose python name or ``keys.txt`` old name is most
    similar to the rule form of ``name`` (best first)."""
    target = _rule_name(name)
    score: dict[str, float] = {}
    forms = [(py, py) for py in _filter_set()]
    forms += [(old, new) for old, new in _keys().items() if new in _filter_set()]
    forms += [(_rule_name(rec["display"]), py) for py, rec in _PROBED.items() if rec.get("display")]
    matcher = difflib.SequenceMatcher()
    matcher.set_seq2(target)
    for form, py in forms:
        matcher.set_seq1(form)
        if matcher.real_quick_ratio() < cutoff or matcher.quick_ratio() < cutoff:
            continue
        r = matcher.ratio()
        if r >= cutoff and r > score.get(py, 0.0):
            score[py] = r
    return sorted(score, key=lambda py: (-score[py], py))[:n]


def resolve_builtin_names(display_names: Iterable[str]) -> dict[str, str | None]:
    """Batch version of :func:`builtin_python_name` (one probe run for all the names)."""
    names = list(dict.fromkeys(display_names))
    _load_cache()
    exact = _exact_map()
    cands = {d: _rule_python_name(d) for d in names if d not in exact}
    _probe(c for c in cands.values() if c in _filter_set())
    out: dict[str, str | None] = {}
    for d in names:
        if d in exact:
            out[d] = exact[d]
            continue
        cand = cands[d]
        canonical = _PROBED.get(cand, {}).get("display") if cand in _filter_set() else None
        # the rule ignores case and punctuation, pymeshlab's script runner does not
        out[d] = cand if cand in _filter_set() and canonical in (None, d) else None
    unresolved = [d for d in names if out[d] is None]
    if unresolved:
        # display names the rule does not reach: built-ins that are not keys.txt
        # targets, and the built-ins most similar to each name
        _probe_specials()
        similar: set[str] = set()
        for d in unresolved:
            similar.update(_similar_builtins(d, n=8, cutoff=0.55))
        _probe(similar)
        exact = _exact_map()
        for d in unresolved:
            out[d] = exact.get(d)
    return out


def builtin_python_name(display_name: str) -> str | None:
    """pymeshlab's python name of the MeshLab filter whose display name is ``display_name``.

    Parameters
    ----------
    display_name : str
        As written in ``filter@name`` (e.g. ``'Remove Isolated pieces (wrt Diameter)'``).

    Returns
    -------
    str or None
        e.g. ``'meshing_remove_connected_component_by_diameter'``; None if no
        built-in has that exact display name (see the module notes for how it is found).
    """
    return resolve_builtin_names([display_name])[display_name]


def builtin_display_name(python_name: str) -> str | None:
    """MeshLab's exact display name of the built-in ``python_name``, or None if it
    cannot be learned (the filter cannot run on a throwaway mesh)."""
    if python_name not in _filter_set():
        return None
    _probe([python_name])
    return _PROBED.get(python_name, {}).get("display")


def builtin_parameter_names(python_name: str) -> tuple[str, ...] | None:
    """pymeshlab's python parameter names of the built-in, or None if unknown."""
    if python_name not in _filter_set():
        return None
    _probe([python_name])
    params = _PROBED.get(python_name, {}).get("params")
    return tuple(params) if params is not None else None


def suggest_filters(name: str, n: int = 3) -> list[str]:
    """Up to ``n`` filter names close to ``name``: our display names, and built-ins by
    their exact display name when it can be learned (else by their python name)."""
    target = _rule_name(name)
    ours: dict[str, str] = {}
    for spec in registry.all_filters().values():
        ours.setdefault(_rule_name(spec.display_name), spec.display_name)
        ours.setdefault(spec.name, spec.display_name)
    scored: list[tuple[float, str, str]] = []
    for key in difflib.get_close_matches(target, list(ours), n=n, cutoff=0.6):
        scored.append((difflib.SequenceMatcher(None, target, key).ratio(), "ours", ours[key]))
    builtins = _similar_builtins(name, n=n, cutoff=0.6)
    _probe(builtins)
    for py in builtins:
        forms = [py] + [old for old, new in _keys().items() if new == py]
        disp = _PROBED.get(py, {}).get("display")
        if disp:
            forms.append(_rule_name(disp))
        r = max(difflib.SequenceMatcher(None, target, f).ratio() for f in forms)
        scored.append((r, "builtin", disp or py))
    out: list[str] = []
    for _, _, shown in sorted(scored, key=lambda t: -t[0]):
        if shown not in out and shown != name:
            out.append(shown)
    return out[:n]


def _hint(name: str) -> str:
    close = suggest_filters(name)
    return f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""


# ---------------------------------------------------------------- built-in steps
def _probe_meshset(probe_mesh) -> pymeshlab.MeshSet:
    ms = pymeshlab.MeshSet()
    if probe_mesh is None:
        # a unit sphere with vertex quality (= x) and vertex colour, so that filters
        # needing those can be probed too
        ms.create_sphere(subdiv=3)
        ms.compute_scalar_by_function_per_vertex(q="x")
        ms.compute_color_by_function_per_vertex()
        return ms
    src = probe_mesh.current_mesh() if isinstance(probe_mesh, pymeshlab.MeshSet) else probe_mesh
    if not isinstance(src, pymeshlab.Mesh):
        raise ParameterError(f"probe_mesh must be a pymeshlab Mesh or MeshSet, got {type(probe_mesh).__name__}")
    # a fresh copy of the geometry only: custom attributes copied across MeshSets are
    # a known source of pymeshlab crashes
    kwargs: dict[str, Any] = {"vertex_matrix": src.vertex_matrix(), "face_matrix": src.face_matrix()}
    if src.has_vertex_scalar():
        kwargs["v_scalar_array"] = src.vertex_scalar_array()
    if src.has_vertex_color():
        kwargs["v_color_matrix"] = src.vertex_color_matrix()
    ms.add_mesh(pymeshlab.Mesh(**kwargs), "probe")
    return ms


def builtin_step(python_name: str, probe_mesh=None, **params) -> ScriptStep:
    """A script step for a pymeshlab built-in, with MeshLab's own display name and Params.

    The built-in is applied with ``params`` to a throwaway mesh and the step is read
    from what ``save_filter_script`` writes, so every Param has MeshLab's exact name,
    type (RichAbsPerc, RichEnum, ...) and attributes.

    Parameters
    ----------
    python_name : str
        pymeshlab python name, e.g. ``'meshing_remove_connected_component_by_diameter'``.
    probe_mesh : pymeshlab.Mesh or pymeshlab.MeshSet, optional
        Mesh to probe on (its current mesh for a MeshSet; it is copied, never changed).
        Default: a pymeshlab sphere of radius 1 (bounding-box diagonal 3.4641) with
        vertex quality (its x coordinate) and vertex colour.
    **params
        The built-in's parameters, as for pymeshlab (e.g.
        ``mincomponentdiag=pymeshlab.PercentageValue(5)``).

    Returns
    -------
    ScriptStep

    Notes
    -----
    MeshLab scripts store a RichAbsPerc value (a length) as an *absolute* value.  A
    ``pymeshlab.PercentageValue`` is therefore turned into an absolute length **of the
    probe mesh** (5 % of the default sphere is 0.173205) and stays that length on any
    mesh the script later runs on; pass the real mesh as ``probe_mesh``, or a
    ``pymeshlab.PureValue``, to get the length you mean.  Defaults that pymeshlab
    computes from the mesh (quality ranges, ...) are likewise those of the probe mesh:
    pass such parameters explicitly.  Numbers are written with MeshLab's 6
    significant digits.

    Raises
    ------
    UnknownFilterError
        ``python_name`` is not a pymeshlab built-in.
    ParameterError
        pymeshlab refuses the parameters (or the filter cannot run on the probe mesh).
    """
    if python_name not in _filter_set():
        raise UnknownFilterError(f"'{python_name}' is not a pymeshlab built-in filter.{_hint(python_name)}")
    ms = _probe_meshset(probe_mesh)
    ms.clear_filter_script()
    try:
        ms.apply_filter(python_name, **params)
    except pymeshlab.PyMeshLabException as exc:
        raise ParameterError(f"builtin_step {python_name}: pymeshlab refused it on the probe mesh: "
                             f"{_one_line(exc)}") from None
    with tempfile.TemporaryDirectory(prefix="meshfilters-step-") as tmp:
        fn = os.path.join(tmp, "step.mlx")
        ms.save_filter_script(fn)
        script = read_script(fn, source=f"<{python_name}>")
    if len(script.steps) != 1:
        raise ScriptError(f"builtin_step {python_name}: pymeshlab wrote {len(script.steps)} filters for it, "
                          f"expected 1 (it cannot be written to a script)")
    step = script.steps[0]
    _learn(python_name, step.display_name)
    return ScriptStep(step.display_name, step.params, 0)

