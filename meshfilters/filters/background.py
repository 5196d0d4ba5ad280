"""Background surface estimation (paper Sec. 3, 4.1): parametrisation, the
B-spline fit with an ignore area, and the relief height field."""
from __future__ import annotations

import time

import numpy as np

from .. import meshset as mds
from ..core.bspline import TENSIONS, BSplineFitter, foot_points
from ..core.parametrisation import frame_all, frame_around, frame_from_three_points, parametrise
from ..errors import FitError, InputError
from ..io import read_pp
from ..params import Param
from ..registry import register

PARAM_NAME = "compute_texcoord_by_relief_plane_per_vertex"
FIT_NAME = "generate_relief_background_bspline"
HEIGHT_NAME = "compute_scalar_by_relief_height_per_vertex"


def ignore_mask(ms, filter_name: str, ignore: str) -> np.ndarray:
    n = ms.current_mesh().vertex_number()
    if ignore == "none":
        return np.zeros(n, dtype=bool)
    if ignore == "selection":
        return mds.get_selection(ms)
    if ignore == "label":
        return mds.require_scalar(ms, mds.LABEL, filter_name, "compute_selection_by_relief_svm_per_vertex") > 0.5
    return mds.require_scalar(ms, mds.COARSE, filter_name, "compute_selection_by_relief_coarse_per_vertex") > 0.5


@register(
    name=PARAM_NAME,
    display_name="Relief: Plane Parametrization",
    description=(
        "Parameters (u, v) in [0, 1]^2 for the patch around the relief (paper Sec. 3.2): a plane and a "
        "rectangle, either from three picked points (the first two give one side, the third the height) "
        "or automatic (the plane of the coarse background, the rectangle = the coarse relief's extent plus "
        "a margin of 'margin' x its diameter, or all the data); then a base_ctrl x base_ctrl B-spline fit "
        "and closest-point reparametrisation, repeated while it improves. Writes relief_u, relief_v, relief_patch."
    ),
    params=(
        Param("mode", "enum", "automatic", "How the plane and rectangle are found.", choices=("automatic", "three_points", "all_data")),
        Param("points", "points", "", "Three points 'x y z; x y z; x y z' (three_points mode), if no pp_file."),
        Param("pp_file", "path", "", "MeshLab PickPoints .pp file with the three points (three_points mode)."),
        Param("margin", "float", 0.4, "Margin around the coarse relief, as a fraction of its diameter (paper: 1/3 to 1/2).", low=0.0, high=5.0),
        Param("ignore", "enum", "coarse", "Vertices not used for the plane and base fit.", choices=("coarse", "label", "selection", "none")),
        Param("base_ctrl", "int", 4, "Control points per direction of the base surface (paper: 4).", low=4, high=12),
        Param("max_rounds", "int", 5, "Most rounds of base fit + closest-point reparametrisation.", low=1, high=50),
    ),
    returns=("patch_vertices", "rounds", "rms_plane", "rms_base", "size_u", "size_v"),
)
def _parametrise_filter(ms, mode, points, pp_file, margin, ignore, base_ctrl, max_rounds):
    mds.scan_mesh(ms, PARAM_NAME)
    V, N = mds.vertices(ms), mds.normals(ms)
    hint = N.mean(axis=0)
    ign = ignore_mask(ms, PARAM_NAME, ignore)
    bg = ~ign
    if bg.sum() < 3:
        raise InputError(f"{PARAM_NAME}: fewer than 3 vertices are outside the ignore area ('{ignore}')")
    if mode == "three_points":
        pts = read_pp(pp_file) if pp_file else np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if pts.shape[0] != 3:
            raise InputError(f"{PARAM_NAME}: three_points mode needs exactly 3 points (from 'points' or 'pp_file'), got {pts.shape[0]}")
        frame = frame_from_three_points(pts, hint)
    elif mode == "all_data":
        frame = frame_all(V, hint)
    else:
        if not ign.any():
            frame = frame_all(V, hint)
        else:
            frame = frame_around(V[bg], V[ign], margin, hint)
    par = parametrise(V, frame, fit_mask=bg, base_ctrl=base_ctrl, max_rounds=max_rounds)
    if par.patch.sum() == 0:
        raise InputError(f"{PARAM_NAME}: the rectangle contains no vertex")
    mds.set_scalar(ms, mds.U, par.uv[:, 0])
    mds.set_scalar(ms, mds.V, par.uv[:, 1])
    mds.set_scalar(ms, mds.PATCH, par.patch.astype(np.float64))
    return {"patch_vertices": int(par.patch.sum()), "rounds": par.rounds, "rms_plane": par.rms[0],
            "rms_base": par.rms[-1], "size_u": float(frame.size[0]), "size_v": float(frame.size[1])}


def patch_parameters(ms, filter_name):
    u = mds.require_scalar(ms, mds.U, filter_name, PARAM_NAME)
    v = mds.require_scalar(ms, mds.V, filter_name, PARAM_NAME)
    patch = mds.require_scalar(ms, mds.PATCH, filter_name, PARAM_NAME) > 0.5
    return np.column_stack([u, v]), patch


def fit_background(V, uv, fit, n_u, n_v, gamma, tension, measure_points: int = 200_000):
    """Fit and measure: returns (surface, report dict).  Pure arrays in, arrays out.

    eps_B (mean closest-point distance of the fitted points) is measured on at
    most ``measure_points`` of them (a fixed random subset; its standard error
    is then negligible against the noise)."""
    fitter = BSplineFitter(n_u, n_v, 3, tension)
    surf, rep = fitter.fit(uv[fit], V[fit], gamma)
    t0 = time.perf_counter()
    idx = np.flatnonzero(fit)
    if idx.size > measure_points:
        idx = np.sort(np.random.default_rng(0).choice(idx, measure_points, replace=False))
    fp = foot_points(surf, V[idx], uv[idx])
    return surf, {"eps_B": float(fp.distance.mean()), "rms": float(np.sqrt(np.mean(fp.distance ** 2))),
                  "n_points": rep.n_points, "zero_weakness": rep.zero_weakness, "rcond": rep.rcond,
                  "fit_seconds": rep.seconds, "measure_seconds": time.perf_counter() - t0}


@register(
    name=FIT_NAME,
    display_name="Relief: Fit Background B-Spline",
    description=(
        "Fits one bicubic tensor-product B-spline with open uniform knots to the patch vertices outside "
        "the ignore area, minimising sum |S(u_i,v_i) - p_i|^2 + gamma * T(S) with T the thin-plate tension "
        "int S_uu^2 + 2 S_uv^2 + S_vv^2 over (u, v) in [0, 1]^2 (mesh units), so the surface continues "
        "smoothly under the relief. Adds the layers relief_background and relief_control_net. Reports eps_B "
        "(mean distance of the fitted points to the surface) and the control points with zero weakness."
    ),
    params=(
        Param("n_u", "int", 16, "Control points along u.", low=4, high=200),
        Param("n_v", "int", 16, "Control points along v.", low=4, high=200),
        Param("gamma", "float", 1e-3, "Tension weight (dimensionless with u, v in [0, 1] and lengths in mesh units).", low=0.0),
        Param("tension", "enum", "thin_plate", "Tension functional.", choices=TENSIONS),
        Param("ignore", "enum", "coarse", "Vertices left out of the fit: the coarse segmentation, the current relief label, the selection, or none.",
              choices=("coarse", "label", "selection", "none")),
        Param("resolution", "int", 96, "Samples per direction of the relief_background display layer.", low=8, high=2048),
    ),
    returns=("eps_B", "rms", "n_points", "zero_weakness", "rcond", "fit_seconds"),
)
def _fit_filter(ms, n_u, n_v, gamma, tension, ignore, resolution):
    mds.scan_mesh(ms, FIT_NAME)
    V = mds.vertices(ms)
    uv, patch = patch_parameters(ms, FIT_NAME)
    fit = patch & ~ignore_mask(ms, FIT_NAME, ignore)
    try:
        surf, rep = fit_background(V, uv, fit, n_u, n_v, gamma, tension)
    except FitError as e:
        raise FitError(f"{FIT_NAME}: {e}") from None
    mds.write_background(ms, surf, {"gamma": gamma, "tension": tension}, resolution)
    return rep


def signed_heights(surf, V, uv0, normals):
    """Foot points and signed heights along the background's outward normal.

    V : (m, 3), uv0 : (m, 2) start parameters, normals : (m, 3) mesh vertex
    normals (used only to orient the background normal).
    Returns (h (m,), FootPoints, orientation +-1).
    """
    fp = foot_points(surf, V, uv0)
    orient = 1.0 if np.einsum("ij,ij->i", fp.normals, normals).mean() >= 0 else -1.0
    h = orient * np.einsum("ij,ij->i", V - fp.points, fp.normals)
    return h, fp, orient


@register(
    name=HEIGHT_NAME,
    display_name="Relief: Height Above Background",
    description=(
        "Foot point of every patch vertex on the fitted background and the signed height (positive along "
        "the outward normal: raised relief; negative: engraved) into vertex quality (0 outside the patch); "
        "the foot-point parameters into relief_foot_u / relief_foot_v."
    ),
    params=(),
    returns=("patch_vertices", "converged", "iterations", "h_min", "h_max", "seconds"),
)
def _height_filter(ms):
    mds.scan_mesh(ms, HEIGHT_NAME)
    t0 = time.perf_counter()
    surf, _ = mds.read_background(ms, HEIGHT_NAME)
    V, N = mds.vertices(ms), mds.normals(ms)
    uv, patch = patch_parameters(ms, HEIGHT_NAME)
    idx = np.flatnonzero(patch)
    h_p, fp, _ = signed_heights(surf, V[idx], uv[idx], N[idx])
    h = np.zeros(V.shape[0])
    h[idx] = h_p
    fu, fv = uv[:, 0].copy(), uv[:, 1].copy()
    fu[idx], fv[idx] = fp.uv[:, 0], fp.uv[:, 1]
    mds.set_quality(ms, h)
    mds.set_scalar(ms, mds.FOOT_U, fu)
    mds.set_scalar(ms, mds.FOOT_V, fv)
    return {"patch_vertices": int(idx.size), "converged": float(fp.converged.mean()) if idx.size else 1.0,
            "iterations": fp.iterations, "h_min": float(h_p.min()), "h_max": float(h_p.max()),
            "seconds": time.perf_counter() - t0}
