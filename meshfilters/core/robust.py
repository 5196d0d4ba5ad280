"""Robust statistics shared by every stage: one definition of the noise level."""
from __future__ import annotations

import numpy as np

#: Scales the median absolute deviation to the standard deviation of a
#: Gaussian (1 / Phi^-1(3/4)), so a robust sigma is comparable to the noise.
MAD_TO_SIGMA = 1.4826


def robust_location_scale(x: np.ndarray) -> tuple[float, float]:
    """(median, 1.4826 x median absolute deviation) of ``x`` (any shape, flattened).

    The scale is the standard deviation of Gaussian data, unmoved by outliers
    (a relief among background heights).  ``x`` must not be empty.
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    med = float(np.median(x))
    return med, float(MAD_TO_SIGMA * np.median(np.abs(x - med)))


def robust_sigma(x: np.ndarray) -> float:
    """1.4826 x the median absolute deviation of ``x`` about its median."""
    return robust_location_scale(x)[1]
