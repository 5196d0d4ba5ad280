"""2-D relief footprints: signed-distance primitives and the figure and lettering designs.

Everything here is in the relief's own coordinates ``p = (u, v)`` in mm (the
background's ``(s, t)``), centred on ``(0, 0)``, with ``p`` of shape (m, 2).
Signed distances are negative inside.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

# ----------------------------------------------------------------------------
# signed distance primitives
# ----------------------------------------------------------------------------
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
    raise ValueError(f"unknown primitive {kind!r}")  # a programming error in a design table


def _dist_path(p, path):
    kind = path[0]
    if kind == "seg":
        return _dist_segment(p, path[1], path[2])
    if kind == "arc":
        return _dist_arc(p, *path[1:])
    raise ValueError(f"unknown primitive {kind!r}")  # a programming error in a design table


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
    """``base`` plus a sum of isotropic Gaussians ``(cx, cy, amplitude, sigma)``."""
    out = np.full(len(p), base, dtype=np.float64)
    for cx, cy, amp, sig in bumps:
        out += amp * np.exp(-((p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2) / (2.0 * sig * sig))
    return out


# ----------------------------------------------------------------------------
# the designs
# ----------------------------------------------------------------------------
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
# Top of the figure: a sculpted (not flat) plateau, base + Gaussians in units of
# relief_height, >= 0.35 everywhere so the relief never thins out to nothing.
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
_LET_HEIGHT = 16.0  # centre-line height of a letter (mm)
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
_LET_BASE = 0.55  # as the figure's top: base + Gaussians >= 0.35
_LET_BUMPS = (  # (u, v, amplitude, sigma)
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
        paths.extend(_move_path(p, x, -_LET_HEIGHT / 2.0) for p in strokes)
        x += width + 2 * _LET_HALF_STROKE + _LET_GAP
    return tuple(paths)


def figure_sdf(p):
    """``(sdf, solid_sdf)`` of the figure: the footprint with its holes and pockets cut, and the uncut solid."""
    solid = _union(p, _FIG_SOLID, _sdf_prim)
    cuts = _union(p, _FIG_HOLES + tuple(q for pocket in _FIG_POCKETS for q in pocket), _sdf_prim)
    return np.maximum(solid, -cuts), solid


def lettering_sdf(p):
    """Signed distance of the lettering's footprint (strokes of half width ``_LET_HALF_STROKE``)."""
    return _union(p, _word_paths(), _dist_path) - _LET_HALF_STROKE


def relief_bbox(relief):
    """``(u_min, u_max, v_min, v_max)`` enclosing the footprint of ``figure`` or ``lettering``."""
    if relief == "figure":
        return _merge_bbox(_prim_bbox(q) for q in _FIG_SOLID)
    return _merge_bbox(_path_bbox(q, _LET_HALF_STROKE) for q in _word_paths())


def top_field(relief, p):
    """Sculpted top of ``figure`` or ``lettering`` at ``p``, in units of the relief height (>= 0.35)."""
    if relief == "figure":
        return _bumps(p, _FIG_BASE, _FIG_BUMPS)
    return _bumps(p, _LET_BASE, _LET_BUMPS)


def design_meta(relief):
    """JSON-able description of the design of ``figure`` or ``lettering`` (holes, pockets, strokes)."""
    if relief == "figure":
        return {
            "relief_description": "person waving: torso stadium, head disc, capsule arms/legs",
            "relief_n_holes": len(_FIG_HOLES),
            "relief_hole_diameters_mm": ",".join(f"{2 * h[3]:g}" for h in _FIG_HOLES),
            "relief_n_pockets": len(_FIG_POCKETS),
            "relief_pocket_cavity_diameters_mm": ",".join(f"{2 * c[3]:g}" for c, _ in _FIG_POCKETS),
            "relief_pocket_mouth_widths_mm": ",".join(f"{2 * ch[5]:g}" for _, ch in _FIG_POCKETS),
        }
    return {
        "relief_description": f"block letters {_LET_WORD!r}",
        "relief_word": _LET_WORD,
        "relief_letter_height_mm": _LET_HEIGHT + 2 * _LET_HALF_STROKE,
        "relief_stroke_width_mm": 2 * _LET_HALF_STROKE,
        "relief_n_holes": int(sum(_LET_COUNTERS[c] for c in _LET_WORD)),
        "relief_n_pockets": 0,
    }
