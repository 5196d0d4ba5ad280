"""Relief fields: footprint label, height profile and the enclosed background (hidden / outer)."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..errors import ParameterError
from scipy import ndimage

from .shapes import design_meta, figure_sdf, lettering_sdf, relief_bbox, top_field

RELIEFS = ("figure", "lettering", "none")

#: Width (mm) over which the relief height rises from 0 to its plateau.
STEP_WIDTH = 0.4

_RASTER_DX = 0.05  # raster resolution (mm) for the lettering counters
_RASTER_MARGIN = 1.0  # background ring (mm) around the footprint's box: the raster's outside is connected
_HOLE_DILATION = 3  # raster cells (0.15 mm) a counter grows into its 2 mm strokes, so that a point whose
#                     nearest raster cell is a stroke cell still finds its counter
_NEAR_PAD = 1.0  # margin (mm) around the footprint's box within which the sdf is evaluated (+inf beyond)


def check_relief(relief):
    """Raise ValueError unless ``relief`` is one of :data:`RELIEFS`."""
    if relief not in RELIEFS:
        raise ParameterError(f"unknown relief {relief!r}; expected one of {RELIEFS}")


@lru_cache(maxsize=None)
def _relief_raster(relief):
    """Fine raster of the footprint and its enclosed background (lettering/figure).

    Returns ``(u0, v0, dx, label, holes)`` where ``label`` and ``holes`` are
    boolean images indexed ``[iv, iu]`` with cell centres ``(u0 + iu*dx, v0 + iv*dx)``.
    ``holes`` is ``binary_fill_holes(label) & ~label``.
    """
    u_lo, u_hi, v_lo, v_hi = relief_bbox(relief)
    dx = _RASTER_DX
    u0, v0 = u_lo - _RASTER_MARGIN, v_lo - _RASTER_MARGIN
    nu = int(math.ceil((u_hi + _RASTER_MARGIN - u0) / dx)) + 1
    nv = int(math.ceil((v_hi + _RASTER_MARGIN - v0) / dx)) + 1
    uu, vv = np.meshgrid(u0 + dx * np.arange(nu), v0 + dx * np.arange(nv))
    p = np.column_stack([uu.ravel(), vv.ravel()])
    sdf = figure_sdf(p)[0] if relief == "figure" else lettering_sdf(p)
    label = (sdf < 0).reshape(nv, nu)
    holes = ndimage.binary_fill_holes(label) & ~label
    return u0, v0, dx, label, holes


@lru_cache(maxsize=None)
def _dilated_holes(relief):
    holes = _relief_raster(relief)[4]
    return ndimage.binary_dilation(holes, iterations=_HOLE_DILATION)


def _lettering_outer(p, d):
    """Inside the lettering's outer contour: the strokes (``d < 0``) and their counters (raster lookup)."""
    u0, v0, dx = _relief_raster("lettering")[:3]
    holes_r = _dilated_holes("lettering")
    iu = np.clip(np.rint((p[:, 0] - u0) / dx).astype(np.int64), 0, holes_r.shape[1] - 1)
    iv = np.clip(np.rint((p[:, 1] - v0) / dx).astype(np.int64), 0, holes_r.shape[0] - 1)
    return (d < 0) | holes_r[iv, iu]


def _near_fields(relief, p, relief_height, engraved, step_width):
    """``(sdf, label, height, outer)`` at points ``p`` (k, 2) near the relief."""
    if relief == "figure":
        d, solid = figure_sdf(p)
        o = solid < 0
    else:
        d = lettering_sdf(p)
        o = _lettering_outer(p, d)
    lab = d < 0
    q = np.clip(-d / step_width, 0.0, 1.0)
    h = np.zeros(len(p))
    inside = np.flatnonzero(lab)
    qi = q[inside]
    h[inside] = relief_height * (qi * qi * (3.0 - 2.0 * qi)) * top_field(relief, p[inside])
    if engraved:
        h = -h
    return d, lab, h, o


def relief_fields(relief, st, relief_height=1.0, engraved=False, step_width=STEP_WIDTH):
    """Evaluate a relief footprint and height field at surface coordinates.

    The relief is centred on ``(s, t) = (0, 0)``.

    Parameters
    ----------
    relief : str
        One of :data:`RELIEFS`.
    st : array_like, shape (m, 2)
        Surface coordinates in mm.
    relief_height : float
        Scale of the height field (mm).
    engraved : bool
        If True the height is negated (relief cut into the material).
    step_width : float
        Width (mm) of the steep boundary step.

    Returns
    -------
    dict
        ``sdf`` (m,) float64 footprint signed distance (negative inside; +inf
        far outside the relief's bounding box), ``label`` (m,) bool,
        ``height`` (m,) float64, ``hidden`` (m,) bool, ``outer`` (m,) bool.

    Notes
    -----
    ``hidden`` is the background (``label == 0``) inside the relief's outer
    contour:

    * ``figure``: the footprint is ``solid - (holes + pocket cavities + mouth
      channels)`` with all cut primitives inside the solid except the outer
      end of the channels; ``outer`` is exactly the solid (``solid_sdf < 0``)
      and ``hidden = outer & ~label``, i.e. the 3 holes and the 2 pockets
      including their mouth channels.
    * ``lettering``: ``hidden`` = background points not connected to the
      outside of the footprint (the letters' counters; ``binary_fill_holes``
      on a 0.05 mm raster).  The raster only decides *which* background
      region a point is in; ``label`` is exact, so ``hidden`` is exact too.
    * ``none``: all False.

    Height: ``h = relief_height * S(-sdf / step_width) * top`` with ``S`` the
    clamped smoothstep ``3q^2 - 2q^3`` and ``top = base + sum of Gaussians``
    (``top >= 0.35`` everywhere), so ``h > 0`` exactly where ``label``, and
    ``h >= 0.35 * relief_height`` where ``sdf <= -step_width``.
    """
    check_relief(relief)
    st = np.asarray(st, dtype=np.float64).reshape(-1, 2)
    m = st.shape[0]
    out = dict(sdf=np.full(m, np.inf), label=np.zeros(m, dtype=bool), height=np.zeros(m, dtype=np.float64),
               hidden=np.zeros(m, dtype=bool), outer=np.zeros(m, dtype=bool))
    if relief == "none":
        return out
    u_lo, u_hi, v_lo, v_hi = relief_bbox(relief)
    near = np.flatnonzero((st[:, 0] > u_lo - _NEAR_PAD) & (st[:, 0] < u_hi + _NEAR_PAD)
                          & (st[:, 1] > v_lo - _NEAR_PAD) & (st[:, 1] < v_hi + _NEAR_PAD))
    d, lab, h, o = _near_fields(relief, st[near], relief_height, engraved, step_width)
    out["sdf"][near] = d
    out["label"][near] = lab
    out["height"][near] = h
    out["outer"][near] = o | lab
    out["hidden"][near] = o & ~lab
    return out


def relief_meta(relief):
    """JSON-able description of a relief: extent, area, holes and pockets, hidden area (a fresh dict)."""
    return dict(_relief_meta_cached(relief))


@lru_cache(maxsize=None)
def _relief_meta_cached(relief):
    if relief == "none":
        return {"relief_n_holes": 0, "relief_n_pockets": 0}
    u0, v0, dx, label, holes = _relief_raster(relief)
    iv, iu = np.nonzero(label)
    meta = {
        "relief_s_min": float(u0 + dx * iu.min()),
        "relief_s_max": float(u0 + dx * iu.max()),
        "relief_t_min": float(v0 + dx * iv.min()),
        "relief_t_max": float(v0 + dx * iv.max()),
        "relief_area_mm2": float(label.sum() * dx * dx),
    }
    meta.update(design_meta(relief))
    if relief == "figure":  # the pockets are open: fill_holes misses them, the exact truth does not
        uu, vv = np.meshgrid(u0 + dx * np.arange(label.shape[1]), v0 + dx * np.arange(label.shape[0]))
        hidden = relief_fields("figure", np.column_stack([uu.ravel(), vv.ravel()]))["hidden"]
    else:
        hidden = holes
    meta["relief_hidden_area_mm2"] = float(hidden.sum() * dx * dx)
    return meta
