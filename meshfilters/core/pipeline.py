"""The whole method on arrays: :func:`extract_relief`.

Coarse segmentation -> patch parametrisation -> background fit -> heights ->
SVM refinement with refits -> the boundary at the step's foot.  Each stage is
a pure function of its own module; this one only chains them and passes on
what each stage found (the sign, the relief height).  The filters on a
MeshSet run the same functions, one stage per filter, and give the same
labels and heights (a test checks it).

Example::

    from meshfilters.core import extract_relief
    res = extract_relief(vertices, faces)
    res.label, res.height          # (n,) bool relief, (n,) signed heights
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import FitError
from .background import FitOptions, FitSummary, fit_background, patch_heights
from .boundary import BoundaryOptions, BoundaryResult, place_boundary
from .bspline import BSplineSurface
from .coarse import SIGNS, CoarseResult, coarse_segmentation, region_sign
from .parametrisation import Parametrisation, PatchOptions, parametrise_patch
from .refine import RefineOptions, Refinement, refine_segmentation
from .topology import vertex_normals


@dataclass(frozen=True)
class CoarseOptions:
    """The automatic coarse segmentation (:func:`~meshfilters.core.coarse.coarse_segmentation`):
    sign 'auto' | 'raised' | 'engraved'; threshold (0 = automatic), closing
    radius and safety margin (negative = automatic), mesh units."""

    sign: str = "auto"
    threshold: float = 0.0
    closing: float = 1.5
    margin: float = -1.0

    def __post_init__(self):
        if self.sign not in SIGNS:
            raise FitError(f"sign must be one of {SIGNS}, got {self.sign!r}")


#: The automatic coarse region must leave at least this share of the scan as
#: background: a 16 x 16 background fit on less is a guess, and a region that
#: swallowed (nearly) the whole scan means the field was not found.
MIN_BACKGROUND_SHARE = 0.02


def segment_coarse(points: np.ndarray, normal_hint: np.ndarray,
                   options: CoarseOptions = CoarseOptions()) -> CoarseResult:
    """The automatic coarse region (outer contour + safety margin) and the relief's sign.

    Raises FitError, saying what was found and what to do, when the region
    leaves less than :data:`MIN_BACKGROUND_SHARE` of the scan as background."""
    res = coarse_segmentation(points, normal_hint, options.sign, options.threshold, options.closing,
                              options.margin)
    left = int(np.count_nonzero(~res.mask))
    if left < MIN_BACKGROUND_SHARE * res.mask.size:
        raise FitError(f"the automatic coarse segmentation found relief over {res.mask.mean():.1%} of the scan and "
                       f"left {left} background vertices, too few to fit the background; give the coarse region "
                       "yourself: select the relief (source='selection'), mark it with vertex quality > 0.5 "
                       "(the relief_from_quality script) or pick its contour (source='polygon')")
    return res


@dataclass(frozen=True)
class ReliefOptions:
    """Options of every stage; ``boundary=None`` keeps the SVM's own boundary."""

    coarse: CoarseOptions = CoarseOptions()
    patch: PatchOptions = PatchOptions()
    fit: FitOptions = FitOptions()
    refine: RefineOptions = RefineOptions()
    boundary: BoundaryOptions | None = BoundaryOptions()


@dataclass(frozen=True)
class ReliefResult:
    """Everything :func:`extract_relief` found, per vertex (n,) and per stage.

    label : bool relief;  height : signed height along the background's
    outward normal (0 outside the patch);  coarse : bool coarse region (the
    first ignore area);  sign : +1 raised / -1 engraved;  patch : bool inside
    the parametrisation rectangle;  uv (n, 2) : its parameters;  foot_uv
    (n, 2) : the foot points' parameters on ``surface``, the final background.
    The stages' own reports follow; ``seconds`` is the time of each stage.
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
    seconds: dict = field(default_factory=dict)


def extract_relief(points: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None,
                   options: ReliefOptions = ReliefOptions(), coarse: np.ndarray | None = None) -> ReliefResult:
    """Run the whole method on a triangle mesh.

    points : (n, 3) float;  faces : (f, 3) int;  normals : (n, 3) unit vertex
    normals (default: area-weighted from the faces), which orient the
    background outward;  coarse : (n,) bool, a coarse region given by the
    user (its sign is then judged by :func:`~meshfilters.core.coarse.region_sign`)
    instead of the automatic one.  Raises FitError when a stage cannot run.
    """
    P = np.asarray(points, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    N = vertex_normals(P, F) if normals is None else np.asarray(normals, dtype=np.float64)
    hint = N.mean(axis=0)
    clock = _Clock()
    if coarse is None:
        crs = clock("coarse", segment_coarse, P, hint, options.coarse)
        mask, sign = crs.mask, int(crs.sign)
    else:
        crs, mask = None, np.asarray(coarse, dtype=bool)
        sign = clock("coarse", region_sign, P, hint, mask)
    _, par = clock("parametrisation", parametrise_patch, P, hint, mask, options.patch)
    surf, fit = clock("fit", fit_background, P, par.uv, par.patch & ~mask, options.fit)
    h, foot_uv, _ = clock("heights", patch_heights, surf, P, par.uv, par.patch, N)
    ref = clock("refine", refine_segmentation, P, F, N, par.uv, par.patch, mask, sign, surf, h, foot_uv,
                options.fit, options.refine)
    label, bnd = ref.label, None
    if options.boundary is not None:
        bnd = clock("boundary", place_boundary, P, F, ref.surface, ref.foot_uv, sign * ref.height, ref.label,
                    par.patch, ref.relief_height, options.boundary)
        label = bnd.label
    return ReliefResult(label, ref.height, mask, sign, par.patch, par.uv, ref.foot_uv, ref.surface, crs, par, fit,
                        ref, bnd, clock.seconds)


class _Clock:
    """Calls a stage and records its wall time under a name."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    def __call__(self, name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        self.seconds[name] = time.perf_counter() - t0
        return out
