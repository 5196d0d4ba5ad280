"""The data model on a ``pymeshlab.MeshSet``: where each stage leaves its results.

Per vertex of the scan layer (the current mesh when a filter starts):

===================  ==========================================================
vertex quality       signed relief height in mesh units (+ raised along the
                     background's outward normal, - engraved)
vertex selection     the relief (``relief_label == 1``)
vertex colour        preview colours from the height / label (background exact
                     greys, relief never: the label survives a MeshLab re-save)
``relief_label``     1 relief, 0 background (custom scalar attribute)
``relief_coarse``    the coarse segmentation (the ignore area): the relief's
                     sign inside it (+1 raised, -1 engraved), 0 outside
``relief_patch``     1 inside the parametrisation rectangle
``relief_u/v``       parameters of the base-surface parametrisation, [0, 1]
``relief_foot_u/v``  parameters of the foot point on the fitted background
``relief_planarity`` the paper's planarity l_i
``input_vertex``     index of the vertex in the input file (before cleaning)
===================  ==========================================================

Layers: ``relief_background`` (the fitted B-spline sampled as a triangle grid)
and ``relief_control_net nu=.. nv=.. degree=.. gamma=.. tension=..`` (its control
net, vertices in row-major order ``j * nv + k``; the label carries what is
needed to rebuild the surface, so it survives a MeshLab project round trip,
which drops custom attributes).

pymeshlab has no in-place setters for quality, selection, colour or for
overwriting a custom attribute; we write through a fresh temporary attribute and
the expression filters (see ../shared/PYMESHLAB_NOTES.md), colours by a vertex
attribute transfer from a temporary point cloud (:func:`set_colors`).  Attributes are only
ever added to meshes already in the MeshSet.
"""
from __future__ import annotations

import itertools
import re

import numpy as np
import pymeshlab

from .core.background import BACKGROUND_RESOLUTION, FitOptions
from .core.depth import depth_scale
from .core.memo import LastResult, content_key, read_only
from .core.unroll import Unrolled, WorkingCopy, unrolled_copy, unrolling
from .core.bspline import BSplineSurface, grid_faces
from .errors import FitError, InputError

LABEL = "relief_label"
COARSE = "relief_coarse"
PATCH = "relief_patch"
U, V = "relief_u", "relief_v"
FOOT_U, FOOT_V = "relief_foot_u", "relief_foot_v"
PLANARITY = "relief_planarity"
INPUT_INDEX = "input_vertex"
ATTRIBUTES = (LABEL, COARSE, PATCH, U, V, FOOT_U, FOOT_V, PLANARITY, INPUT_INDEX)

BACKGROUND_LAYER = "relief_background"
NET_LAYER = "relief_control_net"

_tmp_counter = itertools.count()


def _tmp_name() -> str:
    return f"mf_tmp_{next(_tmp_counter)}"


# ------------------------------------------------------------------- access
def scan_mesh(ms: pymeshlab.MeshSet, filter_name: str, need_faces: bool = True):
    """The current mesh, checked to be usable by ``filter_name``."""
    if ms.mesh_number() == 0:
        raise InputError(f"{filter_name}: the MeshSet has no mesh; load one first")
    m = ms.current_mesh()
    if m.vertex_number() == 0:
        raise InputError(f"{filter_name}: the current mesh '{m.label()}' has no vertices")
    if need_faces and m.face_number() == 0:
        raise InputError(f"{filter_name}: the current mesh '{m.label()}' has no faces (a point cloud); this filter needs a triangle mesh")
    return m


def vertices(ms) -> np.ndarray:
    """(n, 3) float64 copy of the current mesh's vertex positions."""
    return np.array(ms.current_mesh().vertex_matrix(), dtype=np.float64)


def faces(ms) -> np.ndarray:
    """(f, 3) int64 copy of the current mesh's faces."""
    return np.array(ms.current_mesh().face_matrix(), dtype=np.int64)


def normals(ms) -> np.ndarray:
    """(n, 3) unit vertex normals (area weighted, recomputed if missing)."""
    m = ms.current_mesh()
    N = np.array(m.vertex_normal_matrix(), dtype=np.float64)
    ln = np.linalg.norm(N, axis=1)
    if N.shape[0] and (not np.all(np.isfinite(ln)) or np.median(ln) < 0.5):
        ms.compute_normal_per_vertex(weightmode="By Area")
        N = np.array(ms.current_mesh().vertex_normal_matrix(), dtype=np.float64)
        ln = np.linalg.norm(N, axis=1)
    return N / np.maximum(ln, 1e-300)[:, None]


def get_scalar(ms, name: str) -> np.ndarray | None:
    """Custom per-vertex scalar attribute ``name`` of the current mesh, or None."""
    try:
        return np.array(ms.current_mesh().vertex_custom_scalar_attribute_array(name), dtype=np.float64)
    except Exception:  # pymeshlab raises its own exception type for a missing name
        return None


def require_scalar(ms, name: str, filter_name: str, produced_by: str) -> np.ndarray:
    a = get_scalar(ms, name)
    if a is None:
        raise InputError(f"{filter_name}: the current mesh has no '{name}' attribute; run {produced_by} first")
    return a


def set_scalar(ms, name: str, values) -> None:
    """Create or overwrite custom scalar attribute ``name`` with ``values`` (n,)."""
    m = ms.current_mesh()
    vals = np.ascontiguousarray(values, dtype=np.float64).ravel()
    if vals.shape[0] != m.vertex_number():
        raise ValueError(f"attribute {name}: {vals.shape[0]} values for {m.vertex_number()} vertices")
    if get_scalar(ms, name) is None:
        m.add_vertex_custom_scalar_attribute(vals, name)
        return
    ms.compute_new_custom_scalar_attribute_per_vertex(name=name, expr=_temporary_attribute(ms, vals))


def _region(c: np.ndarray) -> tuple[np.ndarray, int]:
    mask = np.abs(c) > 0.5
    return mask, (-1 if mask.any() and np.median(c[mask]) < 0 else 1)


def coarse_region(ms, filter_name: str) -> tuple[np.ndarray, int]:
    """The coarse region (n,) bool and the relief's sign (+1 raised, -1
    engraved), from ``relief_coarse`` (see the module notes)."""
    return _region(require_scalar(ms, COARSE, filter_name, "compute_selection_by_relief_coarse_per_vertex"))


def unrolled_scan(ms) -> tuple[np.ndarray, np.ndarray, Unrolled | None]:
    """(vertices (n, 3), normals (n, 3), Unrolled or None): the scan, unrolled
    when its background wraps round an axis (:mod:`meshfilters.core.unroll`;
    derived from the mesh alone, so every filter finds the same copy)."""
    return unrolled_copy(vertices(ms), normals(ms))


def scan_unrolling(ms) -> Unrolled | None:
    """The unroll :func:`unrolled_scan` applies (None: the scan is not wrapped), without the copy."""
    return unrolling(vertices(ms), normals(ms))


def working_scan(ms) -> tuple[np.ndarray, np.ndarray, WorkingCopy]:
    """(vertices (n, 3), normals (n, 3), WorkingCopy) of the working copy the
    stages measure on: the scan unrolled when it wraps round an axis
    (:func:`unrolled_scan`), with its z in the unit of x and y when it is a
    depth map in other units (:mod:`meshfilters.core.depth`), as its coarse
    region tells (no ``relief_coarse`` yet: not depth-scaled).  Every filter
    derives the same copy from the same mesh, as
    :func:`~meshfilters.core.extract_relief` does, and a script's next filter
    gets the last one's when the mesh and its coarse region are unchanged
    (read-only arrays)."""
    V, N, F, c = vertices(ms), normals(ms), faces(ms), get_scalar(ms, COARSE)
    return _LAST_WORKING_COPY(content_key(V, N, F, c), lambda: _working_copy(V, N, F, c))


#: The working copy of a script's scan, derived once for its filters (0.9 s a filter at 2M vertices).
_LAST_WORKING_COPY = LastResult()


def _working_copy(V: np.ndarray, N: np.ndarray, F: np.ndarray,
                  c: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, WorkingCopy]:
    """:func:`working_scan` of the scan's vertices, normals, faces and coarse scalar (or None)."""
    V, N, roll = unrolled_copy(V, N)
    if c is None:
        out = V, N, WorkingCopy(unrolled=roll)
    else:
        mask, sign = _region(c)
        depth = depth_scale(V, N.mean(axis=0), mask, sign, N, F)
        out = depth.to_working(V), depth.normals_to_working(N), WorkingCopy(depth, roll)
    for a in out[:2]:
        read_only(a)
    return out


def set_coarse_region(ms, mask: np.ndarray, sign: int) -> None:
    """Write the coarse region with the relief's sign into ``relief_coarse`` and select it."""
    mask = np.asarray(mask, dtype=bool)
    set_scalar(ms, COARSE, np.where(mask, float(np.sign(sign) or 1), 0.0))
    set_selection(ms, mask)


def get_quality(ms) -> np.ndarray | None:
    m = ms.current_mesh()
    if not m.has_vertex_scalar():
        return None
    return np.array(m.vertex_scalar_array(), dtype=np.float64)


def set_quality(ms, values) -> None:
    ms.compute_scalar_by_function_per_vertex(q=_temporary_attribute(ms, values))


def set_heights(ms, height: np.ndarray, foot_uv: np.ndarray, depth: WorkingCopy = WorkingCopy()) -> None:
    """Heights into vertex quality (measured on ``depth``'s working copy,
    stored in the scan's units), foot-point parameters into relief_foot_u / _v."""
    set_quality(ms, depth.heights(height))
    set_scalar(ms, FOOT_U, foot_uv[:, 0])
    set_scalar(ms, FOOT_V, foot_uv[:, 1])


def heights_and_feet(ms, filter_name: str, depth: WorkingCopy = WorkingCopy()) -> tuple[np.ndarray, np.ndarray]:
    """(height (n,) on ``depth``'s working copy, foot_uv (n, 2)) of the height filter."""
    h = get_quality(ms)
    fu, fv = get_scalar(ms, FOOT_U), get_scalar(ms, FOOT_V)
    if h is None or fu is None or fv is None:
        raise InputError(f"{filter_name}: no heights and foot points on the current mesh; "
                         "run compute_scalar_by_relief_height_per_vertex first")
    return depth.heights_to_working(h), np.column_stack([fu, fv])


def get_selection(ms) -> np.ndarray:
    return np.array(ms.current_mesh().vertex_selection_array(), dtype=bool)


def set_selection(ms, mask) -> None:
    """Vertex selection = ``mask`` (n,) bool; faces keep their own selection."""
    ms.compute_selection_by_condition_per_vertex(condselect=f"{_temporary_attribute(ms, mask)} > 0.5")


def set_vertices(ms, V: np.ndarray) -> None:
    """The current mesh's vertex positions = ``V`` (n, 3), in place (the mesh
    keeps its id, faces and attributes; MeshLab updates its normals): through
    temporary attributes and the coordinate expression filter, which copies
    doubles exactly."""
    x, y, z = _columns_as_attributes(ms, V)
    ms.compute_coord_by_function(x=x, y=y, z=z)


def set_normals(ms, N: np.ndarray) -> None:
    """The current mesh's vertex normals = ``N`` (n, 3), in place, through
    temporary attributes and the normal expression filter."""
    x, y, z = _columns_as_attributes(ms, N)
    ms.compute_normal_by_function_per_vertex(x=x, y=y, z=z)


def _columns_as_attributes(ms, values: np.ndarray) -> list[str]:
    """The columns of ``values`` (n, k) as temporary custom attributes of the
    current mesh; their names, for an expression filter."""
    return [_temporary_attribute(ms, values[:, c]) for c in range(values.shape[1])]


def _temporary_attribute(ms, values) -> str:
    """``values`` (n,) as a temporary custom attribute of the current mesh; its
    name, for an expression filter."""
    name = _tmp_name()
    ms.current_mesh().add_vertex_custom_scalar_attribute(np.ascontiguousarray(values, dtype=np.float64), name)
    return name


def set_colors(ms, rgb) -> None:
    """Vertex colours from (n, 3) integer values in 0..255.

    Copied from a point cloud of the same vertices by MeshLab's vertex
    attribute transfer (each vertex's closest source point is its own copy):
    0.05 s at 100k vertices, where the colour expression filter takes 0.22 s
    (5 s at 2M).  The colours are read back; where any differ (two vertices
    on one position, a layer transform) the expression filter writes them."""
    rgb = np.asarray(rgb, dtype=np.float64)
    if not _colors_by_transfer(ms, rgb):
        _colors_by_function(ms, rgb)


#: The transfer's search radius, a percentage of the bounding box diagonal:
#: every vertex's own copy lies at distance 0.
_TRANSFER_REACH = pymeshlab.PercentageValue(1e-3)


def _colors_by_transfer(ms, rgb: np.ndarray) -> bool:
    """:func:`set_colors` through a temporary point-cloud layer; whether every
    vertex got its colour (else the caller writes them another way)."""
    scan = ms.current_mesh_id()
    V = ms.current_mesh().vertex_matrix()
    rgba = np.column_stack([rgb / 255.0, np.ones(rgb.shape[0])])
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, v_color_matrix=rgba), _tmp_name())
    source = ms.current_mesh_id()
    try:
        ms.set_current_mesh(scan)
        ms.transfer_attributes_per_vertex(sourcemesh=source, targetmesh=scan, colortransfer=True,
                                          upperbound=_TRANSFER_REACH)
    except pymeshlab.PyMeshLabException:
        return False
    finally:
        ms.set_current_mesh(source)
        ms.delete_current_mesh()
        ms.set_current_mesh(scan)
    got = np.round(ms.current_mesh().vertex_color_matrix()[:, :3] * 255.0)
    return bool(np.array_equal(got, rgb))


def _colors_by_function(ms, rgb: np.ndarray) -> None:
    """:func:`set_colors` through temporary attributes and the colour expression filter."""
    r, g, b = _columns_as_attributes(ms, rgb)
    ms.compute_color_by_function_per_vertex(x=r, y=g, z=b, a="255")


# ------------------------------------------------------------------- layers
def find_layer(ms, prefix: str) -> int | None:
    """Id of the newest mesh whose label is ``prefix`` or starts with ``prefix + ' '``."""
    found = None
    seen, mid = 0, 0
    while seen < ms.mesh_number():  # ids grow monotonically; some may be deleted
        if ms.mesh_id_exists(mid):
            seen += 1
            lab = ms.mesh(mid).label()
            if lab == prefix or lab.startswith(prefix + " "):
                found = mid
        mid += 1
    return found


def replace_layer(ms, prefix: str, label: str, V: np.ndarray, F: np.ndarray) -> int:
    """Delete layers named ``prefix`` (see find_layer), add a new one; the scan stays current."""
    keep = ms.current_mesh_id()
    while (old := find_layer(ms, prefix)) is not None:
        if old == keep:
            raise InputError(f"the current mesh is itself a '{prefix}' layer; select the scan layer first")
        ms.set_current_mesh(old)
        ms.delete_current_mesh()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(V, np.float64), face_matrix=np.asarray(F, np.int32)), label)
    new = ms.current_mesh_id()
    ms.set_current_mesh(keep)
    return new


def uv_base(ms, filter_name: str, scale: float = 0.0, uv_origin=None):
    """The current mesh as a :class:`~meshfilters.core.apply.UVBase`: its
    wedge texture coordinates (or its vertex ones) as the (u, v) chart."""
    from .core.apply import UVBase

    m = ms.current_mesh()
    F = np.asarray(m.face_matrix(), dtype=np.int64)
    if m.has_wedge_tex_coord():
        cuv = np.asarray(m.wedge_tex_coord_matrix(), dtype=np.float64).reshape(-1, 3, 2)
    elif m.has_vertex_tex_coord():
        cuv = np.asarray(m.vertex_tex_coord_matrix(), dtype=np.float64)[F]
    else:
        raise InputError(f"{filter_name}: the mesh '{m.label()}' has no texture coordinates to put the relief by; "
                         "parametrise it first (MeshLab: Filters > Texture, e.g. Parametrization: Flat Plane)")
    return UVBase(np.asarray(m.vertex_matrix(), dtype=np.float64), F, cuv, normals(ms), scale, uv_origin)


def fit_meta(options: FitOptions) -> dict:
    """What the control-net layer's label records of the fit's options, as
    resolved ('as_given': an automatic choice's values), which
    :func:`read_background` reads back for a refit."""
    return {"gamma": options.gamma, "tension": options.tension, "net": f"{options.n_u}x{options.n_v}",
            "adapt_net": int(options.adapt_net)}


def write_background(ms, surface: BSplineSurface, meta: dict, resolution: int = BACKGROUND_RESOLUTION,
                     depth: WorkingCopy = WorkingCopy()) -> tuple[int, int]:
    """Write the fitted background (fitted on ``depth``'s working copy) and its
    control net as layers, in the scan's coordinates."""
    Vs, Fs, _ = surface.grid(resolution)
    bg = replace_layer(ms, BACKGROUND_LAYER, BACKGROUND_LAYER, depth.from_working(Vs), Fs)
    nu, nv = surface.shape
    desc = " ".join(f"{k}={v}" for k, v in {"nu": nu, "nv": nv, "degree": surface.degree, **meta}.items())
    # the control points mapped back one by one (a B-spline maps with them under a depth scale; an unrolled
    # net is drawn round the scan and read back exactly by read_background)
    net = replace_layer(ms, NET_LAYER, f"{NET_LAYER} {desc}", depth.from_working(surface.control.reshape(-1, 3)),
                        grid_faces(nu, nv))
    return bg, net


def read_background(ms, filter_name: str, depth: WorkingCopy = WorkingCopy()) -> tuple[BSplineSurface, FitOptions]:
    """Rebuild the fitted background from its control-net layer, on ``depth``'s
    working copy; with the options it was fitted with (what a refit needs)."""
    mid = find_layer(ms, NET_LAYER)
    if mid is None:
        raise InputError(f"{filter_name}: no '{NET_LAYER}' layer in the MeshSet; run generate_relief_background_bspline first")
    lab = ms.mesh(mid).label()
    meta = dict(re.findall(r"(\w+)=(\S+)", lab))
    try:
        nu, nv, deg = int(meta["nu"]), int(meta["nv"]), int(meta.get("degree", 3))
    except (KeyError, ValueError):
        raise InputError(f"{filter_name}: layer '{lab}' does not say its control net size (nu=.. nv=..)") from None
    C = np.array(ms.mesh(mid).vertex_matrix(), dtype=np.float64)
    if C.shape[0] != nu * nv:
        raise InputError(f"{filter_name}: layer '{lab}' has {C.shape[0]} vertices, expected {nu}x{nv}")
    try:
        # the net the fit was asked for (an adapted net was refined from it) and whether it adapts
        req_u, req_v = (int(x) for x in meta.get("net", f"{nu}x{nv}").split("x"))
        fit = FitOptions(req_u, req_v, float(meta.get("gamma", 1e-3)), meta.get("tension", "thin_plate"),
                         meta.get("adapt_net", "0") == "1", mode="as_given")
    except (ValueError, FitError) as e:
        raise InputError(f"{filter_name}: layer '{lab}' does not describe a background fit: {e}") from None
    return BSplineSurface(depth.to_working(C).reshape(nu, nv, 3), deg), fit


def extracted(ms, filter_name: str, report: dict | None = None):
    """The current mesh's extraction (labels, heights, foot points, the
    background layer) as an :class:`~meshfilters.export.Extracted`, in the
    scan's coordinates and units (its background unrolled where the scan is)."""
    from .export import Extracted

    label = require_scalar(ms, LABEL, filter_name, "compute_selection_by_relief_svm_per_vertex")
    patch = require_scalar(ms, PATCH, filter_name, "compute_texcoord_by_relief_plane_per_vertex")
    h, foot = heights_and_feet(ms, filter_name)
    roll = scan_unrolling(ms)
    surface, _ = read_background(ms, filter_name, WorkingCopy(unrolled=roll))  # unrolled, in the scan's z units
    sign = coarse_region(ms, filter_name)[1]  # the sign the stages ran with
    return Extracted(vertices(ms), faces(ms), label > 0.5, h, patch > 0.5, foot, surface, sign, dict(report or {}),
                     roll)
