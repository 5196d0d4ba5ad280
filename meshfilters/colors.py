"""Preview colours of heights and labels (pure numpy and matplotlib: the
filters and the exports share them)."""
from __future__ import annotations

import numpy as np


def height_colors(h: np.ndarray, label: np.ndarray | None, vrange: float, colormap: str = "coolwarm") -> np.ndarray:
    """Preview colours. h : (n,) heights; label : (n,) 0/1 or None.

    Heights map through ``colormap`` over [-vrange, vrange]; background vertices
    (label 0) are blended 70 % towards grey so the relief stands out.
    Returns (n, 3) float in 0..255.
    """
    import matplotlib

    cmap = matplotlib.colormaps[colormap]
    t = np.clip(0.5 + 0.5 * h / vrange, 0.0, 1.0)
    rgb = cmap(t)[:, :3] * 255.0
    if label is not None:
        bg = label < 0.5
        rgb[bg] = 0.3 * rgb[bg] + 0.7 * 170.0
    return rgb


#: The automatic colour range: this percentile of |height|.
RANGE_PERCENTILE = 99.0


def colour_range(h: np.ndarray, percentile: float = RANGE_PERCENTILE) -> float:
    """The height mapped to the colour map's ends: ``percentile`` of the finite
    |h|, or 1 where there is none (or it is 0)."""
    a = np.abs(np.asarray(h, dtype=np.float64))
    a = a[np.isfinite(a)]
    r = float(np.percentile(a, percentile)) if a.size else 0.0
    return r if r > 0 else 1.0
