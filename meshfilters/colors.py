"""Preview colours of heights and labels (pure numpy and matplotlib: the
filters and the exports share them)."""
from __future__ import annotations

import numpy as np


#: Background vertices are shown as a grey this far towards :data:`BACKGROUND_GREY`
#: from their colour's luminance: dim, yet with the background's own small
#: height structure still visible.
BACKGROUND_BLEND = 0.7
BACKGROUND_GREY = 170.0
#: Luminance weights of R, G, B (ITU-R BT.601, what "grey" means on screen).
LUMINANCE = np.array([0.299, 0.587, 0.114])


def height_colors(h: np.ndarray, label: np.ndarray | None, vrange: float, colormap: str = "coolwarm") -> np.ndarray:
    """Preview colours. h : (n,) heights; label : (n,) 0/1 or None.

    Heights map through ``colormap`` over [-vrange, vrange].  With a label,
    background vertices (label 0) are exact greys (r = g = b) and relief
    vertices never are (red and blue differ by at least one level), so the
    label survives wherever colours do - a MeshLab re-save, which drops our
    own PLY properties: :func:`label_from_colors` reads it back.
    Returns (n, 3) integer-valued float in 0..255.
    """
    import matplotlib

    cmap = matplotlib.colormaps[colormap]
    t = np.clip(0.5 + 0.5 * np.asarray(h, dtype=np.float64) / vrange, 0.0, 1.0)
    rgb = np.round(cmap(t)[:, :3] * 255.0)
    if label is None:
        return rgb
    bg = np.asarray(label) < 0.5
    grey = np.round((1 - BACKGROUND_BLEND) * (rgb[bg] @ LUMINANCE) + BACKGROUND_BLEND * BACKGROUND_GREY)
    rgb[bg] = grey[:, None]
    tie = ~bg & (rgb[:, 0] == rgb[:, 2])
    rgb[tie, 0] += np.where(rgb[tie, 0] < 255, 1.0, -1.0)  # one level off grey: invisible, but decodable
    return rgb


def label_from_colors(rgb: np.ndarray) -> np.ndarray:
    """The label :func:`height_colors` put into the colours: relief where red
    and blue differ. rgb : (n, 3) in 0..255 (or 0..1, any channel scale)."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb[:, 0] != rgb[:, 2]


#: The automatic colour range: this percentile of |height|.
RANGE_PERCENTILE = 99.0


def colour_range(h: np.ndarray, percentile: float = RANGE_PERCENTILE) -> float:
    """The height mapped to the colour map's ends: ``percentile`` of the finite
    |h|, or 1 where there is none (or it is 0)."""
    a = np.abs(np.asarray(h, dtype=np.float64))
    a = a[np.isfinite(a)]
    r = float(np.percentile(a, percentile)) if a.size else 0.0
    return r if r > 0 else 1.0
