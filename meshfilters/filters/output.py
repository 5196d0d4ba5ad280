"""Outputs for MeshLab: preview colours from the height and label, the
exports, and the re-application of an extracted relief onto a new base."""
from __future__ import annotations

import numpy as np
import pymeshlab

from .. import meshset as mds
from ..errors import InputError, ParameterError
from ..params import Param, numbers_from_text
from ..colors import colour_range, height_colors
from ..core.flatten import SMOOTHING_SPACINGS
from ..registry import register

COLOR_NAME = "compute_color_by_relief_height_per_vertex"


@register(
    name=COLOR_NAME,
    display_name="Relief: Colorize by Height and Label",
    description=(
        "Vertex colours for preview in MeshLab: the height (vertex quality) through a diverging colour map "
        "(blue engraved, red raised); background vertices (relief_label 0) in exact greys (r = g = b) and relief "
        "vertices never, so the label survives a MeshLab re-save: Conditional Vertex Selection 'r != b' selects "
        "the relief again."
    ),
    params=(
        Param("range", "float", 0.0, "Height mapped to the ends of the colour map, mesh units; 0 = the 99th percentile of |height|.", low=0.0),
        Param("colormap", "enum", "coolwarm", "Matplotlib colour map.", choices=("coolwarm", "RdBu_r", "viridis", "turbo")),
    ),
    returns=("range",),
)
def _color_filter(ms, range, colormap):  # noqa: A002  (MeshLab-style parameter name)
    mds.scan_mesh(ms, COLOR_NAME, need_faces=False)
    h = mds.get_quality(ms)
    if h is None:
        raise InputError(f"{COLOR_NAME}: the mesh has no vertex quality; run compute_scalar_by_relief_height_per_vertex first")
    label = mds.get_scalar(ms, mds.LABEL)
    vr = range if range > 0 else colour_range(h)
    mds.set_colors(ms, height_colors(h, label, vr, colormap))
    return {"range": vr}


EXPORT_NAME = "generate_relief_exports"


@register(
    name=EXPORT_NAME,
    display_name="Relief: Export Height Map, Meshes and Report",
    description=(
        "Write the extraction into a folder: heightmap.tif (float32) and heightmap.png (16-bit) of the height "
        "over the background on a regular grid of lengths along the background, heightmap.json (pixel, origin, "
        "PNG scale and offset, which side is up), relief.ply (the relief alone, quality = height), "
        "relief_flat.ply (the relief flattened onto z = 0, x and y lengths along the background, z = height), "
        "background.ply and background_net.ply (the fitted surface and its control net), report.json, report.png "
        "(the height map, the labels and the height histograms) and project.mlp (a MeshLab project of them). "
        "Needs the labels and heights of the relief script."
    ),
    params=(
        Param("directory", "string", "", "Folder the files are written into (created if missing)."),
        Param("pixel", "float", 0.0, "Pixel of the height map, mesh units; 0 = the scan's vertex spacing.", low=0.0),
        Param("smoothing", "float", SMOOTHING_SPACINGS,
              "Radius of the height map's local-linear smoothing, in vertex spacings; 0 = linear interpolation "
              "of the raw heights.", low=0.0, high=10.0),
    ),
    returns=("pixel", "rows", "cols"),
)
def _export_filter(ms, directory, pixel, smoothing):
    from ..export import export

    if not directory:
        raise InputError(f"{EXPORT_NAME}: directory is empty; give the folder to write the files into")
    mds.scan_mesh(ms, EXPORT_NAME)
    meta = export(mds.extracted(ms, EXPORT_NAME), directory, pixel, smoothing)
    return {k: meta[k] for k in ("pixel", "rows", "cols")}


APPLY_NAME = "generate_relief_on_base"
BASE_KINDS = ("plane", "cylinder", "current_mesh")


def parse_uv_origin(text: str, what: str = f"{APPLY_NAME}: uv_origin") -> np.ndarray | None:
    if not text.strip():
        return None
    return numbers_from_text(text, 2, what, "two numbers 'u v' (or empty: centred)")


@register(
    name=APPLY_NAME,
    display_name="Relief: Apply onto a Base",
    description=(
        "Put an extracted relief (relief_flat.ply or heightmap.json from the exports) onto a new base as an "
        "offset along the base's outward normal: a plane or a cylinder placed by 'frame', or the current mesh "
        "through its texture coordinates (x and y become (u, v) at uv_scale mesh units per unit). The border is "
        "seated at height 0 so the relief meets its base. The result is a new layer 'relief_on_plane', '_cylinder' or '_mesh' (quality "
        "= height), made the current mesh, as MeshLab's generate filters do."
    ),
    params=(
        Param("source", "path", "", "relief_flat.ply or heightmap.json written by the exports."),
        Param("base", "enum", "plane", "What the relief goes onto.", choices=BASE_KINDS),
        Param("radius", "float", 0.0, "The cylinder's radius, mesh units.", low=0.0),
        Param("frame", "points", np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]),
              "Plane or cylinder: three rows 'origin; x direction; y direction' - where the relief's origin lands "
              "(on the cylinder's surface), its x (on a cylinder: round the axis) and y (the axis)."),
        Param("uv_scale", "float", 0.0, "Current-mesh base: mesh units per (u, v) unit; 0 = the chart's mean "
              "(sqrt of 3-D area over (u, v) area).", low=0.0),
        Param("uv_origin", "string", "", "Current-mesh base: 'u v' where the relief's origin lands; empty = its "
              "footprint centred on the chart."),
        Param("keep_border", "bool", False, "Keep the border's heights instead of seating them at 0."),
    ),
    returns=("vertices", "faces"),
)
def _apply_filter(ms, source, base, radius, frame, uv_scale, uv_origin, keep_border):
    from ..core.apply import Base
    from ..export import reapply

    if not source:
        raise InputError(f"{APPLY_NAME}: source is empty; give a relief_flat.ply or heightmap.json from the exports")
    try:
        if base == "current_mesh":
            where = mds.uv_base(ms, APPLY_NAME, uv_scale, parse_uv_origin(uv_origin))
        else:
            if frame.shape != (3, 3):
                raise ParameterError(f"frame must be three points 'origin; x direction; y direction', got {len(frame)}")
            where = Base(base, frame[0], frame[1], frame[2], radius)
        V, F, h = reapply(source, where, keep_border)
    except (ParameterError, InputError) as e:
        msg = str(e)
        raise type(e)(msg if msg.startswith(APPLY_NAME) else f"{APPLY_NAME}: {msg}") from None
    layer = f"relief_on_{'mesh' if base == 'current_mesh' else base}"
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F.astype(np.int32), v_scalar_array=h), layer)
    return {"vertices": int(len(V)), "faces": int(len(F))}
