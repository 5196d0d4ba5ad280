"""Background surface estimation (paper Sec. 3, 4.1) as filters: the patch
parametrisation, the B-spline fit with an ignore area, and the height field.
The algorithms are :mod:`meshfilters.core.parametrisation` and
:mod:`meshfilters.core.background`."""
from __future__ import annotations

import logging
import time

import numpy as np

from .. import meshset as mds
from ..core.background import FIT_MODES, FitOptions, FitSummary, fit_background, patch_heights
from ..core.bspline import TENSIONS
from ..core.parametrisation import PATCH_MODES, PatchOptions, parametrise_patch
from ..errors import FitError, InputError, ParameterError
from ..io import read_pp
from ..params import Param
from ..registry import register

log = logging.getLogger("meshfilters")

PARAM_NAME = "compute_texcoord_by_relief_plane_per_vertex"
FIT_NAME = "generate_relief_background_bspline"
HEIGHT_NAME = "compute_scalar_by_relief_height_per_vertex"
IGNORE_CHOICES = ("coarse", "label", "selection", "none")


def ignore_mask(ms, filter_name: str, ignore: str) -> np.ndarray:
    """The vertices an ``ignore`` choice leaves out of a fit."""
    n = ms.current_mesh().vertex_number()
    if ignore == "none":
        return np.zeros(n, dtype=bool)
    if ignore == "selection":
        return mds.get_selection(ms)
    if ignore == "label":
        return mds.require_scalar(ms, mds.LABEL, filter_name, "compute_selection_by_relief_svm_per_vertex") > 0.5
    return mds.coarse_region(ms, filter_name)[0]


def _picked_points(points, pp_file):
    pts = read_pp(pp_file) if pp_file else np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] != 3:
        raise InputError(f"{PARAM_NAME}: three_points mode needs exactly 3 points (from 'points' or 'pp_file'), got {pts.shape[0]}")
    return pts


@register(
    name=PARAM_NAME,
    display_name="Relief: Plane Parametrization",
    description=(
        "Parameters (u, v) in [0, 1]^2 for the patch around the relief (paper Sec. 3.2): a plane and a "
        "rectangle, either from three picked points (the first two give one side, the third the height) "
        "or automatic (the plane of the coarse background, the rectangle = the coarse relief's extent plus "
        "a margin of 'margin' x its diameter, or all the data); then a base_ctrl x base_ctrl B-spline fit "
        "and closest-point reparametrisation, repeated while it improves. Writes relief_u, relief_v, relief_patch. "
        "A depth map whose z is in other units than x and y (a relief higher than 1.5 % of the scan's size, as "
        "pixels and depth counts make it) is measured, by this and every later stage, on a copy with z divided "
        "by the factor that brings the relief to 1.5 % of the size (depth_factor); heights stay in z's units. "
        "A scan whose field is sampled evenly in its own units (its steep edges as long as its flat ones, as a "
        "3D scanner's are) is measured as it is where flattening would move its relief's foot points sideways "
        "(a tall relief on a curved field)."
    ),
    params=(
        Param("mode", "enum", "automatic", "How the plane and rectangle are found.", choices=PATCH_MODES),
        Param("points", "points", "", "Three points 'x y z; x y z; x y z' (three_points mode), if no pp_file."),
        Param("pp_file", "path", "", "MeshLab PickPoints .pp file with the three points (three_points mode)."),
        Param("margin", "float", 0.4, "Margin around the coarse relief, as a fraction of its diameter (paper: 1/3 to 1/2).", low=0.0, high=5.0),
        Param("ignore", "enum", "coarse", "Vertices not used for the plane and base fit.", choices=IGNORE_CHOICES),
        Param("base_ctrl", "int", 4, "Control points per direction of the base surface (paper: 4).", low=4, high=12),
        Param("max_rounds", "int", 5, "Most rounds of base fit + closest-point reparametrisation.", low=1, high=50),
    ),
    returns=("patch_vertices", "rounds", "rms_plane", "rms_base", "size_u", "size_v", "depth_factor"),
)
def _parametrise_filter(ms, mode, points, pp_file, margin, ignore, base_ctrl, max_rounds):
    mds.scan_mesh(ms, PARAM_NAME)
    V, N, depth = mds.working_scan(ms)
    if not depth.identity:
        log.info("  a depth map in other z units than x, y: measured on a copy with z / %.3g", depth.factor)
    ign = ignore_mask(ms, PARAM_NAME, ignore)
    if (~ign).sum() < 3:
        raise InputError(f"{PARAM_NAME}: fewer than 3 vertices are outside the ignore area ('{ignore}')")
    picked = depth.to_working(_picked_points(points, pp_file)) if mode == "three_points" else None
    try:
        frame, par = parametrise_patch(V, N.mean(axis=0), ign, PatchOptions(mode, margin, base_ctrl, max_rounds), picked)
    except FitError as e:
        raise FitError(f"{PARAM_NAME}: {e}") from None
    mds.set_scalar(ms, mds.U, par.uv[:, 0])
    mds.set_scalar(ms, mds.V, par.uv[:, 1])
    mds.set_scalar(ms, mds.PATCH, par.patch.astype(np.float64))
    return {"patch_vertices": int(par.patch.sum()), "rounds": par.rounds, "rms_plane": par.rms[0],
            "rms_base": par.rms[-1], "size_u": float(frame.size[0]), "size_v": float(frame.size[1]),
            "depth_factor": depth.factor}


def patch_parameters(ms, filter_name):
    """(uv (n, 2), patch (n,) bool) of the parametrisation filter."""
    u = mds.require_scalar(ms, mds.U, filter_name, PARAM_NAME)
    v = mds.require_scalar(ms, mds.V, filter_name, PARAM_NAME)
    patch = mds.require_scalar(ms, mds.PATCH, filter_name, PARAM_NAME) > 0.5
    return np.column_stack([u, v]), patch


@register(
    name=FIT_NAME,
    display_name="Relief: Fit Background B-Spline",
    description=(
        "Fits one bicubic tensor-product B-spline with open uniform knots to the patch vertices outside "
        "the ignore area, minimising (60000 / m) sum |S(u_i,v_i) - p_i|^2 + gamma * T(S) over the m fitted "
        "points, with T the tension (thin plate: int S_uu^2 + 2 S_uv^2 + S_vv^2) over (u, v) in [0, 1]^2 "
        "(mesh units), so the surface continues smoothly under the relief and gamma smooths the same at any "
        "scan density. By default the tension (thin plate or third derivative), gamma and the net are chosen per "
        "scan by held-out background. Adds the layers relief_background and relief_control_net. Reports eps_B "
        "(mean distance of the fitted points to the surface), the setting used and the control points with zero weakness."
    ),
    params=(
        Param("mode", "enum", "automatic", "automatic: tension, gamma and a net of 16 to 32 per direction chosen by "
              "how well each predicts background hidden beside the ignore area (under copies of it, or nearest its "
              "centre where it covers most of the scan); paper: 16 x 16, gamma 1e-3, "
              "thin plate; as_given: the values below.", choices=FIT_MODES),
        Param("n_u", "int", 16, "Control points along u (as_given).", low=4, high=200),
        Param("n_v", "int", 16, "Control points along v (as_given).", low=4, high=200),
        Param("gamma", "float", 1e-3, "Tension weight (as_given; dimensionless with u, v in [0, 1] and lengths in mesh units).", low=0.0),
        Param("tension", "enum", "thin_plate", "Tension functional (as_given).", choices=TENSIONS),
        Param("ignore", "enum", "coarse", "Vertices left out of the fit: the coarse segmentation, the current relief label, the selection, or none.",
              choices=IGNORE_CHOICES),
        Param("resolution", "int", 96, "Samples per direction of the relief_background display layer.", low=8, high=2048),
        Param("adapt_net", "bool", True, "as_given: refine the control net (1.5 x, then 2 x) where the fit misses its own points "
              "(residuals that survive averaging over ~16 neighbours: a tray's turned-up edge under 16 x 16)."),
    ),
    returns=("eps_B", "rms", "n_points", "zero_weakness", "rcond", "fit_seconds", "measure_seconds", "n_u_used",
             "n_v_used", "gamma_used", "tension_used", "chosen", "held_out_error", "paper_held_out_error",
             "choice_seconds"),
)
def _fit_filter(ms, mode, n_u, n_v, gamma, tension, ignore, resolution, adapt_net):
    mds.scan_mesh(ms, FIT_NAME)
    V, _, depth = mds.working_scan(ms)
    uv, patch = patch_parameters(ms, FIT_NAME)
    fit = patch & ~ignore_mask(ms, FIT_NAME, ignore)
    try:
        surf, summary = fit_background(V, uv, fit, FitOptions(n_u, n_v, gamma, tension, adapt_net, mode))
    except (FitError, ParameterError) as e:
        raise FitError(f"{FIT_NAME}: {e}") from None
    mds.write_background(ms, surf, mds.fit_meta(summary.options), resolution, depth)
    return dict(fit_report(summary), n_u_used=surf.shape[0], n_v_used=surf.shape[1])


def fit_report(summary: FitSummary) -> dict:
    """A fit's summary as the filter reports it: the measures, the setting in
    force and, when it was chosen automatically, the held-out mean absolute residual of
    the choice and of the paper's setting (mesh units, working copy)."""
    ch = summary.choice
    nan = float("nan")
    return {**{k: getattr(summary, k) for k in ("eps_B", "rms", "n_points", "zero_weakness", "rcond", "fit_seconds",
                                                "measure_seconds")},
            "gamma_used": summary.options.gamma, "tension_used": summary.options.tension, "chosen": ch is not None,
            "held_out_error": ch.held_out_error if ch else nan, "paper_held_out_error": ch.paper_error if ch else nan,
            "choice_seconds": ch.seconds if ch else 0.0}


@register(
    name=HEIGHT_NAME,
    display_name="Relief: Height Above Background",
    description=(
        "Foot point of every patch vertex on the fitted background and the signed height (positive along "
        "the outward normal: raised relief; negative: engraved) into vertex quality (beyond the patch: over the background's tangent-plane extension, bounded by the patch's heights, so MeshLab's histogram and colour range see no spike at 0); "
        "the foot-point parameters into relief_foot_u / relief_foot_v."
    ),
    params=(),
    returns=("patch_vertices", "converged", "iterations", "h_min", "h_max", "seconds"),
)
def _height_filter(ms):
    mds.scan_mesh(ms, HEIGHT_NAME)
    t0 = time.perf_counter()
    V, N, depth = mds.working_scan(ms)
    surf, _ = mds.read_background(ms, HEIGHT_NAME, depth)
    uv, patch = patch_parameters(ms, HEIGHT_NAME)
    h, foot_uv, hp = patch_heights(surf, V, uv, patch, N)
    mds.set_heights(ms, h, foot_uv, depth)
    h = depth.heights(h[patch])
    return {"patch_vertices": int(patch.sum()), "converged": float(hp.converged.mean()) if patch.any() else 1.0,
            "iterations": hp.iterations, "h_min": float(h.min()) if h.size else 0.0,
            "h_max": float(h.max()) if h.size else 0.0,
            "seconds": time.perf_counter() - t0}
