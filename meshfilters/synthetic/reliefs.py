"""Relief fields: footprint label, height profile and the enclosed background (hidden / outer)."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..errors import ParameterError
from scipy import ndimage

from . import coin_design
from .flanks import check_flank, flank_height
from .shapes import design_meta, design_sdf, relief_bbox, top_field

RELIEFS = ("figure", "lettering", "plaque", "label", "none")

_RASTER_DX = 0.05  # raster resolution (mm) for the lettering counters
_COIN_RASTER_DX = 0.02  # the coin's: its glyphs' counters are 0.3-0.5 mm across, its strokes 0.25 mm
_RASTER_MARGIN = 1.0  # background ring (mm) around the footprint's box: the raster's outside is connected
_HOLE_DILATION = 3  # raster cells (0.15 / 0.06 mm) a counter grows into its 2 / 0.25 mm strokes, so that a point whose
#                     nearest raster cell is a stroke cell still finds its counter
_NEAR_PAD = 1.0  # margin (mm) around the footprint's box within which the sdf is evaluated (+inf beyond)


def check_relief(relief):
    """Raise ValueError unless ``relief`` is one of :data:`RELIEFS`."""
    if relief not in RELIEFS:
        raise ParameterError(f"unknown relief {relief!r}; expected one of {RELIEFS}")


def _raster_spec(key):
    """``(bbox, sdf function, dx)`` of a design (a relief name or a :class:`coin_design.CoinDesign`) for its raster."""
    if isinstance(key, coin_design.CoinDesign):
        return coin_design.design_bbox(key), (lambda p: coin_design.design_sdf(p, key)), _COIN_RASTER_DX
    return relief_bbox(key), (lambda p: design_sdf(key, p)[0]), _RASTER_DX


#: Rasters kept: the named reliefs and the last few coin designs (about 5 MB
#: each at the coin's 0.02 mm; a sweep of random faces would keep every one).
_RASTERS_KEPT = 16


@lru_cache(maxsize=_RASTERS_KEPT)
def _relief_raster(key):
    """Fine raster of a footprint and its enclosed background (a relief name or a coin's design).

    Returns ``(u0, v0, dx, label, holes)`` where ``label`` and ``holes`` are
    boolean images indexed ``[iv, iu]`` with cell centres ``(u0 + iu*dx, v0 + iv*dx)``.
    ``holes`` is ``binary_fill_holes(label) & ~label``.
    """
    (u_lo, u_hi, v_lo, v_hi), sdf_fn, dx = _raster_spec(key)
    u0, v0 = u_lo - _RASTER_MARGIN, v_lo - _RASTER_MARGIN
    nu = int(math.ceil((u_hi + _RASTER_MARGIN - u0) / dx)) + 1
    nv = int(math.ceil((v_hi + _RASTER_MARGIN - v0) / dx)) + 1
    uu, vv = np.meshgrid(u0 + dx * np.arange(nu), v0 + dx * np.arange(nv))
    label = (sdf_fn(np.column_stack([uu.ravel(), vv.ravel()])) < 0).reshape(nv, nu)
    holes = ndimage.binary_fill_holes(label) & ~label
    return u0, v0, dx, label, holes


@lru_cache(maxsize=_RASTERS_KEPT)
def _dilated_holes(key):
    holes = _relief_raster(key)[4]
    return ndimage.binary_dilation(holes, iterations=_HOLE_DILATION)


def _raster_outer(key, p, d):
    """Inside the design's outer contour: the footprint (``d < 0``) and its counters (raster lookup)."""
    u0, v0, dx = _relief_raster(key)[:3]
    holes_r = _dilated_holes(key)
    iu = np.clip(np.rint((p[:, 0] - u0) / dx).astype(np.int64), 0, holes_r.shape[1] - 1)
    iv = np.clip(np.rint((p[:, 1] - v0) / dx).astype(np.int64), 0, holes_r.shape[0] - 1)
    return (d < 0) | holes_r[iv, iu]


def _near_fields(relief, p, relief_height, engraved, flank, step_width):
    """``(sdf, label, height, outer)`` at points ``p`` (k, 2) near the relief."""
    d, solid = design_sdf(relief, p)
    o = solid < 0 if solid is not None else _raster_outer(relief, p, d)
    lab = d < 0
    h = np.zeros(len(p))
    inside = np.flatnonzero(lab)
    h[inside] = flank_height(flank, -d[inside], relief_height, top_field(relief, p[inside]), step_width)
    if engraved:
        h = -h
    return d, lab, h, o


def relief_fields(relief, st, relief_height=1.0, engraved=False, step_width=None, flank="smoothstep"):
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
    step_width : float, optional
        Width (mm) of the flank; default the flank's own (0.4 mm for
        ``smoothstep``, see :mod:`flanks`).  Not used by ``quarter_round``.
    flank : str
        One of :data:`FLANKS`: how the height rises from the footprint's edge.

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
    * ``plaque``: ``outer`` is the uncut panel; ``hidden`` its two holes.
    * ``none``: all False.

    Height: ``h = relief_height * S(-sdf) * top`` with ``S`` the flank's rise
    (default the clamped smoothstep ``3q^2 - 2q^3``, ``q = -sdf / 0.4``; see
    :func:`flanks.rise`) and ``top = base + sum of Gaussians`` (``top >= 0.35``
    everywhere), so ``h > 0`` exactly where ``label``, and, for the flanks of
    finite width, ``h >= 0.35 * relief_height`` where ``sdf <= -width``.
    """
    check_relief(relief)
    check_flank(flank)
    st = np.asarray(st, dtype=np.float64).reshape(-1, 2)
    m = st.shape[0]
    out = dict(sdf=np.full(m, np.inf), label=np.zeros(m, dtype=bool), height=np.zeros(m, dtype=np.float64),
               hidden=np.zeros(m, dtype=bool), outer=np.zeros(m, dtype=bool))
    if relief == "none":
        return out
    u_lo, u_hi, v_lo, v_hi = relief_bbox(relief)
    near = np.flatnonzero((st[:, 0] > u_lo - _NEAR_PAD) & (st[:, 0] < u_hi + _NEAR_PAD)
                          & (st[:, 1] > v_lo - _NEAR_PAD) & (st[:, 1] < v_hi + _NEAR_PAD))
    d, lab, h, o = _near_fields(relief, st[near], relief_height, engraved, flank, step_width)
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
    if relief in ("figure", "plaque", "label"):  # the figure's pockets are open: fill_holes misses them, the solid does not
        uu, vv = np.meshgrid(u0 + dx * np.arange(label.shape[1]), v0 + dx * np.arange(label.shape[0]))
        hidden = relief_fields(relief, np.column_stack([uu.ravel(), vv.ravel()]))["hidden"]
    else:
        hidden = holes
    meta["relief_hidden_area_mm2"] = float(hidden.sum() * dx * dx)
    return meta


def coin_fields(p, engraved=False, design=coin_design.DEFAULT_DESIGN):
    """Relief truth of the coin at points ``p`` (m, 2) of its plane (mm): the face's ``design`` and rim.

    Returns a dict: ``label`` (m,) bool (rim, portrait, legend, date),
    ``height`` (m,) float64 (negated when ``engraved``), ``part`` (m,) int8
    (0 field, 1 rim, 2 portrait, 3 lettering), ``hidden`` (the glyphs'
    counters: background an outer contour of a design element would miss)
    and ``outer`` (``label | hidden``).  The field enclosed by the rim is not
    hidden: the rim is a relief of its own, not a design's outer contour.
    """
    parts = coin_design.coin_parts(p, design)
    sdf = np.stack([d for d, _ in parts.values()])
    label = (sdf < 0).any(axis=0)
    height = np.max([h for _, h in parts.values()], axis=0)
    part = np.where(label, np.argmin(sdf, axis=0) + 1, 0).astype(np.int8)
    hidden = _raster_outer(design, p, np.minimum(parts["portrait"][0], parts["lettering"][0])) & ~label
    return {"label": label, "height": -height if engraved else height, "part": part, "hidden": hidden,
            "outer": label | hidden}
