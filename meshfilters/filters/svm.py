"""SVM refinement with the refit loop (paper Sec. 4.2) and the boundary at the
step's foot, as two filters over :mod:`meshfilters.core.refine` and
:mod:`meshfilters.core.boundary`."""
from __future__ import annotations

import dataclasses
import logging

import numpy as np

from .. import meshset as mds
from ..core.boundary import BoundaryOptions, place_boundary
from ..core.refine import RefineOptions, refine_segmentation, resolve_sign
from ..core.svm import relief_height_estimate
from ..errors import FitError
from ..params import Param
from ..registry import register
from .background import patch_parameters

NAME = "compute_selection_by_relief_svm_per_vertex"
STEP_NAME = "compute_selection_by_relief_step_per_vertex"
log = logging.getLogger("meshfilters")


@register(
    name=NAME,
    display_name="Relief: SVM Segmentation Refinement",
    description=(
        "Refines the coarse segmentation with an RBF support vector machine (LIBSVM via scikit-learn's SVC) "
        "trained on strips either side of the coarse boundary (3.3 x the relief height wide, labelled by their "
        "side) on the height smoothed over a small ball, and applied to every patch vertex; then refits the "
        "background with every vertex now labelled background (holes, pockets), recomputes heights and "
        "classifies again until fewer than 'tol' of the labels change or max_rounds; a round that changes more "
        "labels than the one before (the refits climbing the relief) is dropped and that round's labels and "
        "background kept (diverged). The relief's sign comes "
        "from the coarse segmentation. Writes relief_label, the selection, quality = height and the refitted "
        "background layers. The README's ablation explains the fixed choices."
    ),
    params=(
        Param("min_gap", "float", 0.0, "Narrowest background gap (a pocket's mouth, a hole) the height smoothing must not bridge, mesh units; 0 = 0.97 % of the scan's size (0.9 mm on a 100 x 80 mm scan).", low=0.0),
        Param("smooth_radius", "float", 0.0, "Radius of the height smoothing, mesh units; 0 = the median distance to the 16th nearest vertex (about 15 neighbours in the ball), at most 0.6 x min_gap.", low=0.0),
        Param("max_rounds", "int", 3, "Most classification rounds (each after the first refits the background).", low=1, high=50),
        Param("tol", "float", 0.001, "Stop when fewer than this fraction of patch labels change.", low=0.0, high=1.0),
        Param("refit_margin", "float", -1.0, "Relief grown by this (mesh units), within the coarse region, makes the ignore area of each refit; -1 = 0.49 % of the scan's size (0.45 mm on a 100 x 80 mm scan).", low=-1.0),
        Param("seed", "int", 0, "Random seed of the training subset and LIBSVM.", low=0),
    ),
    returns=("relief_vertices", "rounds", "changed", "diverged", "relief_height", "strip_width", "n_support",
             "smooth_radius", "log", "seconds"),
)
def _svm_filter(ms, min_gap, smooth_radius, max_rounds, tol, refit_margin, seed):
    mds.scan_mesh(ms, NAME)
    F = mds.faces(ms)
    uv0, patch = patch_parameters(ms, NAME)
    coarse, sign = mds.coarse_region(ms, NAME)
    V, N, depth = mds.working_scan(ms)
    surf, fit = mds.read_background(ms, NAME, depth)
    h, foot_uv = mds.heights_and_feet(ms, NAME, depth)
    opts = RefineOptions(min_gap=min_gap, smooth_radius=smooth_radius, max_rounds=max_rounds, tol=tol,
                         refit_margin=refit_margin, seed=seed)
    try:
        ref = refine_segmentation(V, F, N, uv0, patch, coarse, sign, surf, h, foot_uv, fit, opts)
    except FitError as e:
        raise FitError(f"{NAME}: {e}") from None
    mds.set_scalar(ms, mds.LABEL, ref.label.astype(np.float64))
    mds.set_selection(ms, ref.label)
    if ref.refitted:
        mds.set_heights(ms, ref.height, ref.foot_uv, depth)
        mds.write_background(ms, ref.surface, mds.fit_meta(fit), depth=depth)
    last = ref.rounds[-1]
    return {"relief_vertices": int(ref.label.sum()), "rounds": len(ref.rounds), "changed": last.changed,
            "diverged": ref.diverged, "relief_height": ref.relief_height, "strip_width": ref.strip_width,
            "n_support": ref.n_support,
            "smooth_radius": ref.smooth_radius, "log": [dataclasses.asdict(r) for r in ref.rounds],
            "seconds": ref.seconds}


@register(
    name=STEP_NAME,
    display_name="Relief: Boundary at the Step Foot",
    description=(
        "Moves the relief boundary (relief_label) to the foot of the relief's step: the height is smoothed, "
        "its mid-height contour found, and a step profile fitted to the heights against the distance to that "
        "contour; vertices within 'reach' of the current boundary are relief where they lie inside the fitted "
        "foot (one fit per relief region with enough data). Keeps the labels, and says why, when no step "
        "stands above the noise or the sampling does not resolve it; then only relief vertices whose smoothed "
        "height stands 4 robust sigmas above the background's stay relief. Run after the SVM refinement."
    ),
    params=(
        Param("radius", "float", 0.0, "Smoothing width of the height for the mid-height contour, mesh units; "
              "0 = 1.1 x the median distance to the 16th nearest vertex.", low=0.0),
        Param("reach", "float", 0.0, "How far from the current boundary vertices are re-decided, and the radius the "
              "step's plateau is looked for in, mesh units; 0 = max(2 x radius, relief height at most 5 % of the "
              "scan's size), doubled up to twice when the step is wider.", low=0.0),
    ),
    returns=("relief_vertices", "changed", "band", "radius", "reach", "wobble", "step_width", "step_offset",
             "blur", "foot", "skipped", "seconds"),
)
def _step_filter(ms, radius, reach):
    mds.scan_mesh(ms, STEP_NAME)
    F = mds.faces(ms)
    _, patch = patch_parameters(ms, STEP_NAME)
    coarse, sign = mds.coarse_region(ms, STEP_NAME)
    V, _, depth = mds.working_scan(ms)
    label = mds.require_scalar(ms, mds.LABEL, STEP_NAME, NAME) > 0.5
    surf, _ = mds.read_background(ms, STEP_NAME, depth)
    h, foot_uv = mds.heights_and_feet(ms, STEP_NAME, depth)
    if not (coarse & patch).any():
        raise FitError(f"{STEP_NAME}: the coarse region has no vertex inside the patch")
    hs = resolve_sign(sign, h, coarse & patch) * h
    res = place_boundary(V, F, surf, foot_uv, hs, label & patch, patch, relief_height_estimate(hs, coarse & patch),
                         BoundaryOptions(radius, reach))
    mds.set_scalar(ms, mds.LABEL, res.label.astype(np.float64))
    mds.set_selection(ms, res.label)
    fit = res.fit
    nan = float("nan")
    if fit is None:
        log.info("  boundary: kept the labels (%s)", res.reason)
    else:
        log.info("  boundary: step width %.3f, foot %.3f from the mid-height contour, %d of %d vertices changed",
                 fit.width, fit.foot, res.changed, res.band)
    return {"relief_vertices": int(res.label.sum()), "changed": res.changed, "band": res.band,
            "radius": res.radius, "reach": res.reach, "wobble": res.wobble,
            "step_width": fit.width if fit else nan, "step_offset": fit.offset if fit else nan,
            "blur": fit.blur if fit else nan, "foot": fit.foot if fit else nan, "skipped": res.reason,
            "seconds": res.seconds}
