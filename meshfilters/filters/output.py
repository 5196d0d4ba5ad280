"""Outputs for MeshLab: preview colours from the height and label."""
from __future__ import annotations

import numpy as np

from .. import meshset as mds
from ..errors import InputError
from ..params import Param
from ..registry import register

COLOR_NAME = "compute_color_by_relief_height_per_vertex"


def height_colors(h: np.ndarray, label: np.ndarray | None, vrange: float, colormap: str = "coolwarm") -> np.ndarray:
    """Preview colours. h : (n,) heights; label : (n,) 0/1 or None.

    Heights map through ``colormap`` over [-vrange, vrange]; background vertices
    (label 0) are blended 70 % towards grey so the relief stands out.
    Returns (n, 3) float in 0..255.
    """
    import matplotlib

    cmap = matplotlib.colormaps[colormap]
    t = np.clip(0.5 + 0.5 * h / vrange, 0.0, 1.0)
    rgb = cmap(t)[:, :3] * 255.0
    if label is not None:
        bg = label < 0.5
        rgb[bg] = 0.3 * rgb[bg] + 0.7 * 170.0
    return rgb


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
    vr = range if range > 0 else float(np.percentile(np.abs(h), 99)) or 1.0
    mds.set_colors(ms, height_colors(h, label, vr, colormap))
    return {"range": vr}
