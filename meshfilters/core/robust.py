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


def row_nanmedian(values: np.ndarray) -> np.ndarray:
    """``np.nanmedian(values, axis=1)`` of a (m, k) array, the same numbers
    (the mean of the two middle values of an even count; NaN for a row
    without a number), from one sort of the rows: numpy's own goes through
    masked arrays below 600 columns, 20 x slower on 20k rows of 300."""
    v = np.asarray(values, dtype=np.float64)
    s = np.sort(v, axis=1)  # NaN sorts last
    count = np.count_nonzero(~np.isnan(v), axis=1)
    rows, half = np.arange(v.shape[0]), count // 2
    upper = s[rows, np.minimum(half, v.shape[1] - 1)]
    lower = s[rows, np.maximum(half - 1, 0)]
    med = np.where(count % 2 == 1, upper, (lower + upper) / 2.0)
    return np.where(count > 0, med, np.nan)
