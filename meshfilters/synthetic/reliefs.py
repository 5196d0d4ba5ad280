"""Relief fields: footprint label, height profile and the enclosed background (hidden / outer)."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import ndimage

from .shapes import (_FIG_BASE, _FIG_BUMPS, _FIG_HOLES, _FIG_POCKETS, _LET_BASE, _LET_BUMPS, _LET_COUNTERS,
                     _LET_HALF_STROKE, _LET_WORD, _bumps, _figure_sdf, _lettering_sdf, _relief_bbox)

RELIEFS = ("figure", "lettering", "none")

#: Width (mm) over which the relief height rises from 0 to its plateau.
STEP_WIDTH = 0.4
_RASTER_DX = 0.05  # raster resolution (mm) for the lettering counters


@lru_cache(maxsize=None)
def _relief_raster(relief):
    """Fine raster of the footprint and its enclosed background (lettering/figure).

    Returns ``(u0, v0, dx, label, holes)`` where ``label`` and ``holes`` are
    boolean images indexed ``[iv, iu]`` with cell centres ``(u0 + iu*dx, v0 + iv*dx)``.
    ``holes`` is ``binary_fill_holes(label) & ~label``.
    """
    u_lo, u_hi, v_lo, v_hi = _relief_bbox(relief)
    dx = _RASTER_DX
    u0, v0 = u_lo - 1.0, v_lo - 1.0
    nu = int(math.ceil((u_hi + 1.0 - u0) / dx)) + 1
    nv = int(math.ceil((v_hi + 1.0 - v0) / dx)) + 1
    uu, vv = np.meshgrid(u0 + dx * np.arange(nu), v0 + dx * np.arange(nv))
    p = np.column_stack([uu.ravel(), vv.ravel()])
    sdf = _figure_sdf(p)[0] if relief == "figure" else _lettering_sdf(p)
    label = (sdf < 0).reshape(nv, nu)
    holes = ndimage.binary_fill_holes(label) & ~label
    return u0, v0, dx, label, holes


@lru_cache(maxsize=None)
def _dilated_holes(relief):
    u0, v0, dx, label, holes = _relief_raster(relief)
    return ndimage.binary_dilation(holes, iterations=3)


def _check_relief(relief):
    if relief not in RELIEFS:
        raise ValueError(f"unknown relief {relief!r}; expected one of {RELIEFS}")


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
    _check_relief(relief)
    st = np.asarray(st, dtype=np.float64).reshape(-1, 2)
    m = st.shape[0]
    sdf = np.full(m, np.inf)
    label = np.zeros(m, dtype=bool)
    height = np.zeros(m, dtype=np.float64)
    hidden = np.zeros(m, dtype=bool)
    outer = np.zeros(m, dtype=bool)
    if relief == "none":
        return dict(sdf=sdf, label=label, height=height, hidden=hidden, outer=outer)

    u_lo, u_hi, v_lo, v_hi = _relief_bbox(relief)
    pad = 1.0
    near = np.flatnonzero(
        (st[:, 0] > u_lo - pad) & (st[:, 0] < u_hi + pad) & (st[:, 1] > v_lo - pad) & (st[:, 1] < v_hi + pad)
    )
    p = st[near]
    if relief == "figure":
        d, solid = _figure_sdf(p)
        o = solid < 0
        base, bumps = _FIG_BASE, _FIG_BUMPS
    else:
        d = _lettering_sdf(p)
        u0, v0, dx, lab_r, _ = _relief_raster(relief)
        holes_r = _dilated_holes(relief)
        iu = np.clip(np.rint((p[:, 0] - u0) / dx).astype(np.int64), 0, holes_r.shape[1] - 1)
        iv = np.clip(np.rint((p[:, 1] - v0) / dx).astype(np.int64), 0, holes_r.shape[0] - 1)
        o = (d < 0) | holes_r[iv, iu]
        base, bumps = _LET_BASE, _LET_BUMPS
    lab = d < 0
    q = np.clip(-d / step_width, 0.0, 1.0)
    h = np.zeros(len(p))
    inside = np.flatnonzero(lab)
    qi = q[inside]
    h[inside] = relief_height * (qi * qi * (3.0 - 2.0 * qi)) * _bumps(p[inside], base, bumps)
    if engraved:
        h = -h
    sdf[near] = d
    label[near] = lab
    height[near] = h
    outer[near] = o | lab
    hidden[near] = o & ~lab
    return dict(sdf=sdf, label=label, height=height, hidden=hidden, outer=outer)


def _relief_meta(relief):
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
    if relief == "figure":
        meta["relief_description"] = "person waving: torso stadium, head disc, capsule arms/legs"
        meta["relief_n_holes"] = len(_FIG_HOLES)
        meta["relief_hole_diameters_mm"] = ",".join(f"{2 * h[3]:g}" for h in _FIG_HOLES)
        meta["relief_n_pockets"] = len(_FIG_POCKETS)
        meta["relief_pocket_cavity_diameters_mm"] = ",".join(f"{2 * c[3]:g}" for c, _ in _FIG_POCKETS)
        meta["relief_pocket_mouth_widths_mm"] = ",".join(f"{2 * ch[5]:g}" for _, ch in _FIG_POCKETS)
        uu, vv = np.meshgrid(u0 + dx * np.arange(label.shape[1]), v0 + dx * np.arange(label.shape[0]))
        hid = relief_fields("figure", np.column_stack([uu.ravel(), vv.ravel()]))["hidden"]
        meta["relief_hidden_area_mm2"] = float(hid.sum() * dx * dx)
    else:
        meta["relief_description"] = f"block letters {_LET_WORD!r}"
        meta["relief_word"] = _LET_WORD
        meta["relief_letter_height_mm"] = 16.0 + 2 * _LET_HALF_STROKE
        meta["relief_stroke_width_mm"] = 2 * _LET_HALF_STROKE
        meta["relief_n_holes"] = int(sum(_LET_COUNTERS[c] for c in _LET_WORD))
        meta["relief_n_pockets"] = 0
        meta["relief_hidden_area_mm2"] = float(holes.sum() * dx * dx)
    return meta
