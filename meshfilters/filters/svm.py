"""SVM refinement of the segmentation and the refit loop (paper Sec. 4.2)."""
from __future__ import annotations

import logging
import time

import numpy as np
from scipy.spatial import cKDTree

from .. import meshset as mds
from ..core import svm as core
from ..core.boundary import neighbourhood_scale, refine_boundary
from ..core.planarity import planarity, planarity_radius as planarity_in_radius
from ..core.topology import connected_components, vertex_adjacency
from ..errors import FitError, InputError
from ..params import Param
from ..registry import register
from .background import fit_background, patch_parameters, signed_heights

NAME = "compute_selection_by_relief_svm_per_vertex"
log = logging.getLogger("meshfilters")


def grow_mask(points: np.ndarray, mask: np.ndarray, radius: float) -> np.ndarray:
    """``mask`` plus every vertex within ``radius`` of it (Euclidean)."""
    if radius <= 0 or not mask.any():
        return mask.copy()
    d, _ = cKDTree(points[mask]).query(points, k=1, distance_upper_bound=radius)
    return mask | np.isfinite(d)


def touching(label: np.ndarray, region: np.ndarray, adjacency) -> np.ndarray:
    """The connected components of ``label`` (on the mesh graph) that share a vertex with ``region``."""
    n_comp, comp = connected_components(label, adjacency)
    if n_comp == 0:
        return label.copy()
    hit = np.zeros(n_comp, dtype=bool)
    hit[np.unique(comp[label & region])] = True
    return label & (comp >= 0) & hit[np.maximum(comp, 0)]


@register(
    name=NAME,
    display_name="Relief: SVM Segmentation Refinement",
    description=(
        "Refines the coarse segmentation with an RBF support vector machine (LIBSVM via scikit-learn's SVC) "
        "trained on strips either side of the coarse boundary (width strip_factor x the relief height, labelled "
        "by their side) and applied to every patch vertex; then refits the background with every vertex now "
        "labelled background (holes, pockets), recomputes heights and classifies again until fewer than 'tol' "
        "of the labels change or max_rounds. Then (boundary='step') the vertices near the boundary are re-decided "
        "at the foot of the relief's step: a smoothstep profile fitted to the heights against the distance to the "
        "mid-height contour. Writes relief_label, the selection, quality = height and the refitted background "
        "layers. Default features: the height smoothed over smooth_radius (see README for the ablation behind "
        "this choice)."
    ),
    params=(
        Param("features", "enum", "hs", "Feature set: u, v foot-point parameters; h height; hs smoothed height; l planarity.",
              choices=core.FEATURE_SETS),
        Param("smooth_radius", "float", 0.0, "Radius of the height smoothing (feature hs), mesh units; 0 = the median distance to the 16th nearest vertex (about 15 neighbours in the ball), at most 0.6 x min_gap.", low=0.0),
        Param("min_gap", "float", 1.0, "Narrowest background gap (a pocket's mouth, a hole) the smoothing must not bridge, mesh units.", low=0.0, low_open=True),
        Param("planarity_radius", "float", 0.0, "Radius of the planarity (feature l), mesh units; 0 = the paper's 2-ring.", low=0.0),
        Param("strip_factor", "float", 3.3, "Training strip width on each side, as a multiple of the relief height (paper: just over 3).", low=0.1, high=100.0),
        Param("C", "float", 1.0, "SVM penalty C (LIBSVM default 1).", low=0.0, low_open=True),
        Param("kernel_gamma", "float", 0.0, "RBF kernel width on the [-1, 1]-scaled features; 0 = LIBSVM's default 1/n_features.", low=0.0),
        Param("max_train", "int", 4000, "Most training vertices (a class-balanced random subset of the strips).", low=20, high=1_000_000),
        Param("uv_weight", "float", 1.0, "Weight of the u, v features relative to the height (feature sets with u, v).", low=0.0),
        Param("relief_sign", "enum", "auto", "Raised or engraved relief; auto = the sign of the median height in the coarse region.",
              choices=("auto", "raised", "engraved")),
        Param("max_rounds", "int", 3, "Most classification rounds (each after the first refits the background).", low=1, high=50),
        Param("tol", "float", 0.001, "Stop when fewer than this fraction of patch labels change.", low=0.0, high=1.0),
        Param("refit_margin", "float", 0.5, "Relief grown by this (mesh units), within the coarse region, makes the ignore area of each refit.", low=0.0),
        Param("seed", "int", 0, "Random seed of the training subset and LIBSVM.", low=0),
        Param("boundary", "enum", "step", "Final boundary: 'step' re-decides the vertices within boundary_reach of the SVM's "
              "boundary at the foot of the fitted step profile; 'svm' keeps the SVM's labels.", choices=("step", "svm")),
        Param("boundary_radius", "float", 0.0, "Smoothing width of the height for the mid-height contour, mesh units; "
              "0 = 1.1 x the median distance to the 16th nearest vertex.", low=0.0),
        Param("boundary_reach", "float", 0.0, "How far from the SVM's boundary vertices are re-decided, and the radius the "
              "step's plateau is looked for in, mesh units; 0 = max(2 x boundary_radius, relief height).", low=0.0),
        Param("outside_coarse", "enum", "drop", "Relief regions (mesh-connected) that do not touch the coarse region: "
              "drop them (the coarse contour encloses the relief; misfit at a weakly supported border is not relief) or keep them.",
              choices=("drop", "keep")),
    ),
    returns=("relief_vertices", "rounds", "changed", "relief_height", "strip_width", "n_support", "boundary", "log",
             "seconds"),
)
def _svm_filter(ms, features, smooth_radius, min_gap, planarity_radius, strip_factor, C, kernel_gamma, max_train, uv_weight,
                relief_sign, max_rounds, tol, refit_margin, seed, boundary, boundary_radius, boundary_reach, outside_coarse):
    mds.scan_mesh(ms, NAME)
    t_all = time.perf_counter()
    V, F, N = mds.vertices(ms), mds.faces(ms), mds.normals(ms)
    uv0, patch = patch_parameters(ms, NAME)
    coarse = mds.require_scalar(ms, mds.COARSE, NAME, "compute_selection_by_relief_coarse_per_vertex") > 0.5
    surf, meta = mds.read_background(ms, NAME)
    h = mds.get_quality(ms)
    if h is None:
        raise InputError(f"{NAME}: no vertex quality (heights); run compute_scalar_by_relief_height_per_vertex first")
    fu, fv = mds.get_scalar(ms, mds.FOOT_U), mds.get_scalar(ms, mds.FOOT_V)
    uv = np.column_stack([fu, fv]) if fu is not None and fv is not None else uv0.copy()
    if not (coarse & patch).any():
        raise InputError(f"{NAME}: the coarse region has no vertex inside the patch")
    names = tuple(features.split(","))
    A = vertex_adjacency(F, V.shape[0])
    tree = cKDTree(V)
    if smooth_radius > 0:
        rad = smooth_radius
    else:
        # the ball that holds ~15 neighbours (the noise of hs falls as 1/sqrt of
        # the count); measured by nearest-neighbour distances, which unlike edge
        # lengths are not inflated by the noise on dense scans; never wider than
        # the gaps to keep open
        smp = V[np.random.default_rng(seed).choice(V.shape[0], min(V.shape[0], 5000), replace=False)]
        k = min(16, V.shape[0])
        d16, _ = tree.query(smp, k=[k])
        rad = min(float(np.median(d16)), 0.6 * min_gap)
    dist = core.distance_to_boundary(V, coarse, A)
    pl = None
    if "l" in names:
        pl = planarity_in_radius(V, N, planarity_radius) if planarity_radius > 0 else planarity(V, F, N, 2)
    if relief_sign == "auto":
        sign = 1.0 if np.median(h[coarse & patch]) >= 0 else -1.0
    else:
        sign = 1.0 if relief_sign == "raised" else -1.0
    n_u, n_v = int(meta.get("nu", 16)), int(meta.get("nv", 16))
    gamma_fit = float(meta.get("gamma", 1e-3))
    tension = meta.get("tension", "thin_plate")
    label_prev = None
    rounds_log = []
    res = None
    refitted = False
    for rnd in range(max_rounds):
        t0 = time.perf_counter()
        hsig = sign * h
        H = core.relief_height_estimate(hsig, coarse & patch)
        hs = core.smoothed(hsig, V, rad, tree) if "hs" in names else None
        X = core.build_features(names, uv, hsig, None if pl is None else sign * pl, hs, H, uv_weight)
        try:
            res = core.train_and_classify(X, coarse, dist, strip_factor * H, patch, C, kernel_gamma, max_train, seed)
        except FitError as e:
            raise FitError(f"{NAME}: {e}") from None
        label = res.label
        if outside_coarse == "drop":
            label = touching(label, coarse, A)
        changed = float((label != label_prev)[patch].mean()) if label_prev is not None else 1.0
        entry = {"round": rnd + 1, "relief": int(label.sum()), "changed": changed, "n_support": res.n_support,
                 "relief_height": H, "seconds": time.perf_counter() - t0}
        rounds_log.append(entry)
        log.info("  svm round %d: %d relief vertices, %.3f%% changed, %d support vectors, %.2f s",
                 rnd + 1, entry["relief"], 100 * changed, res.n_support, entry["seconds"])
        label_prev = label
        if changed < tol or rnd == max_rounds - 1:
            break
        # refit with every vertex now labelled background, then new heights
        t1 = time.perf_counter()
        # the refit only gains background data inside the old ignore area (holes,
        # pockets: the paper's point); it never drops data outside it, which at a
        # weakly supported border (a rim) fed false relief back into the fit
        fit = patch & ~(coarse & grow_mask(V, label, refit_margin))
        try:
            surf, rep = fit_background(V, uv0, fit, n_u, n_v, gamma_fit, tension)
        except FitError as e:
            raise FitError(f"{NAME}: refit: {e}") from None
        idx = np.flatnonzero(patch)
        hp, fp, _ = signed_heights(surf, V[idx], uv[idx], N[idx])
        h = np.zeros(V.shape[0])
        h[idx] = hp
        uv[idx] = fp.uv
        refitted = True
        entry["refit_eps_B"] = rep["eps_B"]
        entry["refit_seconds"] = time.perf_counter() - t1
    label = label_prev & patch
    bnd = {"method": boundary}
    if boundary == "step":
        bnd.update(_step_boundary(V, F, uv, sign * h, label, patch, surf, rounds_log[-1]["relief_height"],
                                  boundary_radius, boundary_reach, seed))
        label = bnd.pop("label")
    mds.set_scalar(ms, mds.LABEL, label.astype(np.float64))
    mds.set_selection(ms, label)
    if refitted:
        mds.set_quality(ms, h)
        mds.set_scalar(ms, mds.FOOT_U, uv[:, 0])
        mds.set_scalar(ms, mds.FOOT_V, uv[:, 1])
        mds.write_background(ms, surf, {"gamma": gamma_fit, "tension": tension})
    return {"relief_vertices": int(label.sum()), "rounds": len(rounds_log), "changed": rounds_log[-1]["changed"],
            "relief_height": rounds_log[-1]["relief_height"], "strip_width": res.strip_width,
            "n_support": res.n_support, "boundary": bnd, "log": rounds_log, "seconds": time.perf_counter() - t_all}


def _step_boundary(V, F, uv, h_signed, label, patch, surf, relief_height, radius, reach, seed):
    """Run :func:`refine_boundary` on the vertices' foot points; returns a report dict with the new ``label``."""
    t0 = time.perf_counter()
    q = V.copy()
    idx = np.flatnonzero(patch)
    q[idx] = surf.evaluate(uv[idx])
    if radius <= 0:
        radius = 1.1 * neighbourhood_scale(q[idx], seed=seed)
    auto_reach = reach <= 0
    if auto_reach:
        reach = max(2.0 * radius, relief_height)
    res = refine_boundary(q, F, uv, h_signed, label, patch, radius, reach, seed)
    for _ in range(2):  # a gentle step wider than the automatic reach: look farther
        if not (auto_reach and res.width_at_limit):
            break
        reach *= 2.0
        res = refine_boundary(q, F, uv, h_signed, label, patch, radius, reach, seed)
    out = {"label": res.label, "changed": res.changed, "band": res.band, "radius": radius, "reach": reach,
           "wobble": res.wobble, "seconds": time.perf_counter() - t0}
    if res.fit is None:
        out["skipped"] = res.reason
        log.info("  boundary: kept the SVM's labels (%s)", res.reason)
    else:
        out.update(step_width=res.fit.width, step_offset=res.fit.offset, blur=res.fit.blur, foot=res.fit.foot)
        log.info("  boundary: step width %.3f, foot %.3f from the mid-height contour, %d of %d vertices changed, %.2f s",
                 res.fit.width, res.fit.foot, res.changed, res.band, out["seconds"])
    return out
