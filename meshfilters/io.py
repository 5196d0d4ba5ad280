"""Reading scans into a MeshSet and writing results atomically.

pymeshlab reads every format MeshLab reads, but does not read back custom PLY
properties (it writes them); we read ours (``relief_label``, ...) with plyfile.
"""
from __future__ import annotations

import os

import numpy as np
import pymeshlab

from . import meshset as mds
from .atomic import atomic_path
from .errors import InputError


def load_mesh(ms: pymeshlab.MeshSet, path: str) -> None:
    """Load ``path`` as a new current layer; PLY properties of our data model are restored."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"input file '{path}' does not exist or is not a file")
    if not os.access(path, os.R_OK):
        raise InputError(f"input file '{path}' is not readable")
    if os.path.getsize(path) == 0:
        raise InputError(f"input file '{path}' is empty")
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
    if path.lower().endswith(".ply"):
        _restore_ply_properties(ms, path)


def _ply_vertex_property_names(path: str) -> set[str]:
    """Vertex property names from a PLY header (the header only: cheap)."""
    names, in_vertex = set(), False
    with open(path, "rb") as fh:
        if fh.readline().strip() != b"ply":
            return names
        for _ in range(10_000):
            line = fh.readline()
            if not line or line.strip() == b"end_header":
                break
            words = line.split()
            if words[:1] == [b"element"]:
                in_vertex = words[1:2] == [b"vertex"]
            elif in_vertex and words[:1] == [b"property"] and len(words) >= 3:
                names.add(words[-1].decode("ascii", "replace"))
    return names


def _restore_ply_properties(ms, path: str) -> None:
    from plyfile import PlyData

    try:
        if not set(mds.ATTRIBUTES) & _ply_vertex_property_names(path):
            return  # none of ours: skip parsing the body (plyfile reads faces slowly)
    except OSError:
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
    """Write the current mesh as binary PLY with quality, colour, selection flags
    and our custom attributes, atomically (temp file in the same folder + rename)."""
    _atomic_target(path, overwrite)
    if not path.lower().endswith(".ply"):
        raise InputError(f"output file '{path}' must be a .ply file (binary PLY with quality, relief_label, colours and flags)")
    m = ms.current_mesh()
    extra = {f"__ca_vs__{a}": True for a in mds.ATTRIBUTES if mds.get_scalar(ms, a) is not None}
    with atomic_path(path, suffix=".ply") as tmp:
        ms.save_current_mesh(tmp, binary=True, save_vertex_quality=m.has_vertex_scalar(),
                             save_vertex_color=m.has_vertex_color(), save_vertex_flag=True,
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
