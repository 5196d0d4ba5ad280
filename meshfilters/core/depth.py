"""Depth maps whose z is in other units than x and y: the working copy in one unit.

A height-field capture (a profilometer's or a GelSight's depth map, a coin
scanned by a structured-light head) often comes in pixel indices (x, y) and
depth counts (z).  The method measures lengths in space -- closest foot
points, balls of neighbours, training strips and safety margins a few relief
heights wide -- so it needs the three axes in one unit: in counts a coin's
5 degree tilt is 70 degrees, the foot point of a relief vertex lands a relief
height away along the field, and a margin one relief height wide covers the
coin.

The scale is read off the relief itself.  A relief is thin: its height is a
small share of the scan's size (over an 8 x 8 stiff background: 0.6-1.5 % on
every generator scan and coin in millimetres, 2.5 % on the real GelSight
plate; 44 % on the coin in pixels and counts).  A relief taller than
:data:`~meshfilters.core.neighbours.DEPTH_TARGET_SHARE` of the size is read
as a depth map whose z is in other units, and the stages work on a copy
whose heights (along the axis the scan is a height field over) are divided
by :func:`~meshfilters.core.neighbours.depth_factor`, which brings the relief
to that share.  The rule has no step: a relief read at 4 % of the size once
fell under a 5 % detection threshold and ran 3 x exaggerated (coin IoU 0.50
against 0.95).  Heights are given back in the scan's own z units.  Every
other scan is its own working copy (factor 1).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import FitError
from .coarse import TOP_PERCENTILE
from .neighbours import depth_factor, fixed_subset, mean_spacing

#: Control net of the stiff background the relief height is read over: it
#: follows a tilt, a bowl and a tray's turned-up edge, not a relief.  One
#: cubic span each way (4 x 4) cannot follow the tray: it read 4.7 % of the
#: size on the bas-relief tray, where 8 x 8 reads 1.0 % (0.6-1.5 % on every
#: generator scan and coin in millimetres, 44 % on the coin in pixels).
FIELD_NET = 8

#: Most background points the low-order fit uses (a fixed-seed subset).
FIELD_POINTS = 20_000

#: Most vertices the decision reads (a fixed-seed subset): one factor for the
#: whole scan, and every filter derives it again (1.2 s a filter on all of a
#: 2M scan).
DECISION_POINTS = 200_000

#: A scan whose field is sampled evenly in its own units is not a depth map in
#: other units, however tall its relief: a 3D scanner samples a surface about
#: evenly in space, so its field's steep edges (their direction over
#: :data:`STEEP_COS` along the height-field axis) are about as long as its flat
#: ones (under :data:`FLAT_COS`), while a depth map in other units stretches
#: every edge that climbs.  The ratio: 0.93-1.02 on the generator's 100k
#: millimetre scans with 3 mm reliefs (plane, dome, cylinder), 1.24-1.44 at 1M
#: (its noise tilts short edges past the steep bound and lengthens them);
#: 1.68-31 on pixel coins in depth counts (30k-150k, 0.005-0.03 mm of noise,
#: tilted 0-10 degrees, jittered and on the pixel grid).  The bound keeps to the
#: even side: a scan under it is its own working copy; any other is flattened
#: as before.  Flattening a scan in one unit along one axis tilts a curved
#: field's normals and moves its relief's foot points sideways (the cylinder's
#: 3 mm lettering at 100k: 0.75 mm, IoU 0.754).  A field with under
#: :data:`MIN_STEEP_SHARE` of its edges steep (or :data:`MIN_EDGES`) cannot
#: tell (the GelSight plate, a millimetre coin): flattened as before.
STEEP_COS, FLAT_COS = 0.5, 0.15
ONE_UNIT_EDGE_RATIO = 1.15
#: Flattening a relief of height H by a factor f over a field that slopes by
#: theta off the flattening axis moves its top's foot points sideways by about
#: H sin(theta) (1 - 1/f).  An evenly sampled scan is kept unflattened where
#: that is over this many vertex spacings (half a vertex across a step).  At
#: 60k: the 3 mm relief on the paper's cylinder 3.9, on the tray 3.3, on the
#: dome 1.2 (their 95th-percentile slopes 47, 44 and 19 degrees), the dome's
#: 2 mm lettering 0.48, the plane's 3 mm 0.015; the 20 millimetre coins of
#: ``bench_coins.py --seed 20``, their reliefs a few tenths of a millimetre on
#: fields within 13 degrees, 0.31 at most.
FOOT_SHIFT_SPACINGS = 0.5
SLOPE_PERCENTILE = 95.0
MIN_STEEP_SHARE = 0.02
MIN_EDGES = 50


def steep_edge_ratio(points: np.ndarray, faces: np.ndarray, field: np.ndarray, axis: np.ndarray) -> float:
    """The median length of the steep edges between ``field`` vertices over
    that of the flat ones (:data:`STEEP_COS`, :data:`FLAT_COS`; on at most
    :data:`DECISION_POINTS` faces); NaN where too few are steep or flat."""
    F = np.asarray(faces)[fixed_subset(len(faces), DECISION_POINTS)]
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    E = E[field[E[:, 0]] & field[E[:, 1]]]
    e = points[E[:, 1]] - points[E[:, 0]]
    length = np.linalg.norm(e, axis=1)
    along = np.abs(e @ np.asarray(axis, dtype=np.float64)) / np.maximum(length, 1e-300)
    steep, flat = along > STEEP_COS, along < FLAT_COS
    if steep.sum() < max(MIN_EDGES, MIN_STEEP_SHARE * E.shape[0]) or flat.sum() < MIN_EDGES:
        return float("nan")
    return float(np.median(length[steep]) / np.median(length[flat]))


@dataclass(frozen=True)
class DepthScale:
    """The working copy's z: ``factor`` (>= 1) times smaller along ``axis``
    (unit (3,)) about ``origin`` (3,).  Factor 1 is the identity."""

    factor: float = 1.0
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def identity(self) -> bool:
        return self.factor == 1.0

    def _scaled(self, points: np.ndarray, f: float) -> np.ndarray:
        P = np.asarray(points, dtype=np.float64)
        if self.identity:
            return P
        along = (P - self.origin) @ self.axis
        return P + ((f - 1.0) * along)[:, None] * self.axis

    def to_working(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) scan coordinates -> working coordinates."""
        return self._scaled(points, 1.0 / self.factor)

    def from_working(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) working coordinates -> scan coordinates."""
        return self._scaled(points, self.factor)

    def _surface(self, surface, f: float):
        if self.identity:
            return surface
        from dataclasses import replace

        ctrl = surface.control
        return replace(surface, control=self._scaled(ctrl.reshape(-1, 3), f).reshape(ctrl.shape))

    def surface_from_working(self, surface):
        """A B-spline surface fitted to the working copy, in scan coordinates
        (a B-spline maps with its control points)."""
        return self._surface(surface, self.factor)

    def normals_to_working(self, normals: np.ndarray) -> np.ndarray:
        """Unit normals (m, 3) of the scan, on the working copy (a normal's
        component along the axis grows by the factor the copy shrinks it by)."""
        N = np.asarray(normals, dtype=np.float64)
        if self.identity:
            return N
        out = N + ((self.factor - 1.0) * (N @ self.axis))[:, None] * self.axis
        return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)

    def heights_to_working(self, heights: np.ndarray) -> np.ndarray:
        """Heights in the scan's z units, on the working copy."""
        h = np.asarray(heights, dtype=np.float64)
        return h if self.identity else h / self.factor

    def heights(self, working_heights: np.ndarray) -> np.ndarray:
        """Heights measured on the working copy, in the scan's z units."""
        h = np.asarray(working_heights, dtype=np.float64)
        return h if self.identity else h * self.factor


def relief_height_over_field(points: np.ndarray, frame, mask: np.ndarray, sign: int) -> tuple[float, float]:
    """(the relief's height, the field's slope): the height is the
    :data:`~meshfilters.core.coarse.TOP_PERCENTILE` of the sign-corrected
    heights inside ``mask`` over a :data:`FIELD_NET` x :data:`FIELD_NET`
    cubic fitted to the points outside it, along ``frame``'s normal (both
    along one axis, so in z's own units whatever those are); the slope is the
    fit's :data:`SLOPE_PERCENTILE` angle off the plane over those points, in
    degrees.  (0, 0) when either side is empty or too small to fit."""
    from .background import shared_fitter

    mask = np.asarray(mask, dtype=bool)
    if mask.all() or not mask.any():
        return 0.0, 0.0
    c = frame.plane_coords(points)
    lo, span = c[:, :2].min(axis=0), np.ptp(c[:, :2], axis=0)
    uv = (c[:, :2] - lo) / np.where(span > 0, span, 1.0)
    out = fixed_subset(np.flatnonzero(~mask), FIELD_POINTS)
    try:
        surf, _ = shared_fitter(FIELD_NET, FIELD_NET).fit(uv[out], c[out], 1e-3, measure=False)
    except FitError:
        return 0.0, 0.0  # too little outside the region to read a height: the scan is taken as it is
    r = c[mask, 2] - surf.evaluate(uv[mask])[:, 2]
    tilt = np.degrees(np.arccos(np.clip(np.abs(surf.points_and_normals(uv[out])[1][:, 2]), 0.0, 1.0)))
    return (float(max(np.percentile((1.0 if sign >= 0 else -1.0) * r, TOP_PERCENTILE), 0.0)),
            float(np.percentile(tilt, SLOPE_PERCENTILE)))


def depth_scale(points: np.ndarray, normal_hint: np.ndarray, mask: np.ndarray, sign: int,
                normals: np.ndarray | None = None, faces: np.ndarray | None = None) -> DepthScale:
    """The working copy of a scan with coarse region ``mask`` (n,) bool and
    relief sign ``sign`` (module notes): over the plane it is a height field
    over (:func:`~meshfilters.core.parametrisation.graph_frame`; its frame
    and the relief's height read on at most :data:`DECISION_POINTS` of the
    vertices, the scan's size on all).  Given its ``faces``, a scan whose
    field is sampled evenly in its own units (:data:`ONE_UNIT_EDGE_RATIO`)
    is its own working copy where flattening would move its relief's foot
    points (:data:`FOOT_SHIFT_SPACINGS`)."""
    from .coarse import data_size, default_pixel
    from .parametrisation import graph_frame

    P = np.asarray(points, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    sub = fixed_subset(P.shape[0], DECISION_POINTS)
    frame = graph_frame(P[sub], normal_hint, None if normals is None else np.asarray(normals)[sub])
    # the size on every vertex: a random subset fills fewer pixels at its own spacing (6-11 % smaller)
    xy = frame.plane_coords(P)[:, :2]
    size = data_size(xy, default_pixel(xy, P.shape[0]))
    height, slope = relief_height_over_field(P[sub], frame, mask[sub], sign)
    f = depth_factor(height, size)
    shift = height * np.sin(np.radians(slope)) * (1.0 - 1.0 / f)
    if f == 1.0 or (faces is not None and shift > FOOT_SHIFT_SPACINGS * mean_spacing(size, P.shape[0])
                    and steep_edge_ratio(P, faces, ~mask, frame.normal) <= ONE_UNIT_EDGE_RATIO):
        return DepthScale()
    return DepthScale(float(f), np.asarray(frame.normal, dtype=np.float64), np.asarray(frame.origin, dtype=np.float64))
