"""Coarse segmentation of the relief (the paper's starting point) as a filter."""
from __future__ import annotations

import logging

from .. import meshset as mds
from ..core.coarse import SIGN_NAME, SIGN_VALUE, SIGNS, mask_with_margin, polygon_mask, region_sign
from ..core.pipeline import COARSE_WORKING_VERTICES, CoarseOptions, segment_coarse
from ..errors import FitError, InputError
from ..io import read_pp
from ..params import Param
from ..registry import register

NAME = "compute_selection_by_relief_coarse_per_vertex"

#: The key of the filter's result saying the sign was read for want of
#: evidence (a batch's summary finds the coarse step of a script by it).
GUESSED_KEY = "sign_guessed"

log = logging.getLogger("meshfilters")


def guessed_sign_note(sign: int) -> str:
    """The stage note when the automatic source read the relief's ``sign``
    (+1 / -1) for want of evidence: what was read and what the user can set."""
    other = SIGN_NAME[-sign]
    return (f"  coarse: the heights did not tell the relief's sign (no reading of the field under it decided); "
            f"read {SIGN_NAME[sign]}, the default. If it is {other}, set {NAME}.relief_sign={other}")


def _given_region(ms, m, source, quality_threshold, pp_file, V, hint, roll=None):
    """The vertex mask of a user-given coarse region (before its margin); V
    and the contour points unrolled by ``roll`` when the scan is."""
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
        picked = read_pp(pp_file)
        base = polygon_mask(V, hint, picked if roll is None else roll.to_working(picked))
        if not base.any():
            raise InputError(f"{NAME}: the contour in '{pp_file}' encloses no vertex")
    return base


@register(
    name=NAME,
    display_name="Relief: Coarse Segmentation",
    description=(
        "Coarse relief region: the relief's outline grown by a safety margin, the ignore area "
        "of the background fit. 'automatic' thresholds heights over a robust low-order background, keeps "
        "its regions (small ones only away from the data's edge), closes narrow concavities and grows them "
        "by the margin; a hole wider than twice "
        "the margin (a letter's counter) keeps its field beyond the margin as background. Or taken "
        "from the current vertex selection, from vertex quality > quality_threshold, or from a closed "
        "contour of points picked in MeshLab (.pp file). On a scan of over "
        f"{COARSE_WORKING_VERTICES:,} vertices the automatic region is found on a fixed random subset of that "
        "many and spread to every vertex by its nearest. Writes relief_coarse (the relief's sign inside "
        "the region: +1 raised, -1 engraved; 0 outside) and selects the region."
    ),
    params=(
        Param("source", "enum", "automatic", "Where the coarse region comes from.",
              choices=("automatic", "selection", "quality", "polygon")),
        Param("margin", "float", -1.0, "Safety margin the region is grown by, mesh units; negative = automatic (automatic source: the relief height estimate, at most 1.5 % of the scan's size (a taller relief is read as a depth map in other units); other sources: 1.1 % of the scan's size, 1 mm on a 100 x 80 mm scan).", low=-1.0),
        Param("relief_sign", "enum", "auto", "Raised or engraved relief; auto = judged from the heights "
              "(automatic source: the heavier tail; other sources: the region against a smooth background). "
              "Given, the automatic source keeps its own region where it reads that sign, and else reads "
              "the field for the sign given.", choices=SIGNS),
        Param("threshold", "float", 0.0, "Height threshold (automatic source), mesh units; 0 = 4 x the robust noise level, at least 15 % of the relief height.", low=0.0),
        Param("closing", "float", -1.0, "Radius closing narrow concavities (automatic source), mesh units; mouths up to twice this are closed; -1 = 1.7 % of the scan's size.", low=-1.0),
        Param("fill_holes", "bool", True, "Fill holes of the region, as an outer contour does (selection and quality sources).") ,
        Param("quality_threshold", "float", 0.5, "Vertices with quality above this are relief (quality source)."),
        Param("pp_file", "path", "", "MeshLab PickPoints .pp file with the contour points, in order (polygon source)."),
    ),
    returns=("selected", "fraction", "sign", GUESSED_KEY, "noise", "threshold", "margin"),
)
def _coarse_filter(ms, source, margin, relief_sign, threshold, closing, fill_holes, quality_threshold, pp_file):
    m = mds.scan_mesh(ms, NAME, need_faces=False)
    V, N, roll = mds.unrolled_scan(ms)  # a background that wraps round: segmented unrolled, as extract_relief does
    hint = N.mean(axis=0)
    noise, thr, guessed = float("nan"), float("nan"), False
    try:
        if source == "automatic":
            res = segment_coarse(V, hint, CoarseOptions(relief_sign, threshold, closing, margin), N, mds.faces(ms))
            mask, sign, noise, thr, margin = res.mask, res.sign, res.noise, res.threshold, res.margin
            guessed = res.sign_by_default
        else:
            base = _given_region(ms, m, source, quality_threshold, pp_file, V, hint, roll)
            mask = mask_with_margin(V, hint, base, margin, fill_holes=fill_holes)
            sign = SIGN_VALUE.get(relief_sign) or region_sign(V, hint, mask)
    except FitError as e:
        raise FitError(f"{NAME}: {e}") from None
    mds.set_coarse_region(ms, mask, sign)
    if guessed:
        log.info(guessed_sign_note(int(sign)))
    return {"selected": int(mask.sum()), "fraction": float(mask.mean()), "sign": int(sign),
            GUESSED_KEY: bool(guessed), "noise": float(noise), "threshold": float(thr), "margin": float(margin)}
