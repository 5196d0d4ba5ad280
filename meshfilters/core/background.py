"""The background surface and the height field over it (paper Sec. 3.3, 4.1).

One bicubic B-spline is fitted to the patch vertices outside the ignore area
(:func:`fit_background`); every patch vertex then gets its foot point on it and
its signed height along the surface's outward normal (:func:`signed_heights`).
This module is the one place where heights over a fitted surface are computed
and oriented; the coarse segmentation's refined pass uses it too.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from ..errors import FitError, ParameterError
from .bspline import TENSIONS, BSplineFitter, BSplineSurface, foot_points
from .choice import FitChoice, choose_fit
from .neighbours import fixed_subset

#: eps_B is measured on at most this many fitted points (a fixed random
#: subset): its standard error is then about 0.3 % of it (a mean of |residual|,
#: whose spread is about 0.75 x its mean), negligible against any scanner
#: noise; it is a report, which no stage decides by.  The foot points of
#: 200,000 took 0.26-0.31 s a fit at 400k vertices (two fits a run), of a
#: 2M-vertex fit's whole background seconds.
MEASURE_POINTS = 50_000

#: The background is fitted to at most this many of the points it may use (a
#: fixed random subset): 500 to 2000 points a control point on the nets the
#: choice tries, far more than the noise needs averaging over, where the
#: whole background of a 2M-vertex scan cost 2 s a fit.
FIT_POINTS = 500_000

#: A fit misses its own data where its residuals survive averaging over a
#: neighbourhood: over the ~16 neighbours of :func:`~meshfilters.core.neighbours.neighbourhood_scale`
#: (the centre counted twice) pure noise keeps about a quarter of its typical
#: size; a background too stiff to follow its field keeps most of it (0.8 on
#: a tray's turned-up edges under a 16 x 16 net, where eps_B was 2.7 x the
#: noise).  Above this share of the raw residuals the net is refined.
MISFIT_SHARE = 0.5

#: Refined nets tried, as multiples of the requested one (16 -> 24, 32): the
#: first that fits its data is kept, else the one that misses it least.
NET_STEPS = (1.5, 2.0)

#: Points the misfit is judged on (a fixed random subset of the fitted ones).
MISFIT_POINTS = 30_000


#: How a fit's control net, tension weight and functional are set:
#: ``automatic`` chosen per scan by held-out background (:mod:`~meshfilters.core.choice`),
#: ``paper`` the paper's 16 x 16, gamma 1e-3, thin plate, ``as_given`` the options' own values.
FIT_MODES = ("automatic", "paper", "as_given")


@dataclass(frozen=True)
class FitOptions:
    """The background's control net, tension weight and functional, used as
    given in ``mode`` 'as_given' (:data:`FIT_MODES`; their defaults are the
    paper's: 16 x 16, gamma 1e-3, thin plate); ``adapt_net``: refine that net
    where the fit misses its own data (:func:`misfit`, :data:`NET_STEPS`)."""

    n_u: int = 16
    n_v: int = 16
    gamma: float = 1e-3
    tension: str = "thin_plate"
    adapt_net: bool = True
    mode: str = "automatic"

    def __post_init__(self):
        if self.n_u < 4 or self.n_v < 4:
            raise ParameterError(f"a bicubic control net needs at least 4 x 4 points, got {self.n_u} x {self.n_v}")
        if not self.gamma >= 0:
            raise ParameterError(f"gamma must be >= 0, got {self.gamma}")
        if self.tension not in TENSIONS:
            raise ParameterError(f"tension must be one of {TENSIONS}, got {self.tension!r}")
        if self.mode not in FIT_MODES:
            raise ParameterError(f"mode must be one of {FIT_MODES}, got {self.mode!r}")
        given = [f"{k}={getattr(self, k)!r}" for k in ("n_u", "n_v", "gamma", "tension")
                 if getattr(self, k) != getattr(FitOptions, k)]
        if given and self.mode != "as_given":  # never a value silently ignored
            raise ParameterError(f"{', '.join(given)} would be ignored in mode {self.mode!r} (the net, gamma and "
                                 "tension are chosen there); set mode='as_given' to use them, or leave them out")


#: The paper's setting, as a preset (``FitOptions(mode='paper')`` resolves to it).
PAPER_FIT = FitOptions(16, 16, 1e-3, "thin_plate", adapt_net=False, mode="as_given")


@dataclass(frozen=True)
class FitSummary:
    """What a background fit reports: ``eps_B`` (mean closest-point distance of
    the fitted points, on at most :data:`MEASURE_POINTS` of them) and ``rms``,
    the number of points the surface was fitted to (at most
    :data:`FIT_POINTS`), control points with no data in their support
    (``zero_weakness``), a reciprocal condition estimate and the times (the
    fit's including the choice); ``options`` the fit was made with (mode
    'as_given': what a refit reuses) and the automatic ``choice``, if one was made."""

    eps_B: float
    rms: float
    n_points: int
    zero_weakness: int
    rcond: float
    fit_seconds: float
    measure_seconds: float
    options: FitOptions = PAPER_FIT
    choice: FitChoice | None = None


@dataclass(frozen=True)
class Heights:
    """Foot points and heights of m points: ``height`` (m,) signed along the
    outward normal; ``foot_uv`` (m, 2); ``converged`` (m,) bool; the Newton
    ``iterations``; ``orientation`` +-1, the factor that turned the surface's
    own normal outward."""

    height: np.ndarray
    foot_uv: np.ndarray
    converged: np.ndarray
    iterations: int
    orientation: float


#: Fitters kept by :func:`shared_fitter`: every square net from 4 x 4 to 16 x 16
#: (the coarse stage's stiff and capped nets, the background's), the automatic
#: choice's 16, 24 and 32 in both its tensions, and the refined nets.
SHARED_FITTERS = 24


#: Samples per direction of the fitted background drawn as a mesh (its layer
#: in the MeshSet and the export's background.ply): 96 x 96 vertices show a
#: 16 x 16 bicubic net's shape, a few spans per control point.
BACKGROUND_RESOLUTION = 96


@lru_cache(maxsize=SHARED_FITTERS)
def shared_fitter(n_u: int, n_v: int, tension: str = "thin_plate") -> BSplineFitter:
    """A :class:`BSplineFitter` for the control net, built once and reused by
    every fit on it (its knots and tension matrix do not depend on the data)."""
    return BSplineFitter(n_u, n_v, 3, tension)


def misfit(surface: BSplineSurface, points: np.ndarray, uv: np.ndarray) -> float:
    """How much of a fit's residuals survive averaging over a neighbourhood
    (:data:`MISFIT_SHARE`): median |smoothed residual| / median |residual| of
    the points (m, 3) at parameters ``uv`` (m, 2); about 0.25 for noise alone."""
    from .neighbours import neighbourhood_scale
    from .svm import smoothed

    if points.shape[0] > MISFIT_POINTS:
        keep = fixed_subset(points.shape[0], MISFIT_POINTS)
        points, uv = points[keep], uv[keep]
    S = surface.evaluate(uv)
    r = np.einsum("ij,ij->i", points - S, surface.normals(uv))
    raw = float(np.median(np.abs(r)))
    if not raw > 0:
        return 0.0
    return float(np.median(np.abs(smoothed(r, points, neighbourhood_scale(points))))) / raw


def _fit_net(points, uv, options: FitOptions):
    """The fit on ``options``' net, refined (:data:`NET_STEPS`) while it misses
    its data (:func:`misfit`).  Returns (surface, fit report)."""
    fit = shared_fitter(options.n_u, options.n_v, options.tension).fit(uv, points, options.gamma, measure=False)
    if not options.adapt_net:
        return fit
    best, least = fit, misfit(fit[0], points, uv)
    for step in NET_STEPS if least > MISFIT_SHARE else ():
        nu, nv = int(round(options.n_u * step)), int(round(options.n_v * step))
        try:
            cand = shared_fitter(nu, nv, options.tension).fit(uv, points, options.gamma, measure=False)
        except FitError:
            break  # too few points for a finer net: keep the best so far
        m = misfit(cand[0], points, uv)
        if m < least:
            best, least = cand, m
        if m <= MISFIT_SHARE:
            break
    return best


def fit_background(points: np.ndarray, uv: np.ndarray, fit_mask: np.ndarray,
                   options: FitOptions = FitOptions()) -> tuple[BSplineSurface, FitSummary]:
    """Fit the background to the ``fit_mask`` points and measure it.

    points : (n, 3);  uv : (n, 2) parameters;  fit_mask : (n,) bool.  The
    surface's own shape says the net it was fitted on (``options``' net, or
    a refined one: ``adapt_net``).
    Raises FitError when the fit is ill-posed (too few points, singular system).
    """
    fit_mask = np.asarray(fit_mask, dtype=bool)
    t_fit = time.perf_counter()
    options, choice = resolved(points, uv, fit_mask, options)
    fitted = fixed_subset(np.flatnonzero(fit_mask), FIT_POINTS)
    surf, rep = _fit_net(points[fitted], uv[fitted], options)
    t0 = time.perf_counter()
    idx = fixed_subset(np.flatnonzero(fit_mask), MEASURE_POINTS)
    fp = foot_points(surf, points[idx], uv[idx])
    summary = FitSummary(eps_B=float(fp.distance.mean()), rms=float(np.sqrt(np.mean(fp.distance ** 2))),
                         n_points=rep.n_points, zero_weakness=rep.zero_weakness, rcond=rep.rcond,
                         fit_seconds=t0 - t_fit, measure_seconds=time.perf_counter() - t0,
                         options=options, choice=choice)
    return surf, summary


def resolved(points: np.ndarray, uv: np.ndarray, fit_mask: np.ndarray,
             options: FitOptions) -> tuple[FitOptions, FitChoice | None]:
    """``options`` in mode 'as_given' for this fit, and the automatic choice
    behind them if one was made.  The ignore area the automatic choice holds
    copies of is every point strictly inside the (u, v) square that is not
    fitted (a point beyond the patch has its parameters clamped onto the
    square's border); where no copy hides enough background or nothing can
    be solved (:func:`~meshfilters.core.choice.choose_fit` returns None) the paper's
    setting is used, its net refined where it misses its data (``options.adapt_net``)."""
    if options.mode == "as_given":
        return options, None
    if options.mode == "paper":
        return PAPER_FIT, None
    inside = np.all((uv > 0.0) & (uv < 1.0), axis=1)
    choice = choose_fit(points, uv, fit_mask, inside & ~fit_mask)
    if choice is None:
        return replace(PAPER_FIT, adapt_net=options.adapt_net), None
    return FitOptions(choice.net, choice.net, choice.gamma, choice.tension, adapt_net=False, mode="as_given"), choice


def outward_orientation(surface_normals: np.ndarray, reference: np.ndarray) -> float:
    """+1 if the surface normals agree on average with ``reference`` (a (3,)
    outward direction, or (m, 3) per-point mesh normals), else -1."""
    reference = np.asarray(reference, dtype=np.float64)
    agree = surface_normals @ reference if reference.ndim == 1 else np.einsum("ij,ij->i", surface_normals, reference)
    return 1.0 if agree.mean() >= 0 else -1.0


def signed_heights(surface: BSplineSurface, points: np.ndarray, uv0: np.ndarray,
                   reference: np.ndarray) -> Heights:
    """Foot points of ``points`` (m, 3) on ``surface`` from the start parameters
    ``uv0`` (m, 2) and their heights along the outward normal, positive out of
    the material; ``reference`` orients the normal (see :func:`outward_orientation`)."""
    fp = foot_points(surface, points, uv0)
    orient = outward_orientation(fp.normals, reference) if len(points) else 1.0
    h = orient * np.einsum("ij,ij->i", points - fp.points, fp.normals)
    return Heights(h, fp.uv, fp.converged, fp.iterations, orient)


def patch_heights(surface: BSplineSurface, points: np.ndarray, uv: np.ndarray, patch: np.ndarray,
                  normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, Heights]:
    """:func:`signed_heights` of the patch vertices, spread to all n vertices.

    Returns (height (n,), :func:`extended_heights` outside the patch; foot_uv
    (n, 2), ``uv`` outside the patch; the patch's :class:`Heights`)."""
    idx = np.flatnonzero(patch)
    hp = signed_heights(surface, points[idx], uv[idx], normals[idx])
    h = np.zeros(points.shape[0])
    h[idx] = hp.height
    out = np.flatnonzero(~np.asarray(patch, dtype=bool))
    if out.size:
        h[out] = extended_heights(surface, points[out], uv[out], hp.orientation, hp.height)
    foot_uv = np.array(uv, dtype=np.float64, copy=True)
    foot_uv[idx] = hp.foot_uv
    return h, foot_uv, hp


def extended_heights(surface: BSplineSurface, points: np.ndarray, uv: np.ndarray, orientation: float,
                     measured: np.ndarray) -> np.ndarray:
    """Heights of points beyond the patch (their parametrisation's ``uv`` (m,
    2), clamped to [0, 1]^2: the nearest border parameter for a point past the
    rectangle) over the background's first-order extension: the tangent plane
    there, so the height field runs on continuously past the border instead of
    jumping to 0.  Bounded by the ``measured`` patch heights' range: far from
    the border the extension is a guess, and it must not widen the colour
    range or the histogram MeshLab draws.  0 where nothing was measured."""
    if measured.size == 0:
        return np.zeros(len(points))
    S, n = surface.points_and_normals(np.clip(uv, 0.0, 1.0))
    h = orientation * np.einsum("ij,ij->i", points - S, n)
    return np.clip(h, measured.min(), measured.max())
