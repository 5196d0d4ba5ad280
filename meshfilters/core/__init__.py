"""Pure numerical algorithms over numpy arrays.  Nothing here imports pymeshlab.

The whole method is :func:`extract_relief` (:mod:`meshfilters.core.pipeline`);
each stage is a function of its own module:

=====================  ====================================================
``despike``            the first cleaning step: single outlier vertices repaired
``coarse``             coarse segmentation (relief outline + safety margin)
``parametrisation``    plane frame, rectangle, base surface, closest points
``background``         the B-spline fit with an ignore area; signed heights
``choice``             tension, gamma and net chosen by held-out background
``refine``             the SVM rounds with background refits
``boundary``           the boundary at the foot of the relief's step
``svm``                training strips, features, LIBSVM classifier
``bspline``            knots, basis, tension matrices, fitter, foot points
``topology``           mesh adjacency, components, morphology, normals
``planarity``          the paper's planarity l_i
``neighbours``         metric length scale, masks grown by a distance
``robust``             the robust noise level
=====================  ====================================================
"""
from .background import PAPER_FIT, FitOptions, FitSummary, Heights, fit_background, patch_heights, signed_heights
from .choice import FitChoice, choose_fit
from .boundary import BoundaryOptions, BoundaryResult, place_boundary
from .parametrisation import PatchOptions, parametrise_patch
from .pipeline import CoarseOptions, ReliefOptions, ReliefResult, extract_relief, segment_coarse
from .refine import RefineOptions, Refinement, refine_segmentation

__all__ = [
    "extract_relief", "ReliefOptions", "ReliefResult",
    "CoarseOptions", "segment_coarse",
    "PatchOptions", "parametrise_patch",
    "FitOptions", "FitSummary", "PAPER_FIT", "fit_background", "Heights", "signed_heights", "patch_heights",
    "FitChoice", "choose_fit",
    "RefineOptions", "Refinement", "refine_segmentation",
    "BoundaryOptions", "BoundaryResult", "place_boundary",
]
