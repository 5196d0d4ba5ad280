"""Outputs for MeshLab: preview colours from the height and label."""
from __future__ import annotations

from .. import meshset as mds
from ..errors import InputError
from ..params import Param
from ..colors import colour_range, height_colors
from ..core.flatten import SMOOTHING_SPACINGS
from ..registry import register

COLOR_NAME = "compute_color_by_relief_height_per_vertex"


@register(
    name=COLOR_NAME,
    display_name="Relief: Colorize by Height and Label",
    description=(
        "Vertex colours for preview in MeshLab: the height (vertex quality) through a diverging colour map "
        "(blue engraved, red raised), background vertices (relief_label 0) greyed."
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
