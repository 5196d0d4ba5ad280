"""MeshLab FilterScript (.mlx) files: safe reading and writing, and which filter a name means.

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

``filter@name`` is a *display* name: MeshLab's for its built-in filters or ours.

Which filter a name means
-------------------------
:func:`resolve_filter` is the one place that decides: our filter (python or display
name, :mod:`meshfilters.registry`), a MeshLab built-in (its python name in chains, its
exact display name in scripts; the catalogue of :mod:`meshfilters.builtins`), or an
error naming where the name was read, with close names as a hint.

Parsing is done with :mod:`defusedxml`: entity declarations (billion-laughs bombs,
external entities) are refused, files over 10 MB are refused, and MeshLab's own
``<!DOCTYPE FilterScript>`` is accepted.
"""
from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any, Iterable, Literal

import defusedxml
import defusedxml.ElementTree as DET
import pymeshlab

from . import builtins, registry
from .atomic import atomic_path
from .errors import MeshfiltersError, ParameterError, ScriptError, UnknownFilterError, did_you_mean

__all__ = [
    "MAX_SCRIPT_BYTES", "ScriptStep", "Script", "read_script", "write_script", "script_text",
    "Target", "resolve_filter", "filter_hint", "chain_item", "chain_steps", "filter_step", "our_step",
    "our_step_to_xml", "builtin_step", "builtin_display_name", "step_to_xml",
]

MAX_SCRIPT_BYTES = 10 * 1024 * 1024  # MeshLab's own scripts are a few kB; anything near this is not one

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


# ---------------------------------------------------------------- which filter a name means
@dataclass(frozen=True)
class Target:
    """The filter a name stands for: ours (``spec``) or a built-in (``spec`` is None)."""

    python_name: str
    spec: registry.FilterSpec | None = None

    @property
    def ours(self) -> bool:
        return self.spec is not None


def _name_pool(shown: Literal["python", "display"]) -> dict[str, str]:
    """Forms compared with a misspelt name (rule forms, python names, ``keys.txt`` old
    names) -> the name a hint shows: python names of built-ins for ``shown='python'``,
    their exact display names where known for ``shown='display'``."""
    pool: dict[str, str] = {}
    for spec in registry.all_filters().values():
        pool.setdefault(builtins.rule_name(spec.display_name), spec.display_name)
        pool.setdefault(spec.name, spec.name if shown == "python" else spec.display_name)
    for form, python, display in builtins.name_forms():
        pool.setdefault(form, python if shown == "python" else display or python)
    return pool


def filter_hint(name: str, shown: Literal["python", "display"] = "python") -> str:
    """``" Did you mean ...?"`` for a filter name that is neither ours nor a built-in."""
    pool = _name_pool(shown)
    return did_you_mean(builtins.rule_name(name), pool, show=pool)


def resolve_filter(name: str, where: str, *, by: Literal["python", "display", "any"] = "python",
                   error: type[MeshfiltersError] = UnknownFilterError) -> Target:
    """The filter ``name`` means, or ``error`` naming ``where`` and close names.

    Our filters go by python or display name.  A built-in goes by its python name when
    ``by='python'`` (chains: ``ms.apply_filter`` takes no other), by its exact MeshLab
    display name when ``by='display'`` (``filter@name``: pymeshlab's script runner
    takes no other), by either when ``by='any'`` (overrides).
    """
    if registry.has(name):
        spec = registry.get(name)
        return Target(spec.name, spec)
    python = name if by != "display" and builtins.is_builtin(name) else None
    if python is None and by != "python":
        python = builtins.python_name(name)
    if python is None:
        shown, note = ("display", builtins.catalogue_note()) if by == "display" else ("python", "")
        raise error(f"{where}: unknown filter '{name}'.{filter_hint(name, shown)}{note}")
    return Target(python)


def chain_item(item: Any, where: str) -> tuple[str, dict[str, Any]]:
    """``(name, params)`` of a chain item: ``'name'``, ``(name,)`` or ``(name, params)``."""
    if isinstance(item, str):
        return item, {}
    if not (isinstance(item, (tuple, list)) and 1 <= len(item) <= 2 and isinstance(item[0], str)):
        raise ScriptError(f"{where}: expected (filter_name, params_dict), got {item!r}")
    params = item[1] if len(item) == 2 and item[1] is not None else {}
    if not isinstance(params, dict):
        raise ScriptError(f"{where} '{item[0]}': params must be a dict, got {type(params).__name__}")
    return item[0], dict(params)


# ---------------------------------------------------------------- writing
def step_to_xml(step: ScriptStep) -> ET.Element:
    """The ``<filter>`` element of ``step`` (its Param attributes unchanged)."""
    elem = ET.Element("filter", {"name": step.display_name})
    for attrs in step.params:
        ET.SubElement(elem, "Param", {str(k): str(v) for k, v in attrs.items()})
    return elem


def our_step(name: str, values: dict[str, Any] | None = None) -> ScriptStep:
    """A :class:`ScriptStep` for our filter ``name`` (python or display name): one
    ``<Param>`` per declared parameter (:meth:`Param.to_mlx_attrs`); missing values
    take their defaults; every value is validated."""
    spec = registry.get(name)
    resolved = spec.resolve(dict(values or {}))
    return ScriptStep(spec.display_name, [p.to_mlx_attrs(resolved[p.name]) for p in spec.params])


def our_step_to_xml(spec: registry.FilterSpec, values: dict[str, Any] | None = None) -> ET.Element:
    """The ``<filter>`` element of :func:`our_step` for our filter ``spec``."""
    return step_to_xml(our_step(spec.name, values))


def filter_step(target: Target, values: dict[str, Any], probe_mesh=None) -> ScriptStep:
    """The script step of ``target`` with ``values``: :func:`our_step` for ours,
    :func:`builtin_step` (on ``probe_mesh``) for a built-in."""
    if target.ours:
        return our_step(target.python_name, values)
    return builtin_step(target.python_name, probe_mesh=probe_mesh, **values)


def chain_steps(chain: Iterable, what: str = "step", probe_mesh=None) -> list[ScriptStep]:
    """Script steps of a chain of ScriptSteps, ``<filter>`` Elements and ``(filter_name,
    params)`` tuples (see :func:`write_script`); ``what`` starts each error's ``where``
    (``'step 3'``).  Every filter name and value is checked."""
    steps = []
    for pos, item in enumerate(chain, start=1):
        if isinstance(item, ScriptStep):
            steps.append(item)
            continue
        if isinstance(item, ET.Element) and item.tag == "filter":
            steps.append(ScriptStep(item.get("name", ""), [dict(p.attrib) for p in item]))
            continue
        name, values = chain_item(item, f"{what} {pos}")
        target = resolve_filter(name, f"{what} {pos}")
        try:
            steps.append(filter_step(target, values, probe_mesh))
        except ParameterError as exc:
            raise ParameterError(f"{what} {pos} '{name}': {exc}") from None
    return steps


#: The comment a script holding our filters carries after its DOCTYPE, so that
#: whoever opens it in MeshLab (whose Apply Script stops, or crashes, at the
#: first filter it does not have) reads what it is (no double hyphen: XML).
OURS_NOTE = ("meshfilters script: the filters named 'Relief: ...' in it are meshfilters filters, which MeshLab "
             "does not have. Run it with: meshfilters run SCRIPT INPUT OUTPUT.ply. Its MeshLab part alone, "
             "as a script MeshLab runs: meshfilters meshlab-part SCRIPT OUTPUT.mlx")


def is_ours(step: ScriptStep) -> bool:
    """Whether a script step is one of our filters (scripts name them by display name)."""
    return registry.has(step.display_name)


def script_text(steps: Iterable, meshlab_only: bool = False) -> str:
    """The .mlx text of ``steps`` (see :func:`write_script`); ``meshlab_only``:
    MeshLab's built-ins alone, in order (a script MeshLab itself runs)."""
    steps = [s for s in chain_steps(steps) if not (meshlab_only and is_ours(s))]
    root = ET.Element("FilterScript")
    for step in steps:
        root.append(step_to_xml(step))
    ET.indent(root, space=" ")
    note = f"<!-- {OURS_NOTE} -->\n" if any(is_ours(s) for s in steps) else ""
    return _DOCTYPE + "\n" + note + ET.tostring(root, encoding="unicode") + "\n"


def write_script(steps: Iterable, path, meshlab_only: bool = False) -> None:
    """Write a MeshLab filter script.

    Parameters
    ----------
    steps : iterable
        Each item is a :class:`ScriptStep` (written as is), a ``<filter>`` Element, or a
        ``(filter_name, params_dict)`` tuple: ``filter_name`` is ours (python or
        display name; written with :func:`our_step`) or a pymeshlab built-in python
        name (written with :func:`builtin_step`, so with MeshLab's own Params; see its
        caveat on absolute/percentage values).
    path : str or os.PathLike
        Destination; written atomically (temporary file in the same folder, then
        ``os.replace``).

    Notes
    -----
    The file starts with ``<!DOCTYPE FilterScript>`` and uses one-space indentation,
    as MeshLab writes it.  A script holding our filters runs with
    :func:`meshfilters.run_script`, not in the MeshLab GUI, and says so in a
    comment after the DOCTYPE (:data:`OURS_NOTE`); ``meshlab_only`` writes
    MeshLab's built-ins alone.
    """
    text = script_text(steps, meshlab_only)
    with atomic_path(path, suffix=".tmp") as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


# ---------------------------------------------------------------- built-in steps
def _probe_meshset(probe_mesh) -> pymeshlab.MeshSet:
    """The MeshSet :func:`builtin_step` applies a built-in to: a copy of ``probe_mesh``'s
    geometry, quality and colour, or a unit sphere with quality (= x) and colour."""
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
    if not builtins.is_builtin(python_name):
        raise UnknownFilterError(f"'{python_name}' is not a pymeshlab built-in filter.{filter_hint(python_name)}")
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
    builtins.learn(python_name, step.display_name)
    return ScriptStep(step.display_name, step.params, 0)


builtin_display_name = builtins.display_name  # MeshLab's exact display name of a built-in, or None

