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
    if kind == "rounded_rect":  # exact: half sizes (hx, hy), corner radius r
        _, cx, cy, hx, hy, r = prim
        qx, qy = np.abs(p[:, 0] - cx) - (hx - r), np.abs(p[:, 1] - cy) - (hy - r)
        return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0) - r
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
    if prim[0] == "rounded_rect":
        _, cx, cy, hx, hy, _ = prim
        return cx - hx, cx + hx, cy - hy, cy + hy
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


# Plaque: a raised panel (rounded rectangle) filling most of its box, with two
# round holes; with make_scan's ``coverage`` it covers up to ~90 % of a patch.
_PLAQUE_SOLID = (("rounded_rect", 0.0, 0.0, 30.0, 24.0, 6.0),)  # 60 x 48 mm, 6 mm corners
_PLAQUE_HOLES = (
    ("disc", -14.0, 8.0, 2.5),  # 5 mm
    ("disc", 15.0, -9.0, 3.0),  # 6 mm
)
_PLAQUE_BASE = 0.6  # as the figure's top: base + Gaussians >= 0.35
_PLAQUE_BUMPS = (  # (u, v, amplitude, sigma)
    (-12.0, -6.0, 0.35, 9.0),
    (10.0, 8.0, 0.30, 8.0),
    (2.0, -2.0, -0.20, 5.0),
)

# Label: a band wrapped about 220 degrees round a R 30 mm bottle (115 mm of arc),
# 36 mm tall, with three round holes along it.
_LABEL_SOLID = (("rounded_rect", 0.0, 0.0, 57.5, 18.0, 4.0),)  # 115 x 36 mm, 4 mm corners
_LABEL_HOLES = (
    ("disc", -38.0, 5.0, 2.5),  # 5 mm
    ("disc", 4.0, -6.0, 3.0),  # 6 mm
    ("disc", 41.0, 4.0, 2.0),  # 4 mm
)
_LABEL_BASE = 0.6
_LABEL_BUMPS = (  # (u, v, amplitude, sigma)
    (-30.0, -4.0, 0.35, 10.0),
    (20.0, 6.0, 0.30, 9.0),
    (45.0, -8.0, -0.15, 6.0),
)

# Digits in the letters' 16 mm centre-line font, for a coin's date: (width, strokes).
_DIGITS = {
    "1": (5.0, (("seg", (4.0, 0.0), (4.0, 16.0)), ("seg", (4.0, 16.0), (0.0, 12.5)))),
    "9": (9.0, (("arc", (4.5, 11.5), 4.5, 0.0, 360.0), ("seg", (9.0, 11.5), (5.5, 0.0)))),
    "8": (9.0, (("arc", (4.5, 12.25), 3.75, 0.0, 360.0), ("arc", (4.5, 4.25), 4.25, 0.0, 360.0))),
    "7": (9.0, (("seg", (0.0, 16.0), (9.0, 16.0)), ("seg", (9.0, 16.0), (3.0, 0.0)))),
}
_DIGIT_COUNTERS = {"1": 0, "9": 1, "8": 2, "7": 0}
GLYPH_HEIGHT = _LET_HEIGHT  # centre-line height of every glyph (mm, before scaling)


def glyph(ch):
    """``(width, strokes)`` of a letter of "BOARD" or a digit of "1987" (centre lines, baseline y = 0)."""
    return _LETTERS[ch] if ch in _LETTERS else _DIGITS[ch]


def glyph_counters(ch):
    """Number of enclosed counters of a glyph (0 for a space)."""
    return _LET_COUNTERS.get(ch, _DIGIT_COUNTERS.get(ch, 0))


def place_path(path, scale, angle_deg, dx, dy):
    """A stroke path scaled about the origin, rotated by ``angle_deg`` (CCW) and moved by ``(dx, dy)``."""
    c, s_ = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))

    def move(x, y):
        return (scale * (c * x - s_ * y) + dx, scale * (s_ * x + c * y) + dy)

    if path[0] == "seg":
        return ("seg", move(*path[1]), move(*path[2]))
    (cx, cy), r, a0, a1 = path[1], path[2], path[3], path[4]
    return ("arc", move(cx, cy), scale * r, a0 + angle_deg, a1 + angle_deg)


def path_bbox(path, pad):
    """``(u_min, u_max, v_min, v_max)`` of a stroke path padded by ``pad``."""
    return _path_bbox(path, pad)


def dist_paths(p, paths, pad):
    """Distance from ``p`` to the nearest of ``paths``; ``+inf`` beyond ``pad`` of every path's box.

    Each path is evaluated only at the points inside its padded box, so many
    small glyphs cost little more than one.
    """
    out = np.full(len(p), np.inf)
    for path in paths:  # a few dozen strokes
        u0, u1, v0, v1 = _path_bbox(path, pad)
        near = np.flatnonzero((p[:, 0] > u0) & (p[:, 0] < u1) & (p[:, 1] > v0) & (p[:, 1] < v1))
        out[near] = np.minimum(out[near], _dist_path(p[near], path))
    return out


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


def plaque_sdf(p):
    """``(sdf, solid_sdf)`` of the plaque: the panel with its holes cut, and the uncut panel."""
    solid = _union(p, _PLAQUE_SOLID, _sdf_prim)
    return np.maximum(solid, -_union(p, _PLAQUE_HOLES, _sdf_prim)), solid


def label_sdf(p):
    """``(sdf, solid_sdf)`` of the bottle label: the band with its holes cut, and the uncut band."""
    solid = _union(p, _LABEL_SOLID, _sdf_prim)
    return np.maximum(solid, -_union(p, _LABEL_HOLES, _sdf_prim)), solid


def design_sdf(relief, p):
    """``(sdf, solid_sdf or None)`` of a design; None: its enclosed background is found on a raster."""
    if relief == "figure":
        return figure_sdf(p)
    if relief == "plaque":
        return plaque_sdf(p)
    if relief == "label":
        return label_sdf(p)
    return lettering_sdf(p), None


def relief_bbox(relief):
    """``(u_min, u_max, v_min, v_max)`` enclosing the footprint of ``figure``, ``lettering`` or ``plaque``."""
    if relief == "figure":
        return _merge_bbox(_prim_bbox(q) for q in _FIG_SOLID)
    if relief == "plaque":
        return _merge_bbox(_prim_bbox(q) for q in _PLAQUE_SOLID)
    if relief == "label":
        return _merge_bbox(_prim_bbox(q) for q in _LABEL_SOLID)
    return _merge_bbox(_path_bbox(q, _LET_HALF_STROKE) for q in _word_paths())


def top_field(relief, p):
    """Sculpted top of a design at ``p``, in units of the relief height (>= 0.35)."""
    if relief == "figure":
        return _bumps(p, _FIG_BASE, _FIG_BUMPS)
    if relief == "plaque":
        return _bumps(p, _PLAQUE_BASE, _PLAQUE_BUMPS)
    if relief == "label":
        return _bumps(p, _LABEL_BASE, _LABEL_BUMPS)
    return _bumps(p, _LET_BASE, _LET_BUMPS)


def bumps(p, base, table):
    """``base`` plus a sum of isotropic Gaussians ``(cx, cy, amplitude, sigma)`` at ``p`` (m, 2)."""
    return _bumps(p, base, table)


def union_sdf(p, prims):
    """Signed distance of a union of ``disc`` / ``capsule`` / ``rounded_rect`` primitives."""
    return _union(p, prims, _sdf_prim)


def prims_bbox(prims):
    """Bounding box of a union of primitives."""
    return _merge_bbox(_prim_bbox(q) for q in prims)


def design_meta(relief):
    """JSON-able description of a design (holes, pockets, strokes)."""
    if relief == "figure":
        return {
            "relief_description": "person waving: torso stadium, head disc, capsule arms/legs",
            "relief_n_holes": len(_FIG_HOLES),
            "relief_hole_diameters_mm": ",".join(f"{2 * h[3]:g}" for h in _FIG_HOLES),
            "relief_n_pockets": len(_FIG_POCKETS),
            "relief_pocket_cavity_diameters_mm": ",".join(f"{2 * c[3]:g}" for c, _ in _FIG_POCKETS),
            "relief_pocket_mouth_widths_mm": ",".join(f"{2 * ch[5]:g}" for _, ch in _FIG_POCKETS),
        }
    if relief == "plaque":
        return {
            "relief_description": "raised panel: 60 x 48 mm rounded rectangle, 6 mm corners, 2 round holes",
            "relief_n_holes": len(_PLAQUE_HOLES),
            "relief_hole_diameters_mm": ",".join(f"{2 * h[3]:g}" for h in _PLAQUE_HOLES),
            "relief_n_pockets": 0,
        }
    if relief == "label":
        return {
            "relief_description": "raised band: 115 x 36 mm rounded rectangle, 4 mm corners, 3 round holes "
                                  "(220 degrees round the bottle)",
            "relief_n_holes": len(_LABEL_HOLES),
            "relief_hole_diameters_mm": ",".join(f"{2 * h[3]:g}" for h in _LABEL_HOLES),
            "relief_n_pockets": 0,
        }
    return {
        "relief_description": f"block letters {_LET_WORD!r}",
        "relief_word": _LET_WORD,
        "relief_letter_height_mm": _LET_HEIGHT + 2 * _LET_HALF_STROKE,
        "relief_stroke_width_mm": 2 * _LET_HALF_STROKE,
        "relief_n_holes": int(sum(_LET_COUNTERS[c] for c in _LET_WORD)),
        "relief_n_pockets": 0,
    }
