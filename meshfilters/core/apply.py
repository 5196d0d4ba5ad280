"""Re-application: an extracted relief, flattened (x, y lengths along its old
background, z its height), put onto a new base as an offset along the base's
normal.  Pure functions of arrays.

A flattened relief's x and y become lengths along the new base: on a plane
they are its two in-plane directions; on a cylinder, x runs round the axis
(an arc of length x, angle x / R) and y along it, so a relief taken off one
cylinder and put onto another of the same radius keeps its shape exactly,
and onto a plane it is developed.  Onto a triangle mesh with a (u, v)
parametrisation (:class:`UVBase`), x and y become texture coordinates at a
scale of mesh units per (u, v) unit, and the height goes along the mesh's
interpolated vertex normal.  The height goes along the base's outward normal
(an engraved relief's negative heights go inwards).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ParameterError
from .topology import boundary_vertices, face_cross

BASES = ("plane", "cylinder")


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n == 0.0:
        raise ParameterError(f"{name} must be a non-zero 3-vector, got {v.tolist()}")
    return v / n


@dataclass(frozen=True)
class Base:
    """Where a flattened relief goes.

    kind : 'plane' or 'cylinder';  origin : (3,) where the flattened origin
    lands (on a cylinder: a point on its surface);  x_dir : (3,) the direction
    of +x there (on a cylinder: tangent, round the axis);  y_dir : (3,) of +y
    (on a cylinder: the axis);  radius : the cylinder's radius.  The outward
    normal is x_dir x y_dir (on a cylinder it points away from the axis)."""

    kind: str
    origin: np.ndarray
    x_dir: np.ndarray
    y_dir: np.ndarray
    radius: float = 0.0

    def __post_init__(self):
        if self.kind not in BASES:
            raise ParameterError(f"base must be one of {BASES}, got {self.kind!r}")
        x, y = _unit(self.x_dir, "x_dir"), _unit(self.y_dir, "y_dir")
        if abs(float(x @ y)) > 1e-6:
            raise ParameterError(f"x_dir and y_dir must be perpendicular (their cosine is {float(x @ y):.3g})")
        if self.kind == "cylinder" and not (np.isfinite(self.radius) and self.radius > 0):
            raise ParameterError(f"a cylinder base needs radius > 0, got {self.radius!r}")
        object.__setattr__(self, "origin", np.asarray(self.origin, dtype=np.float64).reshape(3))
        object.__setattr__(self, "x_dir", x)
        object.__setattr__(self, "y_dir", y)

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.x_dir, self.y_dir)


def apply_relief(flat: np.ndarray, base: Base) -> np.ndarray:
    """The flattened vertices ``flat`` (n, 3: x, y, height) put onto ``base``.
    Returns (n, 3) positions."""
    flat = np.asarray(flat, dtype=np.float64)
    x, y, h = flat[:, 0], flat[:, 1], flat[:, 2]
    n = base.normal
    if base.kind == "plane":
        return base.origin + np.outer(x, base.x_dir) + np.outer(y, base.y_dir) + np.outer(h, n)
    R = base.radius
    centre = base.origin - R * n  # the axis passes here, along y_dir
    theta = x / R
    radial = np.outer(np.cos(theta), n) + np.outer(np.sin(theta), base.x_dir)
    return centre + np.outer(y, base.y_dir) + (R + h)[:, None] * radial


#: Triangles tried per point when locating it in the (u, v) chart: the
#: nearest by centroid.  Enough for any chart that is not wildly anisotropic;
#: a point no candidate contains is counted outside.
UV_CANDIDATES = 12
#: Barycentric slack, as a share of the triangle: a point on an edge between
#: two triangles belongs to both, not to neither.
UV_SLACK = 1e-9


@dataclass(frozen=True)
class UVBase:
    """A triangle mesh with a (u, v) parametrisation as a base.

    points : (n, 3);  faces : (f, 3);  corner_uv : (f, 3, 2) the (u, v) of
    each face's corners (wedge texture coordinates; vertex ones repeated);
    normals : (n, 3) unit vertex normals, pointing out;  scale : mesh units
    per (u, v) unit (0 = :func:`uv_scale`, the chart's mean);  uv_origin :
    (2,) where the flattened origin lands in (u, v) (None = the relief's
    footprint centred on the chart)."""

    points: np.ndarray
    faces: np.ndarray
    corner_uv: np.ndarray
    normals: np.ndarray
    scale: float = 0.0
    uv_origin: np.ndarray | None = None

    def __post_init__(self):
        f = np.asarray(self.faces).shape[0]
        if f == 0 or np.asarray(self.corner_uv).shape != (f, 3, 2):
            raise ParameterError(f"a mesh base needs triangles with (u, v) at their corners: {f} faces, "
                                 f"corner (u, v) of shape {np.asarray(self.corner_uv).shape}")
        if not np.all(np.isfinite(self.corner_uv)):
            raise ParameterError("the mesh base's (u, v) coordinates are not all finite")
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise ParameterError(f"uv scale must be >= 0 (0 = automatic), got {self.scale!r}")


def uv_scale(points: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray) -> float:
    """Mesh units per (u, v) unit over the chart: sqrt(3-D area / (u, v)
    area), so a relief keeps its size on average wherever the chart is not
    too stretched.  ParameterError for a chart of zero area."""
    area3 = 0.5 * np.linalg.norm(face_cross(points, faces), axis=1).sum()
    d1, d2 = corner_uv[:, 1] - corner_uv[:, 0], corner_uv[:, 2] - corner_uv[:, 0]
    area2 = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).sum()
    if not area2 > 0:
        raise ParameterError("the mesh base's (u, v) chart has zero area: parametrise the mesh first")
    return float(np.sqrt(area3 / area2))


def _locate(corner_uv: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangle of the chart holding each query (m, 2): (face (m,),
    barycentrics (m, 3), found (m,) bool)."""
    k = min(UV_CANDIDATES, corner_uv.shape[0])
    _, cand = cKDTree(corner_uv.mean(axis=1)).query(q, k=k)
    cand = cand.reshape(len(q), k)
    T = corner_uv[cand]  # (m, k, 3, 2)
    a, b, c = T[:, :, 0], T[:, :, 1], T[:, :, 2]
    e1, e2, r = b - a, c - a, q[:, None, :] - a
    det = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    safe = np.where(np.abs(det) > 0, det, np.inf)
    l1 = (r[..., 0] * e2[..., 1] - r[..., 1] * e2[..., 0]) / safe
    l2 = (e1[..., 0] * r[..., 1] - e1[..., 1] * r[..., 0]) / safe
    lam = np.stack([1.0 - l1 - l2, l1, l2], axis=-1)  # (m, k, 3)
    score = np.where(np.abs(det) > 0, lam.min(axis=-1), -np.inf)  # a zero-area (u, v) face holds nothing
    best = np.argmax(score, axis=1)
    rows = np.arange(len(q))
    return cand[rows, best], lam[rows, best], score[rows, best] >= -UV_SLACK


def chart_orientation(points: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, normals: np.ndarray) -> float:
    """+1 if the chart's (u, v) turn as the surface does seen from outside
    (along ``normals``), -1 if the chart is mirrored: the sign of the (u, v)
    areas summed, each face's taken against its own winding's agreement with
    its vertices' normals."""
    agree = np.sign(np.einsum("ij,ij->i", face_cross(points, faces), normals[faces].sum(axis=1)))
    d1, d2 = corner_uv[:, 1] - corner_uv[:, 0], corner_uv[:, 2] - corner_uv[:, 0]
    area = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return 1.0 if float(np.sum(area * agree)) >= 0 else -1.0


def apply_onto_mesh(flat: np.ndarray, base: UVBase) -> np.ndarray:
    """The flattened vertices ``flat`` (n, 3: x, y, height) put onto a mesh
    ``base``: (x, y) / scale + uv_origin located in the chart, the point
    there plus the height along the interpolated normal.  On a mirrored chart
    (:func:`chart_orientation`) y runs along -v, so the relief reads as it did
    on its scan, seen from outside.  Returns (n, 3); ParameterError naming how
    many fall outside the chart."""
    flat = np.asarray(flat, dtype=np.float64)
    cuv = np.asarray(base.corner_uv, dtype=np.float64)
    if chart_orientation(base.points, np.asarray(base.faces), cuv, base.normals) < 0:
        flat = flat * np.array([1.0, -1.0, 1.0])
    scale = base.scale or uv_scale(base.points, base.faces, cuv)
    if base.uv_origin is None:
        lo, hi = cuv.reshape(-1, 2).min(axis=0), cuv.reshape(-1, 2).max(axis=0)
        mid = 0.5 * (flat[:, :2].min(axis=0) + flat[:, :2].max(axis=0))
        origin = 0.5 * (lo + hi) - mid / scale
    else:
        origin = np.asarray(base.uv_origin, dtype=np.float64).reshape(2)
    face, lam, found = _locate(cuv, origin + flat[:, :2] / scale)
    if not found.all():
        raise ParameterError(f"{int((~found).sum())} of {len(flat)} relief vertices fall outside the base's (u, v) "
                             f"chart at {scale:.4g} mesh units per (u, v) unit; give a larger uv scale (mesh units per (u, v) unit) or another origin")
    corners = np.asarray(base.faces)[face]  # (n, 3)
    pos = np.einsum("nc,nck->nk", lam, base.points[corners])
    nrm = np.einsum("nc,nck->nk", lam, base.normals[corners])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    return pos + flat[:, 2:3] * nrm


def seat_border(flat: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``flat`` with the heights of the mesh's border vertices set to 0, so the
    re-applied relief meets its base along its border."""
    out = np.array(flat, dtype=np.float64, copy=True)
    out[boundary_vertices(np.asarray(faces), out.shape[0]), 2] = 0.0
    return out


def height_map_mesh(image: np.ndarray, pixel: float, origin: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A height map (rows, cols; NaN = no data; row 0 on top, y up) as a
    flattened mesh: a vertex at each pixel centre with data, two triangles per
    square of four such pixels.  Returns (vertices (m, 3), faces (g, 3))."""
    img = np.asarray(image, dtype=np.float64)
    rows, cols = img.shape
    ok = np.isfinite(img)
    idx = np.full(img.shape, -1, dtype=np.int64)
    idx[ok] = np.arange(int(ok.sum()))
    r, c = np.nonzero(ok)
    V = np.column_stack([origin[0] + (c + 0.5) * pixel, origin[1] + (rows - r - 0.5) * pixel, img[ok]])
    a, b, d, e = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]  # top-left, top-right, bottom-left, -right
    quad = (a >= 0) & (b >= 0) & (d >= 0) & (e >= 0)
    # counter-clockwise seen from +z (y up): bottom-left, bottom-right, top-right and bottom-left, top-right, top-left
    F = np.concatenate([np.column_stack([d[quad], e[quad], b[quad]]), np.column_stack([d[quad], b[quad], a[quad]])])
    return V, F
