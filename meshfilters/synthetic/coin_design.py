"""The coin's face: rim, bas-relief portrait, legend along the rim and date, as 2-D fields.

Coordinates ``p = (u, v)`` (m, 2) are in mm in the coin's own plane, centred on
its axis.  Each part is a footprint (signed distance, negative inside) with its
own height and flank; heights are offsets along the field's outward normal.
A :class:`CoinDesign` sets the parts' sizes and heights (the default is the
coin of the benchmarks' tables); :func:`random_design` draws one from the
ranges struck coins and medals span, so that a sweep meets coins other than
the default one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from .flanks import flank_height
from .shapes import GLYPH_HEIGHT, bumps, dist_paths, glyph, glyph_counters, place_path, prims_bbox, union_sdf

COIN_RADIUS = 12.5  # a 25 mm coin, between a 1 euro (23.25) and a 2 euro (25.75)
RIM_WIDTH = 0.9  # the raised border band (mm), as on struck coins
RIM_HEIGHT = 0.25  # rim above the field (mm): the highest part, protecting the design
_RIM_FLANK = 0.3  # smoothstep width (mm) of the rim's inner wall
RIM_INNER = COIN_RADIUS - RIM_WIDTH  # of the default design

PORTRAIT_HEIGHT = 0.18  # scale (mm) of the portrait; its top is 0.4-1.1 times this
_PORTRAIT_RISE = 0.6  # bas-relief e-folding depth (mm): 95 % of the top 1.8 mm inside, slope ~0.3 at the foot
# A bust facing right, ~15 x 18 mm: 38 % of the coin's face.
_PORTRAIT = (
    ("disc", -0.6, 2.6, 5.2),  # cranium
    ("capsule", 1.6, 2.8, 3.3, -0.8, 2.9),  # face and jaw
    ("capsule", 3.6, 2.7, 5.5, 1.0, 0.85),  # nose
    ("disc", -5.2, 4.2, 2.2),  # hair bun
    ("capsule", 0.2, -2.0, 0.5, -4.8, 2.9),  # neck
    ("capsule", -5.8, -5.6, 5.8, -5.6, 1.9),  # shoulders, the bust's truncation below
)
_PORTRAIT_BASE = 0.6  # top = base + Gaussians, >= 0.4 everywhere (as the other designs' >= 0.35)
_PORTRAIT_BUMPS = (  # (u, v, amplitude, sigma) in units of PORTRAIT_HEIGHT / mm
    (-1.0, 4.0, 0.30, 2.8),  # crown
    (2.8, 0.6, 0.35, 1.5),  # cheek
    (3.1, 3.1, -0.20, 0.6),  # eye socket
    (-5.2, 4.2, 0.25, 1.3),  # bun
    (0.0, -5.4, 0.20, 2.8),  # chest
)

LETTER_HEIGHT = 0.10  # legend and date above the field (mm)
_LETTER_FLANK = 0.06  # smoothstep width (mm): a struck letter's steep wall
_GLYPH_SCALE = 1.35 / GLYPH_HEIGHT  # glyphs 1.35 mm on the centre line, 1.6 mm outside
_STROKE_HALF = 0.125  # 0.25 mm strokes
_ADVANCE_GAP = 0.3  # gap (mm) between glyphs
_SPACE = 0.7  # advance (mm) of a space
LEGEND = "BROAD ROAD BOARD"
_LEGEND_BASELINE = 9.45  # radius (mm) of the default coin's legend baseline: 0.5 mm clear of the rim and the portrait
DATE = "1987"
_DATE_BASELINE = -10.1  # v (mm) of the date's baseline, below the bust


@dataclass(frozen=True)
class CoinDesign:
    """Sizes (mm) and heights (mm) of a coin's parts; the defaults are the benchmarks' coin.

    portrait_scale : the bust scaled about the coin's axis (1: ~15 x 18 mm,
        35 % of the face; 0.93 / 1.2 give about 30 / 50 %);
    portrait_height : scale of the bust's top (0.4-1.1 times it);
    portrait_rise : the bas-relief's e-folding depth from its foot (slope at
        the foot ``portrait_height * top / portrait_rise``);
    rim_width, rim_height : the raised border band;
    letter_height : the legend and date above the field.
    """

    portrait_scale: float = 1.0
    portrait_height: float = PORTRAIT_HEIGHT
    portrait_rise: float = _PORTRAIT_RISE
    rim_width: float = RIM_WIDTH
    rim_height: float = RIM_HEIGHT
    letter_height: float = LETTER_HEIGHT

    @property
    def rim_inner(self) -> float:
        return COIN_RADIUS - self.rim_width


DEFAULT_DESIGN = CoinDesign()

#: The ranges :func:`random_design` draws from (uniformly): struck coins and
#: medals of 20-30 mm carry a bust over 30-50 % of the face, 0.08-0.3 mm
#: high, and a rim 0.5-1.5 mm wide, 0.1-0.4 mm high (a worn coin's lower);
#: with the widest rim and bust the relief covers about 75 % of the face.
DESIGN_RANGES = {
    "portrait_scale": (0.93, 1.20),
    "portrait_height": (0.08, 0.30),
    "portrait_rise": (0.3, 1.2),
    "rim_width": (0.5, 1.5),
    "rim_height": (0.10, 0.40),
    "letter_height": (0.05, 0.15),
}


def random_design(rng: np.random.Generator) -> CoinDesign:
    """A design drawn uniformly from :data:`DESIGN_RANGES` (rounded to 0.01, so that it prints)."""
    return replace(DEFAULT_DESIGN, **{k: round(float(rng.uniform(lo, hi)), 2) for k, (lo, hi) in DESIGN_RANGES.items()})


def _scaled(prims, s):
    """Primitives (``disc`` / ``capsule``) scaled by ``s`` about the origin."""
    return tuple((q[0],) + tuple(s * x for x in q[1:]) for q in prims)


def _portrait(design):
    return _scaled(_PORTRAIT, design.portrait_scale)


def _portrait_bumps(design):
    s = design.portrait_scale
    return tuple((u * s, v * s, a, sigma * s) for u, v, a, sigma in _PORTRAIT_BUMPS)


def _advances(text):
    """Widths (mm) of the glyphs of ``text`` and the centre of each along the line, centred on 0."""
    widths = np.array([_SPACE if ch == " " else glyph(ch)[0] * _GLYPH_SCALE + 2 * _STROKE_HALF for ch in text])
    right = np.cumsum(widths + _ADVANCE_GAP) - _ADVANCE_GAP
    return widths, right - widths / 2.0 - right[-1] / 2.0


def _glyph_paths(ch, angle_deg, dx, dy):
    """A glyph's strokes, centred on its own width, rotated and moved (baseline through ``(dx, dy)``)."""
    width, strokes = glyph(ch)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    x0 = -width / 2.0 * _GLYPH_SCALE  # the glyph's left edge, in the rotated frame
    return [place_path(path, _GLYPH_SCALE, angle_deg, dx + c * x0, dy + s * x0) for path in strokes]


def _legend_baseline(design):
    """Radius (mm) of the legend's baseline: as far inside the rim as on the default coin."""
    return _LEGEND_BASELINE + (design.rim_inner - RIM_INNER)


@lru_cache(maxsize=None)
def _legend_paths(baseline):
    """Strokes of the legend, reading clockwise over the top, glyph bottoms towards the centre."""
    _, centres = _advances(LEGEND)
    r_mid = baseline + GLYPH_HEIGHT * _GLYPH_SCALE / 2.0
    paths = []
    for ch, x in zip(LEGEND, centres):  # a handful of glyphs
        if ch != " ":
            phi = math.pi / 2.0 - x / r_mid
            paths += _glyph_paths(ch, math.degrees(phi) - 90.0, baseline * math.cos(phi), baseline * math.sin(phi))
    return tuple(paths)


@lru_cache(maxsize=None)
def _date_paths():
    _, centres = _advances(DATE)
    return tuple(q for ch, x in zip(DATE, centres) for q in _glyph_paths(ch, 0.0, x, _DATE_BASELINE))


def _text_sdf(p, design):
    return dist_paths(p, _legend_paths(_legend_baseline(design)) + _date_paths(), _STROKE_HALF + 1.0) - _STROKE_HALF


def design_sdf(p, design=DEFAULT_DESIGN):
    """Signed distance of the design inside the rim: portrait, legend and date."""
    return np.minimum(union_sdf(p, _portrait(design)), _text_sdf(p, design))


def design_bbox(design=DEFAULT_DESIGN):
    """Box enclosing the design (the field inside the rim)."""
    r = design.rim_inner
    return (-r, r, -r, r)


def coin_parts(p, design=DEFAULT_DESIGN):
    """``{part: (sdf, height)}`` for ``rim``, ``portrait`` and ``lettering`` (legend and date) at ``p``.

    Heights are >= 0, nonzero exactly inside each footprint: the rim rises
    ``design.rim_height`` with a 0.3 mm smoothstep; the portrait is a
    bas-relief (``portrait_height * (1 - exp(-d / portrait_rise)) * top``);
    the lettering rises ``letter_height`` with a 0.06 mm smoothstep.
    """
    rim = design.rim_inner - np.hypot(p[:, 0], p[:, 1])
    portrait = union_sdf(p, _portrait(design))
    text = _text_sdf(p, design)
    one = np.ones(len(p))
    top = bumps(p, _PORTRAIT_BASE, _portrait_bumps(design))
    return {
        "rim": (rim, _part_height("smoothstep", rim, design.rim_height, one, _RIM_FLANK)),
        "portrait": (portrait, _part_height("bas_relief", portrait, design.portrait_height, top,
                                            design.portrait_rise)),
        "lettering": (text, _part_height("smoothstep", text, design.letter_height, one, _LETTER_FLANK)),
    }


def _part_height(flank, sdf, scale, top, width):
    h = np.zeros(len(sdf))
    inside = np.flatnonzero(sdf < 0)
    h[inside] = flank_height(flank, -sdf[inside], scale, top[inside], width)
    return h


def coin_meta(design=DEFAULT_DESIGN):
    """JSON-able description of the coin's design."""
    return {
        "coin_diameter_mm": 2 * COIN_RADIUS,
        "rim_width_mm": design.rim_width,
        "rim_height_mm": design.rim_height,
        "portrait_scale": design.portrait_scale,
        "portrait_height_mm": design.portrait_height,
        "portrait_rise_mm": design.portrait_rise,
        "lettering_height_mm": design.letter_height,
        "lettering_stroke_mm": 2 * _STROKE_HALF,
        "lettering_glyph_height_mm": GLYPH_HEIGHT * _GLYPH_SCALE + 2 * _STROKE_HALF,
        "legend": LEGEND,
        "date": DATE,
        "relief_n_holes": int(sum(glyph_counters(ch) for ch in LEGEND + DATE)),
        "relief_n_pockets": 0,
        "portrait_bbox_mm": ",".join(f"{x:g}" for x in prims_bbox(_portrait(design))),
    }
