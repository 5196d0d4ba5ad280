"""Reading scans into a MeshSet and writing results atomically.

pymeshlab reads every format MeshLab reads, but does not read back custom PLY
properties (it writes them); we read ours (``relief_label``, ...) with plyfile.
"""
from __future__ import annotations

import logging
import os

import numpy as np
import pymeshlab

from . import meshset as mds
from .atomic import atomic_path
from .errors import InputError


log = logging.getLogger("meshfilters")


def load_mesh(ms: pymeshlab.MeshSet, path: str) -> None:
    """Load ``path`` as a new current layer; PLY properties of our data model are restored."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"input file '{path}' does not exist or is not a file")
    if not os.access(path, os.R_OK):
        raise InputError(f"input file '{path}' is not readable")
    if os.path.getsize(path) == 0:
        raise InputError(f"input file '{path}' is empty")
    head = check_ply_header(path) if path.lower().endswith(".ply") else None
    try:
        ms.load_new_mesh(path)
    except pymeshlab.PyMeshLabException as e:
        raise InputError(f"input file '{path}' could not be read as a mesh: {str(e).strip().splitlines()[0] if str(e).strip() else 'unknown format or corrupt file'}") from None
    m = ms.current_mesh()
    if m.vertex_number() == 0:
        raise InputError(f"input file '{path}' holds no vertices")
    V = m.vertex_matrix()
    if not np.all(np.isfinite(V)):
        raise InputError(f"input file '{path}' has non-finite vertex coordinates (NaN or inf)")
    declared = next((count for name, count, _ in head[2] if name == "vertex"), None) if head else None
    if declared is not None and declared > m.vertex_number():
        # MeshLab's PLY reader drops vertices with NaN coordinates (a depth map's missing pixels)
        log.warning("input file '%s': %d of its %d vertices were dropped on reading (NaN coordinates); "
                    "input_vertex numbers the vertices that remain", path, declared - m.vertex_number(), declared)
    if path.lower().endswith(".ply"):
        _restore_ply_properties(ms, path)


#: Bytes of each PLY scalar type (the PLY spec's names and their aliases).
PLY_TYPE_BYTES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
                  "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
                  "double": 8, "float64": 8}
#: A header longer than this many lines is not a mesh's (MeshLab writes about 20).
MAX_HEADER_LINES = 10_000
#: Fewest bytes one value takes in an ASCII PLY body: a digit and a separator.
ASCII_VALUE_BYTES = 2


def _ply_header(path: str):
    """(format, header length in bytes, [(element, count, [(property, bytes or
    None for a list with its count's bytes as a negative)])]) of a PLY file,
    or None when the file does not start with 'ply'.  Raises InputError for a
    header that is not a PLY header."""
    elements, fmt, size = [], None, 0
    with open(path, "rb") as fh:
        first = fh.readline()
        if first.strip() != b"ply":
            return None
        size += len(first)
        for _ in range(MAX_HEADER_LINES):
            line = fh.readline()
            size += len(line)
            words = line.decode("ascii", "replace").split()
            if not line or words[:1] == ["end_header"]:
                return (fmt, size, elements) if line else _bad_header(path, "it has no end_header line")
            if words[:1] == ["format"] and len(words) >= 2:
                fmt = words[1]
            elif words[:1] == ["element"]:
                elements.append((words[1] if len(words) > 1 else "", _count(path, words), []))
            elif words[:1] == ["property"] and elements:
                elements[-1][2].append(_property(path, words))
    return _bad_header(path, f"its header is longer than {MAX_HEADER_LINES} lines")


def _bad_header(path, why):
    raise InputError(f"input file '{path}' is not a valid PLY file: {why}")


def _count(path, words):
    if len(words) != 3 or not words[2].isdigit():
        _bad_header(path, f"the header line '{' '.join(words)}' needs an element name and a whole count")
    return int(words[2])


def _property(path, words):
    """(name, bytes of a value; for a list, minus the bytes of its count)."""
    if words[1:2] == ["list"] and len(words) == 5 and words[2] in PLY_TYPE_BYTES and words[3] in PLY_TYPE_BYTES:
        return words[4], -PLY_TYPE_BYTES[words[2]]
    if len(words) == 3 and words[1] in PLY_TYPE_BYTES:
        return words[2], PLY_TYPE_BYTES[words[1]]
    return _bad_header(path, f"the header line '{' '.join(words)}' is not a property of a known type")


def check_ply_header(path: str):
    """Refuse a PLY file whose header declares more data than the file holds,
    before anything is allocated for it (a count of 4 billion vertices in a
    small file must be a one-line error, not an out-of-memory crash).
    Returns the parsed header (see :func:`_ply_header`), None for a non-PLY file."""
    head = _ply_header(path)
    if head is None:
        return None
    fmt, header_bytes, elements = head
    for name, _, props in elements:
        lists = [prop for prop, b in props if b < 0]
        if name == "vertex" and lists:
            # MeshLab's reader overflows its buffer on a list in the vertex element (found by fuzzing)
            raise InputError(f"input file '{path}': its PLY vertex element has a list property '{lists[0]}'; "
                             "vertices take scalar properties only (a face list belongs to 'element face')")
    # an ASCII body's last value need not be followed by a separator
    body = os.path.getsize(path) - header_bytes + (1 if fmt == "ascii" else 0)
    for name, count, props in elements:
        per_item = sum(abs(b) for _, b in props) if fmt != "ascii" else ASCII_VALUE_BYTES * max(len(props), 1)
        need = count * per_item
        if need > body:
            raise InputError(f"input file '{path}': its PLY header declares {count} '{name}' elements, at least "
                             f"{need} bytes, but only {max(body, 0)} bytes follow the header; the file is truncated "
                             "or its header is corrupt")
        body -= need
    return head


def ply_vertex_count(path: str) -> int | None:
    """The vertex count a PLY header declares (checked against the file), or
    None for a file that is not PLY."""
    head = check_ply_header(path)
    return next((count for name, count, _ in head[2] if name == "vertex"), None) if head else None


def _ply_vertex_property_names(path: str) -> set[str]:
    """Vertex property names from a PLY header (the header only: cheap)."""
    head = _ply_header(path)
    return {p for name, _, props in (head[2] if head else ()) if name == "vertex" for p, _ in props}


def _restore_ply_properties(ms, path: str) -> None:
    from plyfile import PlyData

    try:
        if not set(mds.ATTRIBUTES) & _ply_vertex_property_names(path):
            return  # none of ours: skip parsing the body (plyfile reads faces slowly)
    except (OSError, InputError):
        return
    try:
        with open(path, "rb") as fh:
            ply = PlyData.read(fh)
        vert = ply["vertex"]
    except Exception:
        return  # pymeshlab read it; our extra properties are optional
    n = ms.current_mesh().vertex_number()
    if vert.count != n:
        return
    names = set(vert.data.dtype.names or ())
    for name in mds.ATTRIBUTES:
        if name in names:
            mds.set_scalar(ms, name, np.asarray(vert[name], dtype=np.float64))


def _atomic_target(path: str, overwrite: bool) -> str:
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise InputError(f"output directory '{d}' does not exist")
    if os.path.exists(path) and not overwrite:
        raise InputError(f"output file '{path}' exists; pass --overwrite (overwrite=True) to replace it")
    return d


def save_output(ms: pymeshlab.MeshSet, path: str, overwrite: bool = True) -> None:
    """Write the current mesh as binary PLY with quality, colour and our custom
    attributes, atomically (temp file in the same folder + rename).

    Selection flags only when there is a selection that says something the label does not:
    MeshLab draws a vertex selection red over the colours, so a selection that
    merely repeats ``relief_label`` would hide the height colours the file is
    opened for.  The label is kept in ``relief_label`` and, for tools that drop
    our properties, in the colours (:func:`meshfilters.colors.label_from_colors`)."""
    _atomic_target(path, overwrite)
    if not path.lower().endswith(".ply"):
        raise InputError(f"output file '{path}' must be a .ply file (binary PLY with quality, relief_label and colours)")
    m = ms.current_mesh()
    extra = {f"__ca_vs__{a}": True for a in mds.ATTRIBUTES if mds.get_scalar(ms, a) is not None}
    label = mds.get_scalar(ms, mds.LABEL)
    sel = mds.get_selection(ms)
    flags = bool(sel.any()) and (label is None or not np.array_equal(sel, label > 0.5))
    with atomic_path(path, suffix=".ply") as tmp:
        ms.save_current_mesh(tmp, binary=True, save_vertex_quality=m.has_vertex_scalar(),
                             save_vertex_color=m.has_vertex_color(), save_vertex_flag=flags,
                             save_face_color=False, save_wedge_texcoord=False, **extra)


def read_ply_vertex_properties(path: str) -> dict[str, np.ndarray]:
    """All vertex properties of a PLY file (e.g. one we wrote), as arrays."""
    from plyfile import PlyData

    with open(path, "rb") as fh:
        ply = PlyData.read(fh)
    v = ply["vertex"].data
    return {name: np.asarray(v[name]) for name in v.dtype.names}


def read_pp(path: str) -> np.ndarray:
    """Points picked in MeshLab (PickPoints ``.pp`` XML), in file order.

    Returns (k, 3) float of the active points (``active="1"`` or absent).
    """
    import defusedxml.ElementTree as DET
    from defusedxml import DefusedXmlException

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"picked-points file '{path}' does not exist")
    if os.path.getsize(path) > 10_000_000:
        raise InputError(f"picked-points file '{path}' is larger than 10 MB; expected a MeshLab .pp file")
    try:
        root = DET.parse(path).getroot()
    except DefusedXmlException:
        raise InputError(f"picked-points file '{path}' declares XML entities; refused") from None
    except Exception as e:
        raise InputError(f"picked-points file '{path}' is not valid XML: {e}") from None
    if root.tag != "PickedPoints":
        raise InputError(f"picked-points file '{path}' has root <{root.tag}>, expected <PickedPoints> (a MeshLab .pp file)")
    pts = []
    for el in root.iter("point"):
        if el.get("active", "1") in ("0", "false"):
            continue
        try:
            pts.append([float(el.get("x")), float(el.get("y")), float(el.get("z"))])
        except (TypeError, ValueError):
            raise InputError(f"picked-points file '{path}': a <point> lacks numeric x, y, z") from None
    return np.array(pts, dtype=np.float64).reshape(-1, 3)
