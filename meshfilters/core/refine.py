"""SVM refinement of the segmentation with background refits (paper Sec. 4.2).

Each round trains LIBSVM's RBF C-SVC on strips either side of the coarse
boundary (:mod:`meshfilters.core.svm`), classifies every patch vertex, and --
until fewer than ``tol`` of the labels change -- refits the background with
every vertex now labelled background (holes, pockets) and recomputes the
heights.  Pure numpy/scipy/scikit-learn.

The settings the README's ablation settled (feature ``hs``, C = 1, LIBSVM's
kernel width, strips of 3.3 x the relief height, 4000 training vertices,
relief regions off the coarse region dropped) are fields of
:class:`RefineOptions` with those defaults, not filter parameters.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from ..errors import FitError, ParameterError
from . import svm
from .background import FitOptions, fit_background, patch_heights
from .bspline import BSplineSurface
from .coarse import GIVE_THE_REGION
from .neighbours import DEPTH_TARGET_SHARE, mean_spacing, near_mask, neighbourhood_scale, relief_length, scan_size
from .planarity import planarity, planarity_radius
from .topology import components_touching, vertex_adjacency

log = logging.getLogger("meshfilters")

#: The smoothing ball of the ``hs`` feature is at most this fraction of the
#: narrowest gap to keep open: a ball wider than ~half a pocket's mouth
#: averages the walls on both sides into it and bridges the gap.
GAP_FRACTION = 0.6

#: The automatic ``min_gap`` and ``refit_margin`` are these shares of the scan's
#: size (:func:`~meshfilters.core.neighbours.scan_size`): at most 1.0 and 0.5
#: mm on the generator's scans (size 90 mm on the plane, 97-103 mm on the
#: curved backgrounds, whose 1.2 mm pocket mouths a larger smoothing bridges),
#: 0.22 and 0.11 mm on a 25 mm coin.  Shares, not millimetres, so that the
#: labels do not depend on the units.
MIN_GAP_SHARE = 0.0097
REFIT_MARGIN_SHARE = 0.0049

#: The distances to the coarse boundary are searched this many strip widths
#: of the first round out (beyond: inf); a later round whose relief height
#: estimate widens the strips past them searches again.
DISTANCE_STRIPS = 2.0


@dataclass(frozen=True)
class RefineOptions:
    """Options of :func:`refine_segmentation`.

    min_gap : narrowest background gap (a pocket's mouth, a hole) the height
        smoothing must not bridge, mesh units; 0 = :data:`MIN_GAP_SHARE` of the
        scan's size (:func:`~meshfilters.core.neighbours.scan_size`).
    smooth_radius : radius of the ``hs`` smoothing; 0 = the median distance to
        the 16th nearest vertex, at most ``GAP_FRACTION`` x ``min_gap``.
    max_rounds, tol : at most this many classification rounds; stop when fewer
        than ``tol`` of the patch labels change.
    refit_margin : the relief grown by this, within the coarse region, is the
        ignore area of each refit (mesh units); negative = :data:`REFIT_MARGIN_SHARE`
        of the scan's size.
    seed : random seed of the training subset, LIBSVM and the scale sample.
    The remaining fields are the ablation's settled choices (module notes).
    """

    min_gap: float = 0.0
    smooth_radius: float = 0.0
    max_rounds: int = 3
    tol: float = 1e-3
    refit_margin: float = -1.0
    seed: int = 0
    features: str = "hs"
    C: float = 1.0
    kernel_gamma: float = 0.0
    strip_factor: float = 3.3
    max_train: int = svm.MAX_TRAIN
    uv_weight: float = 1.0
    planarity_radius: float = 0.0
    outside_coarse: str = "drop"

    def __post_init__(self):
        if self.features not in svm.FEATURE_SETS:
            raise ParameterError(f"features must be one of {svm.FEATURE_SETS}, got {self.features!r}")
        if self.outside_coarse not in ("drop", "keep"):
            raise ParameterError(f"outside_coarse must be 'drop' or 'keep', got {self.outside_coarse!r}")
        checks = {"max_rounds >= 1": self.max_rounds >= 1, "min_gap >= 0": self.min_gap >= 0,
                  "C > 0": self.C > 0, "0 <= tol <= 1": 0 <= self.tol <= 1, "strip_factor > 0": self.strip_factor > 0,
                  "max_train >= 20": self.max_train >= 20, "smooth_radius >= 0": self.smooth_radius >= 0,
                  "refit_margin >= 0 or -1": self.refit_margin >= 0 or self.refit_margin == -1.0, "kernel_gamma >= 0": self.kernel_gamma >= 0}
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ParameterError(f"RefineOptions needs {', '.join(bad)}")


@dataclass(frozen=True)
class RoundReport:
    """One classification round: relief vertices, fraction of patch labels
    changed, support vectors, the relief height estimate, its time; and when
    a refit followed, the refit's eps_B and time (NaN otherwise)."""

    round: int
    relief: int
    changed: float
    n_support: int
    relief_height: float
    seconds: float
    refit_eps_B: float = float("nan")
    refit_seconds: float = float("nan")


@dataclass(frozen=True)
class Refinement:
    """Result of :func:`refine_segmentation`: ``label`` (n,) bool relief;
    ``height`` (n,) and ``foot_uv`` (n, 2) over ``surface`` (the last refit, or
    the input surface when no refit ran: ``refitted``); the ``rounds``; the
    last ``relief_height`` (mesh units), ``strip_width``, ``n_support``; the
    smoothing radius used; the ``sign`` used (see :func:`resolve_sign`);
    total seconds; ``diverged``: the last round changed more labels than the
    one before (:func:`_diverges`), whose labels and background were kept."""

    label: np.ndarray
    height: np.ndarray
    foot_uv: np.ndarray
    surface: BSplineSurface
    refitted: bool
    rounds: tuple[RoundReport, ...]
    relief_height: float
    strip_width: float
    n_support: int
    smooth_radius: float
    sign: float
    seconds: float
    diverged: bool = False


@dataclass
class _Scan:
    """What every round needs of the scan, computed once."""

    points: np.ndarray
    normals: np.ndarray
    uv0: np.ndarray
    patch: np.ndarray
    coarse: np.ndarray
    sign: float
    adjacency: object
    tree: cKDTree
    dist: np.ndarray  # to the coarse boundary, inf beyond dist_limit
    dist_limit: float
    planarity: np.ndarray | None
    radius: float
    refit_margin: float
    size: float  # the scan's size (:func:`~meshfilters.core.neighbours.scan_size`), which caps the strips
    names: tuple[str, ...] = field(default=())
    ball: object = None  # the ``hs`` smoothing's neighbourhoods (svm.ball_neighbours), built once


def resolve_sign(sign: float, height: np.ndarray, region: np.ndarray) -> float:
    """The relief's sign for the SVM: ``sign`` as the coarse stage stored it,
    except that a +1 region whose heights are mostly below the background is
    engraved: a 0/1 coarse region (written before the sign was stored in it,
    or by hand) cannot say so itself."""
    if sign > 0 and region.any() and np.median(height[region]) < 0:
        return -1.0
    return float(np.sign(sign) or 1.0)


def scan_lengths(size: float, options: RefineOptions) -> tuple[float, float]:
    """``min_gap`` and ``refit_margin`` (see :class:`RefineOptions`), the
    automatic ones from the scan's ``size`` (:func:`~meshfilters.core.neighbours.scan_size`)."""
    return (options.min_gap if options.min_gap > 0 else MIN_GAP_SHARE * size,
            options.refit_margin if options.refit_margin >= 0 else REFIT_MARGIN_SHARE * size)


def strip_width(height: float, size: float, n: int, options: RefineOptions) -> float:
    """The training strips' width for a relief of ``height`` on a scan of
    ``size`` and ``n`` vertices: ``strip_factor`` times the height as a length
    (:func:`~meshfilters.core.neighbours.relief_length`, at least a few mean
    vertex spacings, :func:`~meshfilters.core.neighbours.mean_spacing`)."""
    return options.strip_factor * relief_length(height, size, mean_spacing(size, n))


def smoothing_radius(points: np.ndarray, tree: cKDTree, options: RefineOptions, min_gap: float) -> float:
    """The ``hs`` smoothing radius (see :class:`RefineOptions`)."""
    if options.smooth_radius > 0:
        return options.smooth_radius
    scale = neighbourhood_scale(points, seed=options.seed, tree=tree)
    return min(scale, GAP_FRACTION * min_gap)


def _prepare(points, faces, normals, uv0, patch, coarse, sign, height, options) -> _Scan:
    svm.start_import()  # beside the C work below
    names = tuple(options.features.split(","))
    tree = cKDTree(points)
    A = vertex_adjacency(faces, points.shape[0])
    pl = None
    if "l" in names:
        pl = (planarity_radius(points, normals, options.planarity_radius) if options.planarity_radius > 0
              else planarity(points, faces, normals, 2))
    size = scan_size(points, tree, options.seed)  # the automatic lengths' and the strips' cap
    min_gap, refit_margin = scan_lengths(size, options)
    radius = smoothing_radius(points, tree, options, min_gap)
    ball = svm.ball_neighbours(points, radius, tree) if "hs" in names else None
    sign = resolve_sign(sign, height, coarse & patch)
    limit = DISTANCE_STRIPS * strip_width(svm.relief_height_estimate(sign * height, coarse & patch), size,
                                          points.shape[0], options)
    return _Scan(points, normals, uv0, patch, coarse, sign, A, tree, svm.distance_to_boundary(points, coarse, A, limit),
                 limit, pl, radius, refit_margin, size, names, ball)


def _distances(scan: _Scan, strip: float) -> np.ndarray:
    """The distances to the coarse boundary, searched again if ``strip`` reaches past them."""
    if strip >= scan.dist_limit:  # (the search is strict: a distance equal to the limit is not found)
        scan.dist_limit = DISTANCE_STRIPS * strip
        scan.dist = svm.distance_to_boundary(scan.points, scan.coarse, scan.adjacency, scan.dist_limit)
    return scan.dist


def _classify(scan: _Scan, height: np.ndarray, foot_uv: np.ndarray, options: RefineOptions):
    """One SVM round: (label (n,) bool, relief height, SVMResult)."""
    hsig = scan.sign * height
    H = svm.relief_height_estimate(hsig, scan.coarse & scan.patch)
    hs = svm.smoothed(hsig, scan.points, scan.radius, ball=scan.ball) if scan.ball is not None else None
    pl = None if scan.planarity is None else scan.sign * scan.planarity
    X = svm.build_features(scan.names, foot_uv, hsig, pl, hs, H, options.uv_weight)
    strip = strip_width(H, scan.size, scan.points.shape[0], options)  # a tall relief's as its flattened copy's
    try:
        res = svm.train_and_classify(X, scan.coarse, _distances(scan, strip), strip, scan.patch, options.C,
                                     options.kernel_gamma, options.max_train, options.seed)
    except FitError as e:  # empty strips: say what that means and what to do
        raise FitError(f"{e} within {strip:.3g} of the coarse boundary ({options.strip_factor:g} x the relief "
                       f"height in the coarse region, {H:.3g}, at most {DEPTH_TARGET_SHARE * scan.size:.3g} as a "
                       "length): the coarse region holds no relief of its sign; " + GIVE_THE_REGION) from None
    label = res.label
    if options.outside_coarse == "drop":
        label = components_touching(label, scan.coarse, scan.adjacency)
    return label, H, res


def _refit(scan: _Scan, label: np.ndarray, foot_uv: np.ndarray, fit: FitOptions, options: RefineOptions):
    """Refit the background with the relief grown by the refit margin ignored,
    but only inside the coarse region: a refit gains the holes and pockets
    (their part within the coarse region) as data and never drops data outside the old ignore area (at a weakly
    supported border, such as a rim, that fed false relief back into the fit).
    Returns (surface, eps_B, height (n,), foot_uv (n, 2))."""
    keep = scan.patch & ~(scan.coarse & near_mask(scan.points, label, scan.refit_margin))
    try:
        surf, summary = fit_background(scan.points, scan.uv0, keep, fit)
    except FitError as e:
        raise FitError(f"refit: {e}") from None
    h, foot_uv, _ = patch_heights(surf, scan.points, foot_uv, scan.patch, scan.normals)
    return surf, summary.eps_B, h, foot_uv


def refine_segmentation(points: np.ndarray, faces: np.ndarray, normals: np.ndarray, uv0: np.ndarray,
                        patch: np.ndarray, coarse: np.ndarray, sign: float, surface: BSplineSurface,
                        height: np.ndarray, foot_uv: np.ndarray, fit: FitOptions = FitOptions(mode="as_given"),
                        options: RefineOptions = RefineOptions()) -> Refinement:
    """The SVM rounds with refits (module notes).

    points, normals : (n, 3);  faces : (f, 3);  uv0 : (n, 2) the patch
    parameters the background is fitted over;  patch, coarse : (n,) bool;
    sign : +1 raised / -1 engraved relief;  surface, height (n,), foot_uv
    (n, 2) : the first background and the heights over it;  fit : the
    background's options for the refits: the first fit's own
    (``FitSummary.options``, an automatic choice resolved), so that every
    round refits with one setting (an 'automatic' one would choose anew at
    each refit).
    """
    t_all = time.perf_counter()
    if not (coarse & patch).any():
        raise FitError("the coarse region has no vertex inside the patch")
    scan = _prepare(points, faces, normals, uv0, patch, coarse, sign, height, options)
    over = _Read(surface, height, np.array(foot_uv, dtype=np.float64, copy=True))
    rounds, kept, diverged = [], None, False
    for rnd in range(options.max_rounds):
        t0 = time.perf_counter()
        label, H, res = _classify(scan, over.height, over.foot_uv, options)
        changed = float((label != kept.label)[patch].mean()) if kept is not None else 1.0
        report = dict(round=rnd + 1, relief=int(label.sum()), changed=changed, n_support=res.n_support,
                      relief_height=H, seconds=time.perf_counter() - t0)
        log.info("  svm round %d: %d relief vertices, %.3f%% changed, %d support vectors, %.2f s",
                 rnd + 1, report["relief"], 100 * changed, res.n_support, report["seconds"])
        if rounds and _diverges(changed, rounds[-1].changed):
            rounds.append(RoundReport(**report))
            log.info("  svm round %d changed more labels than round %d: its refit climbed the relief; round %d's "
                     "labels kept", rnd + 1, rnd, rnd)
            label, H, res, over = kept
            diverged = True
            break
        kept = _Round(label, H, res, over)
        if changed < options.tol or rnd == options.max_rounds - 1:
            rounds.append(RoundReport(**report))
            break
        t1 = time.perf_counter()
        surf, eps_b, h, feet = _refit(scan, label, over.foot_uv, fit, options)
        over = _Read(surf, h, feet)
        rounds.append(RoundReport(**report, refit_eps_B=eps_b, refit_seconds=time.perf_counter() - t1))
    return Refinement(label & patch, over.height, over.foot_uv, over.surface, over.surface is not surface,
                      tuple(rounds), H, res.strip_width, res.n_support, scan.radius, scan.sign,
                      time.perf_counter() - t_all, diverged)


class _Read(NamedTuple):
    """The background an SVM round reads its heights over."""

    surface: BSplineSurface
    height: np.ndarray
    foot_uv: np.ndarray


class _Round(NamedTuple):
    """One round's labels, relief height, SVM result and the background it read."""

    label: np.ndarray
    H: float
    res: object
    over: _Read


#: A round that changes more labels than the one before diverges only where it
#: changes at least this share of the patch labels: a settled loop's last
#: rounds move a few boundary vertices to and fro (0.12-0.22 % at round 3,
#: more than round 2's 0.10-0.20 %, on five random coins and a 30k shared-noise
#: height map, whose round 2 kept lost 0.28 of its hidden recall), while
#: refits climbing a relief changed 1.7 -> 2.5 %, 3.7 -> 4.3 % and
#: 5.9 -> 8.9 % (three random coins).
DIVERGED_CHANGE = 0.01


def _diverges(changed: float, before: float) -> bool:
    """Whether a round that changed ``changed`` of the patch labels, after one
    that changed ``before``, leaves the refit loop diverging: it changed more,
    and at least :data:`DIVERGED_CHANGE`.  A loop that settles changes fewer
    labels each round (all, then 0.06 % on the 100k figure; 1.5 % then 0.6 %
    on a 50k coin); where a refit takes in relief the coarse region missed
    (a bust's low slopes outside it, fitted as background) the next round
    loses relief and the next refit climbs further: a 50k height-map coin
    whose bust is as high as its rim changed 5.9 % then 8.9 %, its IoU 0.643,
    0.591, 0.448 round by round.  Round 2 never diverges (round 1 changes
    every label)."""
    return changed > before and changed >= DIVERGED_CHANGE
