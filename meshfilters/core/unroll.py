"""Backgrounds that wrap round an axis: the scan unrolled onto a plane.

The method's parametrisation is a plane and a rectangle: the background must
be a height field over some plane.  A label wrapped 220 degrees round a
bottle is not (no plane sees all of it), and the coarse segmentation, the
rectangle and the foot points all fail on it.  Such a scan is unrolled: a
cylinder is fitted to it (axis: the direction its normals are all
perpendicular to; radius and centre: a circle fitted to the points seen along
the axis), and every stage works on the copy

    x' = R (theta - theta_0),   y' = height along the axis,   z' = r - R

(arc length round the axis at the fitted radius, height, radial offset),
where the background is close to a plane and a relief's height is its radial
distance from it.  Lengths on the cylinder are kept; a point at height h over
it has its arc lengths scaled by R / (R + h) (0.3 % for 1 mm on R 30), and
heights along the background's normal are radial, the true normal of a
cylinder.  The cut (theta_0 +- pi) lies in the widest angular gap of the data;
a scan that spans less than :data:`MIN_ARC_DEG` round the axis or leaves a gap
narrower than :data:`MIN_GAP_DEG` (closed all the way round) is not unrolled.

The unrolled copy is the outermost working copy: a depth map's z scale
(:mod:`~meshfilters.core.depth`) is derived on it.  The next parametrisations
(a sphere for a dome that wraps, a general mesh parametrisation for a freeform
base) would plug in here with the same interface: points, normals and back.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .depth import DepthScale
from .memo import LastResult, content_key, read_only
from .neighbours import fixed_subset

#: A scan is considered for unrolling when at least this share of its
#: vertices has a normal more than :data:`WRAP_ANGLE_DEG` from the mean normal:
#: the background turns away from any one view (the paper's 100 degree
#: cylinder: none; a bottle scanned 280 degrees round: 60 %).  Steep relief
#: walls are a few per cent of a scan's vertices.
WRAP_SHARE = 0.15
WRAP_ANGLE_DEG = 75.0

#: ... and when it is a cylinder: its normals all perpendicular to one axis
#: (the smallest eigenvalue of their second moment at most AXIS_SPREAD: about
#: sin^2 of their mean angle to the plane across the axis; a dome's normals
#: spread both ways) and its points on a circle seen along that axis (radial
#: RMS at most RADIAL_SPREAD of the radius; a relief 1 mm high on R 30 is 1-3 %).
AXIS_SPREAD = 0.03
RADIAL_SPREAD = 0.06

#: The normals those tests read are the surface's at a fixed sampling, not
#: the vertices' own: the planes of each point's AXIS_NEIGHBOURS nearest
#: among a fixed random subset of AXIS_POINTS (oriented as the vertex
#: normals).  A vertex normal's noise grows as the spacing shrinks under the
#: same scanner noise: on the generator's bottle the axis spread was 0.020 at
#: 100k vertices, 0.035 at 200k and 0.060 at 400k, so denser scans of it were
#: not unrolled (IoU 0.00 at 400k).
AXIS_POINTS = 20_000
AXIS_NEIGHBOURS = 16

#: The circle is fitted again to the points within this many times the
#: median radial offset of the first fit: the background, not a relief a third
#: of the points stand on (a 115 mm label on R 30: radius 30.17 -> 30.003 in four rounds).
CIRCLE_REFIT = 2.0
CIRCLE_ROUNDS = 4

#: The cylinder and the data's angular gap are found on at most this many
#: points (a fixed random subset): every filter derives the copy again from
#: the mesh, and all of a 2M-vertex bottle cost 2.5 s a call.
FIT_POINTS = 200_000

#: Angular bins the widest gap of the data (where the cut goes) is found in.
GAP_BINS = 360

#: The data must span at least MIN_ARC_DEG round the axis: a scan that
#: turns its normals away from the view over a short arc is a plate with
#: steep walls (40 parallel 1 mm ribs on a plate fitted a R 149 mm "cylinder"
#: over 37 degrees), not a background that wraps.  And it must leave a gap of
#: at least MIN_GAP_DEG: a ring scanned all round, or a lathe mesh with a few
#: degrees between its segments, would be cut through its faces, and the
#: control net (within the data's box) must stay clear of the cut.
MIN_ARC_DEG = 150.0
MIN_GAP_DEG = 20.0

#: On a cylinder each normal points away from the axis, so the normals turn
#: round it as far as the points do; a scan is taken for one (:func:`cylinder`)
#: where the spread of its normals' angles round the axis (interquartile) is
#: at least half the points' (a plane's: a few degrees of noise and flanks
#: against tens).
NORMALS_FOLLOW = 0.5
#: ... and they turn round one axis only: their second moment's smallest
#: eigenvalue (the spread along the axis) at most a quarter of the next (the
#: spread across it).  A bowl or a dome turns them round every axis (a coin's
#: bowl: about equal; the generator's dome, R 150 by R 250: about 0.36).
ONE_AXIS = 0.25
#: Lines whose normal equations are this close to singular (relative to
#: their largest eigenvalue) are parallel to rounding: a plane's exact normals.
PARALLEL_LINES = 1e-12


@dataclass(frozen=True)
class Unrolled:
    """The unrolled copy of a scan round ``axis`` (3,) through ``centre`` (3,):
    ``radius`` R, ``e1`` (3,) the direction theta is measured from (e2 = axis
    x e1) and ``theta0`` the data's angular middle."""

    axis: np.ndarray
    centre: np.ndarray
    radius: float
    e1: np.ndarray
    theta0: float

    @property
    def e2(self) -> np.ndarray:
        return np.cross(self.axis, self.e1)

    def _cylindrical(self, points):
        d = np.asarray(points, dtype=np.float64) - self.centre
        x, y, t = d @ self.e1, d @ self.e2, d @ self.axis
        theta = np.angle(np.exp(1j * (np.arctan2(y, x) - self.theta0)))  # in (-pi, pi] about the middle
        return theta, np.hypot(x, y), t

    def to_working(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) scan coordinates -> the unrolled copy (module notes)."""
        return self._working(*self._cylindrical(points))

    def _working(self, theta, r, t):
        return np.column_stack([self.radius * theta, t, r - self.radius])

    def from_working(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) unrolled coordinates -> scan coordinates."""
        W = np.asarray(points, dtype=np.float64)
        theta = W[:, 0] / self.radius + self.theta0
        r = W[:, 2] + self.radius
        radial = np.cos(theta)[:, None] * self.e1 + np.sin(theta)[:, None] * self.e2
        return self.centre + W[:, 1:2] * self.axis + r[:, None] * radial

    def working(self, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(points (m, 3), unit normals (m, 3)) of the scan on the unrolled copy."""
        cyl = self._cylindrical(points)
        return self._working(*cyl), self._normals(cyl, normals)

    def normals_to_working(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Unit normals (m, 3) at scan ``points`` (m, 3), on the unrolled copy
        (the inverse transpose of the map: the tangential component grows by
        r / R as arc lengths shrink by R / r)."""
        return self._normals(self._cylindrical(points), normals)

    def _normals(self, cyl, normals):
        theta, r, _ = cyl
        th = theta + self.theta0
        radial = np.cos(th)[:, None] * self.e1 + np.sin(th)[:, None] * self.e2
        tangential = np.cross(self.axis, radial)
        N = np.asarray(normals, dtype=np.float64)
        out = np.column_stack([(N * tangential).sum(1) * r / self.radius, N @ self.axis, (N * radial).sum(1)])
        return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)


def _circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares circle (Kasa) through (m, 2) points: (centre (2,), radius)."""
    A = np.column_stack([xy, np.ones(len(xy))])
    D, E, F = np.linalg.lstsq(A, -(xy ** 2).sum(1), rcond=None)[0]
    centre = -0.5 * np.array([D, E])
    return centre, float(np.sqrt(max(centre @ centre - F, 0.0)))


def _widest_gap(theta: np.ndarray) -> tuple[float, float]:
    """(middle angle of the data, opposite the middle of its widest empty
    angular gap; the gap's width in degrees, 0 when every bin holds data)."""
    bins = np.floor((theta + np.pi) / (2 * np.pi) * GAP_BINS).astype(np.int64) % GAP_BINS
    empty = np.bincount(bins, minlength=GAP_BINS) == 0
    if not empty.any():
        return 0.0, 0.0
    # longest circular run of empty bins: the bins twice over, runs measured by their ends
    e = np.concatenate([empty, empty]).astype(np.int64)
    starts = np.flatnonzero(np.diff(np.concatenate([[0], e])) == 1)
    ends = np.flatnonzero(np.diff(np.concatenate([e, [0]])) == -1)
    lengths = np.minimum(ends - starts + 1, GAP_BINS)
    k = int(np.argmax(lengths))
    gap_mid = (starts[k] + lengths[k] / 2.0) / GAP_BINS * 2 * np.pi - np.pi
    return float(np.angle(np.exp(1j * (gap_mid + np.pi)))), float(lengths[k]) * 360.0 / GAP_BINS


def unrolling(points: np.ndarray, normals: np.ndarray) -> Unrolled | None:
    """The unrolled copy of a scan that wraps round an axis (module notes), or
    None for a scan the plane parametrisation sees whole (points, normals (n, 3))."""
    N = _sampled_normals(np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64))
    mean = N.mean(axis=0)
    if not np.linalg.norm(mean) > 0:
        return None
    mean /= np.linalg.norm(mean)
    if np.mean(N @ mean < np.cos(np.radians(WRAP_ANGLE_DEG))) < WRAP_SHARE:
        return None
    found = _cylinder(points, N)
    if found is None or not MIN_GAP_DEG <= found[1] <= 360.0 - MIN_ARC_DEG:
        return None
    return found[0]


def cylinder(points: np.ndarray, normals: np.ndarray) -> Unrolled | None:
    """The unrolled copy of the cylinder a scan lies on, wrapped round or not;
    None where the surface's normals are not all perpendicular to one axis or
    its points not on a circle seen along it (:data:`AXIS_SPREAD`,
    :data:`RADIAL_SPREAD`), or where the data leave no angular gap of
    :data:`MIN_GAP_DEG` to cut in.

    The axis is then placed where the normals meet (:func:`_centre_from_normals`),
    not where a circle through the points has its centre: over an arc of 90
    degrees a plaque covering 70 % of it (1 mm on R 50) pulled that circle to
    R 47.7, 3.1 mm off the axis, and the copy unrolled about it was no flatter.
    The normals must turn round one axis and not round every one, as a
    bowl's or a dome's do (:data:`ONE_AXIS`), and round it with the points
    (:data:`NORMALS_FOLLOW`):
    a plane's normals all but parallel meet anywhere, and a circle seen
    along a line in a plane can come out at any radius."""
    P = np.asarray(points, dtype=np.float64)
    N = _sampled_normals(P, np.asarray(normals, dtype=np.float64))
    frame = _axis_frame(N)
    if frame is None:
        return None
    w, axis, e1, e2 = frame
    if not w[0] <= ONE_AXIS * w[1] or _on_a_circle(P, e1, e2) is None:
        return None
    S = P[fixed_subset(P.shape[0], AXIS_POINTS)]
    xy, n2 = np.column_stack([S @ e1, S @ e2]), np.column_stack([N @ e1, N @ e2])
    c2 = _centre_from_normals(xy, n2)
    if c2 is None:
        return None
    radius = float(np.median(np.linalg.norm(xy - c2, axis=1)))
    centre = c2[0] * e1 + c2[1] * e2
    d = P - centre
    middle, gap = _widest_gap(np.arctan2(d @ e2, d @ e1))
    if not (radius > 0 and gap >= MIN_GAP_DEG) or not _normals_follow(xy - c2, n2, middle):
        return None
    return Unrolled(axis, centre, radius, e1, middle)


def _normals_follow(offsets: np.ndarray, n2: np.ndarray, middle: float) -> bool:
    """Whether the normals ``n2`` (m, 2) turn round the axis at least
    :data:`NORMALS_FOLLOW` as far as the points do (their ``offsets`` (m, 2)
    from it): interquartile ranges of the angles about the data's ``middle``."""
    def spread(v):
        q1, q3 = np.percentile(np.angle(np.exp(1j * (np.arctan2(v[:, 1], v[:, 0]) - middle))), [25, 75])
        return q3 - q1
    return spread(n2) >= NORMALS_FOLLOW * spread(offsets)


def _centre_from_normals(xy: np.ndarray, n2: np.ndarray) -> np.ndarray | None:
    """(2,) the point nearest in least squares to the lines through ``xy``
    (m, 2) along ``n2`` (m, 2), the normals seen along the axis: every normal
    of a cylinder passes through its axis, and so does every normal of a
    relief's top concentric with it.  Lines farther from it than
    :data:`CIRCLE_REFIT` times their median distance (a relief's flanks) are
    left out of the next :data:`CIRCLE_ROUNDS` rounds.  None where the lines
    are parallel (to rounding: :data:`PARALLEL_LINES`) and meet nowhere."""
    n = n2 / np.maximum(np.linalg.norm(n2, axis=1, keepdims=True), 1e-300)
    use = np.ones(len(xy), dtype=bool)
    for _ in range(CIRCLE_ROUNDS + 1):
        M = np.eye(2)[None] - n[use, :, None] * n[use, None, :]     # projections across each line
        A = M.sum(axis=0)
        w = np.linalg.eigvalsh(A)
        if not w[0] > PARALLEL_LINES * w[1]:
            return None
        c = np.linalg.solve(A, np.einsum("mij,mj->i", M, xy[use]))
        off = xy - c
        dist = np.abs(off[:, 0] * n[:, 1] - off[:, 1] * n[:, 0])     # distance of c from each line
        use = dist <= CIRCLE_REFIT * np.median(dist)
    return c


def _cylinder(points: np.ndarray, N: np.ndarray) -> tuple[Unrolled, float] | None:
    """The wrap test's cylinder (:func:`unrolling`): (its Unrolled, the data's
    widest angular gap in degrees) from the points and their sampled normals
    ``N``, the circle refitted without the points far off it; or None."""
    frame = _axis_frame(N)
    circle = None if frame is None else _on_a_circle(points, *frame[2:])
    if circle is None:
        return None
    _, axis, e1, e2 = frame
    xy, P, c2, radius, resid = circle
    for _ in range(CIRCLE_ROUNDS):  # again without the relief: the points off the circle by more than is typical
        c2, radius = _circle(xy[np.abs(resid) <= CIRCLE_REFIT * np.median(np.abs(resid))])
        resid = np.linalg.norm(xy - c2, axis=1) - radius
    centre = c2[0] * e1 + c2[1] * e2
    d = P - centre
    middle, gap = _widest_gap(np.arctan2(d @ e2, d @ e1))
    return Unrolled(axis, centre, radius, e1, middle), gap


def _axis_frame(N: np.ndarray):
    """(the eigenvalues (3,) of the sampled normals' second moment, the axis
    they are all most nearly perpendicular to, e1 the mean normal's direction
    across it, e2 = axis x e1), or None where the normals' mean vanishes or
    lies along that axis, or where they spread along it beyond :data:`AXIS_SPREAD`."""
    mean = N.mean(axis=0)
    if not np.linalg.norm(mean) > 0:
        return None
    mean /= np.linalg.norm(mean)
    w, vecs = np.linalg.eigh(N.T @ N / N.shape[0])
    if w[0] > AXIS_SPREAD:
        return None
    axis = vecs[:, 0]
    e1 = mean - (mean @ axis) * axis
    if not np.linalg.norm(e1) > 0:
        return None
    e1 /= np.linalg.norm(e1)
    return w, axis, e1, np.cross(axis, e1)


def _on_a_circle(points: np.ndarray, e1: np.ndarray, e2: np.ndarray):
    """(xy, the points (at most :data:`FIT_POINTS`, a fixed subset), the
    least-squares circle's centre and radius, the radial residuals) of the
    points seen along the axis (coordinates on ``e1``, ``e2``), or None where
    they do not lie on a circle (radial RMS over :data:`RADIAL_SPREAD` of the radius)."""
    P = np.asarray(points, dtype=np.float64)
    if P.shape[0] > FIT_POINTS:
        P = P[fixed_subset(P.shape[0], FIT_POINTS)]
    xy = np.column_stack([P @ e1, P @ e2])
    c2, radius = _circle(xy)
    resid = np.linalg.norm(xy - c2, axis=1) - radius
    if not radius > 0 or np.sqrt(np.mean(resid ** 2)) > RADIAL_SPREAD * radius:
        return None
    return xy, P, c2, radius, resid


_LAST_SAMPLED_NORMALS = LastResult()


def _sampled_normals(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(m, 3) unit normals of the surface at :data:`AXIS_POINTS` of the points
    (a fixed subset): each the direction of least spread of its
    :data:`AXIS_NEIGHBOURS` nearest in the subset, turned to the side of the
    point's own normal (``normals`` (n, 3)).  Read-only, kept for the next
    call on the same arrays (the wrap test and the coarse stage's, on one scan)."""
    return _LAST_SAMPLED_NORMALS(content_key(points, normals), lambda: read_only(_surface_normals(points, normals)))


def _surface_normals(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    sub = fixed_subset(points.shape[0], AXIS_POINTS)
    P, k = points[sub], min(AXIS_NEIGHBOURS, sub.size)
    if k < 3:
        return normals[sub]
    _, nb = cKDTree(P).query(P, k=k)
    Q = P[nb] - P[nb].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("mki,mkj->mij", Q, Q))
    n = vecs[:, :, 0]  # eigh sorts ascending: the least spread
    return np.where(np.einsum("ij,ij->i", n, normals[sub])[:, None] < 0, -n, n)


def unrolled_copy(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, Unrolled | None]:
    """(points, normals, Unrolled) of the scan on its unrolled copy when it
    wraps round an axis (:func:`unrolling`); else the scan itself and None."""
    roll = unrolling(points, normals)
    if roll is None:
        return np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64), None
    return (*roll.working(points, normals), roll)


@dataclass(frozen=True)
class WorkingCopy:
    """The copy every stage measures on: the scan unrolled when it wraps round
    an axis (``unrolled``), then with its z in the unit of x and y when it is a
    depth map (``depth``); both None / identity for most scans."""

    depth: DepthScale = field(default_factory=DepthScale)
    unrolled: Unrolled | None = None

    @property
    def identity(self) -> bool:
        """No depth scaling (the copy may still be unrolled)."""
        return self.depth.identity

    @property
    def factor(self) -> float:
        return self.depth.factor

    def to_working(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) scan coordinates -> the working copy."""
        P = np.asarray(points, dtype=np.float64)
        return self.depth.to_working(P if self.unrolled is None else self.unrolled.to_working(P))

    def from_working(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) working coordinates -> the scan's."""
        P = self.depth.from_working(points)
        return P if self.unrolled is None else self.unrolled.from_working(P)

    def heights(self, working_heights: np.ndarray) -> np.ndarray:
        """Heights measured on the copy, in the scan's units (unrolled heights are radial lengths)."""
        return self.depth.heights(working_heights)

    def heights_to_working(self, heights: np.ndarray) -> np.ndarray:
        return self.depth.heights_to_working(heights)
