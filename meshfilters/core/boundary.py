"""Placing the relief boundary at the foot of its step (after the SVM).

The SVM separates "clearly relief" from "clearly background", but where
exactly the relief starts is not something its training strips can tell it:
the strips are labelled by the coarse contour, which lies a safety margin
outside the relief.  On a scan whose step rises with a tangent foot (a fillet)
the SVM's boundary sits part-way up the step, above the noise, and the lowest
part of the step is lost.  This module puts the boundary where the relief
actually leaves the background, from the data:

1. ``h_hat``: the height smoothed by a local-linear fit (Gaussian weights of
   width ``radius``) over the neighbours of each vertex on the background
   (foot points), which, unlike a plain mean, has no first-order bias on a
   slope;
2. the local step amplitude ``A`` (the plateau next to the step) and the
   **mid-height contour** ``h_hat = A / 2``, the zero set of a piecewise
   linear function on the mesh edges.  For a step whose profile is symmetric
   about its middle, blurring does not move its mid-height point, so this
   contour is located to a few hundredths of a millimetre;
3. the signed distance ``d`` of every vertex near the boundary to that
   contour, and the **step profile**: the raw heights ``h / A`` against ``d``
   are fitted (binned least squares) by a step of width ``w`` centred at
   ``offset``, blurred by the contour's own wobble ``s`` (measured by
   splitting the vertices into two random halves and comparing the two
   contours) plus any extra blur the fit needs (tangential scanner noise), in
   each family of :data:`STEP_PROFILES` (:func:`fit_best_step` chooses,
   comparing the families with the blur free);
4. the foot: every vertex near the boundary with ``d > offset - w / 2`` is
   relief, the others background; where the step rises steeply at its foot
   (a quarter round) a vertex's own height joins its distance in the
   decision (:func:`foot_decision`).

Where no step can be placed (or its foot would eat the relief's holes), the
SVM's labels are kept, less the relief vertices whose smoothed height does
not stand above the background's noise and is not joined to one that does
through faint relief (:func:`insignificant_relief`).

The step families (a smoothstep ``3q^2 - 2q^3``: fillets at the foot and the
top; a ramp; a quarter round) are the swappable piece: :data:`STEP_PROFILES`.
Pure numpy/scipy; no pymeshlab.
"""
from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from ..errors import ParameterError
from .memo import read_only
from .neighbours import (SCALE_NEIGHBOURS, local_linear, local_linear_at, near_mask, relief_length,
                         neighbourhood_scale, scan_size)
from .robust import robust_location_scale, robust_sigma, row_nanmedian
from .svm import relief_height_estimate
from .threads import query_workers
from .topology import components_touching, connected_components, vertex_adjacency

__all__ = [
    "StepFit",
    "BoundaryResult",
    "smoothstep",
    "ramp",
    "quarter_round",
    "STEP_PROFILES",
    "fit_best_step",
    "local_linear",
    "contour_distance",
    "fit_step_profile",
    "refine_boundary",
    "BoundaryOptions",
    "place_boundary",
    "foot_decision",
]


@dataclass
class StepFit:
    """The fitted step profile, in mesh units along the contour's normal
    (positive into the relief): ``offset`` of its middle from the mid-height
    contour, ``width`` (foot to top), ``blur`` (standard deviation of the
    Gaussian the data were blurred by), ``amplitude`` (plateau of h / A, ~1),
    ``rms`` residual of the binned fit and the number of ``samples``; the
    ``profile`` family (:data:`STEP_PROFILES`) and ``spread``, the standard
    deviation of the samples about their bin means (their own noise)."""

    offset: float
    width: float
    blur: float
    amplitude: float
    rms: float
    samples: int
    profile: str = "smoothstep"
    spread: float = float("nan")

    @property
    def foot(self) -> float:
        """Signed distance of the step's foot from the mid-height contour."""
        return self.offset - 0.5 * self.width


@dataclass
class BoundaryResult:
    """label : (n,) bool, the refined relief;  changed : vertices whose label
    changed;  band : vertices re-decided;  fit : the step profile (None when
    the refinement was skipped, see ``reason``);  radius / reach : the scales
    used;  wobble : the contour's own standard deviation (split halves)."""

    label: np.ndarray
    changed: int
    band: int
    fit: StepFit | None
    radius: float
    reach: float
    wobble: float
    reason: str = ""
    seconds: float = 0.0
    width_at_limit: bool = False
    extra: dict = field(default_factory=dict)


def smoothstep(x: np.ndarray) -> np.ndarray:
    """Clamped C1 smoothstep ``3x^2 - 2x^3`` on [0, 1] (0 below, 1 above):
    a fillet at the foot and at the top."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def ramp(x: np.ndarray) -> np.ndarray:
    """Clamped straight ramp on [0, 1]: a bevel, sharp at the foot and the top."""
    return np.clip(x, 0.0, 1.0)


def quarter_round(x: np.ndarray) -> np.ndarray:
    """Clamped quarter circle ``sqrt(1 - (1 - x)^2)`` on [0, 1]: vertical at the
    foot, tangent to the top (a rounded-over edge)."""
    x = np.clip(x, 0.0, 1.0)
    return np.sqrt(1.0 - (1.0 - x) ** 2)


#: The step profiles the boundary chooses between by their fit, each rising
#: from its foot at x = 0 to its top at x = 1: real reliefs are moulded with
#: fillets, cut with a bevel, or rounded over, and a profile of the wrong family
#: misplaces the foot by a fraction of the step's width.
STEP_PROFILES = {"smoothstep": smoothstep, "ramp": ramp, "quarter_round": quarter_round}

#: The offsets searched, as fractions of the reach, for the profile's middle
#: from the mid-height contour: a symmetric step's middle is on the contour (a
#: blurred contour moves it a little); a quarter round's middle lies 0.366 of
#: its width inside (its mid-height point is near its vertical foot), up to
#: 0.55 reach for the widest step searched.
OFFSET_RANGE = {"smoothstep": (-0.25, 0.25), "ramp": (-0.25, 0.25), "quarter_round": (-0.25, 0.6)}
#: The plateau fitted (of the local amplitude) must lie in this range, or the
#: profile is not a step; the fit's plateau is also clipped to it.  A stroke
#: narrower than its two flanks never reaches its top (2 mm letters under a
#: 1.2 mm smoothstep: 0.93 of it), and the amplitude read just inside the
#: fitted top lies on the rise: their fitted plateaus are 1.34-1.45 (100k and
#: 40k), and with the wider clip some fits land lower (1.15-1.30 at 40k).
#: With 1.3 as the bound the wide-smoothstep lettering was a step or not by
#: chance (IoU 0.95 or 0.84 with the seed at 100k, at plateaus pinned at the
#: bound); bas reliefs are refused for other reasons (no step above the noise,
#: holes taken) and did not move.  At 40k the accepted steps cost hidden
#: recall on two cells (0.983 -> 0.962, 0.994 -> 0.980) for IoU +0.03-0.18.
AMPLITUDE_RANGE = (0.7, 1.6)

#: Standard deviations by which a step family must fit worse than the best to
#: be ruled out (see :func:`fit_best_step`): two, so a chance winner among
#: look-alike fits (a narrow step under blur) does not move the foot, while a
#: real bevel or rounded edge (measured: 2.4 to 10 standard deviations better
#: than the smoothstep on the generator's flanks) is still told apart.  Read
#: as a smoothstep, a bevel puts the foot ~0.2 x its width too far out
#: (hidden-background recall fell to 0.80).
PROFILE_Z = 2.0
#: Extra blur the profile search allows by default, in reaches.
EXTRA_BLUR_REACH = 0.15


def contour_distance(F: np.ndarray, faces: np.ndarray, points: np.ndarray, index: np.ndarray,
                     samples: int = 5) -> tuple[np.ndarray, int]:
    """Signed distance of the vertices ``index`` to the zero set of ``F``.

    F : (n,) float, NaN where undefined; faces : (f, 3) int; points : (n, 3).
    ``F`` is linear on each edge; a face with two sign changes on its edges
    holds one segment of the contour.  The distance is the exact distance to
    the nearest of the segments owning the 4 contour samples (``samples`` per
    segment) nearest to the vertex, positive where ``F > 0``.
    Returns ((m,) float, NaN where F is NaN or there is no contour;
    number of contour segments).
    """
    f = faces
    Fa = F[f]                                   # (f, 3)
    Fb = F[np.roll(f, -1, axis=1)]              # edge j: corner j -> corner j+1
    cross = np.isfinite(Fa) & np.isfinite(Fb) & ((Fa > 0) != (Fb > 0))
    two = cross.sum(axis=1) == 2
    out = np.full(index.size, np.nan)
    if not two.any():
        return out, 0
    fi = np.flatnonzero(two)
    cr = cross[fi]
    # the two crossing edges of each face, in order
    e0 = np.argmax(cr, axis=1)
    e1 = 2 - np.argmax(cr[:, ::-1], axis=1)
    pts = []
    for e in (e0, e1):
        a = f[fi, e]
        b = f[fi, (e + 1) % 3]
        t = F[a] / (F[a] - F[b])
        pts.append(points[a] + t[:, None] * (points[b] - points[a]))
    a, b = pts
    s = np.linspace(0.0, 1.0, samples)
    seg = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]
    owner = np.repeat(np.arange(fi.size), samples)
    q = points[index]
    # candidate segments: those of the nearest samples; then exact point-to-segment distances
    kk = min(4, owner.size)
    _, near = cKDTree(seg.reshape(-1, 3)).query(q, k=kk, workers=query_workers())
    near = near.reshape(index.size, kk)
    cand = owner[near]                                      # (m, kk)
    A, B = a[cand], b[cand]
    AB = B - A
    t = np.einsum("mkj,mkj->mk", q[:, None, :] - A, AB) / np.maximum(np.einsum("mkj,mkj->mk", AB, AB), 1e-300)
    foot = A + np.clip(t, 0.0, 1.0)[..., None] * AB
    dist = np.linalg.norm(q[:, None, :] - foot, axis=2).min(axis=1)
    Fi = F[index]
    out = np.where(np.isfinite(Fi), np.where(Fi > 0, dist, -dist), np.nan)
    return out, int(fi.size)


def _binned(d, y, reach, bin_width):
    """Bin centres, means and counts of ``y`` over ``d`` in [-reach, reach];
    and the samples' standard deviation about their bin means."""
    edges = np.arange(-reach, reach + 0.5 * bin_width, bin_width)
    b = np.digitize(d, edges) - 1
    ok = (b >= 0) & (b < edges.size - 1)
    cnt = np.bincount(b[ok], minlength=edges.size - 1).astype(float)
    tot = np.bincount(b[ok], weights=y[ok], minlength=edges.size - 1)
    sq = np.bincount(b[ok], weights=y[ok] ** 2, minlength=edges.size - 1)
    c = edges[:-1] + 0.5 * bin_width
    m = cnt > 0
    mean = tot[m] / cnt[m]
    spread = float(np.sqrt(max(sq[m].sum() - (cnt[m] * mean ** 2).sum(), 0.0) / max(cnt[m].sum(), 1.0)))
    return c[m], mean, cnt[m], spread


def _interp_rows(x: np.ndarray, grid: np.ndarray, prof: np.ndarray) -> np.ndarray:
    """``np.interp(x, grid, row)`` for every row of ``prof`` (k, g) at once:
    (k,) + x.shape, the same numbers (numpy's slope formula, its ends held)."""
    j = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
    slope = (prof[:, 1:] - prof[:, :-1]) / (grid[1:] - grid[:-1])
    out = slope[:, j] * (x - grid[j]) + prof[:, j]
    ends = (-1,) + (1,) * x.ndim
    out = np.where(x >= grid[-1], prof[:, -1].reshape(ends), out)
    return np.where(x < grid[0], prof[:, 0].reshape(ends), out)


#: Blurred step families kept by :func:`_blurred_family`: the blur-free
#: comparisons of the step families search the same coarse grid of widths and
#: blurs on every profile of a band (four fits of three families a run).  On
#: the 100k figure on the cylinder 104 of 208 searches found theirs kept (the
#: searches 0.58 -> 0.35 s); 256 families of at most 40 widths on a grid of
#: 2000 hold at most 150 MB; that run kept 104 of them.
BLURRED_FAMILIES_KEPT = 256


@functools.lru_cache(maxsize=BLURRED_FAMILIES_KEPT)
def _blurred_family(shape, widths: bytes, blur: float, grid: bytes) -> np.ndarray:
    """The steps of profile ``shape`` of every width (float64 bytes) on the
    grid (float64 bytes), blurred by a Gaussian of ``blur`` (read-only)."""
    w, g = np.frombuffer(widths), np.frombuffer(grid)
    prof = shape(g[None, :] / w[:, None] + 0.5)
    if blur > 0:
        prof = gaussian_filter1d(prof, blur / (g[1] - g[0]), axis=-1, mode="nearest")
    return read_only(prof)


def _profile_losses(c, ym, cw, offsets, widths, blur, grid, amp_range, shape=smoothstep):
    """Weighted SSE of the blurred step against the binned profile, and the
    step's amplitude, for every width and offset: (widths, offsets) each."""
    prof = _blurred_family(shape, np.ascontiguousarray(widths, dtype=np.float64).tobytes(), float(blur),
                           np.ascontiguousarray(grid, dtype=np.float64).tobytes())
    # (widths, offsets, bins), contiguous: the sums over the bins then add in a single width's order
    M = np.ascontiguousarray(_interp_rows(c[None, :] - offsets[:, None], grid, prof))
    a = np.clip((M * ym * cw).sum(-1) / np.maximum((M * M * cw).sum(-1), 1e-30), *amp_range)
    loss = (((a[..., None] * M - ym) ** 2) * cw).sum(-1)
    return loss, a


def fit_step_profile(d: np.ndarray, y: np.ndarray, reach: float, blur_min: float = 0.0, blur_max: float | None = None,
                     bin_width: float | None = None, amp_range=AMPLITUDE_RANGE, profile: str = "smoothstep") -> StepFit:
    """Fit ``y ~ a * (P((d - offset) / width + 1/2) * N(0, blur^2))(d)`` with P
    the ``profile`` (a name of :data:`STEP_PROFILES`; the smoothstep by default).

    d : (m,) signed distances to the mid-height contour (positive into the
    relief); y : (m,) heights over the local step amplitude.  The data are
    binned over [-reach, reach]; the grid search runs coarse then fine over
    offset in :data:`OFFSET_RANGE` x reach, width in (0, 1.5 reach] and blur in
    [blur_min, blur_max] (default blur_min + 0.15 reach); the amplitude ``a``
    is solved in closed form and clipped to ``amp_range``.
    """
    reach = float(reach)
    bin_width = bin_width or reach / 100.0
    blur_max = _blur_max(reach, blur_min, blur_max)
    c, ym, cw, spread = _binned(d, y, reach, bin_width)
    if c.size < 10:
        return StepFit(0.0, 0.0, blur_min, 1.0, np.inf, int(cw.sum()), profile, spread)
    grid = np.arange(-2.5 * reach, 2.5 * reach, bin_width / 4.0)
    shape = STEP_PROFILES[profile]

    def search(offsets, widths, blurs):
        best = (np.inf, 0.0, 0.0, 0.0, 1.0)
        for s in blurs:  # the first of equal losses wins: blur, then width, then offset
            loss, a = _profile_losses(c, ym, cw, offsets, widths, s, grid, amp_range, shape)
            loss = np.where(np.isnan(loss), np.inf, loss)  # an undefined loss is never the best
            wi, oi = np.unravel_index(int(np.argmin(loss)), loss.shape)
            if loss[wi, oi] < best[0]:
                best = (float(loss[wi, oi]), float(offsets[oi]), float(widths[wi]), float(s), float(a[wi, oi]))
        return best

    coarse = 4.0 * bin_width
    lo, hi = OFFSET_RANGE[profile]
    offs = np.arange(lo * reach, hi * reach + 1e-12, coarse)
    widths = np.arange(2.0 * bin_width, WIDTH_LIMIT_REACH * reach + 1e-12, coarse)
    blurs = np.arange(blur_min, blur_max + 1e-12, coarse) if blur_max > blur_min else np.array([blur_min])
    _, o0, w0, s0, _ = search(offs, widths, blurs)
    fine = bin_width / 2.0
    offs = np.arange(o0 - coarse, o0 + coarse + 1e-12, fine)
    widths = np.arange(max(w0 - coarse, 2.0 * bin_width), w0 + coarse + 1e-12, fine)
    blurs = (np.arange(max(s0 - coarse, blur_min), min(s0 + coarse, blur_max) + 1e-12, fine)
             if blur_max > blur_min else np.array([blur_min]))
    loss, o, w, s, a = search(offs, widths, blurs)
    rms = float(np.sqrt(loss / cw.sum()))
    return StepFit(o, w, s, a, rms, int(cw.sum()), profile, spread)


def _blur_max(reach: float, blur_min: float, blur_max: float | None) -> float:
    """The profile search's largest blur: ``blur_max``, at least ``blur_min``;
    by default ``blur_min`` + :data:`EXTRA_BLUR_REACH` x reach."""
    return blur_min + EXTRA_BLUR_REACH * reach if blur_max is None else max(blur_max, blur_min)


def fit_best_step(d: np.ndarray, y: np.ndarray, reach: float, blur_min: float = 0.0, blur_max: float | None = None,
                  profiles: tuple[str, ...] = tuple(STEP_PROFILES)) -> StepFit:
    """:func:`fit_step_profile` with each of ``profiles``: the first of them (in
    that order of preference) whose fit the data cannot tell from the best.

    Every family has the same four parameters, so the fits compare by their
    weighted squared error L.  Between two fitted curves the data's own noise
    (per sample ``spread``) moves the difference of L by about 2 x spread x
    sqrt(difference); a family is worse only when its L exceeds the best by
    more than ``(2 z spread)^2`` with z = :data:`PROFILE_Z`.  A narrow step
    blurred by the noise looks alike in every family: the preferred one decides.

    The families are compared with the blur free from 0 up to ``blur_max``, and
    the chosen one is then refitted with the blur from ``blur_min``: a floor
    above the blur the data show (the contour's wobble read from halves of the
    vertices, where the sampling and not the noise moves them) rounds off a
    soft foot further than the data do, and a sharper-cornered family under the
    same blur then fits them better."""
    hi = _blur_max(reach, blur_min, blur_max)
    if blur_min > 0.0 and len(profiles) == 1:
        return fit_step_profile(d, y, reach, blur_min, hi, profile=profiles[0])
    fits = [fit_step_profile(d, y, reach, 0.0, hi, profile=p) for p in profiles]
    loss = np.array([f.rms ** 2 * f.samples for f in fits])
    if not np.isfinite(loss).any():
        best = 0
    else:
        tied = loss <= loss.min() + (2.0 * PROFILE_Z * fits[0].spread) ** 2
        best = int(np.argmax(tied))
    if blur_min <= 0.0:
        return fits[best]
    return fit_step_profile(d, y, reach, blur_min, hi, profile=profiles[best])


#: Neighbours of the local-linear smoothing: about 16 per disc of the
#: neighbourhood scale, over the Gaussian's 1.5-radius support; at least 24
#: (a plane fit needs a margin over 3) and at most 200 (cost).
SMOOTH_NEIGHBOURS_PER_SCALE = 16.0
SMOOTH_NEIGHBOURS_RANGE = (24, 200)

#: The step amplitude is a smooth field: evaluated at ~36 anchors per disc of
#: radius reach (at least 200 anchors), from ~150 random relief neighbours per
#: disc (at most 300 looked up), and spread by inverse distance to the 4
#: nearest anchors.
ANCHORS_PER_DISC, MIN_ANCHORS = 36.0, 200
CANDIDATES_PER_DISC, MAX_CANDIDATES = 150.0, 300
SPREAD_ANCHORS = 4

#: A first-pass amplitude below this fraction of the relief height is no step
#: (a vertex whose only relief neighbours are the step's own foot).
MIN_AMPLITUDE_FRACTION = 0.25
#: The plateau is looked for from 0.6 step widths past the fitted middle
#: (just above the top of a smoothstep) over half the reach, with >= 3 samples;
#: a plateau below 0.3 x the first-pass amplitude is distrusted.
PLATEAU_START_WIDTHS, PLATEAU_DEPTH_REACH, PLATEAU_MIN_SAMPLES = 0.6, 0.5, 3
PLATEAU_MIN_FRACTION = 0.3
#: Heights over the amplitude are clipped to this range for the profile
#: (outliers of a noisy vertex must not dominate a least-squares bin).
PROFILE_CLIP = (-0.5, 1.5)
#: The contour's wobble is compared within 0.3 x reach of the contour, from
#: at least 20 paired distances, after a 5-MAD outlier cut.
WOBBLE_ZONE_REACH, WOBBLE_MIN_PAIRS, WOBBLE_OUTLIER_MADS = 0.3, 20, 5.0
#: A step must stand above this many noise sigmas to be placed.
MIN_STEP_SNR = 4.0
#: Fewest background vertices beyond reach of the relief for their noise to
#: be measured there (else every background vertex of the band counts).
MIN_BACKGROUND_SAMPLES = 20
#: A fitted width at 1.5 x reach is the search limit: no step was found.
WIDTH_LIMIT_REACH = 1.5
#: Vertices "on the rise" of the step: between 10 % and 90 % of its height.
RISE_RANGE = (0.1, 0.9)
#: A relief region gets its own step fit with this many x min_step_samples
#: vertices near its boundary.
REGION_SAMPLES_FACTOR = 4


@dataclass
class _Band:
    """The vertices near the current boundary and what every pass shares:
    ``ib`` re-decided (within reach of both sides), ``i1`` within reach of
    those (the neighbourhoods), the smoothed height ``hh``, the KD-tree and
    neighbour count of the smoothing."""

    points: np.ndarray
    faces: np.ndarray
    coords: np.ndarray
    height: np.ndarray
    patch: np.ndarray
    inside: np.ndarray
    outside: np.ndarray
    near_relief: np.ndarray
    ib: np.ndarray
    i1: np.ndarray
    radius: float
    reach: float
    scale: float
    tree: cKDTree
    k: int
    hh: np.ndarray
    profiles: tuple = tuple(STEP_PROFILES)
    adjacency: object = None  # the mesh's vertex adjacency, when the caller has it


def _band(points, faces, coords, height, label, patch, radius, reach, seed, profiles, adjacency=None, tree=None):
    """The :class:`_Band` of the boundary of ``label`` within ``patch``, or a
    reason string when there is nothing to refine."""
    inside, outside = label & patch, ~label & patch
    if not inside.any() or not outside.any():
        return "the patch has no boundary between relief and background"
    near_relief = near_mask(points, inside, reach)
    # a relief vertex's background within reach is itself within reach of the
    # relief: the search needs only that background, not all of it
    band = patch & near_relief & (outside | near_mask(points, outside & near_relief, reach))
    ib = np.flatnonzero(band)
    if ib.size == 0:
        return "no vertex near the boundary"
    near = patch & near_mask(points, band, reach)
    i1 = np.flatnonzero(near)
    scale = neighbourhood_scale(points[near], seed=seed)
    if scale <= 0:
        return "degenerate neighbourhoods"
    tree = cKDTree(points) if tree is None else tree
    k = int(np.clip(SMOOTH_NEIGHBOURS_PER_SCALE * (1.5 * radius / scale) ** 2, *SMOOTH_NEIGHBOURS_RANGE))
    hh = np.full(points.shape[0], np.nan)
    hh[i1] = local_linear(height, points, coords, i1, radius, tree, k, usable=patch)
    return _Band(points, faces, coords, height, patch, inside, outside, near_relief, ib, i1, radius, reach,
                 scale, tree, k, hh, tuple(profiles), adjacency)


class _AmplitudeField:
    """A smooth field over the band's neighbourhoods: a function of the relief
    neighbours within reach, evaluated at random anchors and spread to every
    vertex of ``i1`` by inverse-distance weights (constants above)."""

    def __init__(self, b: _Band, label: np.ndarray, seed: int):
        pts, i1, n = b.points, b.i1, b.points.shape[0]
        rng = np.random.default_rng(seed + 1)
        disc = SCALE_NEIGHBOURS * (b.reach / b.scale) ** 2     # vertices within reach of one
        anchors = i1[rng.random(i1.size) < min(1.0, ANCHORS_PER_DISC / disc)]
        if anchors.size < min(i1.size, MIN_ANCHORS):
            anchors = i1[rng.choice(i1.size, min(i1.size, MIN_ANCHORS), replace=False)]
        cand = np.flatnonzero(label & b.patch & (rng.random(n) < min(1.0, CANDIDATES_PER_DISC / disc)))
        if cand.size == 0:
            cand = np.flatnonzero(label & b.patch)
        self.anchors, self.cand, self.reach = anchors, cand, b.reach
        self.ctree = cKDTree(pts[cand])
        self.k_reach = int(min(cand.size, MAX_CANDIDATES))
        _, a_nb = cKDTree(pts[anchors]).query(pts[i1], k=min(SPREAD_ANCHORS, anchors.size), workers=query_workers())
        self.a_nb = a_nb.reshape(i1.size, -1)
        self.a_w = 1.0 / (np.linalg.norm(pts[i1][:, None, :] - pts[anchors][self.a_nb], axis=2) + 1e-3 * b.radius)
        self.points = pts

    def __call__(self, fn, chunk: int = 20_000) -> np.ndarray:
        """fn(nb (c, k) vertex indices, ok (c, k)) -> (c,) at the anchors, from the
        candidate neighbours within reach; spread to i1 (NaN-aware weights)."""
        vals = np.empty(self.anchors.size)
        for lo in range(0, self.anchors.size, chunk):
            d, j = self.ctree.query(self.points[self.anchors[lo:lo + chunk]], k=self.k_reach,
                                    distance_upper_bound=self.reach, workers=query_workers())
            if d.ndim == 1:
                d, j = d[:, None], j[:, None]
            ok = np.isfinite(d)
            vals[lo:lo + chunk] = fn(self.cand[np.where(ok, j, 0)], ok)
        v = vals[self.a_nb]
        w = np.where(np.isfinite(v), self.a_w, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = (w * np.where(np.isfinite(v), v, 0.0)).sum(axis=1) / w.sum(axis=1)
        return np.where(w.sum(axis=1) > 0, out, np.nan)


def _on_band(b: _Band, values_i1: np.ndarray) -> np.ndarray:
    out = np.full(b.points.shape[0], np.nan)
    out[b.i1] = values_i1
    return out


def _profile(b: _Band, A: np.ndarray, blur_min: float, blur_max: float | None = None):
    """The mid-height contour of amplitude ``A`` and the step fitted to the
    profile across it.  Returns (signed distances (n,), segments, StepFit)."""
    F = np.where(np.isfinite(A), b.hh - 0.5 * A, np.nan)
    sd = np.full(b.points.shape[0], np.nan)
    sd[b.i1], nseg = contour_distance(F, b.faces, b.points, b.i1)
    return sd, nseg, _fit_profile(b, sd, _relative_height(b, A), blur_min, blur_max)


def _fit_profile(b: _Band, sd: np.ndarray, y: np.ndarray, blur_min: float, blur_max: float | None = None) -> StepFit:
    """The best step of the band's profile: heights ``y`` against distances ``sd``."""
    use = b.ib[np.isfinite(sd[b.ib]) & np.isfinite(y[b.ib])]
    return fit_best_step(sd[use], y[use], b.reach, blur_min, blur_max, b.profiles)


#: The curvature correction is smoothed over this many smoothing widths: the
#: contour's own wobble lies at the smoothing's scale and would otherwise be
#: doubled, the curvature of holes and outlines a few widths across is kept.
#: Measured near the figure's holes and pockets (cylinder, 100k): distance
#: error +0.031 +- 0.047 mm uncorrected, +0.014 +- 0.044 corrected unsmoothed,
#: +0.007 +- 0.037 at 2 widths (+0.004 +- 0.038 at 1.5); +0.005 +- 0.038 with
#: the data within one width of the contour (:func:`_curvature_shift`).
CURVATURE_SMOOTHING = 2.0


def _curvature_shift(b: _Band, sd: np.ndarray) -> np.ndarray:
    """(n,) how far the smoothing of the heights moved the mid-height contour
    into the relief, at the vertices the step is fitted on and decided (NaN
    where unknown).

    Smoothing a step whose contour curves moves its mid-height line towards
    the contour's centre of curvature by ``kappa s^2 / 2`` (``s`` the
    kernel's standard deviation): into a convex outline, out into a hole.  The
    same smoother applied to the distances near the contour measures that: for
    a distance field ``L[d] - d = s^2 Laplacian(d) / 2 = -kappa s^2 / 2``.
    A vertex's distance to the contour the smoothing did not move is then
    ``d + shift`` (to second order in ``s kappa``)."""
    # the data are the vertices within one smoothing width of the contour: farther
    # in, the distances of a stroke or a gap meet at a ridge, whose kink the
    # smoother would read as curvature
    near = b.i1[np.abs(sd[b.i1]) < b.radius]             # NaN (no contour) compares False
    out = np.full(b.points.shape[0], np.nan)
    if near.size < 3:                                   # a local plane needs three
        return out
    ok = np.isfinite(sd)
    c = local_linear(np.where(ok, sd, 0.0), b.points, b.coords, near, b.radius, b.tree, b.k, usable=b.patch & ok)
    known = np.isfinite(c)
    near, c = near[known], c[known] - sd[near[known]]
    if near.size < 3:
        return out
    k = int(min(CURVATURE_SMOOTHING ** 2 * b.k, near.size))
    out[b.ib] = -local_linear_at(c, b.coords[near], b.points[b.ib], b.coords[b.ib], CURVATURE_SMOOTHING * b.radius,
                                 cKDTree(b.points[near]), k)
    return out


def _without_curvature_bias(b: _Band, sd: np.ndarray, y: np.ndarray, blur: tuple[float, float]):
    """The distances corrected for the smoothing's curvature shift
    (:func:`_curvature_shift`; unknown shifts left at 0) and the step fitted to them."""
    shift = _curvature_shift(b, sd)
    sdc = sd + np.where(np.isfinite(shift), shift, 0.0)
    return sdc, _fit_profile(b, sdc, y, *blur)


def _relative_height(b: _Band, A: np.ndarray) -> np.ndarray:
    return np.clip(b.height / np.where(A > 0, A, np.nan), *PROFILE_CLIP)


def _amplitudes(b: _Band, field_: _AmplitudeField, relief_height: float, min_segments: int):
    """Pass 1 (the highest smoothed relief height within reach) and pass 2 (the
    plateau just inside the fitted top).  Returns (A (n,), signed distances of
    pass 1) or a reason string."""
    hh = b.hh
    a1 = field_(lambda nb, ok: np.where(ok & np.isfinite(hh[nb]), hh[nb], -np.inf).max(axis=1))
    a1 = np.where(a1 > MIN_AMPLITUDE_FRACTION * relief_height, a1, np.nan)
    sd, nseg, fit1 = _profile(b, _on_band(b, a1), 0.0)
    if nseg < min_segments or not np.isfinite(fit1.rms):
        return f"the mid-height contour has only {nseg} segments"
    lo_ = fit1.offset + PLATEAU_START_WIDTHS * fit1.width
    hi_ = lo_ + PLATEAU_DEPTH_REACH * b.reach

    def plateau(nb, ok):
        sel = ok & (sd[nb] > lo_) & (sd[nb] <= hi_)      # NaN distances compare False
        cnt = sel.sum(axis=1)
        vals = np.where(sel, b.height[nb], np.nan)
        vals[cnt < PLATEAU_MIN_SAMPLES] = 0.0             # rows without a plateau: no all-NaN median
        return np.where(cnt >= PLATEAU_MIN_SAMPLES, row_nanmedian(vals), np.nan)

    a2 = field_(plateau)
    a2 = np.where(a2 > PLATEAU_MIN_FRACTION * a1, a2, a1)
    return _on_band(b, a2), sd, fit1


def _contour_wobble(b: _Band, A: np.ndarray, sd: np.ndarray, seed: int) -> float:
    """The contour's own standard deviation: two contours from two random
    halves of the vertices, compared near the contour, where they can cross
    (each half has twice the variance of the whole: var(diff) = 4 var(whole))."""
    n = b.points.shape[0]
    half = np.random.default_rng(seed).random(n) < 0.5
    zone = b.i1[np.isfinite(sd[b.i1]) & (np.abs(sd[b.i1]) < WOBBLE_ZONE_REACH * b.reach + 2.0 * b.radius)]
    query = b.ib[np.isfinite(sd[b.ib]) & (np.abs(sd[b.ib]) < WOBBLE_ZONE_REACH * b.reach)]
    sds = []
    Fh = np.full(n, np.nan)
    for part in (half, ~half):
        Fh[:] = np.nan
        Fh[zone] = local_linear(b.height, b.points, b.coords, zone, b.radius, b.tree, b.k,
                                usable=b.patch & part) - 0.5 * A[zone]
        sds.append(contour_distance(Fh, b.faces, b.points, query)[0])
    diff = sds[0] - sds[1]
    diff = diff[np.isfinite(diff)]
    if diff.size < WOBBLE_MIN_PAIRS:
        return 0.0
    med, mad = robust_location_scale(diff)
    diff = diff[np.abs(diff - med) <= WOBBLE_OUTLIER_MADS * mad + 1e-30]
    return float(diff.std() / 2.0)


def _background_noise(b: _Band) -> float:
    """The scanner noise from the heights of the background away from the
    relief (its tangential part blurs the step: the extra blur's bound)."""
    far = b.outside & ~b.near_relief
    hf = b.height[far] if far.sum() >= 20 else b.height[b.outside]
    return robust_sigma(hf)


#: Where the step stage keeps the SVM's labels, a relief vertex near the
#: boundary stays relief where its smoothed height stands this many
#: noise sigmas of a smoothed height (:func:`insignificant_relief`) above the
#: background beyond reach of the relief: the 4 sigmas the coarse threshold
#: and a placed step (:data:`MIN_STEP_SNR`) stand on.  On a bas-relief with no
#: plateau the SVM's threshold follows the faint tails down to about one
#: sigma, and glyph counters held relief specks wherever the noise rose:
#: hidden recall 0.885 / 0.803 on the plane and the dome, 0.983 / 0.979 with
#: the floor (IoU 0.790 -> 0.845, 0.741 -> 0.856; 3 sigmas: recall 0.943 /
#: 0.921).  Where a step is placed, its fitted foot decides instead.
SIGNIFICANCE_SIGMAS = 4.0
#: ... and a relief vertex connected to such a vertex through relief vertices
#: that stand this many sigmas above the background stays too (a hysteresis,
#: as the coarse threshold's): a bas-relief's tails run on from its body
#: between these heights, where the floor alone cut them, while specks apart
#: from the relief (in a counter, out on the field) are cut unless one of
#: them reaches 4 sigmas; a faint fringe joined to a glyph's edge is kept,
#: in a counter too (at 40k the vertices so kept were 39-64 % relief: IoU
#: -0.0003 to +0.004, hidden recall -0.003 to -0.004).  On the bas-relief
#: lettering (plane, dome, tray, cylinder; seeds 0-2, 100k) the SVM's labels
#: gave IoU 0.781-0.847 (hidden recall 0.853-0.981) and the floor alone
#: 0.810-0.852 (0.987-0.997); a connection at 3.5 sigmas 0.836-0.873
#: (0.975-0.994), at 3 sigmas 0.839-0.878 (0.958-0.988); at 2.5 (4 cells:
#: 0.929-0.980) and below the tails bridge into the counters.  3.5 keeps the
#: worst recall off 0.95.
CONTINUITY_SIGMAS = 3.5


def insignificant_relief(b: _Band, label: np.ndarray, seed: int = 0) -> np.ndarray:
    """(n,) bool: the relief vertices of the band's neighbourhood whose
    smoothed height does not stand :data:`SIGNIFICANCE_SIGMAS` above the
    background's, nor :data:`CONTINUITY_SIGMAS` on a mesh path of relief
    vertices from one that does (:func:`_significance_scale`).  A vertex
    with no smoothed height (beyond the neighbourhood) is not judged: it
    stays, and anchors the faint relief joined to it."""
    label = np.asarray(label, dtype=bool)
    scale = _significance_scale(b, seed)
    if scale is None:
        return np.zeros(label.shape, dtype=bool)
    level, noise = scale
    i1 = b.i1[np.isfinite(b.hh[b.i1])]
    z = np.full(label.shape, np.inf)  # beyond the neighbourhood: not judged
    with np.errstate(divide="ignore", invalid="ignore"):  # noiseless: any rise is significant
        z[i1] = (b.hh[i1] - level) / noise
    A = vertex_adjacency(b.faces, label.size) if b.adjacency is None else b.adjacency
    kept = components_touching(label & (z > CONTINUITY_SIGMAS), z > SIGNIFICANCE_SIGMAS, A)
    return label & ~kept


def _significance_scale(b: _Band, seed: int = 0) -> tuple[float, float] | None:
    """(level, noise) of a smoothed height on the background beyond reach of
    the relief (None without such background): its median, and the raw
    heights' noise there through the smoother (:func:`_smoothing_gain`), not
    the spread of the smoothed background itself, which a background fit's
    slow misfit inflates (2 x on the turned-up tray, where the floor then cut
    its faint lettering)."""
    i1 = b.i1[np.isfinite(b.hh[b.i1])]
    far = b.outside[i1] & ~b.near_relief[i1]
    if far.sum() < MIN_BACKGROUND_SAMPLES:
        far = b.outside[i1]
    if not far.any():
        return None
    return float(np.median(b.hh[i1][far])), robust_sigma(b.height[i1][far]) * _smoothing_gain(b, seed)


#: Vertices the smoother's noise gain is measured at (a fixed-seed subset).
GAIN_SAMPLES = 5000


def _smoothing_gain(b: _Band, seed: int) -> float:
    """The standard deviation of the band's local-linear smoothing of unit
    white noise: how much of a vertex's noise a smoothed height keeps."""
    rng = np.random.default_rng(seed + 2)
    at = b.i1 if b.i1.size <= GAIN_SAMPLES else np.sort(rng.choice(b.i1, GAIN_SAMPLES, replace=False))
    g = local_linear(rng.standard_normal(b.points.shape[0]), b.points, b.coords, at, b.radius, b.tree, b.k,
                     usable=b.patch)
    g = g[np.isfinite(g)]
    return robust_sigma(g) if g.size else 1.0


#: How :func:`_why_not_a_step` begins when the sampling does not resolve a
#: step: fewer vertices on its rise than asked for, and gentle against the
#: noise.  A fitted width under one vertex spacing was refused too, until the
#: hole guards of :func:`place_boundary` came to judge what it guarded
#: against (a foot blurred by coarse sampling eating the holes): the fitted
#: width of the generator's 0.4 mm flank scatters about the spacing at
#: 40k-60k vertices, and the refusals fell on one seed or size and not its
#: neighbours (lettering on the R 50 cylinder at 60k: IoU 0.869 refused,
#: 0.930 placed, the other seeds 0.92-0.94 placed).  Down to 5k vertices
#: the hole guards and the rise refuse what the width did.
UNRESOLVED = "the step is not resolved by the sampling"

#: A region's own fit refused only as :data:`UNRESOLVED` is still the one its
#: boundary gets where the whole boundary's fit is more than this many times
#: wider: another step, whose foot lies farther out.  A coin's glyphs at 250k
#: vertices fit 0.061-0.071 mm each (their flank: 0.06; refused for 121-179
#: vertices on the rise, of 200) beside a rim and a bust that make the whole
#: fit 0.135 mm; that fit put their foot a flank's width too far out, into
#: the counters (hidden recall 0.80, with their own fits 0.97).  Within the
#: factor it is the same step fitted on less data, and the whole fit is used:
#: the glyphs of one 0.4 mm flank on the cylinder fit 0.37-0.50, and their
#: own fits cost that cell 0.007 IoU.  An own fit wider than the whole one is
#: not used: on so few vertices its foot would be the one that takes holes.
OTHER_STEP = 1.5


def _why_not_a_step(b: _Band, fit: StepFit, where: np.ndarray, sd: np.ndarray, y: np.ndarray,
                    min_step_samples: int, noise_y=np.nan) -> str:
    """Why ``fit`` (of the vertices ``where``, heights ``y`` with noise
    ``noise_y`` over the amplitude) is not a usable step, or ''.  A step with
    few vertices on its rise is usable when it is steep (:func:`_steep_foot`):
    each vertex's own height then places it (:func:`foot_decision`), and a
    hole's vertices keep their background heights; a gentle one is not."""
    if fit.width >= WIDTH_LIMIT_REACH * b.reach - 1e-9 or fit.width <= 0:
        return (f"no step found in the profile (fitted width {fit.width:.3g} at the search limit "
                f"{WIDTH_LIMIT_REACH:g} x reach {b.reach:.3g})")
    if not AMPLITUDE_RANGE[0] + 1e-9 < fit.amplitude < AMPLITUDE_RANGE[1] - 1e-9:
        return f"the profile is not a step (fitted plateau {fit.amplitude:.3g} of the local amplitude)"
    rise = int(np.count_nonzero((np.abs(sd[where] - fit.offset) < 0.5 * fit.width)
                                & (y[where] > RISE_RANGE[0]) & (y[where] < RISE_RANGE[1])))
    if rise < min_step_samples and not _steep_foot(fit, noise_y):
        return f"{UNRESOLVED} ({rise} vertices on its rise, fewer than {min_step_samples}; width {fit.width:.3g})"
    return ""


def _region_fits(b: _Band, fit: StepFit, decide: np.ndarray, sd, y, blur, check, min_samples: int):
    """The step of every vertex of ``decide``: its relief region's own fit where
    the region (a mesh-connected component of the relief) has enough data near
    its boundary and that fit is usable.  The regions too small for a fit of
    their own share one fit of all their data when some region has a fit of
    its own and the small ones hold enough data together (a coin's glyphs
    beside its rim and portrait, whose feet lie elsewhere); where that shared
    step is not usable they keep their labels.  A region's own fit that only
    the sampling fails to resolve is used where it is another, narrower step
    than ``fit`` (:data:`OTHER_STEP`).  Else, and for a region whose own fit is not
    usable, ``fit``'s (pooling those too took the wide-flanked lettering's
    failed glyphs back to the SVM's labels: IoU 0.95 -> 0.88).
    The vertices near the boundary belong to the region of their nearest
    relief vertex.  Returns (fits: [fit, fits...], which
    (decide.size,) index into fits, -1 for labels kept, {region: fit}, the
    small regions' shared fit or why it is not used, or None)."""
    fits, which, regions = [fit], np.zeros(decide.size, dtype=np.int64), {}
    if not decide.size:
        return fits, which, regions, None
    n_comp, comp = connected_components(b.inside, vertex_adjacency(b.faces, b.points.shape[0])
                                        if b.adjacency is None else b.adjacency)
    if n_comp <= 1:
        return fits, which, regions, None
    rel_idx = np.flatnonzero(b.inside)
    _, j = cKDTree(b.points[rel_idx]).query(b.points[decide], k=1, workers=query_workers())
    owner = comp[rel_idx[j]]
    enough = REGION_SAMPLES_FACTOR * min_samples
    big = np.bincount(owner, minlength=n_comp) >= enough
    # the whole boundary's family first: a region keeps it unless another fits it clearly better
    order = (fit.profile,) + tuple(p for p in b.profiles if p != fit.profile)

    def own_fit(mine):
        where = decide[mine]
        f = fit_best_step(sd[where], y[where], b.reach, *blur, profiles=order)
        return f, (check(f, where) if np.isfinite(f.rms) else "no fit")

    for r in np.flatnonzero(big):
        mine = owner == r
        fr, why = own_fit(mine)
        if not why or (why.startswith(UNRESOLVED) and OTHER_STEP * fr.width < fit.width):
            which[mine] = len(fits)
            fits.append(fr)
            regions[int(r)] = fr
    rest, shared = ~big[owner], None
    if regions and np.count_nonzero(rest) >= enough:
        fs, why = own_fit(rest)
        which[rest] = -1 if why else len(fits)
        shared = why or fs
        if not why:
            fits.append(fs)
    return fits, which, regions, shared


#: A vertex's own height takes part in its decision only where the fitted step
#: rises steeply at its foot: one blur inside the foot it stands at least this
#: many noise sigmas above the background.  Measured on the 32 flank cells of
#: the robustness benchmark (100k vertices): a quarter round 2.6-3.9, a
#: smoothstep 0.02-1.2, a bevel 0.17-0.66.  At a steep foot a single height
#: tells the sides apart better than the distance to the contour, uncertain by
#: the blur (every error of the distance rule on the quarter-round lettering
#: lay within 0.1 mm of the truth, at a 0.3 mm spacing): IoU 0.965-0.970 ->
#: 0.980-0.981.  At a gentle foot the height carries little, and the fitted
#: profile's misfit (one width for glyphs of every height) more: used there,
#: the posterior cost 0.002-0.006 IoU on the smoothstep and bevelled lettering.
STEEP_FOOT_SIGMAS = 1.5
#: The posterior's quadrature: the true distance at this many points over
#: +-POSTERIOR_SIGMAS blurs about the measured one.
POSTERIOR_NODES, POSTERIOR_SIGMAS = 81, 4.0
#: Vertices decided at a time (a few arrays of nodes x chunk floats: about
#: 100 MB of work space).
POSTERIOR_CHUNK = 20_000


def _steep_foot(fit: StepFit, noise_y) -> bool:
    """Whether ``fit`` rises by :data:`STEEP_FOOT_SIGMAS` noise sigmas within
    one blur of its foot; ``noise_y``: the vertices' noise in units of the
    amplitude (their median over the finite, positive ones, or one value)."""
    n = np.asarray(noise_y, dtype=np.float64).ravel()
    n = n[np.isfinite(n) & (n > 0)]
    noise_y = float(np.median(n)) if n.size else np.nan
    if fit.blur <= 0 or fit.width <= 0 or not noise_y > 0:
        return False  # no blur: the distance is exact; no noise: nor is a height needed
    rise = fit.amplitude * STEP_PROFILES[fit.profile](np.array([fit.blur / fit.width]))[0]
    return bool(rise >= STEEP_FOOT_SIGMAS * noise_y)


def foot_decision(d: np.ndarray, y: np.ndarray, noise_y: np.ndarray, fit: StepFit) -> np.ndarray:
    """(m,) bool: relief where the vertex lies inside the foot of ``fit``.

    d : signed distances to the mid-height contour; y : heights over the local
    amplitude; noise_y : their noise (the scanner's over the amplitude).  On a
    gentle step the distance decides (``d > foot``).  On a steep one
    (:func:`_steep_foot`) the decision is the posterior's: the true distance
    ``t ~ N(d, blur^2)``, the height ``y ~ N(a P((t - offset) / width + 1/2),
    noise_y^2)``, relief where P(t > foot | d, y) > 1/2.  With an
    uninformative height it reduces to the distance rule, which also decides
    the vertices whose height or noise is not finite and positive."""
    d, y = np.asarray(d, dtype=np.float64), np.asarray(y, dtype=np.float64)
    noise_y = np.broadcast_to(np.asarray(noise_y, dtype=np.float64), d.shape)
    out = d > fit.foot
    heard = np.isfinite(y) & np.isfinite(noise_y) & (noise_y > 0)   # else the distance alone
    if not heard.any() or not _steep_foot(fit, noise_y[heard]):
        return out
    z = np.linspace(-POSTERIOR_SIGMAS, POSTERIOR_SIGMAS, POSTERIOR_NODES)
    shape = STEP_PROFILES[fit.profile]
    idx = np.flatnonzero(heard)
    for lo in range(0, idx.size, POSTERIOR_CHUNK):
        i = idx[lo:lo + POSTERIOR_CHUNK]
        t = d[i, None] + fit.blur * z[None, :]
        mu = fit.amplitude * shape((t - fit.offset) / fit.width + 0.5)
        loglik = -0.5 * z[None, :] ** 2 - 0.5 * ((y[i, None] - mu) / noise_y[i, None]) ** 2
        w = np.exp(loglik - loglik.max(axis=1, keepdims=True))
        out[i] = (w * (t > fit.foot)).sum(axis=1) > 0.5 * w.sum(axis=1)
    return out


def refine_boundary(points: np.ndarray, faces: np.ndarray, coords: np.ndarray, height: np.ndarray,
                    label: np.ndarray, patch: np.ndarray, radius: float, reach: float, seed: int = 0,
                    min_segments: int = 20, min_step_samples: int = 200, per_region: bool = True,
                    profiles: tuple[str, ...] = tuple(STEP_PROFILES), adjacency=None,
                    tree: cKDTree | None = None) -> BoundaryResult:
    """Re-decide the vertices near the relief boundary: relief where they lie
    inside the foot of the fitted step (module notes).

    points : (n, 3) the vertices' foot points on the background (distances
    along the surface, free of the relief's own height); faces : (f, 3);
    coords : (n, 2) surface parameters (u, v); height : (n,) signed height,
    relief positive; label : (n,) bool current relief (the SVM's); patch :
    (n,) bool; radius : smoothing width of ``h_hat``; reach : how far from the
    current boundary vertices are re-decided, and the radius the step
    amplitude is looked for in.  Vertices farther than ``reach`` from the
    current boundary keep their label.  Deterministic for a given ``seed``.

    The step must be resolved by the sampling -- at least
    ``min_step_samples`` vertices on its rise (:data:`UNRESOLVED`) -- or
    steep against the noise (:func:`_steep_foot`), or the labels are kept.  A
    coarser scan blurs the step into the sampling, and a foot placed from it
    by distance alone eats small holes (which :func:`place_boundary` then
    refuses); a steep one is placed by each vertex's height.

    profiles : the step families tried (:data:`STEP_PROFILES`); the best fit is used.
    per_region : a relief region with at least 4 x ``min_step_samples``
    vertices near its boundary gets its own step fit (e.g. a steep-walled
    groove beside a rounded one); beside such regions the others share a fit
    of their own data, or keep their labels where it is not usable
    (:func:`_region_fits`); else they use the fit of all of them.  The fits are in ``extra['regions']`` and ``extra['small_regions']``.
    adjacency : the mesh's :func:`~meshfilters.core.topology.vertex_adjacency`, if the caller has it.
    tree : the KD-tree of ``points``, if the caller has it.
    """
    t0 = time.perf_counter()
    label, patch = np.asarray(label, dtype=bool), np.asarray(patch, dtype=bool)

    weak = np.zeros(label.shape, dtype=bool)

    def skipped(reason, band=0, wobble=0.0, at_limit=False):
        return BoundaryResult(label & ~weak, int(weak.sum()), band, None, radius, reach, wobble, reason,
                              seconds=time.perf_counter() - t0, width_at_limit=at_limit,
                              extra={"segments": 0, "pass1": None, "noise": float("nan"), "regions": {},
                                     "insignificant": weak, "curvature_corrected": False, "small_regions": None})

    b = _band(points, faces, coords, height, label, patch, radius, reach, seed, profiles, adjacency, tree)
    if isinstance(b, str):
        return skipped(b, 0)
    weak = insignificant_relief(b, label, seed)
    amp = _amplitudes(b, _AmplitudeField(b, label, seed), relief_height_estimate(height, b.inside), min_segments)
    if isinstance(amp, str):
        return skipped(amp, b.ib.size)
    A, sd1, fit1 = amp
    wobble = _contour_wobble(b, A, sd1, seed)
    noise = _background_noise(b)
    a_ib = A[b.ib][np.isfinite(A[b.ib])]
    if a_ib.size == 0 or np.median(a_ib) < MIN_STEP_SNR * noise:
        return skipped("no step above the noise near the boundary", b.ib.size, wobble)
    blur = (wobble, float(np.hypot(wobble, noise)))
    sd, nseg, fit = _profile(b, A, *blur)
    if nseg < min_segments or not np.isfinite(fit.rms):
        return skipped(f"the mid-height contour has only {nseg} segments", b.ib.size, wobble)
    y = _relative_height(b, A)

    def check(f, where, d=None):
        with np.errstate(divide="ignore", invalid="ignore"):  # no amplitude: not counted (_steep_foot)
            noise_y = noise / A[where]
        return _why_not_a_step(b, f, where, sd if d is None else d, y, min_step_samples, noise_y)

    # the curvature correction holds to second order; where it breaks the step
    # (strokes narrower than the smoothing, whose distances meet at a ridge) the
    # distances stay as measured
    sdc, fitc = _without_curvature_bias(b, sd, y, blur)
    corrected = bool(np.isfinite(fitc.rms) and not check(fitc, b.ib, sdc))
    if corrected:
        sd, fit = sdc, fitc
    why = check(fit, b.ib)
    if why:
        return skipped(why, b.ib.size, wobble, at_limit=why.startswith("no step found") and fit.width > 0)
    decide = b.ib[np.isfinite(sd[b.ib])]
    fits, which, regions, shared = (_region_fits(b, fit, decide, sd, y, blur, check, min_step_samples)
                                    if per_region else ([fit], np.zeros(decide.size, dtype=np.int64), {}, None))
    new = label.copy()
    for k, f in enumerate(fits):
        at = decide[which == k]
        new[at] = foot_decision(sd[at], y[at], noise / A[at], f)
    at = decide[which == -1]
    new[at] = label[at] & ~weak[at]
    return BoundaryResult(new, int((new != label).sum()), int(decide.size), fit, radius, reach, wobble, "",
                          time.perf_counter() - t0,
                          extra={"segments": nseg, "pass1": fit1, "noise": noise, "regions": regions,
                                 "insignificant": weak, "curvature_corrected": corrected, "small_regions": shared})


#: The step stage may turn at most this share of the background the SVM found
#: enclosed by the relief (its holes, pockets) into relief: a flank's foot
#: widens a relief by a band, which takes a fifth of a hole at most on the
#: generator's wide flanks (measured 0.01-0.19); a foot that swallows two
#: thirds of them (a gentle bas-relief read as a wide step: 0.67) is not
#: where the relief starts, nor one that takes a third of holes barely wider
#: than the step (a coin's 0.3-0.5 mm glyph counters under a 0.17 mm step: 0.35).
MAX_HOLE_SHARE = 0.3
#: Fewest enclosed background vertices for that share to be judged.
MIN_HOLE_VERTICES = 20
#: A foot is one offset all round a relief, so the band the step stage adds
#: inside the relief's holes is about as wide as the band it adds outside
#: (0.2-2.04 x on 32 flank cells at 100k, :func:`band_rings`; 2.04 for the
#: figure's narrow pockets on the R 50 cylinder, where keeping the SVM's
#: labels cost 0.026 IoU).  In holes not much wider than the smoothing, the
#: mid-height contour is pulled inwards and the foot with it: the pixel
#: coin's glyph counters took bands 2.64 and 2.68 x wider at z / 11 and
#: z / 50, where the step stage cost 0.006 IoU and a third of the hidden
#: recall (the coins in mm, 2.33 and 2.69, are refused by the hole share
#: already).  Wider than this ratio, about the geometric middle of 2.04 and
#: 2.64, the stage keeps the SVM's labels.
HOLE_BAND_RATIO = 2.3
#: The outer band the ratio is taken against is at least this many rings of
#: vertices: thinner bands (a quarter round's foot, under a tenth of a ring)
#: make a ratio of noise.
MIN_BAND_RINGS = 0.2

#: The automatic smoothing width of h_hat, in neighbourhood scales (the
#: distance to the 16th nearest vertex): ~20 vertices under the Gaussian.
RADIUS_PER_SCALE = 1.1
#: A gentle step wider than the automatic reach is looked for again with the
#: reach doubled, at most this many times.
REACH_DOUBLINGS = 2


@dataclass(frozen=True)
class BoundaryOptions:
    """radius : smoothing width of the height for the mid-height contour, mesh
    units; 0 = 1.1 x the median distance to the 16th nearest vertex.  reach :
    how far from the SVM's boundary vertices are re-decided and the step's
    plateau is looked for, mesh units; 0 = max(2 x radius, relief height --
    at most 1.5 % of the scan's size, a taller relief's length being its
    flattened copy's, see :func:`~meshfilters.core.neighbours.relief_length`), doubled up to twice
    while no step is found within it.  seed : random seed.
    profiles : the step families the boundary chooses between by their fit."""

    radius: float = 0.0
    reach: float = 0.0
    seed: int = 0
    profiles: tuple[str, ...] = tuple(STEP_PROFILES)

    def __post_init__(self):
        unknown = [p for p in self.profiles if p not in STEP_PROFILES]
        if not self.profiles or unknown:
            raise ParameterError(f"profiles must be a non-empty tuple of {tuple(STEP_PROFILES)}, got {self.profiles!r}")
        if not (self.radius >= 0 and self.reach >= 0):
            raise ParameterError("BoundaryOptions needs radius >= 0 and reach >= 0")


def place_boundary(points: np.ndarray, faces: np.ndarray, surface, foot_uv: np.ndarray, height_signed: np.ndarray,
                   label: np.ndarray, patch: np.ndarray, relief_height: float,
                   options: BoundaryOptions = BoundaryOptions()) -> BoundaryResult:
    """:func:`refine_boundary` on the vertices' foot points on ``surface`` (a
    :class:`~meshfilters.core.bspline.BSplineSurface`), with the automatic
    radius and reach of :class:`BoundaryOptions`.

    points : (n, 3);  foot_uv : (n, 2);  height_signed : (n,) relief positive;
    label, patch : (n,) bool;  relief_height : the relief's typical height.
    """
    t0 = time.perf_counter()
    q = np.array(points, dtype=np.float64, copy=True)
    idx = np.flatnonzero(patch)
    q[idx] = surface.evaluate(foot_uv[idx])
    tree = cKDTree(q[idx])
    radius = options.radius if options.radius > 0 else RADIUS_PER_SCALE * neighbourhood_scale(q[idx], seed=options.seed,
                                                                                             tree=tree)
    auto_reach = options.reach <= 0
    size = scan_size(q[idx], tree, options.seed)
    reach = max(2.0 * radius, relief_length(relief_height, size)) if auto_reach else options.reach
    A, tree_q = vertex_adjacency(faces, q.shape[0]), cKDTree(q)  # once for every reach tried
    res = refine_boundary(q, faces, foot_uv, height_signed, label, patch, radius, reach, options.seed,
                          profiles=options.profiles, adjacency=A, tree=tree_q)
    for _ in range(REACH_DOUBLINGS):
        if not (auto_reach and res.width_at_limit):
            break
        reach *= 2.0
        res = refine_boundary(q, faces, foot_uv, height_signed, label, patch, radius, reach, options.seed,
                              profiles=options.profiles, adjacency=A, tree=tree_q)
    share, rings = _hole_measures(faces, label, res.label, patch, A)
    why = ""
    if share > MAX_HOLE_SHARE:
        why = f"the fitted foot would take {share:.0%} of the relief's holes and pockets"
    elif rings[1] > HOLE_BAND_RATIO * max(rings[0], MIN_BAND_RINGS):
        why = (f"the fitted foot would widen the relief by {rings[1]:.2g} rings of vertices into its holes "
               f"against {rings[0]:.2g} outside")
    if why:
        weak = res.extra.get("insignificant", np.zeros(label.shape, dtype=bool))
        res = dataclasses.replace(res, label=np.asarray(label, dtype=bool) & ~weak, changed=int(weak.sum()), fit=None,
                                  reason=why)
    res.seconds = time.perf_counter() - t0
    return res


def _hole_measures(faces: np.ndarray, before: np.ndarray, after: np.ndarray, patch: np.ndarray, adjacency=None):
    """What the relief ``before`` gained in ``after`` of the background it
    encloses (every mesh-connected background component of the patch but the
    largest: holes, pockets), from one adjacency and one labelling of the
    components: (the share of that enclosed background now relief, 0 with
    fewer than :data:`MIN_HOLE_VERTICES` of it; the rings of vertices gained
    outside and into the holes, :func:`band_rings`)."""
    before, after = np.asarray(before, bool), np.asarray(after, bool)
    A = vertex_adjacency(faces, patch.shape[0]) if adjacency is None else adjacency
    n_comp, comp = connected_components(~before & patch, A)
    if n_comp < 2:
        return 0.0, (0.0, 0.0)
    largest = np.argmax(np.bincount(comp[comp >= 0]))
    open_, enclosed = comp == largest, (comp >= 0) & (comp != largest)
    next_to = (A @ before.astype(np.float64)) > 0
    rings = tuple(float(np.count_nonzero(m & after) / max(np.count_nonzero(m & next_to), 1)) for m in (open_, enclosed))
    if enclosed.sum() < MIN_HOLE_VERTICES:
        return 0.0, rings
    return float(np.count_nonzero(enclosed & after) / np.count_nonzero(enclosed)), rings


def band_rings(faces: np.ndarray, before: np.ndarray, after: np.ndarray, patch: np.ndarray) -> tuple[float, float]:
    """How many rings of vertices the relief ``before`` gained in ``after``,
    outside it and into its holes: the background vertices turned relief over
    the background vertices next to the relief, on each side; (0, 0) without
    holes (:func:`_hole_measures`)."""
    return _hole_measures(faces, before, after, patch)[1]


def holes_taken(faces: np.ndarray, before: np.ndarray, after: np.ndarray, patch: np.ndarray) -> float:
    """The share of the background enclosed by the relief ``before`` (every
    mesh-connected background component of the patch but the largest: holes,
    pockets) that is relief ``after``; 0 with fewer than
    :data:`MIN_HOLE_VERTICES` of them (:func:`_hole_measures`)."""
    return _hole_measures(faces, before, after, patch)[0]
