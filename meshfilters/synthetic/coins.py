"""Synthetic coins: a disc-shaped scan of a coin's face, in mm or in a height map's pixel units.

The coin is built in its own plane ``(u, v)`` (mm, centred on its axis): a
jittered-grid sample of the disc, the field ``w = bowl * (r / R)^2`` (a flat
field when ``bowl = 0``), the face's reliefs (rim, bas-relief portrait, legend,
date; :mod:`coin_design`) offset along the field's normal, and depth noise.
The whole coin is then tilted as a rigid body, and in ``pixel`` units scaled
to a height map's pixel indices (x, y) and depth counts (z).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.bspline import grid_faces
from ..errors import ParameterError
from . import coin_design
from .backgrounds import height_field
from .coin_design import COIN_RADIUS
from .reliefs import coin_fields
from .sampling import NOISE_MODELS, add_noise, depth_draws, sample_and_triangulate
from .scans import SyntheticScan

UNITS = ("mm", "pixel")
SAMPLINGS = ("jittered", "grid")
PIXELS_PER_MM = 30.0  # a height map's lateral sampling: 33 um pixels, as a GelSight / profilometer capture
COUNTS_PER_MM = 1000.0  # its depth counts: 1 count = 1 um, so x, y and z are in different units
_MAX_TILT_DEG = 10.0  # a coin lying on a stage or held in a jig is tilted by at most ~10 deg
_MAX_BOWL = 2.0  # |bowl| (mm): a depth map's integration bowl is at most a few tenths of the coin's radius
_PIXEL_MARGIN = 0.5  # mm added before scaling: the tilted outline moves < 0.3 mm, so pixel indices stay >= 0
_MAX_SIDE = 1.0  # mm a height map's disc may reach past the face onto the coin's side (a cut a little wide)
_PIXEL_MARGIN_SIDE = _PIXEL_MARGIN + _MAX_SIDE  # with the side, pixel indices stay >= 0 too


def _check_coin(n_vertices, noise, units, tilt_deg, bowl, noise_model, pixels_per_mm, counts_per_mm, design, side):
    if not isinstance(design, coin_design.CoinDesign):
        raise ParameterError(f"design must be a coin_design.CoinDesign; got {type(design).__name__}")
    bad = [k for k, v in vars(design).items() if not (isinstance(v, (int, float)) and v > 0)]
    if bad or design.rim_width >= COIN_RADIUS / 2:
        raise ParameterError(f"design: every size and height must be > 0 and the rim narrower than "
                             f"{COIN_RADIUS / 2:g} mm; got {design}")
    if units not in UNITS:
        raise ParameterError(f"units must be one of {UNITS}; got {units!r}")
    if not 0.0 <= tilt_deg <= _MAX_TILT_DEG:
        raise ParameterError(f"tilt_deg must be in [0, {_MAX_TILT_DEG:g}]; got {tilt_deg!r}")
    if not abs(bowl) <= _MAX_BOWL:
        raise ParameterError(f"bowl must be in [-{_MAX_BOWL:g}, {_MAX_BOWL:g}] mm; got {bowl!r}")
    if not noise >= 0:
        raise ParameterError("noise must be >= 0")
    if noise_model not in NOISE_MODELS:
        raise ParameterError(f"noise_model must be one of {NOISE_MODELS}; got {noise_model!r}")
    if not (pixels_per_mm > 0 and counts_per_mm > 0):
        raise ParameterError("pixels_per_mm and counts_per_mm must be > 0")
    if side is not None and not _side_ok(side):
        raise ParameterError(f"side must be None or (width, fall) mm with 0 < width <= {_MAX_SIDE:g} and fall >= 0; "
                             f"got {side!r}")


def _side_ok(side) -> bool:
    """Whether ``side`` is a (width, fall) pair of numbers in range."""
    try:
        width, fall = (float(x) for x in side)
    except (TypeError, ValueError):
        return False
    return 0.0 < width <= _MAX_SIDE and fall >= 0.0


def _outline(side):
    """The scan's outline radius (mm): the face's, or past it onto the side."""
    return COIN_RADIUS + (0.0 if side is None else float(side[0]))


def _pixel_margin(side):
    """The margin (mm) the pixel coordinates' origin keeps round the outline."""
    return _PIXEL_MARGIN if side is None else _PIXEL_MARGIN_SIDE


def _with_side(rel, st, side):
    """The relief's fields with the coin's side beyond the face (``side`` =
    (width, fall) mm): the rim's height falling by ``fall ((r - R) / width)^2``
    past the face's edge R, away from the viewer whatever the relief's sign.
    Labelled as the rim is: neither field nor the face's design."""
    if side is None:
        return rel
    past = np.clip((np.hypot(st[:, 0], st[:, 1]) - COIN_RADIUS) / float(side[0]), 0.0, None)
    return dict(rel, height=rel["height"] - float(side[1]) * past * past)


def _sample_disc(n_vertices, rng, radius=COIN_RADIUS):
    """``(st, faces)``: the jittered grid of the coin's square, cut to the disc
    of ``radius`` (vertices and whole faces), ``n_vertices`` on the face."""
    n_square = max(int(n_vertices), 16) * 4.0 / math.pi * (radius / COIN_RADIUS) ** 2
    st, faces, _, _ = sample_and_triangulate((-radius, radius) * 2, int(round(n_square)), rng)
    faces = faces[(np.hypot(st[:, 0], st[:, 1]) <= radius)[faces].all(axis=1)]
    used = np.zeros(len(st), dtype=bool)
    used[faces.ravel()] = True
    return st[used], (np.cumsum(used) - 1)[faces].astype(np.int32)


def _tilt(tilt_deg, azimuth):
    """Rotation by ``tilt_deg`` about the horizontal axis at ``azimuth`` (radians), Rodrigues' formula."""
    k = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    a = math.radians(tilt_deg)
    return np.eye(3) + math.sin(a) * kx + (1.0 - math.cos(a)) * (kx @ kx)


def _field(st, bowl, rotation):
    """Points and outward unit normals of the tilted field ``w = bowl (r / R)^2``."""
    c = bowl / (COIN_RADIUS * COIN_RADIUS)

    def bowl_height(s, t):
        return c * (s * s + t * t), 2.0 * c * s, 2.0 * c * t

    points, normals = height_field(st[:, 0], st[:, 1], bowl_height)
    return points @ rotation.T, normals @ rotation.T


def _to_pixels(vertices, bp, bn, height, st, pixels_per_mm, counts_per_mm, margin=_PIXEL_MARGIN):
    """The scan in a height map's units: x, y in pixels (>= 0), z in depth counts; truth to match.

    The offset ``height * bn`` (mm) scales to ``S (height * bn)``; the truth
    normal is the unit normal of the scaled field, ``S^-1 bn`` normalised, and
    the truth height is the offset's component along it (what
    ``(vertex - background_point) . background_normal`` measures).
    """
    scale = np.array([pixels_per_mm, pixels_per_mm, counts_per_mm])
    shift = np.array([COIN_RADIUS + margin, COIN_RADIUS + margin, 0.0])
    bn_px = bn / scale
    bn_px /= np.linalg.norm(bn_px, axis=1)[:, None]
    h_px = np.einsum("ij,ij->i", (height[:, None] * bn) * scale, bn_px)
    return (vertices + shift) * scale, (bp + shift) * scale, bn_px, h_px, st * pixels_per_mm


def _coin_meta(args, rel, n, n_faces, azimuth):
    """The JSON-able construction record of a coin."""
    share = {f"{name}_vertex_share": float((rel["part"] == k).mean()) for k, name in
             ((1, "rim"), (2, "portrait"), (3, "lettering"))}
    meta = dict(kind="coin", background="coin_field", relief="coin", engraved=bool(args["engraved"]),
                sampling=args["sampling"],
                noise=float(args["noise"]), noise_model=args["noise_model"], seed=int(args["seed"]),
                n_vertices=int(n), n_vertices_requested=int(args["n_vertices"]), n_faces=int(n_faces),
                units=args["units"], tilt_deg=float(args["tilt_deg"]), tilt_azimuth_deg=math.degrees(azimuth),
                bowl_mm=float(args["bowl"]), relief_vertex_share=float(rel["label"].mean()),
                mean_spacing_mm=math.sqrt(math.pi * _outline(args["side"]) ** 2 / n), **share)
    if args["side"] is not None:
        meta.update(side_width_mm=float(args["side"][0]), side_fall_mm=float(args["side"][1]))
    if args["units"] == "pixel":
        meta.update(pixels_per_mm=float(args["pixels_per_mm"]), counts_per_mm=float(args["counts_per_mm"]))
    meta.update(coin_design.coin_meta(args["design"]))
    return meta


def _pixel_grid(n_vertices, radius=COIN_RADIUS):
    """``(ij (m, 2) int, faces (f, 3) int32, pixels per mm)``: the pixel centres of a
    height map of the disc of ``radius`` with about ``n_vertices`` on the face,
    two triangles a cell wherever all three corners lie on the disc."""
    ppm = math.sqrt(max(int(n_vertices), 16) / (math.pi * COIN_RADIUS ** 2))
    k = int(math.ceil(radius * ppm)) + 1
    i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
    inside = np.hypot(i, j) <= radius * ppm
    index = np.where(inside.ravel(), np.cumsum(inside.ravel()) - 1, -1)
    faces = index[grid_faces(*i.shape)]  # the square's two triangles a cell, then those on the disc
    faces = faces[(faces >= 0).all(axis=1)]
    used = np.zeros(int(inside.sum()), dtype=bool)
    used[faces.ravel()] = True  # a pixel on the rim with no whole triangle is no vertex
    ij = np.column_stack([i[inside], j[inside]])[used]
    return ij, (np.cumsum(used) - 1)[faces].astype(np.int32), ppm


def _height_map(ij, ppm, noise, units, tilt_deg, bowl, rng_noise, rng_tilt, counts_per_mm, design, engraved,
                side=None, noise_model="normal"):
    """A height map's coin on the pixel grid ``ij``: every vertex at its pixel,
    the tilt and the bowl as depth (the coin seen along z), the relief and the
    noise along z (shared between neighbours for ``correlated`` noise), and in
    ``pixel`` units z rounded to whole depth counts.
    Returns (vertices, truth, the relief's fields, the tilt's azimuth)."""
    st = ij / ppm
    azimuth = float(rng_tilt.uniform(0.0, 2.0 * math.pi))
    slope = math.tan(math.radians(tilt_deg)) * np.array([math.cos(azimuth), math.sin(azimuth)])
    c = bowl / (COIN_RADIUS * COIN_RADIUS)
    w = st @ slope + c * (st ** 2).sum(axis=1)
    grad = slope + 2.0 * c * st
    rel = _with_side(coin_fields(st, engraved=engraved, design=design), st, side)
    z = w + rel["height"] + (noise * depth_draws(st, noise_model, rng_noise) if noise > 0 else 0.0)
    scale = np.array([ppm, ppm, counts_per_mm]) if units == "pixel" else np.ones(3)
    origin = math.ceil((COIN_RADIUS + _pixel_margin(side)) * ppm) / ppm  # whole pixels: x and y are pixel indices
    shift = np.array([origin, origin, 0.0]) if units == "pixel" else 0.0
    vertices = (np.column_stack([st, z]) + shift) * scale
    if units == "pixel":
        vertices = np.round(vertices)  # x and y by a rounding error of the scaling only
    bp = (np.column_stack([st, w]) + shift) * scale
    bn = np.column_stack([-grad, np.ones(len(st))]) / scale  # the field's normal, in the scan's units
    bn /= np.linalg.norm(bn, axis=1)[:, None]
    truth = {"label": rel["label"].astype(np.int8), "height": rel["height"] * scale[2] * bn[:, 2],
             "background_point": bp, "background_normal": bn, "st": st * scale[0], "hidden": rel["hidden"],
             "outer": rel["outer"], "ignore": rel["outer"].copy()}
    return vertices, truth, rel, azimuth


def make_coin(n_vertices=150_000, noise=0.01, seed=0, units="mm", tilt_deg=5.0, bowl=0.0, engraved=False,
              noise_model="normal", pixels_per_mm=PIXELS_PER_MM, counts_per_mm=COUNTS_PER_MM,
              design=None, sampling="jittered", side=None) -> SyntheticScan:
    """Build a synthetic scan of a coin's face with exact truth.

    A 25 mm disc with no data outside the coin: a rim 0.9 mm wide rising
    0.25 mm (0.3 mm smoothstep), a bas-relief bust (~35 % of the face, top
    0.07-0.18 mm, height ``0.18 (1 - exp(-d / 0.6)) top``: no plateau, slope
    ~0.3 at its foot), the legend "BROAD ROAD BOARD" along the rim and the date
    "1987" below the bust (1.6 mm glyphs, 0.25 mm strokes, 0.1 mm high, 0.06 mm
    smoothstep; 19 counters).  Relief is ~52 % of the face.

    Parameters
    ----------
    n_vertices : int
        Approximate number of vertices on the disc (within ~2 %).
    noise : float
        Standard deviation (mm) of the scanner noise, along the field normal by default.
    seed : int
        Seed for the sampling jitter, the noise and the tilt's direction.
    units : str
        ``mm``, or ``pixel``: x and y in pixel indices of a height map
        (``pixels_per_mm``), z in depth counts (``counts_per_mm``), every
        truth array in the same units (see :func:`_to_pixels`).
    tilt_deg : float
        Tilt of the coin (0-10 deg) about a horizontal axis whose direction the seed picks.
    bowl : float
        Rise (mm) of the field's border above its centre, as a depth map's
        integration bowl: ``w = bowl (r / 12.5)^2``; negative domes it; 0 flat.
    engraved : bool
        Cut everything (rim included) into the face: heights negated.
    noise_model : str
        ``normal`` (default), ``isotropic`` or ``correlated``, as in
        :func:`make_scan` (on a ``grid`` coin all depth noise: ``isotropic``
        as ``normal``).
    design : CoinDesign, optional
        The parts' sizes and heights (:class:`coin_design.CoinDesign`; the
        numbers above are the default's); :func:`coin_design.random_design`
        draws one.
    sampling : str
        ``jittered`` (the default: a jittered grid, the coin tilted as a rigid
        body) or ``grid``: a height map as a depth camera or profilometer
        gives it, every vertex on its pixel of a regular grid (about
        ``n_vertices`` of them, which sets the pixel; ``pixels_per_mm`` is
        then unused), two triangles a cell, the tilt and the bowl in the
        depth, relief and noise along z, and in
        ``pixel`` units z rounded to whole counts.  Its truth heights are
        along the field's normal, as the jittered coin's.
    side : (width, fall), optional
        The scan reaches ``width`` mm (at most 1) past the face onto the
        coin's side, which falls ``fall`` mm below the rim's top at the outline
        (quadratically: ``fall ((r - 12.5) / width)^2``), as a height map cut a
        little wide of the face gives it; labelled as the rim.  ``n_vertices``
        is then the face's count (the side adds its own at the same spacing).

    Returns
    -------
    SyntheticScan
        The truth has :func:`make_scan`'s keys: ``label`` (rim, portrait,
        legend, date), ``height``, ``background_point``, ``background_normal``
        (of the tilted field), ``st`` (coin-plane coordinates centred on its
        axis), ``hidden`` (the glyphs' counters; the field inside the rim is
        background, not hidden), ``outer`` and ``ignore`` (= ``outer``).
        ``meta`` records the design, the tilt and each part's vertex share.
    """
    design = coin_design.DEFAULT_DESIGN if design is None else design
    args = dict(locals())
    _check_coin(n_vertices, noise, units, tilt_deg, bowl, noise_model, pixels_per_mm, counts_per_mm, design, side)
    if sampling not in SAMPLINGS:
        raise ParameterError(f"sampling must be one of {SAMPLINGS}; got {sampling!r}")
    rng_grid, rng_noise, rng_tilt = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    if sampling == "grid":
        ij, faces, ppm = _pixel_grid(n_vertices, _outline(side))
        vertices, truth, rel, azimuth = _height_map(ij, ppm, noise, units, tilt_deg, bowl, rng_noise, rng_tilt,
                                                    counts_per_mm, design, engraved, side, noise_model)
        args["pixels_per_mm"] = ppm
        return SyntheticScan(vertices=vertices, faces=faces, truth=truth,
                             meta=_coin_meta(args, rel, len(ij), len(faces), azimuth))
    st, faces = _sample_disc(n_vertices, rng_grid, _outline(side))
    azimuth = float(rng_tilt.uniform(0.0, 2.0 * math.pi))
    bp, bn = _field(st, bowl, _tilt(tilt_deg, azimuth))
    rel = _with_side(coin_fields(st, engraved=engraved, design=design), st, side)
    height = rel["height"]
    vertices = add_noise(bp + height[:, None] * bn, bn, noise, noise_model, rng_noise)
    if units == "pixel":
        vertices, bp, bn, height, st = _to_pixels(vertices, bp, bn, height, st, pixels_per_mm, counts_per_mm,
                                                  _pixel_margin(side))
    truth = {"label": rel["label"].astype(np.int8), "height": height, "background_point": bp,
             "background_normal": bn, "st": st, "hidden": rel["hidden"], "outer": rel["outer"],
             "ignore": rel["outer"].copy()}
    return SyntheticScan(vertices=vertices, faces=faces, truth=truth,
                         meta=_coin_meta(args, rel, len(st), len(faces), azimuth))
