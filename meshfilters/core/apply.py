"""Re-application: an extracted relief, flattened (x, y lengths along its old
background, z its height), put onto a new base as an offset along the base's
normal.  Pure functions of arrays.

A flattened relief's x and y become lengths along the new base: on a plane
they are its two in-plane directions; on a cylinder, x runs round the axis
(an arc of length x, angle x / R) and y along it, so a relief taken off one
cylinder and put onto another of the same radius keeps its shape exactly,
and onto a plane it is developed.  The height goes along the base's outward
normal (an engraved relief's negative heights go inwards).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .topology import boundary_vertices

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
