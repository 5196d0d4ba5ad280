"""The whole method on arrays: :func:`extract_relief`.

Coarse segmentation -> patch parametrisation -> background fit -> heights ->
SVM refinement with refits -> the boundary at the step's foot.  Each stage's
algorithm is a pure function of its own module; this one chains them, passes
on what each stage found (the sign, the relief height), checks the input, and
holds the automatic coarse stage's contract (:func:`segment_coarse`: options,
and a clear error when it finds no relief or no background).  The filters on
a MeshSet run the same functions, one stage per filter, and give the same
labels and heights (a test checks it).

Example::

    from meshfilters.core import extract_relief
    res = extract_relief(vertices, faces)
    res.label, res.height          # (n,) bool relief, (n,) signed heights
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from ..errors import FitError, InputError, ParameterError
from .background import FitOptions, FitSummary, fit_background, patch_heights
from .boundary import BoundaryOptions, BoundaryResult, place_boundary
from .bspline import BSplineSurface
from .coarse import (GIVE_THE_REGION, SIGN_VALUE, SIGNS, CoarseResult, coarse_segmentation, confirmed_sign,
                     default_pixel, local_noise, region_sign, rings_the_border)
from .depth import DepthScale, depth_scale
from .despike import SPIKE_SIGMAS, SpikeRepair, find_spikes, repaired_normals
from .neighbours import fixed_subset
from .parametrisation import Parametrisation, PatchOptions, graph_frame, parametrise_patch
from .refine import RefineOptions, Refinement, refine_segmentation
from .threads import query_workers
from .topology import _check_faces, _check_float3, vertex_normals
from .unroll import Unrolled, cylinder, unrolled_copy


#: The automatic coarse segmentation runs on at most this many vertices (a
#: fixed-seed random subset; every vertex then takes its nearest subset
#: vertex's region and height).  The region is coarse by design - an outline
#: grown by a safety margin several vertex spacings wide - and the
#: later stages set the labels on every vertex; its rasters and robust fits
#: cost time in proportion to the vertices (38.6 s of a 2M scan's 146 s).
#: 120k against 250k at 400k vertices (figure on the cylinder, lettering on
#: the plane and the dome): IoU within 0.0005, the same eps_I, 1.2-1.6 s
#: less; at 80k the figure's eps_I doubled.
COARSE_WORKING_VERTICES = 120_000


@dataclass(frozen=True)
class CoarseOptions:
    """The automatic coarse segmentation (:func:`~meshfilters.core.coarse.coarse_segmentation`):
    sign 'auto' | 'raised' | 'engraved'; threshold (0 = automatic), closing
    radius and safety margin (negative = automatic), mesh units;
    working_vertices: above this many, it runs on a subset of this size (0 =
    on every vertex; :data:`COARSE_WORKING_VERTICES`)."""

    sign: str = "auto"
    threshold: float = 0.0
    closing: float = -1.0
    margin: float = -1.0
    working_vertices: int = COARSE_WORKING_VERTICES

    def __post_init__(self):
        if self.sign not in SIGNS:
            raise ParameterError(f"sign must be one of {SIGNS}, got {self.sign!r}")
        if not (self.threshold >= 0 and (self.closing >= 0 or self.closing == -1.0)):
            raise ParameterError("CoarseOptions needs threshold >= 0 and closing >= 0 (or -1, automatic)")
        if not (self.working_vertices == 0 or self.working_vertices >= MIN_WORKING_VERTICES):
            raise ParameterError(f"CoarseOptions needs working_vertices = 0 (all) or >= {MIN_WORKING_VERTICES}, "
                                 f"got {self.working_vertices}")


#: A working subset smaller than this would leave too few vertices for the
#: coarse stage's rasters on a small relief.
MIN_WORKING_VERTICES = 20_000


#: The automatic coarse region must leave at least this share of the scan as
#: background, in one piece: a 16 x 16 background fit on less is a guess, and a
#: region that swallowed (nearly) the whole scan, or left only specks between
#: its regions, means the field was not found.
MIN_BACKGROUND_SHARE = 0.02


def segment_coarse(points: np.ndarray, normal_hint: np.ndarray,
                   options: CoarseOptions = CoarseOptions(), normals: np.ndarray | None = None,
                   faces: np.ndarray | None = None) -> CoarseResult:
    """The automatic coarse region (the relief's outline + safety margin) and the relief's sign.

    Raises FitError, saying what was found and what to do, when it finds no
    relief, or when the region leaves less than :data:`MIN_BACKGROUND_SHARE`
    of the scan as background, or none of that size in one piece
    (:func:`~meshfilters.core.coarse.largest_field_share`).  A scan on a
    cylinder that one cubic span cannot follow is read on its unrolled copy
    (:func:`cylinder_for_coarse`); the region is per vertex either way.
    ``faces`` (f, 3), when given, tell a scan sampled evenly in its own units
    from a depth map in other units (:func:`~meshfilters.core.depth.depth_scale`);
    a scan read on a subset of ``options.working_vertices`` reads its working
    copy without them."""
    roll = cylinder_for_coarse(points, normals, options.working_vertices)
    if roll is not None:
        points, normals = roll.working(points, normals)
        normal_hint = normals.mean(axis=0)
    res = _coarse_reading(points, normal_hint, options, normals, faces)
    if not res.mask.any():
        raise FitError(f"the automatic coarse segmentation found no relief above the height threshold "
                       f"{res.threshold:.3g} (robust noise {res.noise:.3g}); if the scan has a relief, give the "
                       "coarse region yourself or a lower threshold")
    if not _leaves_background(res):
        raise FitError(f"the automatic coarse segmentation found relief over {res.mask.mean():.1%} of the scan and "
                       f"left {np.count_nonzero(~res.mask)} background vertices, {res.field_share:.1%} of the scan in its largest piece: "
                       "too little in one piece to fit the background; " + GIVE_THE_REGION)
    return res


def _leaves_background(res: CoarseResult) -> bool:
    """Whether a coarse region leaves :data:`MIN_BACKGROUND_SHARE` of the scan as background, in one piece."""
    left = np.count_nonzero(~res.mask)
    return bool(left >= MIN_BACKGROUND_SHARE * res.mask.size and res.field_share >= MIN_BACKGROUND_SHARE)


#: Points the arc's length is read on (a fixed subset).
CYLINDER_CHECK_POINTS = 20_000
#: The largest residual of an arc from the best cubic over it, in units of
#: L^4 / R^3: x^4 / (8 R^3) less its cubic part is 8/35 of it times the
#: Legendre P4, whose largest value is 1.
CUBIC_MISFIT_OF_ARC = 1.0 / 35.0


def cylinder_for_coarse(points: np.ndarray, normals: np.ndarray | None, noise_points: int = 0) -> Unrolled | None:
    """The cylinder the coarse stage reads the scan on, or None.

    The coarse stage's stiff models are one cubic span over the scan.  A
    circle's arc leaves its x^4 term in such a span's residuals,
    L^4 / (35 R^3) at the ends of an arc of half-length L (:data:`CUBIC_MISFIT_OF_ARC`),
    which smears the field over more than one level of the noise's width: a
    plaque over 70 % of a scan on the R 50 cylinder (100k, 0.08 mm; the arc
    0.34 mm off a cubic) was read as an engraving of its ring (IoU 0.020;
    0.37 with the raised sign given) and gives 0.994 read unrolled.  So where
    the scan lies on a cylinder (:func:`~meshfilters.core.unroll.cylinder`)
    whose arc leaves more than the noise in one cubic span, the coarse stage
    reads its unrolled copy.  The noise is read on at most ``noise_points``
    vertices (a fixed subset; 0: all), the coarse stage's own working subset
    (the noise of a 2M-vertex scan's every vertex took 1.2 s)."""
    if normals is None:
        return None
    roll = cylinder(points, normals)
    if roll is None:
        return None
    P = np.asarray(points, dtype=np.float64)
    some = fixed_subset(P.shape[0], noise_points) if 0 < noise_points < P.shape[0] else slice(None)
    c = graph_frame(P[some], normals[some].mean(axis=0), normals[some]).plane_coords(P[some])
    noise = local_noise(c[:, :2], c[:, 2], default_pixel(c[:, :2], c.shape[0]))
    half = 0.5 * float(np.ptp(roll.to_working(P[fixed_subset(P.shape[0], CYLINDER_CHECK_POINTS)])[:, 0]))
    return roll if CUBIC_MISFIT_OF_ARC * half ** 4 / roll.radius ** 3 > noise else None


#: The ring check reads this many of a region's vertices at most (a fixed subset).
RING_POINTS = 100_000

#: The raised reading replaces the engraved ring only where its relief holds
#: at least this share of what the ring's reading left as field (the plaque
#: at 0.8: all of it) and it leaves a background (:func:`_leaves_background`):
#: not a few raised specks beside a real groove.
RING_RELIEF_SHARE = 0.5


def _rings_the_border(points, normal_hint, normals, res: CoarseResult) -> bool:
    """Whether an engraved coarse region only rings the data's border
    (:func:`~meshfilters.core.coarse.rings_the_border`): a groove along the
    border with no field beyond it is the field round a raised relief, seen
    from its top.  A raised plaque over 80 % of the plane read engraved: its
    region, the 1.3 mm ring and the margin, reached 0.185 of the way in (30k);
    engraved lettering and figures cut by the scan's edge reach 0.65, a plaque
    over 70 % 0.78, coins and grooves across a plate more."""
    if res.sign != -1 or not res.mask.any():
        return False
    sub = fixed_subset(len(points), RING_POINTS)
    P = points[sub]
    xy = graph_frame(P, normal_hint, None if normals is None else normals[sub]).plane_coords(P)[:, :2]
    return rings_the_border(xy, res.mask[sub])


def _unringed(points, normal_hint, options: CoarseOptions, normals, res: CoarseResult, faces=None) -> CoarseResult:
    """``res``, or the raised reading where ``res`` is an engraved region that
    only rings the border (:func:`_rings_the_border`) and the raised reading
    takes the ring's field for its relief (:data:`RING_RELIEF_SHARE`)."""
    if not _rings_the_border(points, normal_hint, normals, res):
        return res
    try:
        raised = _coarse_on_subset(points, normal_hint, replace(options, sign="raised"), normals, faces)
    except FitError:
        return res
    field = ~res.mask
    takes_field = field.any() and raised.mask[field].mean() >= RING_RELIEF_SHARE
    return raised if takes_field and _leaves_background(raised) else res


def _coarse_reading(points, normal_hint, options: CoarseOptions, normals, faces=None) -> CoarseResult:
    """:func:`_coarse_on_subset`; with a given sign, the automatic reading's
    result where that reads the same sign and finds a region.

    A given sign tells the stages what they would have found, not that they
    should skip the checks that come with it (the doubt check and the local
    means' pass).  Taken straight, it skipped them: on a raised random-face
    coin (150k pixels, 0.03 mm noise, ``bench_coins.py --seed 18``'s second)
    the automatic reading's local pass gives IoU 0.961 and the right sign
    given gave 0.022.  Only where the automatic reading reads the other sign,
    finds nothing or stops does the given sign decide the fields (a raised
    plaque on a thin ring at coverage 0.8, whose stiff readings read it
    engraved: 0.998 given raised).  Without a given sign, an engraved region
    that only rings the border is read again as raised (:func:`_unringed`:
    the same plaque)."""
    if options.sign != "auto":
        try:
            auto = _coarse_on_subset(points, normal_hint, replace(options, sign="auto"), normals, faces)
        except FitError:
            auto = None
        if auto is not None and auto.sign == SIGN_VALUE[options.sign] and auto.mask.any():
            return replace(auto, sign_by_default=False)
        return _coarse_on_subset(points, normal_hint, options, normals, faces)
    return _unringed(points, normal_hint, options, normals, _coarse_on_subset(points, normal_hint, options, normals, faces),
                     faces)


#: A depth map is segmented again on its working copy only when that copy is
#: flatter than the scan by more than this factor.  The margins already cap a
#: relief height at the copy's share, so the second pass changes what the
#: first measured in 3-D only where z is much exaggerated: on the GelSight
#: plate (factor 1.7, 316k vertices) it gave the same region and doubled the
#: coarse stage's 30 s; the pixel coins' factors are 2-33.
SECOND_PASS_FACTOR = 2.0

#: A working copy whose coarse region, of the scan's own sign, holds under
#: this share of the scan-as-given's region lost the relief it had found:
#: its field's band climbed into the relief.  On 190 pixel coins (seeds
#: 18-22, both samplings) the copy's region held 0.90-1.15 of the given one's
#: on 182; of the same sign it held under 0.85 on three, two of which lost
#: most of the relief the given region held (recall 0.998 -> 0.321 and
#: 0.984 -> 0.568 of a 150k and a 30k height-map coin; IoU 0.30 -> 0.94 and
#: 0.48 -> 0.94 now); the third held little of it either way (0.26 / 0.33).
COPY_KEEPS_SHARE = 0.85


def _coarse_on_subset(points, normal_hint, options: CoarseOptions, normals, faces=None) -> CoarseResult:
    """:func:`_coarse_on_working_copy` of every vertex, or of a fixed-seed
    random subset of ``options.working_vertices`` when the scan has more,
    spread to every vertex by its nearest subset vertex (in 3-D)."""
    n, k = len(points), options.working_vertices
    if k == 0 or n <= k:
        return _coarse_on_working_copy(points, normal_hint, options, normals, faces)
    sub = fixed_subset(n, k)
    res = _coarse_on_working_copy(points[sub], normal_hint, options, None if normals is None else normals[sub])
    _, near = cKDTree(points[sub]).query(points, workers=query_workers())
    return replace(res, mask=res.mask[near], height=res.height[near])


def _coarse_on_working_copy(points, normal_hint, options: CoarseOptions, normals, faces=None) -> CoarseResult:
    """The coarse segmentation of the scan's working copy (:mod:`~meshfilters.core.depth`).

    The working copy's scale is read off a coarse region, so a depth map is
    segmented twice (when its copy is more than :data:`SECOND_PASS_FACTOR`
    flatter): once as given (enough to read its relief's height) and again on
    the copy it gives, where the pass-2 refit's closest points measure in one
    unit; where the first read the relief on local means the copy's local
    pass runs too, guarded (a 30k pixel coin at 0.02 mm found its bust on
    local means as given, and on the copy the per-vertex fields climbed it
    and nothing called the local pass: IoU 0.27).  A copy that reads the
    other sign than the scan as given read from evidence, or loses much of
    its region, gives way to that reading (:func:`_copy_gives_way`).
    Heights, noise and threshold are given
    back in the scan's z units; the mask is per vertex either way."""
    res = coarse_segmentation(points, normal_hint, options.sign, options.threshold, options.closing, options.margin,
                              normals=normals)
    if not res.mask.any() or res.mask.all():
        return res
    depth = depth_scale(points, normal_hint, res.mask, res.sign, normals, faces)
    if depth.factor <= SECOND_PASS_FACTOR:
        return res
    NW = None if normals is None else depth.normals_to_working(normals)
    hint = normal_hint if NW is None else NW.mean(axis=0)
    work = coarse_segmentation(depth.to_working(points), hint, options.sign,
                               float(depth.heights_to_working(options.threshold)), options.closing, options.margin,
                               normals=NW, local_first=res.averaging == "local")
    if _copy_gives_way(work, res, options.sign):
        return res
    return replace(confirmed_sign(work, res), height=depth.heights(work.height), noise=float(depth.heights(work.noise)),
                   threshold=float(depth.heights(work.threshold)))


def _copy_gives_way(work: CoarseResult, given: CoarseResult, asked: str) -> bool:
    """Whether the scan as given keeps its coarse reading over the working
    copy's.  The copy is the same scan in other z units, there to measure
    the heights in one unit, not to read the relief afresh; it gives way

    - where it reads the other sign than the scan as given read from
      evidence (:attr:`CoarseResult.sign_by_default` false, sign 'auto'): a
      150k pixel height-map coin at 0.03 mm, 73 % relief, was read raised as
      given (its local means: the field one level, the engraved reading's a
      mix); on the copy the per-vertex readings found one field, whose
      majority took the rim and bust for the field (engraved, IoU 0.13);
    - where, of the same sign, its region holds under
      :data:`COPY_KEEPS_SHARE` of the given one's."""
    if work.sign != given.sign:
        return asked == "auto" and not given.sign_by_default
    return bool(work.mask.mean() < COPY_KEEPS_SHARE * given.mask.mean())


@dataclass(frozen=True)
class ReliefOptions:
    """Options of every stage; ``boundary=None`` keeps the SVM's own boundary;
    ``spikes`` is the spike repair's threshold in noise sigmas
    (:func:`~meshfilters.core.despike.find_spikes`), None to take the scan's
    vertices as they are."""

    coarse: CoarseOptions = CoarseOptions()
    patch: PatchOptions = PatchOptions()
    fit: FitOptions = FitOptions()
    refine: RefineOptions = RefineOptions()
    boundary: BoundaryOptions | None = BoundaryOptions()
    spikes: float | None = SPIKE_SIGMAS


@dataclass(frozen=True)
class ReliefResult:
    """Everything :func:`extract_relief` found, per vertex (n,) and per stage.

    label : bool relief;  height : signed height along the background's
    outward normal (beyond the patch: over the background's tangent-plane
    extension, within the patch's range);  coarse : bool coarse region (the
    first ignore area);  sign : +1 raised / -1 engraved;  patch : bool inside
    the parametrisation rectangle;  uv (n, 2) : its parameters;  foot_uv
    (n, 2) : the foot points' parameters on ``surface``, the final background.
    The stages' own reports follow, measured on the working copy ``depth``
    (:mod:`~meshfilters.core.depth`: the scan itself unless its z is in other
    units than x and y; ``height`` and ``surface`` are in the scan's units);
    ``seconds`` is the time of each stage that ran (no 'boundary' entry when
    the boundary stage is off).  A scan whose background wraps round an axis
    is worked on unrolled (:mod:`~meshfilters.core.unroll`, ``unrolled``):
    ``surface`` and every report are then in the unrolled copy's coordinates
    (``unrolled.from_working`` maps points back); labels and heights are the
    scan's own.  ``spikes`` is the first step's repair of outlier vertices
    (:mod:`~meshfilters.core.despike`; None when it is off): every stage and
    ``height`` see the scan with its spikes moved (``spikes.applied(points)``).
    """

    label: np.ndarray
    height: np.ndarray
    coarse: np.ndarray
    sign: int
    patch: np.ndarray
    uv: np.ndarray
    foot_uv: np.ndarray
    surface: BSplineSurface
    coarse_report: CoarseResult | None
    parametrisation: Parametrisation
    fit: FitSummary
    refinement: Refinement
    boundary: BoundaryResult | None
    depth: DepthScale = field(default_factory=DepthScale)
    seconds: dict = field(default_factory=dict)
    unrolled: Unrolled | None = None
    spikes: SpikeRepair | None = None

    def scan_points(self, points: np.ndarray) -> np.ndarray:
        """The scan's ``points`` (n, 3) as the stages saw them: with the spikes
        repaired (``points`` itself when none was moved)."""
        return points if self.spikes is None or not self.spikes.count else self.spikes.applied(points)


def extract_relief(points: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None,
                   options: ReliefOptions = ReliefOptions(), coarse: np.ndarray | None = None) -> ReliefResult:
    """Run the whole method on a triangle mesh.

    points : (n, 3) float;  faces : (f, 3) int;  normals : (n, 3) unit vertex
    normals (default: area-weighted from the faces), which orient the
    background outward;  coarse : (n,) bool, a coarse region given by the
    user instead of the automatic one, used exactly as given (grow it by a
    safety margin and fill its holes first if it is a tight outline, as
    :func:`~meshfilters.core.coarse.mask_with_margin` does); its sign is
    ``options.coarse.sign``, or judged by
    :func:`~meshfilters.core.coarse.region_sign` when that is 'auto'.
    The scan's spikes are repaired first (``options.spikes``), and the normals
    round them recomputed (given normals are kept everywhere else).  Raises
    InputError for arrays of the wrong shape, FitError (naming the
    stage) when a stage cannot run.
    """
    P, F, N, mask = _checked(points, faces, normals, coarse)
    clock = _Clock()
    spikes = None
    if options.spikes is not None:
        spikes = clock("spikes", find_spikes, P, F, options.spikes)
        if spikes.count:
            P = spikes.applied(P)
            N = repaired_normals(P, F, N, spikes.spike)
    P, N, roll = unrolled_copy(P, N)  # a background that wraps round: every stage on the unrolled copy
    hint = N.mean(axis=0)
    if mask is None:
        crs = clock("coarse", segment_coarse, P, hint, options.coarse, N, F)
        mask, sign = crs.mask, int(crs.sign)
    else:
        crs = None
        given = SIGN_VALUE.get(options.coarse.sign)
        sign = given or clock("coarse", region_sign, P, hint, mask)
    depth = depth_scale(P, hint, mask, sign, N, F)
    W, NW = depth.to_working(P), depth.normals_to_working(N)
    hint = NW.mean(axis=0)
    _, par = clock("parametrisation", parametrise_patch, W, hint, mask, options.patch)
    surf, fit = clock("fit", fit_background, W, par.uv, par.patch & ~mask, options.fit)
    h, foot_uv, _ = clock("heights", patch_heights, surf, W, par.uv, par.patch, NW)
    ref = clock("refine", refine_segmentation, W, F, NW, par.uv, par.patch, mask, sign, surf, h, foot_uv,
                fit.options, options.refine)  # the refits keep the first fit's (chosen) setting
    label, bnd = ref.label, None
    if options.boundary is not None:
        bnd = clock("boundary", place_boundary, W, F, ref.surface, ref.foot_uv, ref.sign * ref.height, ref.label,
                    par.patch, ref.relief_height, options.boundary)
        label = bnd.label
    return ReliefResult(label, depth.heights(ref.height), mask, int(ref.sign), par.patch, par.uv, ref.foot_uv,
                        depth.surface_from_working(ref.surface), crs, par, fit, ref, bnd, depth, clock.seconds, roll,
                        spikes)


def _checked(points, faces, normals, coarse):
    """The inputs as arrays of the right shapes and types, or an InputError."""
    if np.size(faces) == 0:
        raise InputError("extract_relief: no faces (a point cloud); the method needs a triangle mesh")
    try:
        P = _check_float3(points, "points")
        F = _check_faces(faces, P.shape[0]).astype(np.int64)
        N = vertex_normals(P, F) if normals is None else _check_float3(normals, "normals", P.shape[0])
    except (InputError, ParameterError) as e:
        raise InputError(f"extract_relief: {e}") from None
    mask = None if coarse is None else np.asarray(coarse, dtype=bool)
    if mask is not None and mask.shape != (P.shape[0],):
        raise InputError(f"extract_relief: coarse must be ({P.shape[0]},) bool, got shape {mask.shape}")
    return P, F, N, mask


class _Clock:
    """Calls a stage and records its wall time under a name."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    def __call__(self, name, fn, *args):
        t0 = time.perf_counter()
        try:
            out = fn(*args)
        except FitError as e:
            raise FitError(f"{name} stage: {e}") from None
        self.seconds[name] = time.perf_counter() - t0
        return out
