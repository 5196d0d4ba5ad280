"""Synthetic relief scans with exact ground truth.

A synthetic scan is a triangle mesh sampled from a smooth *background* surface
(plane, cylinder, dome, turned-up lid) on which a *relief* (a figure, a word of
block letters, or nothing) is superimposed as an offset height field along the
background's outward normal, then perturbed by isotropic Gaussian scanner
noise.  Because everything is built analytically from surface coordinates
``(s, t)`` (in mm), the truth of every vertex is known exactly: the noiseless
foot point on the background, the outward normal there, the signed relief
height, the relief label, and the background areas an outer contour of the
relief would miss (internal holes and pockets behind narrow mouths).

Construction
------------
1. A jittered grid of ``(s, t)`` samples covers the background patch (uniform
   jitter of +-0.35 of the local spacing, plus a smooth 0.8-1.2 density
   variation).  Each grid cell is split into two triangles along the diagonal
   chosen by the Delaunay (incircle) criterion, or -- when jitter makes the
   cell non-convex -- along the only valid diagonal.  This gives an irregular,
   locally Delaunay, consistently oriented triangulation in O(n) time
   (``scipy.spatial.Delaunay`` alone needs ~35 s for 2M points).
2. The background map ``B(s, t)`` and its outward unit normal ``N(s, t)`` are
   evaluated with exact formulas.
3. The relief footprint is a signed distance function (negative inside) of
   discs and capsules (union = min, subtraction = max(a, -b)).  The height is
   ``h = relief_height * S(-sdf / step_width) * top(s, t)`` with ``S`` the
   clamped smoothstep (a 0.4 mm steep step at the boundary) and ``top`` a
   smooth sculpted field (constant plus a few Gaussians), ``top >= 0.35``.
   ``engraved=True`` negates ``h``.
4. Vertices are ``B + h * N + noise``.  The default noise model is a
   scanner's depth noise: Gaussian along the background normal (the line of
   sight of a scanner facing the surface; a GelSight or structured-light
   height map has its noise in depth, its samples on the pixel grid).  The
   ``isotropic`` model adds the same sigma on all three axes: its tangential
   part moves a sample along the surface while its truth stays at the
   pre-noise position, so near the relief boundary the truth label of a
   sample is no longer a property of the scan (with the exact boundary known,
   classifying by the observed position gives IoU ~0.976 on the figure and
   ~0.937 on the lettering at sigma 0.08).  It is kept for robustness studies.

The module is pure numpy/scipy.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from scipy import ndimage

__all__ = [
    "BACKGROUNDS",
    "RELIEFS",
    "NOISE_MODELS",
    "STEP_WIDTH",
    "SyntheticScan",
    "make_scan",
    "make_background_test",
    "save_scan",
    "load_truth",
    "background_domain",
    "background_surface",
    "relief_fields",
]

BACKGROUNDS = ("plane", "cylinder", "dome", "turned_up")
RELIEFS = ("figure", "lettering", "none")

#: Width (mm) over which the relief height rises from 0 to its plateau.
STEP_WIDTH = 0.4
NOISE_MODELS = ("normal", "isotropic")

# ----------------------------------------------------------------------------
# background parameters (mm / degrees)
# ----------------------------------------------------------------------------
_PLANE_SIZE = (100.0, 80.0)
_PLANE_TILT_X_DEG = 4.0
_PLANE_TILT_Y_DEG = -3.0

_CYL_RADIUS = 50.0
_CYL_LENGTH = 120.0
_CYL_SPAN_DEG = 100.0

_DOME_SIZE = (100.0, 100.0)
_DOME_RX = 150.0  # radius of curvature at the apex in the x-z plane
_DOME_RY = 250.0  # radius of curvature at the apex in the y-z plane

_TURNED_SIZE = (100.0, 90.0)
_TURNED_RISE = 6.0  # rise of each rim (mm); corners rise 2x
_TURNED_WIDTH = 15.0  # width of the rising band at each edge (mm)

_JITTER = 0.35
_DENSITY_AMPLITUDE = 0.1  # per-axis; combined density factor ~0.83..1.23
_RASTER_DX = 0.05  # raster resolution (mm) for the lettering counters


@dataclass(frozen=True)
class SyntheticScan:
    """A synthetic scan and its exact truth.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3), float64
        Vertex positions in mm, with scanner noise added.
    faces : ndarray, shape (f, 3), int32
        Triangles, consistently oriented so that face normals point out of
        the surface (along the background's outward normal, the side the
        relief is raised towards).
    truth : dict of ndarray
        Per-vertex exact truth (computed from the noiseless construction):

        ``label`` (n,) int8
            1 inside the relief footprint (true height nonzero, including
            the boundary step), else 0.
        ``height`` (n,) float64
            Signed height above the background along its outward normal
            (negative on the relief when engraved); exactly 0 on background.
        ``background_point`` (n, 3) float64
            Noiseless foot point on the background surface.
        ``background_normal`` (n, 3) float64
            Outward unit normal of the background at the foot point.
        ``st`` (n, 2) float64
            Surface coordinates in mm (cylinder: ``s = R * theta``, ``t = y``;
            other backgrounds: the construction's ``x, y``).
        ``hidden`` (n,) bool
            Background vertices an outer contour of the relief would miss:
            internal holes, and pockets behind narrow mouths including the
            mouth channel.  See :func:`relief_fields` for the definition.
        ``outer`` (n,) bool
            Inside the relief's outer contour: ``label | hidden``.
        ``ignore`` (n,) bool
            :func:`make_background_test`: the irregular ignore polygon;
            :func:`make_scan`: equal to ``outer``.
    meta : dict
        JSON-able scalars/strings describing the construction.
    """

    vertices: np.ndarray
    faces: np.ndarray
    truth: dict
    meta: dict


# ============================================================================
# backgrounds
# ============================================================================
def _check_background(background):
    if background not in BACKGROUNDS:
        raise ValueError(f"unknown background {background!r}; expected one of {BACKGROUNDS}")


def background_domain(background):
    """Parameter domain of a background patch.

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`.

    Returns
    -------
    tuple of float
        ``(s_min, s_max, t_min, t_max)`` in mm; the patch is centred at
        ``(0, 0)``.
    """
    _check_background(background)
    if background == "plane":
        w, h = _PLANE_SIZE
    elif background == "cylinder":
        w, h = _CYL_RADIUS * math.radians(_CYL_SPAN_DEG), _CYL_LENGTH
    elif background == "dome":
        w, h = _DOME_SIZE
    else:
        w, h = _TURNED_SIZE
    return (-w / 2.0, w / 2.0, -h / 2.0, h / 2.0)


def _plane_rotation():
    ax = math.radians(_PLANE_TILT_X_DEG)
    ay = math.radians(_PLANE_TILT_Y_DEG)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(ax), -math.sin(ax)], [0.0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0.0, math.sin(ay)], [0.0, 1.0, 0.0], [-math.sin(ay), 0.0, math.cos(ay)]])
    return ry @ rx


def _rim(u, half, width):
    """C2 rim profile: 0 for |u| <= half - width, ((|u| - (half - width)) / width)**3 beyond.

    Returns the value and its derivative with respect to ``u``.
    """
    q = np.clip((np.abs(u) - (half - width)) / width, 0.0, None)
    return q**3, 3.0 * q**2 / width * np.sign(u)


def background_surface(background, st):
    """Evaluate a background surface and its outward unit normal.

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`.
    st : array_like, shape (m, 2)
        Surface coordinates in mm (see :class:`SyntheticScan`).

    Returns
    -------
    points : ndarray, shape (m, 3)
        Background points ``B(s, t)`` in mm.
    normals : ndarray, shape (m, 3)
        Outward unit normals (exact formulas, ``B_s x B_t`` normalised).

    Notes
    -----
    * ``plane``: ``B = Rot @ (s, t, 0)`` with Rot a tilt of 4 deg about x and
      -3 deg about y; ``N = Rot @ (0, 0, 1)``.
    * ``cylinder``: radius 50, axis along y, patch facing +z:
      ``B = (R sin(s/R), t, R cos(s/R))``, ``N = (sin(s/R), 0, cos(s/R))``.
    * ``dome``: elliptic paraboloid ``z = -(x^2 / (2*150) + y^2 / (2*250))``.
    * ``turned_up``: ``z = 6 * (r(x) + r(y))`` with the C2 rim
      ``r(u) = max(0, (|u| - (L - 15)) / 15)^3`` (L the half size).
    """
    _check_background(background)
    st = np.asarray(st, dtype=np.float64)
    s, t = st[:, 0], st[:, 1]
    m = st.shape[0]
    if background == "plane":
        rot = _plane_rotation()
        local = np.zeros((m, 3))
        local[:, 0] = s
        local[:, 1] = t
        points = local @ rot.T
        normals = np.broadcast_to(rot[:, 2], (m, 3)).copy()
        return points, normals
    if background == "cylinder":
        theta = s / _CYL_RADIUS
        normals = np.empty((m, 3))
        normals[:, 0] = np.sin(theta)
        normals[:, 1] = 0.0
        normals[:, 2] = np.cos(theta)
        points = _CYL_RADIUS * normals
        points[:, 1] = t
        return points, normals
    if background == "dome":
        z = -(s * s / (2.0 * _DOME_RX) + t * t / (2.0 * _DOME_RY))
        fx = -s / _DOME_RX
        fy = -t / _DOME_RY
    else:
        w, h = _TURNED_SIZE
        rx, dx = _rim(s, w / 2.0, _TURNED_WIDTH)
        ry, dy = _rim(t, h / 2.0, _TURNED_WIDTH)
        z = _TURNED_RISE * (rx + ry)
        fx = _TURNED_RISE * dx
        fy = _TURNED_RISE * dy
    points = np.empty((m, 3))
    points[:, 0] = s
    points[:, 1] = t
    points[:, 2] = z
    normals = np.empty((m, 3))
    normals[:, 0] = -fx
    normals[:, 1] = -fy
    normals[:, 2] = 1.0
    normals /= np.sqrt(1.0 + fx * fx + fy * fy)[:, None]
    return points, normals


# ============================================================================
# 2-D signed distance primitives (negative inside); p has shape (m, 2)
# ============================================================================
def _dist_segment(p, a, b):
    a = np.asarray(a, dtype=np.float64)
    ab = np.asarray(b, dtype=np.float64) - a
    ap = p - a
    denom = float(ab @ ab)
    w = np.clip((ap @ ab) / denom, 0.0, 1.0) if denom > 0 else np.zeros(len(p))
    d = ap - w[:, None] * ab
    return np.hypot(d[:, 0], d[:, 1])


def _dist_arc(p, c, r, a0_deg, a1_deg):
    """Distance to the circular arc of radius r about c from a0 to a1 (CCW, degrees)."""
    c = np.asarray(c, dtype=np.float64)
    a0, a1 = math.radians(a0_deg), math.radians(a1_deg)
    span = (a1 - a0) % (2.0 * math.pi) or 2.0 * math.pi
    d = p - c
    rho = np.hypot(d[:, 0], d[:, 1])
    rel = (np.arctan2(d[:, 1], d[:, 0]) - a0) % (2.0 * math.pi)
    e0 = c + r * np.array([math.cos(a0), math.sin(a0)])
    e1 = c + r * np.array([math.cos(a1), math.sin(a1)])
    de = np.minimum(np.hypot(*(p - e0).T), np.hypot(*(p - e1).T))
    return np.where(rel <= span, np.abs(rho - r), de)


def _sdf_prim(p, prim):
    kind = prim[0]
    if kind == "disc":
        _, cx, cy, r = prim
        return np.hypot(p[:, 0] - cx, p[:, 1] - cy) - r
    if kind == "capsule":
        _, ax, ay, bx, by, r = prim
        return _dist_segment(p, (ax, ay), (bx, by)) - r
    raise ValueError(kind)


def _dist_path(p, path):
    kind = path[0]
    if kind == "seg":
        return _dist_segment(p, path[1], path[2])
    if kind == "arc":
        return _dist_arc(p, *path[1:])
    raise ValueError(kind)


def _union(p, prims, fn):
    out = None
    for prim in prims:  # a handful of primitives
        d = fn(p, prim)
        out = d if out is None else np.minimum(out, d)
    return out


def _prim_bbox(prim):
    if prim[0] == "disc":
        _, cx, cy, r = prim
        return cx - r, cx + r, cy - r, cy + r
    _, ax, ay, bx, by, r = prim
    return min(ax, bx) - r, max(ax, bx) + r, min(ay, by) - r, max(ay, by) + r


def _path_bbox(path, pad):
    if path[0] == "seg":
        (ax, ay), (bx, by) = path[1], path[2]
        return min(ax, bx) - pad, max(ax, bx) + pad, min(ay, by) - pad, max(ay, by) + pad
    (cx, cy), r = path[1], path[2]
    return cx - r - pad, cx + r + pad, cy - r - pad, cy + r + pad


def _merge_bbox(boxes):
    boxes = np.array(list(boxes), dtype=np.float64)
    return (boxes[:, 0].min(), boxes[:, 1].max(), boxes[:, 2].min(), boxes[:, 3].max())


def _bumps(p, base, bumps):
    out = np.full(len(p), base, dtype=np.float64)
    for cx, cy, amp, sig in bumps:
        out += amp * np.exp(-((p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2) / (2.0 * sig * sig))
    return out


# ============================================================================
# reliefs
# ============================================================================
# Figure: a person waving, ~42 x 50 mm, centred on the patch centre.
_FIG_SOLID = (
    ("capsule", 0.0, -5.0, 0.0, 5.0, 8.5),  # torso (17 x 27 mm stadium)
    ("disc", 0.0, 19.0, 6.0),  # head
    ("capsule", 0.0, 12.0, 0.0, 16.0, 3.0),  # neck
    ("capsule", -6.0, 8.0, -19.0, -3.0, 2.5),  # left arm (hanging)
    ("capsule", 6.0, 8.0, 18.0, 16.0, 2.5),  # right arm (raised)
    ("capsule", -4.0, -11.0, -7.0, -22.0, 3.0),  # left leg
    ("capsule", 4.0, -11.0, 8.0, -22.0, 3.0),  # right leg
)
_FIG_HOLES = (
    ("disc", -2.2, 20.0, 1.25),  # eye, 2.5 mm
    ("disc", -4.0, 6.5, 1.75),  # button, 3.5 mm
    ("disc", 4.0, -9.0, 1.5),  # navel, 3.0 mm
)
# Each pocket: cavity disc + channel capsule running to (and beyond) the outside.
_FIG_POCKETS = (
    (("disc", 2.0, 2.5, 3.0), ("capsule", 2.0, 2.5, 12.0, 2.5, 0.6)),  # 6 mm cavity, 1.2 mm mouth
    (("disc", -2.0, -4.5, 2.75), ("capsule", -2.0, -4.5, -12.0, -4.5, 0.9)),  # 5.5 mm cavity, 1.8 mm mouth
)
_FIG_BASE = 0.5
_FIG_BUMPS = (  # (u, v, amplitude, sigma) in units of relief_height / mm
    (0.0, 19.0, 0.35, 3.5),
    (0.0, 1.0, 0.40, 6.0),
    (12.0, 12.0, 0.25, 3.0),
    (-5.5, -17.0, 0.30, 3.0),
    (0.0, -9.5, -0.15, 2.5),
)

# Lettering: the word "BOARD"; centre-line letter height 16 mm, strokes 2 mm
# wide (outer letter height 18 mm), 2.5 mm gaps between letters.
_LET_HALF_STROKE = 1.0
_LET_GAP = 2.5
_LETTERS = {
    "B": (8.5, (
        ("seg", (0.0, 0.0), (0.0, 16.0)),
        ("seg", (0.0, 16.0), (4.0, 16.0)), ("seg", (0.0, 8.0), (4.5, 8.0)), ("seg", (0.0, 0.0), (4.5, 0.0)),
        ("arc", (4.0, 12.0), 4.0, -90.0, 90.0), ("arc", (4.5, 4.0), 4.0, -90.0, 90.0),
    )),
    "O": (9.0, (
        ("seg", (0.0, 4.5), (0.0, 11.5)), ("seg", (9.0, 4.5), (9.0, 11.5)),
        ("arc", (4.5, 11.5), 4.5, 0.0, 180.0), ("arc", (4.5, 4.5), 4.5, 180.0, 360.0),
    )),
    "A": (10.0, (
        ("seg", (0.0, 0.0), (5.0, 16.0)), ("seg", (10.0, 0.0), (5.0, 16.0)),
        ("seg", (5.0 * 5.5 / 16.0, 5.5), (10.0 - 5.0 * 5.5 / 16.0, 5.5)),
    )),
    "R": (9.0, (
        ("seg", (0.0, 0.0), (0.0, 16.0)),
        ("seg", (0.0, 16.0), (4.5, 16.0)), ("seg", (0.0, 8.0), (4.5, 8.0)),
        ("arc", (4.5, 12.0), 4.0, -90.0, 90.0),
        ("seg", (3.5, 8.0), (9.0, 0.0)),
    )),
    "D": (9.0, (
        ("seg", (0.0, 0.0), (0.0, 16.0)),
        ("seg", (0.0, 16.0), (4.0, 16.0)), ("seg", (0.0, 0.0), (4.0, 0.0)),
        ("arc", (4.0, 11.0), 5.0, 0.0, 90.0), ("arc", (4.0, 5.0), 5.0, -90.0, 0.0),
        ("seg", (9.0, 5.0), (9.0, 11.0)),
    )),
}
_LET_WORD = "BOARD"
_LET_COUNTERS = {"B": 2, "O": 1, "A": 1, "R": 1, "D": 1}
_LET_BASE = 0.55
_LET_BUMPS = (
    (-22.0, 2.0, 0.35, 7.0),
    (0.0, -3.0, 0.30, 6.0),
    (22.0, 3.0, 0.40, 7.0),
    (10.0, 5.0, -0.20, 4.0),
)


def _move_path(path, dx, dy):
    if path[0] == "seg":
        (ax, ay), (bx, by) = path[1], path[2]
        return ("seg", (ax + dx, ay + dy), (bx + dx, by + dy))
    (cx, cy), r, a0, a1 = path[1], path[2], path[3], path[4]
    return ("arc", (cx + dx, cy + dy), r, a0, a1)


@lru_cache(maxsize=None)
def _word_paths():
    """Centre-line strokes of the word, centred at (0, 0)."""
    total = sum(_LETTERS[ch][0] + 2 * _LET_HALF_STROKE for ch in _LET_WORD) + _LET_GAP * (len(_LET_WORD) - 1)
    x = -total / 2.0 + _LET_HALF_STROKE
    paths = []
    for ch in _LET_WORD:  # a handful of letters
        width, strokes = _LETTERS[ch]
        paths.extend(_move_path(p, x, -8.0) for p in strokes)
        x += width + 2 * _LET_HALF_STROKE + _LET_GAP
    return tuple(paths)


def _figure_sdf(p):
    solid = _union(p, _FIG_SOLID, _sdf_prim)
    cuts = _union(p, _FIG_HOLES + tuple(q for pocket in _FIG_POCKETS for q in pocket), _sdf_prim)
    return np.maximum(solid, -cuts), solid


def _lettering_sdf(p):
    return _union(p, _word_paths(), _dist_path) - _LET_HALF_STROKE


def _relief_bbox(relief):
    if relief == "figure":
        return _merge_bbox(_prim_bbox(q) for q in _FIG_SOLID)
    return _merge_bbox(_path_bbox(q, _LET_HALF_STROKE) for q in _word_paths())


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


# ============================================================================
# sampling and triangulation
# ============================================================================
def _warp(x, sign):
    """Monotone map of [0, 1] onto itself with derivative 1 +- a cos(2 pi x)."""
    return x + sign * _DENSITY_AMPLITUDE / (2.0 * math.pi) * np.sin(2.0 * math.pi * x)


def _sample_and_triangulate(domain, n_vertices, rng):
    """Jittered-grid samples of a rectangle and a locally Delaunay triangulation.

    Parameters
    ----------
    domain : tuple of float
        ``(s_min, s_max, t_min, t_max)``.
    n_vertices : int
        Requested number of samples (the result is within ~1%).
    rng : numpy.random.Generator

    Returns
    -------
    st : ndarray, shape (n, 2)
    faces : ndarray, shape (f, 3), int32
        Counter-clockwise in ``(s, t)``.
    nx, ny : int
        Grid size.
    """
    s0, s1, t0, t1 = domain
    w, h = s1 - s0, t1 - t0
    n_vertices = int(n_vertices)
    if n_vertices < 16:
        raise ValueError("n_vertices must be at least 16")
    nx = max(4, int(round(math.sqrt(n_vertices * w / h))))
    ny = max(4, int(round(n_vertices / nx)))
    ju = rng.uniform(-_JITTER, _JITTER, size=(ny, nx))
    jv = rng.uniform(-_JITTER, _JITTER, size=(ny, nx))
    ju[:, 0] = ju[:, -1] = 0.0  # keep the patch boundary straight
    jv[0, :] = jv[-1, :] = 0.0
    x = (np.arange(nx)[None, :] + ju) / (nx - 1)
    y = (np.arange(ny)[:, None] + jv) / (ny - 1)
    st = np.empty((ny * nx, 2))
    st[:, 0] = (s0 + w * _warp(x, 1.0)).ravel()
    st[:, 1] = (t0 + h * _warp(y, -1.0)).ravel()

    idx = np.arange(ny * nx, dtype=np.int64).reshape(ny, nx)
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    pa, pb, pc, pd = st[a], st[b], st[c], st[d]

    def cross(o, p, q):
        return (p[:, 0] - o[:, 0]) * (q[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (q[:, 0] - o[:, 0])

    # a reflex corner can only be split by the diagonal through it
    reflex_a = cross(pd, pa, pb) <= 0
    reflex_b = cross(pa, pb, pc) <= 0
    reflex_c = cross(pb, pc, pd) <= 0
    reflex_d = cross(pc, pd, pa) <= 0
    # incircle test: is d inside the circumcircle of (a, b, c)?
    ad, bd, cd = pa - pd, pb - pd, pc - pd
    incircle = (
        (ad * ad).sum(1) * (bd[:, 0] * cd[:, 1] - cd[:, 0] * bd[:, 1])
        + (bd * bd).sum(1) * (cd[:, 0] * ad[:, 1] - ad[:, 0] * cd[:, 1])
        + (cd * cd).sum(1) * (ad[:, 0] * bd[:, 1] - bd[:, 0] * ad[:, 1])
    )
    use_bd = reflex_b | reflex_d | (~(reflex_a | reflex_c) & (incircle > 0))
    faces = np.empty((2 * len(a), 3), dtype=np.int32)
    first, second = faces[0::2], faces[1::2]
    first[:, 0] = a
    first[:, 1] = b
    first[:, 2] = np.where(use_bd, d, c)
    second[:, 0] = np.where(use_bd, b, a)
    second[:, 1] = c
    second[:, 2] = d
    return st, faces, nx, ny


def _background_meta(background):
    s0, s1, t0, t1 = background_domain(background)
    meta = {"s_min": s0, "s_max": s1, "t_min": t0, "t_max": t1, "patch_width_mm": s1 - s0, "patch_height_mm": t1 - t0}
    if background == "plane":
        meta.update(plane_tilt_x_deg=_PLANE_TILT_X_DEG, plane_tilt_y_deg=_PLANE_TILT_Y_DEG)
    elif background == "cylinder":
        meta.update(cylinder_radius=_CYL_RADIUS, cylinder_length=_CYL_LENGTH, cylinder_span_deg=_CYL_SPAN_DEG,
                    cylinder_axis="y", cylinder_facing="+z")
    elif background == "dome":
        meta.update(dome_kind="elliptic_paraboloid", dome_radius_x=_DOME_RX, dome_radius_y=_DOME_RY)
    else:
        meta.update(turned_up_rise=_TURNED_RISE, turned_up_width=_TURNED_WIDTH)
    return meta


def _build(background, relief, n_vertices, noise, seed, engraved, relief_height, kind, noise_model="normal"):
    _check_background(background)
    _check_relief(relief)
    if noise < 0:
        raise ValueError("noise must be >= 0")
    if noise_model not in NOISE_MODELS:
        raise ValueError(f"noise_model must be one of {NOISE_MODELS}; got {noise_model!r}")
    rng_grid, rng_noise, rng_poly = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    domain = background_domain(background)
    st, faces, nx, ny = _sample_and_triangulate(domain, n_vertices, rng_grid)
    bp, bn = background_surface(background, st)
    rel = relief_fields(relief, st, relief_height=relief_height, engraved=engraved)
    height = rel["height"]
    clean = bp + height[:, None] * bn
    if noise <= 0:
        vertices = clean.copy()
    elif noise_model == "isotropic":
        vertices = clean + rng_noise.normal(0.0, noise, size=clean.shape)
    else:
        vertices = clean + rng_noise.normal(0.0, noise, size=len(clean))[:, None] * bn
    truth = {
        "label": rel["label"].astype(np.int8),
        "height": height,
        "background_point": bp,
        "background_normal": bn,
        "st": st,
        "hidden": rel["hidden"],
        "outer": rel["outer"],
        "ignore": rel["outer"].copy(),
    }
    n = len(st)
    s0, s1, t0, t1 = domain
    meta = {
        "kind": kind,
        "background": background,
        "relief": relief,
        "engraved": bool(engraved),
        "noise": float(noise),
        "noise_model": noise_model,
        "seed": int(seed),
        "n_vertices": int(n),
        "n_vertices_requested": int(n_vertices),
        "n_faces": int(len(faces)),
        "relief_height": float(relief_height),
        "step_width": float(STEP_WIDTH),
        "grid_nx": int(nx),
        "grid_ny": int(ny),
        "mean_spacing_mm": float(math.sqrt((s1 - s0) * (t1 - t0) / n)),
        "units": "mm",
    }
    meta.update(_background_meta(background))
    meta.update(_relief_meta(relief))
    return SyntheticScan(vertices=vertices, faces=faces, truth=truth, meta=meta), rng_poly


def make_scan(background="cylinder", relief="figure", n_vertices=150_000, noise=0.08, seed=0, engraved=False,
              relief_height=1.0, noise_model="normal") -> SyntheticScan:
    """Build a synthetic relief scan with exact truth.

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`: ``plane`` (100 x 80 mm, tilted 4 deg
        about x and -3 deg about y), ``cylinder`` (R = 50 mm, axis y, 120 mm
        long, 100 deg span facing +z), ``dome`` (100 x 100 mm elliptic
        paraboloid, apex curvature radii 150 / 250 mm) or ``turned_up``
        (100 x 90 mm, flat centre, C2 rims rising 6 mm over the last 15 mm).
    relief : str
        One of :data:`RELIEFS`: ``figure`` (a waving person ~42 x 50 mm with
        3 holes of 2.5 / 3.5 / 3 mm and 2 pockets of 6 / 5.5 mm behind
        mouths 1.2 / 1.8 mm wide), ``lettering`` (the word "BOARD", 18 mm
        letters, 2 mm strokes, 6 counters) or ``none``.
    n_vertices : int
        Approximate number of vertices (within ~1%).
    noise : float
        Standard deviation (mm) of the Gaussian scanner noise.
    seed : int
        Seed for the sampling jitter and the noise.
    engraved : bool
        Cut the relief into the surface (negative height) instead of raising it.
    relief_height : float
        Height scale of the relief (mm); the top varies in ~[0.35, 1.1] times this.
    noise_model : str
        ``normal`` (default): depth noise along the background normal;
        ``isotropic``: the same sigma on each axis (see the module notes).

    Returns
    -------
    SyntheticScan
        ``vertices`` (n, 3), ``faces`` (f, 3) int32, ``truth`` dict (see
        :class:`SyntheticScan`; ``ignore`` equals ``outer``) and ``meta``.
    """
    scan, _ = _build(background, relief, n_vertices, noise, seed, engraved, relief_height, "scan", noise_model)
    return scan


def _star_polygon(rng, radius):
    k = int(rng.integers(7, 10))
    ang = (np.arange(k) + rng.uniform(-0.3, 0.3, k)) * (2.0 * math.pi / k) + rng.uniform(0, 2.0 * math.pi)
    rad = radius * rng.uniform(0.7, 1.3, k)
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def _inside_polygon(p, poly):
    """Crossing-number point-in-polygon test, vectorised over points (m, 2)."""
    inside = np.zeros(len(p), dtype=bool)
    x, y = p[:, 0], p[:, 1]
    for i in range(len(poly)):  # 7-9 edges
        (x0, y0), (x1, y1) = poly[i - 1], poly[i]
        crosses = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < xc)
    return inside


def make_background_test(background="cylinder", n_vertices=60_000, noise=0.0, seed=0,
                         noise_model="normal") -> SyntheticScan:
    """Plain background with an irregular "ignore area" (the paper's Fig. 2(a) test).

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`.
    n_vertices : int
        Approximate number of vertices.
    noise : float
        Gaussian noise standard deviation (mm).
    seed : int
        Seed for jitter, noise and the polygon shape.
    noise_model : str
        ``normal`` or ``isotropic``, as in :func:`make_scan`.

    Returns
    -------
    SyntheticScan
        No relief (``label``, ``height``, ``hidden``, ``outer`` all zero);
        ``truth["ignore"]`` marks the vertices whose ``st`` lies inside a
        star-shaped polygon of 7-9 vertices centred on the patch, about 35%
        of the patch's smaller dimension across.  The polygon vertices are in
        ``meta["ignore_polygon_st"]`` (JSON string).
    """
    scan, rng_poly = _build(background, "none", n_vertices, noise, seed, False, 1.0, "background_test", noise_model)
    s0, s1, t0, t1 = background_domain(background)
    radius = 0.175 * min(s1 - s0, t1 - t0)
    poly = _star_polygon(rng_poly, radius)
    scan.truth["ignore"] = _inside_polygon(scan.truth["st"], poly)
    scan.meta.update(
        ignore_n_vertices=int(len(poly)),
        ignore_radius_mm=float(radius),
        ignore_polygon_st=json.dumps(np.round(poly, 6).tolist()),
    )
    return scan


# ============================================================================
# I/O
# ============================================================================
def _atomic_write(path, write):
    """Call ``write(fh)`` on a binary temporary file next to ``path``, then rename it over ``path``."""
    with atomic_path(path, suffix=".tmp") as tmp, open(tmp, "wb") as fh:
        write(fh)


def save_scan(scan, ply_path, truth_path=None):
    """Write a scan as binary PLY plus its truth as ``.npz``.

    Parameters
    ----------
    scan : SyntheticScan
    ply_path : str or path-like
        Output mesh (binary little-endian PLY; vertex ``x y z`` as double,
        faces as ``vertex_indices`` int lists).
    truth_path : str or path-like, optional
        Output truth file; default ``ply_path`` with its suffix replaced by
        ``.truth.npz``.  Holds every truth array plus ``meta`` as a JSON
        string.

    Returns
    -------
    tuple of str
        ``(ply_path, truth_path)``.  Both files are written atomically
        (temporary file in the same directory, then ``os.replace``).
    """
    from plyfile import PlyData, PlyElement

    ply_path = Path(ply_path)
    truth_path = ply_path.with_suffix(".truth.npz") if truth_path is None else Path(truth_path)

    v = np.ascontiguousarray(scan.vertices, dtype="<f8")
    f = np.ascontiguousarray(scan.faces, dtype="<i4")
    vert = v.view([("x", "<f8"), ("y", "<f8"), ("z", "<f8")]).reshape(-1)
    face = f.view([("vertex_indices", "<i4", (3,))]).reshape(-1)
    ply = PlyData(
        [
            PlyElement.describe(vert, "vertex"),
            PlyElement.describe(face, "face", len_types={"vertex_indices": "u1"}, val_types={"vertex_indices": "i4"}),
        ],
        text=False,
        byte_order="<",
        comments=[f"meshfilters.synthetic {scan.meta.get('background')}/{scan.meta.get('relief')}"],
    )
    # plyfile serialises list properties row by row (~12 s for 4M faces), so
    # we let plyfile produce the header and write the payload in exactly the
    # layout plyfile uses for binary little-endian: vertex records, then per
    # face a uint8 count followed by three int32 indices.
    packed = np.empty(len(f), dtype=np.dtype([("n", "u1"), ("v", "<i4", (3,))], align=False))
    packed["n"] = 3
    packed["v"] = f

    def write_ply(fh):
        fh.write(ply.header.encode("ascii") + b"\n")
        fh.write(vert.tobytes())
        fh.write(packed.tobytes())

    _atomic_write(ply_path, write_ply)

    arrays = {k: np.asarray(val) for k, val in scan.truth.items()}
    arrays["meta"] = np.array(json.dumps(scan.meta, sort_keys=True))
    _atomic_write(truth_path, lambda fh: np.savez(fh, **arrays))
    return str(ply_path), str(truth_path)


def load_truth(path):
    """Read a truth file written by :func:`save_scan`.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    dict
        The truth arrays (see :class:`SyntheticScan`) and ``meta`` decoded
        back to a dict.
    """
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"][()])) if "meta" in z.files else {}
    out["meta"] = meta
    return out
