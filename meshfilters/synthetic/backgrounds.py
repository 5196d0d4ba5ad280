"""Background surfaces of the synthetic scans: parameter domains, exact points and outward normals."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError

BACKGROUNDS = ("plane", "cylinder", "dome", "turned_up", "bottle")

# ----------------------------------------------------------------------------
# background scenes (mm / degrees); each patch is centred at (s, t) = (0, 0)
# ----------------------------------------------------------------------------
_PLANE_SIZE = (100.0, 80.0)
_PLANE_TILT_X_DEG = 4.0  # tilted so that the plane is not axis aligned
_PLANE_TILT_Y_DEG = -3.0

_CYL_RADIUS = 50.0  # the paper's cylinder
_CYL_LENGTH = 120.0
_CYL_SPAN_DEG = 100.0

_BOTTLE_RADIUS = 30.0  # a wine bottle's body
_BOTTLE_LENGTH = 80.0
_BOTTLE_SPAN_DEG = 280.0  # a scan from most sides: 30 degrees of field either side of a 220 degree label

_DOME_SIZE = (100.0, 100.0)
_DOME_RX = 150.0  # radius of curvature at the apex in the x-z plane
_DOME_RY = 250.0  # radius of curvature at the apex in the y-z plane

_TURNED_SIZE = (100.0, 90.0)
_TURNED_RISE = 6.0  # rise of each rim (mm); corners rise 2x
_TURNED_WIDTH = 15.0  # width of the rising band at each edge (mm)
_MAX_RIM_RISE = 20.0  # a lid's or tray's rim, not a wall (mm)
_MAX_RIM_WIDTH = 40.0  # leaves a flat centre of at least 20 x 10 mm


def check_background(background):
    """Raise ValueError unless ``background`` is one of :data:`BACKGROUNDS`."""
    if background not in BACKGROUNDS:
        raise ParameterError(f"unknown background {background!r}; expected one of {BACKGROUNDS}")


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
    check_background(background)
    if background == "plane":
        w, h = _PLANE_SIZE
    elif background == "cylinder":
        w, h = _CYL_RADIUS * math.radians(_CYL_SPAN_DEG), _CYL_LENGTH
    elif background == "bottle":
        w, h = _BOTTLE_RADIUS * math.radians(_BOTTLE_SPAN_DEG), _BOTTLE_LENGTH
    elif background == "dome":
        w, h = _DOME_SIZE
    else:
        w, h = _TURNED_SIZE
    return (-w / 2.0, w / 2.0, -h / 2.0, h / 2.0)


def check_rim(background, rim):
    """The tray's rims ``(rise, width)`` in mm (the defaults for None), or a
    ParameterError: rims are the ``turned_up`` background's only."""
    if rim is None:
        return (_TURNED_RISE, _TURNED_WIDTH)
    if background != "turned_up":
        raise ParameterError(f"rim applies to the 'turned_up' background only; got background {background!r}")
    try:
        rise, width = (float(x) for x in rim)
    except (TypeError, ValueError):
        raise ParameterError(f"rim must be (rise, width) in mm; got {rim!r}") from None
    if not (0.0 < rise <= _MAX_RIM_RISE and 0.0 < width <= _MAX_RIM_WIDTH):
        raise ParameterError(f"rim must have a rise in (0, {_MAX_RIM_RISE:g}] mm and a width in "
                             f"(0, {_MAX_RIM_WIDTH:g}] mm; got {rim!r}")
    return (rise, width)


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


def _plane(s, t):
    m = len(s)
    rot = _plane_rotation()
    local = np.zeros((m, 3))
    local[:, 0] = s
    local[:, 1] = t
    points = local @ rot.T
    normals = np.broadcast_to(rot[:, 2], (m, 3)).copy()
    return points, normals


def _cylinder(s, t, radius=_CYL_RADIUS):
    theta = s / radius
    normals = np.empty((len(s), 3))
    normals[:, 0] = np.sin(theta)
    normals[:, 1] = 0.0
    normals[:, 2] = np.cos(theta)
    points = radius * normals
    points[:, 1] = t
    return points, normals


def _dome_height(s, t):
    """``z(s, t)`` of the dome and its partial derivatives."""
    z = -(s * s / (2.0 * _DOME_RX) + t * t / (2.0 * _DOME_RY))
    return z, -s / _DOME_RX, -t / _DOME_RY


def _turned_up_height(rise, width):
    """``z(s, t)`` of the turned-up lid whose rims rise ``rise`` over the
    last ``width`` mm, and its partial derivatives."""
    w, h = _TURNED_SIZE

    def height(s, t):
        rx, dx = _rim(s, w / 2.0, width)
        ry, dy = _rim(t, h / 2.0, width)
        return rise * (rx + ry), rise * dx, rise * dy
    return height


def height_field(s, t, height):
    """Points and upward unit normals of the graph ``z = f(s, t)``; ``height`` returns ``(f, f_s, f_t)``."""
    z, fx, fy = height(s, t)
    m = len(s)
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


def background_surface(background, st, rim=None):
    """Evaluate a background surface and its outward unit normal.

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`.
    st : array_like, shape (m, 2)
        Surface coordinates in mm (see :class:`SyntheticScan`).
    rim : (float, float), optional
        ``turned_up`` only: its rims' rise and width in mm (default 6, 15).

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
    * ``bottle``: the same with radius 30, 80 long, 280 deg round the axis:
      it wraps round (no plane sees all of it).
    * ``dome``: elliptic paraboloid ``z = -(x^2 / (2*150) + y^2 / (2*250))``.
    * ``turned_up``: ``z = 6 * (r(x) + r(y))`` with the C2 rim
      ``r(u) = max(0, (|u| - (L - 15)) / 15)^3`` (L the half size); ``rim``
      sets the 6 and the 15.
    """
    check_background(background)
    rise, width = check_rim(background, rim)
    st = np.asarray(st, dtype=np.float64)
    s, t = st[:, 0], st[:, 1]
    if background == "plane":
        return _plane(s, t)
    if background == "cylinder":
        return _cylinder(s, t)
    if background == "bottle":
        return _cylinder(s, t, _BOTTLE_RADIUS)
    return height_field(s, t, _dome_height if background == "dome" else _turned_up_height(rise, width))


def background_meta(background, rim=None):
    """JSON-able description of a background scene (domain, sizes, curvature; ``rim`` as
    :func:`background_surface` takes it)."""
    s0, s1, t0, t1 = background_domain(background)
    meta = {"s_min": s0, "s_max": s1, "t_min": t0, "t_max": t1, "patch_width_mm": s1 - s0, "patch_height_mm": t1 - t0}
    if background == "plane":
        meta.update(plane_tilt_x_deg=_PLANE_TILT_X_DEG, plane_tilt_y_deg=_PLANE_TILT_Y_DEG)
    elif background == "cylinder":
        meta.update(cylinder_radius=_CYL_RADIUS, cylinder_length=_CYL_LENGTH, cylinder_span_deg=_CYL_SPAN_DEG,
                    cylinder_axis="y", cylinder_facing="+z")
    elif background == "bottle":
        meta.update(cylinder_radius=_BOTTLE_RADIUS, cylinder_length=_BOTTLE_LENGTH,
                    cylinder_span_deg=_BOTTLE_SPAN_DEG, cylinder_axis="y", cylinder_facing="+z")
    elif background == "dome":
        meta.update(dome_kind="elliptic_paraboloid", dome_radius_x=_DOME_RX, dome_radius_y=_DOME_RY)
    else:
        rise, width = check_rim(background, rim)
        meta.update(turned_up_rise=rise, turned_up_width=width)
    return meta
