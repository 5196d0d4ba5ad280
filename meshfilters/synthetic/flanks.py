"""Flank profiles: how a relief rises from its footprint's edge to its top.

A profile maps the depth ``d >= 0`` inside the footprint (``d = -sdf``, in mm)
to the fraction of the full local height ``H = relief_height * top`` reached
there.  Every profile is 0 at the edge and > 0 for any ``d > 0``, so the relief
leaves the background exactly at its footprint whatever the flank.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

#: Width (mm) over which the default relief height rises from 0 to its plateau.
STEP_WIDTH = 0.4

_WIDE_WIDTH = 1.2  # smoothstep_wide and bevel: 3x the default step, a soft moulded edge
_WALL_WIDTH = 0.02  # wall: below one vertex spacing even at the CLI's 5M vertices (0.04 mm on the plane)
_BAS_RELIEF_LENGTH = 2.0  # bas_relief: e-folding depth (mm); 78 % of the top at 3 mm, 92 % at 5 mm

# flank -> (shape, width in mm; None = the local step height H, the quarter circle's radius)
_FLANK_SHAPES = {
    "smoothstep": ("smoothstep", STEP_WIDTH),
    "smoothstep_wide": ("smoothstep", _WIDE_WIDTH),
    "bevel": ("linear", _WIDE_WIDTH),
    "quarter_round": ("circle", None),
    "wall": ("linear", _WALL_WIDTH),
    "bas_relief": ("exponential", _BAS_RELIEF_LENGTH),
}
FLANKS = tuple(_FLANK_SHAPES)


def check_flank(flank):
    """Raise ParameterError unless ``flank`` is one of :data:`FLANKS`."""
    if flank not in FLANKS:
        raise ParameterError(f"unknown flank {flank!r}; expected one of {FLANKS}")


def flank_width(flank):
    """Nominal width (mm) of a flank, or None for ``quarter_round`` (its width is the step height)."""
    check_flank(flank)
    return _FLANK_SHAPES[flank][1]


def rise(shape, depth, width):
    """Fraction in [0, 1] of the full height at ``depth`` (>= 0) inside a footprint.

    ``smoothstep``: ``3q^2 - 2q^3``, ``q = min(d / width, 1)`` (tangent at the
    foot and the top); ``linear``: ``q`` (a constant slope, C0 corners);
    ``circle``: ``sqrt(q (2 - q))``, a quarter circle of radius ``width``,
    vertical at the foot and tangent to the top; ``exponential``:
    ``1 - exp(-d / width)``, slope ``1 / width`` at the foot and no plateau.
    ``width`` is a scalar or an array like ``depth``.
    """
    if shape == "exponential":
        return -np.expm1(-depth / width)
    q = np.clip(depth / width, 0.0, 1.0)
    if shape == "smoothstep":
        return q * q * (3.0 - 2.0 * q)
    if shape == "linear":
        return q
    if shape == "circle":
        return np.sqrt(q * (2.0 - q))
    raise ValueError(f"unknown flank shape {shape!r}")  # a programming error in a design table


def flank_height(flank, depth, scale, top, width=None):
    """Height ``scale * rise(depth) * top`` of a relief with flank ``flank`` at ``depth`` inside its footprint.

    ``scale`` (mm) times the sculpted ``top`` (array like ``depth``) is the full
    local height ``H``.  ``width`` overrides the flank's nominal width (not for
    ``quarter_round``, whose radius is ``|H|``).
    """
    shape, nominal = _FLANK_SHAPES[flank]
    w = np.abs(scale * top) if shape == "circle" else (nominal if width is None else width)
    return scale * rise(shape, depth, w) * top
