"""Coarse segmentation of the relief (the paper's starting point) as a filter."""
from __future__ import annotations

import numpy as np

from .. import meshset as mds
from ..core.coarse import SIGNS, coarse_segmentation, mask_with_margin, polygon_mask
from ..errors import InputError
from ..io import read_pp
from ..params import Param
from ..registry import register

NAME = "compute_selection_by_relief_coarse_per_vertex"


@register(
    name=NAME,
    display_name="Relief: Coarse Segmentation",
    description=(
        "Coarse relief region: an outer contour of the relief grown by a safety margin, the ignore area "
        "of the background fit. 'automatic' thresholds heights over a robust low-order background, keeps "
        "the main regions, closes narrow concavities and fills holes as an outer contour would. Or taken "
        "from the current vertex selection, from vertex quality > quality_threshold, or from a closed "
        "contour of points picked in MeshLab (.pp file). Writes relief_coarse and selects it."
    ),
    params=(
        Param("source", "enum", "automatic", "Where the coarse region comes from.",
              choices=("automatic", "selection", "quality", "polygon")),
        Param("margin", "float", -1.0, "Safety margin the region is grown by, mesh units; negative = automatic (automatic source: the relief height estimate; other sources: 1.0).", low=-1.0),
        Param("relief_sign", "enum", "auto", "Raised or engraved relief (automatic source).", choices=SIGNS),
        Param("threshold", "float", 0.0, "Height threshold (automatic source), mesh units; 0 = 4 x the robust noise level, at least 15 % of the relief height.", low=0.0),
        Param("closing", "float", 1.5, "Radius closing narrow concavities (automatic source), mesh units; mouths up to twice this are closed.", low=0.0),
        Param("fill_holes", "bool", True, "Fill holes of the region, as an outer contour does (selection and quality sources).") ,
        Param("quality_threshold", "float", 0.5, "Vertices with quality above this are relief (quality source)."),
        Param("pp_file", "path", "", "MeshLab PickPoints .pp file with the contour points, in order (polygon source)."),
    ),
    returns=("selected", "fraction", "sign", "noise", "threshold", "margin"),
)
def _coarse_filter(ms, source, margin, relief_sign, threshold, closing, fill_holes, quality_threshold, pp_file):
    m = mds.scan_mesh(ms, NAME, need_faces=False)
    V, N = mds.vertices(ms), mds.normals(ms)
    hint = N.mean(axis=0)
    sign, noise, thr = 0, float("nan"), float("nan")
    if source == "automatic":
        res = coarse_segmentation(V, hint, relief_sign, threshold, closing, margin)
        mask, sign, noise, thr, margin = res.mask, res.sign, res.noise, res.threshold, res.margin
    else:
        if source == "selection":
            base = mds.get_selection(ms)
            if not base.any():
                raise InputError(f"{NAME}: source='selection' but no vertex of '{m.label()}' is selected")
        elif source == "quality":
            q = mds.get_quality(ms)
            if q is None:
                raise InputError(f"{NAME}: source='quality' but the mesh '{m.label()}' has no vertex quality")
            base = q > quality_threshold
            if not base.any():
                raise InputError(f"{NAME}: no vertex has quality > {quality_threshold}")
        else:
            if not pp_file:
                raise InputError(f"{NAME}: source='polygon' needs pp_file, a MeshLab .pp file of contour points")
            base = polygon_mask(V, hint, read_pp(pp_file))
            if not base.any():
                raise InputError(f"{NAME}: the contour in '{pp_file}' encloses no vertex")
        margin = margin if margin >= 0 else 1.0
        mask = mask_with_margin(V, hint, base, margin, fill_holes=fill_holes)
    mds.set_scalar(ms, mds.COARSE, mask.astype(np.float64))
    mds.set_selection(ms, mask)
    return {"selected": int(mask.sum()), "fraction": float(mask.mean()), "sign": int(sign),
            "noise": float(noise), "threshold": float(thr), "margin": float(margin)}
