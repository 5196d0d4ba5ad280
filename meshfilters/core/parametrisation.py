"""Parametrisation of the relief patch (paper Sec. 3.2).

Two steps: an initial map onto a base surface -- here a plane, through a
:class:`PlaneFrame` -- then a 4x4 B-spline fitted with that map and
closest-point reparametrisation on it, repeated while the fit improves.

The frame is the swappable piece: anything with ``project(points) -> (m, 2)``
(rectangle coordinates, [0, 1]^2 inside the patch) and ``normal_at`` can take its
place (a cylindrical frame for backgrounds that wrap round is the next one).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FitError, ParameterError
from .bspline import BSplineFitter, foot_points
from .neighbours import fixed_subset


@dataclass(frozen=True)
class PlaneFrame:
    """A rectangle in a plane: ``x = origin + a * size[0] * e1 + b * size[1] * e2``
    for (a, b) in [0, 1]^2; ``normal = e1 x e2`` points out of the material.

    origin, e1, e2, normal : (3,) float;  size : (2,) float (mesh units)
    """

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    size: np.ndarray

    def plane_coords(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) -> (m, 3): coordinates along e1, e2 (mesh units) and height along the normal."""
        d = np.asarray(points, dtype=np.float64) - self.origin
        return np.column_stack([d @ self.e1, d @ self.e2, d @ self.normal])

    def project(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) -> (m, 2) rectangle coordinates; [0, 1]^2 is the patch."""
        c = self.plane_coords(points)
        return c[:, :2] / self.size

    def lift(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, dtype=np.float64)
        return self.origin + (uv[:, :1] * self.size[0]) * self.e1 + (uv[:, 1:2] * self.size[1]) * self.e2


def _unit(v, what):
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-12:
        raise FitError(f"{what} is degenerate (zero length)")
    return v / n


def frame_from_three_points(points3: np.ndarray, normal_hint: np.ndarray | None = None) -> PlaneFrame:
    """The paper's user frame: points 0 and 1 give one side of the rectangle, point 2 its height.

    points3 : (3, 3) float.  normal_hint : (3,) the outward direction (e.g. the
    mean vertex normal); the frame is flipped, keeping the same rectangle, to agree.
    """
    p = np.asarray(points3, dtype=np.float64)
    if p.shape != (3, 3):
        raise FitError(f"three points are needed for the plane, got an array of shape {p.shape}")
    p0, p1, p2 = p
    e1 = _unit(p1 - p0, "the side from point 1 to point 2")
    n = np.cross(e1, p2 - p0)
    n = _unit(n, "the plane of the three points (they are collinear)")
    origin = p0
    if normal_hint is not None and np.dot(n, normal_hint) < 0:
        # keep e2 towards the third point, so flip e1 (start the side at point 1)
        n, e1, origin = -n, -e1, p1
    e2 = np.cross(n, e1)
    height = float(np.dot(p2 - origin, e2))
    length = float(np.linalg.norm(p1 - p0))
    if height <= 1e-12 * max(length, 1.0):
        raise FitError("the third point must lie off the line through the first two")
    return PlaneFrame(origin, e1, e2, n, np.array([length, height]))


def fit_plane(points: np.ndarray, normal_hint: np.ndarray | None = None):
    """Least-squares plane. points : (m, 3) -> centroid (3,), axes (3, 3) rows e1, e2, n
    (e1 the direction of largest spread; n oriented along ``normal_hint``)."""
    P = np.asarray(points, dtype=np.float64)
    if P.shape[0] < 3:
        raise FitError(f"a plane needs at least 3 points, got {P.shape[0]}")
    c = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    e1, e2, n = vt[0], vt[1], vt[2]
    if normal_hint is not None and np.dot(n, normal_hint) < 0:
        n = -n
    e2 = np.cross(n, e1)
    return c, np.vstack([e1, e2, n])


def frame_around(plane_points: np.ndarray, relief_points: np.ndarray, margin: float,
                 normal_hint: np.ndarray | None = None) -> PlaneFrame:
    """Automatic frame: the plane of ``plane_points`` (the coarse background),
    the rectangle = bounding box of ``relief_points`` in that plane, aligned with
    their principal axes, grown on every side by ``margin`` x the relief diameter
    (the paper: 1/3 to 1/2)."""
    c, ax = fit_plane(plane_points, normal_hint)
    n = ax[2]
    R = np.asarray(relief_points, dtype=np.float64)
    if R.shape[0] < 3:
        raise FitError(f"the relief region has {R.shape[0]} vertices; at least 3 are needed to place the rectangle")
    d = R - c
    xy = np.column_stack([d @ ax[0], d @ ax[1]])
    xy0 = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy0, full_matrices=False)
    a1 = vt[0][0] * ax[0] + vt[0][1] * ax[1]
    a1 = a1 / np.linalg.norm(a1)
    a2 = np.cross(n, a1)
    q = np.column_stack([d @ a1, d @ a2])
    lo, hi = q.min(axis=0), q.max(axis=0)
    diam = float(np.linalg.norm(hi - lo))
    lo = lo - margin * diam
    hi = hi + margin * diam
    origin = c + lo[0] * a1 + lo[1] * a2
    return PlaneFrame(origin, a1, a2, n, hi - lo)


def _rectangle(P: np.ndarray, c: np.ndarray, e1: np.ndarray, e2: np.ndarray, normal: np.ndarray) -> PlaneFrame:
    """Rectangle around all of ``P`` in the plane through ``c`` spanned by ``e1``, ``e2``."""
    d = P - c
    q = np.column_stack([d @ e1, d @ e2])
    lo, hi = q.min(axis=0), q.max(axis=0)
    pad = 0.02 * (hi - lo) + 1e-9  # so edge points project inside, not clamped onto the border
    lo, hi = lo - pad, hi + pad
    return PlaneFrame(c + lo[0] * e1 + lo[1] * e2, e1, e2, normal, hi - lo)


def frame_all(points: np.ndarray, normal_hint: np.ndarray | None = None) -> PlaneFrame:
    """Rectangle around all the data, in its least-squares plane."""
    P = np.asarray(points, dtype=np.float64)
    c, ax = fit_plane(P, normal_hint)
    return _rectangle(P, c, ax[0], ax[1], ax[2])


#: An axis frame replaces the least-squares plane's only if this much larger a
#: share of the vertex normals faces it (:func:`graph_frame`).
GRAPH_GAIN = 0.01


def _frame_along(P: np.ndarray, normal: np.ndarray) -> PlaneFrame:
    """Rectangle around all the data in the plane through its centroid with ``normal``."""
    e1 = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return _rectangle(P, P.mean(axis=0), e1, np.cross(normal, e1), normal)


def graph_frame(points: np.ndarray, normal_hint: np.ndarray | None = None,
                normals: np.ndarray | None = None) -> PlaneFrame:
    """The frame over which the scan is a height field: the least-squares plane
    (:func:`frame_all`), unless a coordinate axis has :data:`GRAPH_GAIN` more
    of the vertex normals facing it.  A depth map in pixels and depth counts
    (z in other units than x and y) is a graph over its own (x, y) plane, but a
    tilt or a bowl that the units exaggerate can fold it over the least-squares
    plane, where no Monge patch can follow it.  An axis frame faces the way
    most of the normals do (outward, for a mesh's vertex normals), whatever
    ``normal_hint`` says.  normals : (n, 3), optional."""
    frame = frame_all(points, normal_hint)
    if normals is None:
        return frame
    N = np.asarray(normals, dtype=np.float64)
    best, share = frame, float(np.mean(N @ frame.normal > 0))
    for axis in np.eye(3):
        # the way most normals face: a bowl the units exaggerate can stand the
        # least-squares plane on its side, across the axis the scan faces
        along = N @ axis
        facing, away = float(np.mean(along > 0)), float(np.mean(along < 0))
        if away > facing:
            axis, facing = -axis, away
        if facing > share + GRAPH_GAIN:
            best, share = _frame_along(np.asarray(points, dtype=np.float64), axis), facing
    return best


@dataclass
class Parametrisation:
    """uv : (n, 2) parameters ([0, 1]^2; meaningful where ``patch``);
    patch : (n,) bool inside the rectangle; rms : RMS distance of the fitting
    points to the base surface per round (round 0 = the plane)."""

    uv: np.ndarray
    patch: np.ndarray
    rms: list
    rounds: int


def parametrise(points: np.ndarray, frame, fit_mask: np.ndarray | None = None, base_ctrl: int = 4,
                max_rounds: int = 3, gamma: float = 1e-3, improve: float = 0.05,
                max_fit_points: int = 30_000, seed: int = 0) -> Parametrisation:
    """Initial projection by ``frame``, then closest-point reparametrisation on a
    ``base_ctrl`` x ``base_ctrl`` B-spline fitted to the ``fit_mask`` points of the
    patch; refit + reproject is repeated while the RMS distance of the fitting
    points drops by more than ``improve`` (relative), at most ``max_rounds``.

    The rounds run on at most ``max_fit_points`` fitting points (a fixed random
    subset: a 4x4 surface is determined by far fewer); every patch vertex is
    then projected once onto the final base surface.

    points : (n, 3) float, fit_mask : (n,) bool (default: all).
    """
    P = np.asarray(points, dtype=np.float64)
    uv = frame.project(P)
    patch = np.all((uv >= 0.0) & (uv <= 1.0), axis=1)
    fm = patch if fit_mask is None else (patch & np.asarray(fit_mask, dtype=bool))
    if fm.sum() < base_ctrl * base_ctrl:
        raise FitError(f"only {int(fm.sum())} background points inside the rectangle; at least {base_ctrl * base_ctrl} are needed")
    uv = np.clip(uv, 0.0, 1.0)
    sub = fixed_subset(np.flatnonzero(fm), max_fit_points, seed)
    h = frame.plane_coords(P[sub])[:, 2]
    rms = [float(np.sqrt(np.mean((h - h.mean()) ** 2)))]
    fitter = BSplineFitter(base_ctrl, base_ctrl)
    uv_sub = uv[sub]
    best = None
    rounds = 0
    for _ in range(max_rounds):
        surf, _ = fitter.fit(uv_sub, P[sub], gamma, measure=False)
        fp = foot_points(surf, P[sub], uv_sub)
        r = float(np.sqrt(np.mean(fp.distance ** 2)))
        rounds += 1
        if best is not None and r >= rms[-1]:
            break  # no longer improving: keep the previous surface
        best = surf
        improved = (rms[-1] - r) / max(rms[-1], 1e-300)
        rms.append(r)
        uv_sub = fp.uv
        if improved < improve:
            break
    idx = np.flatnonzero(patch)
    fp = foot_points(best, P[idx], uv[idx])
    uv[idx] = fp.uv
    # the patch is where the closest point on the base surface lies inside the
    # rectangle: a vertex whose foot point is clamped onto the border has a
    # tangential offset and no valid parameter
    inside = np.all((fp.uv > 0.0) & (fp.uv < 1.0), axis=1)
    patch[idx[~inside]] = False
    return Parametrisation(uv=uv, patch=patch, rms=rms, rounds=rounds)


PATCH_MODES = ("automatic", "three_points", "all_data")


@dataclass(frozen=True)
class PatchOptions:
    """How the patch is parametrised.  mode : 'automatic' (the plane of the
    background outside the ignore area, the rectangle = the ignored relief's
    extent plus ``margin`` x its diameter; all the data when nothing is
    ignored), 'three_points' (the paper's picked points: the first two give
    one side, the third the height) or 'all_data';  base_ctrl x base_ctrl base
    surface, at most ``max_rounds`` rounds of fit + closest-point
    reparametrisation (the paper: 4 x 4)."""

    mode: str = "automatic"
    margin: float = 0.4
    base_ctrl: int = 4
    max_rounds: int = 5

    def __post_init__(self):
        if self.mode not in PATCH_MODES:
            raise ParameterError(f"mode must be one of {PATCH_MODES}, got {self.mode!r}")
        if not (self.margin >= 0 and self.base_ctrl >= 4 and self.max_rounds >= 1):
            raise ParameterError("PatchOptions needs margin >= 0, base_ctrl >= 4 and max_rounds >= 1")


def patch_frame(points: np.ndarray, normal_hint: np.ndarray, ignore: np.ndarray, options: PatchOptions,
                picked: np.ndarray | None = None) -> PlaneFrame:
    """The plane and rectangle of :class:`PatchOptions` (``picked`` : (3, 3)
    for 'three_points')."""
    P = np.asarray(points, dtype=np.float64)
    ignore = np.asarray(ignore, dtype=bool)
    if options.mode == "three_points":
        if picked is None:
            raise FitError("three_points mode needs the three picked points")
        return frame_from_three_points(picked, normal_hint)
    if options.mode == "all_data" or not ignore.any():
        return frame_all(P, normal_hint)
    return frame_around(P[~ignore], P[ignore], options.margin, normal_hint)


def parametrise_patch(points: np.ndarray, normal_hint: np.ndarray, ignore: np.ndarray,
                      options: PatchOptions = PatchOptions(),
                      picked: np.ndarray | None = None) -> tuple[PlaneFrame, Parametrisation]:
    """The frame (:func:`patch_frame`) and the patch's parameters, with the base
    surface fitted to the vertices outside ``ignore`` (n,) bool."""
    ignore = np.asarray(ignore, dtype=bool)
    if (~ignore).sum() < 3:
        raise FitError("fewer than 3 vertices are outside the ignore area")
    frame = patch_frame(points, normal_hint, ignore, options, picked)
    par = parametrise(points, frame, fit_mask=~ignore, base_ctrl=options.base_ctrl, max_rounds=options.max_rounds)
    if not par.patch.any():
        raise FitError("the rectangle contains no vertex")
    return frame, par
