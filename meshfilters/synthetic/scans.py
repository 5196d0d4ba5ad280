"""Assembly of a synthetic scan: sampling, background, relief, noise, truth and meta."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from ..core.topology import vertex_normals
from ..errors import ParameterError

from .backgrounds import background_domain, background_meta, background_surface, check_background, check_rim
from .flanks import check_flank, flank_width
from .reliefs import check_relief, relief_fields, relief_meta
from .sampling import NOISE_MODELS, add_noise, sample_and_triangulate
from .shapes import relief_bbox

_IGNORE_RADIUS_FRACTION = 0.175  # ignore polygon radius / the patch's smaller side: ~35% across
_STAR_CORNERS = (7, 10)  # the ignore polygon has 7-9 corners (integers' upper end excluded)
_STAR_ANGLE_JITTER = 0.3  # corner angles jittered by +-0.3 of the even angular spacing
_STAR_RADIUS_RANGE = (0.7, 1.3)  # corner radii, relative: irregular, yet still star-shaped
_POLYGON_DECIMALS = 6  # the polygon in the meta JSON, rounded to 1e-6 mm
_MIN_RING = 1.0  # thinnest background ring (mm) ``coverage`` leaves around the footprint's box: 8 spacings at 150k


@dataclass(frozen=True)
class SyntheticScan:
    """A synthetic scan and its exact truth.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3), float64
        Vertex positions in mm, with scanner noise added.
    faces : ndarray, shape (f, 3), int32
        Triangles, consistently oriented so that face normals point out of
        the surface (along the background's outward normal, the side the
        relief is raised towards).
    truth : dict of ndarray
        Per-vertex exact truth (computed from the noiseless construction):

        ``label`` (n,) int8
            1 inside the relief footprint (true height nonzero, including
            the boundary step), else 0.
        ``height`` (n,) float64
            Signed height above the background along its outward normal
            (negative on the relief when engraved); exactly 0 on background.
        ``background_point`` (n, 3) float64
            Noiseless foot point on the background surface.
        ``background_normal`` (n, 3) float64
            Outward unit normal of the background at the foot point.
        ``st`` (n, 2) float64
            Surface coordinates in mm (cylinder: ``s = R * theta``, ``t = y``;
            other backgrounds: the construction's ``x, y``).
        ``hidden`` (n,) bool
            Background vertices an outer contour of the relief would miss:
            internal holes, and pockets behind narrow mouths including the
            mouth channel.  See :func:`relief_fields` for the definition.
        ``outer`` (n,) bool
            Inside the relief's outer contour: ``label | hidden``.
        ``ignore`` (n,) bool
            :func:`make_background_test`: the irregular ignore polygon;
            :func:`make_scan`: equal to ``outer``.
    meta : dict
        JSON-able scalars/strings describing the construction.
    """

    vertices: np.ndarray
    faces: np.ndarray
    truth: dict
    meta: dict


def _check_arguments(background, relief, noise, noise_model, flank="smoothstep", rim=None, relief_height=1.0):
    if not relief_height > 0:
        raise ParameterError(f"relief_height must be > 0 (mm); got {relief_height!r}")
    check_background(background)
    check_rim(background, rim)
    check_relief(relief)
    check_flank(flank)
    if noise < 0:
        raise ParameterError("noise must be >= 0")
    if noise_model not in NOISE_MODELS:
        raise ParameterError(f"noise_model must be one of {NOISE_MODELS}; got {noise_model!r}")


def _ring_for(relief, coverage):
    """``(box, ring)``: the footprint's box and the margin (mm) around it giving the area share ``coverage``."""
    u0, u1, v0, v1 = relief_bbox(relief)
    w, h = u1 - u0, v1 - v0
    area = relief_meta(relief)["relief_area_mm2"]
    # (w + 2 ring) (h + 2 ring) = area / coverage
    return (u0, u1, v0, v1), (math.sqrt((w - h) ** 2 + 4.0 * area / coverage) - (w + h)) / 4.0


def _scan_domain(background, relief, coverage):
    """The sampled patch: the whole background, or the crop around the relief for ``coverage``."""
    full = background_domain(background)
    if coverage is None:
        return full, None
    if relief == "none":
        raise ParameterError("coverage needs a relief; got relief 'none'")
    if not 0.0 < coverage < 1.0:
        raise ParameterError(f"coverage must be a share in (0, 1); got {coverage!r}")
    (u0, u1, v0, v1), ring = _ring_for(relief, float(coverage))
    widest = min(u0 - full[0], full[1] - u1, v0 - full[2], full[3] - v1)
    if not _MIN_RING <= ring <= widest:
        area = relief_meta(relief)["relief_area_mm2"]
        lo, hi = (area / ((u1 - u0 + 2 * r) * (v1 - v0 + 2 * r)) for r in (widest, _MIN_RING))
        raise ParameterError(f"coverage must be in [{lo:.3f}, {hi:.3f}] for relief {relief!r} on {background!r} "
                             f"(a background ring of at least {_MIN_RING:g} mm); got {coverage!r}")
    return (u0 - ring, u1 + ring, v0 - ring, v1 + ring), ring


def _cut_shares(cut):
    """``(share along u, share along v or None)`` of :func:`make_scan`'s ``cut``, checked."""
    shares = np.atleast_1d(np.asarray(cut, dtype=object)).tolist()
    ok = 1 <= len(shares) <= 2 and all(isinstance(s, (int, float)) and not isinstance(s, bool) for s in shares)
    if not (ok and 0.0 < shares[0] < 1.0 and (len(shares) == 1 or 0.0 < shares[1] <= 1.0)):
        raise ParameterError(f"cut must be a share of the relief's box in (0, 1), or two (the second in (0, 1]); "
                             f"got {cut!r}")
    return float(shares[0]), (float(shares[1]) if len(shares) == 2 else None)


def _cut_domain(domain, relief, shares):
    """``domain`` cut through the relief: it ends at the ``shares`` (of
    :func:`_cut_shares`) of the relief's box along u (and v), so the relief
    runs off the scan's edge there."""
    if shares is None:
        return domain
    if relief == "none":
        raise ParameterError("cut needs a relief; got relief 'none'")
    cu, cv = shares
    u0, u1, v0, v1 = relief_bbox(relief)
    return (domain[0], u0 + cu * (u1 - u0), domain[2], domain[3] if cv is None else v0 + cv * (v1 - v0))


def _relief_at_cut(label, st, domain):
    """Whether the footprint ``label`` reaches the cut edge along u (within a
    vertex spacing of the domain's end): the relief runs off the scan there."""
    s0, s1, t0, t1 = domain
    spacing = math.sqrt((s1 - s0) * (t1 - t0) / max(len(st), 1))
    return bool(np.any(label[st[:, 0] >= s1 - spacing]))


def _truth(rel, bp, bn, st):
    """The per-vertex truth dict of :class:`SyntheticScan` (``ignore`` = ``outer``)."""
    return {
        "label": rel["label"].astype(np.int8),
        "height": rel["height"],
        "background_point": bp,
        "background_normal": bn,
        "st": st,
        "hidden": rel["hidden"],
        "outer": rel["outer"],
        "ignore": rel["outer"].copy(),
    }


def _meta(kind, args, domain, ring, st, faces, grid, label):
    """The JSON-able construction record of :class:`SyntheticScan` (``args``: make_scan's arguments,
    ``cut`` as :func:`_cut_shares` reads it)."""
    n = len(st)
    s0, s1, t0, t1 = domain
    meta = {key: args[key] for key in ("background", "relief", "noise_model", "flank")}
    meta.update(kind=kind, engraved=bool(args["engraved"]), noise=float(args["noise"]), seed=int(args["seed"]),
                n_vertices=int(n), n_vertices_requested=int(args["n_vertices"]), n_faces=int(len(faces)),
                relief_height=float(args["relief_height"]),
                step_width=float(flank_width(args["flank"]) or args["relief_height"]),
                grid_nx=int(grid[0]), grid_ny=int(grid[1]), mean_spacing_mm=float(math.sqrt((s1 - s0) * (t1 - t0) / n)),
                units="mm", relief_vertex_share=float(label.mean()), aspect=float(args["aspect"]))
    meta.update(background_meta(args["background"], args["rim"]))
    if ring is not None or args["cut"] is not None:
        meta.update(s_min=s0, s_max=s1, t_min=t0, t_max=t1, patch_width_mm=s1 - s0, patch_height_mm=t1 - t0)
    if ring is not None:
        meta.update(coverage=float(args["coverage"]), background_ring_mm=float(ring))
    if args["cut"] is not None:
        meta.update(cut=[s for s in args["cut"] if s is not None])
    meta.update(relief_meta(args["relief"]))
    return meta


def _check_fits(background, relief, domain):
    """A ParameterError unless the relief lies inside the sampled patch with a
    background ring of at least :data:`_MIN_RING` (the label is made for the bottle)."""
    if relief == "none":
        return
    u0, u1, v0, v1 = relief_bbox(relief)
    s0, s1, t0, t1 = domain
    if u0 - _MIN_RING < s0 or u1 + _MIN_RING > s1 or v0 - _MIN_RING < t0 or v1 + _MIN_RING > t1:
        raise ParameterError(f"relief {relief!r} ({u1 - u0:g} x {v1 - v0:g} mm) does not fit on background "
                             f"{background!r} ({s1 - s0:g} x {t1 - t0:g} mm); put it on a larger background "
                             "(the label: the bottle)")


def _build(kind, background, relief, n_vertices, noise, seed, engraved=False, relief_height=1.0,
           noise_model="normal", flank="smoothstep", coverage=None, cut=None, rim=None, aspect=1.0):
    """The scan, and the generator left for the ignore polygon of :func:`make_background_test`."""
    args = dict(locals())
    _check_arguments(background, relief, noise, noise_model, flank, rim, relief_height)
    args["cut"] = None if cut is None else _cut_shares(cut)  # read once: the domain and the meta take it
    domain, ring = _scan_domain(background, relief, coverage)
    _check_fits(background, relief, domain)
    domain = _cut_domain(domain, relief, args["cut"])
    rng_grid, rng_noise, rng_poly = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    st, faces, nx, ny = sample_and_triangulate(domain, n_vertices, rng_grid, aspect)
    bp, bn = background_surface(background, st, rim)
    rel = relief_fields(relief, st, relief_height=relief_height, engraved=engraved, flank=flank)
    if cut is not None and not _relief_at_cut(rel["label"], st, domain):
        raise ParameterError(f"cut {cut!r} ends the scan where relief {relief!r} has no footprint (its box's "
                             "corners are field); cut through the relief, with a larger share")
    vertices = add_noise(bp + rel["height"][:, None] * bn, bn, noise, noise_model, rng_noise)
    meta = _meta(kind, args, domain, ring, st, faces, (nx, ny), rel["label"])
    return SyntheticScan(vertices=vertices, faces=faces, truth=_truth(rel, bp, bn, st), meta=meta), rng_poly


def make_scan(background="cylinder", relief="figure", n_vertices=150_000, noise=0.08, seed=0, engraved=False,
              relief_height=1.0, noise_model="normal", flank="smoothstep", coverage=None,
              cut=None, rim=None, aspect=1.0) -> SyntheticScan:
    """Build a synthetic relief scan with exact truth.

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`: ``plane`` (100 x 80 mm, tilted 4 deg
        about x and -3 deg about y), ``cylinder`` (R = 50 mm, axis y, 120 mm
        long, 100 deg span facing +z), ``dome`` (100 x 100 mm elliptic
        paraboloid, apex curvature radii 150 / 250 mm) or ``turned_up``
        (100 x 90 mm, flat centre, C2 rims rising 6 mm over the last 15 mm)
        or ``bottle`` (R = 30 mm, axis y, 80 mm long, 280 deg round: it wraps).
    relief : str
        One of :data:`RELIEFS`: ``figure`` (a waving person ~42 x 50 mm with
        3 holes of 2.5 / 3.5 / 3 mm and 2 pockets of 6 / 5.5 mm behind
        mouths 1.2 / 1.8 mm wide), ``lettering`` (the word "BOARD", 18 mm
        letters, 2 mm strokes, 6 counters), ``plaque`` (a raised 60 x 48 mm
        panel with 6 mm corners and 2 round holes of 5 / 6 mm), ``label``
        (a raised 115 x 36 mm band with 3 round holes of 4-6 mm, 220 deg
        round the bottle; too wide for the other backgrounds) or ``none``.
    n_vertices : int
        Approximate number of vertices (within ~1%).
    noise : float
        Standard deviation (mm) of the Gaussian scanner noise; by default
        along the background normal (see ``noise_model``).
    seed : int
        Seed for the sampling jitter and the noise.
    engraved : bool
        Cut the relief into the surface (negative height) instead of raising it.
    relief_height : float
        Height scale of the relief (mm); the top varies in ~[0.35, 1.1] times this.
    noise_model : str
        ``normal`` (default): depth noise along the background normal;
        ``isotropic``: the same sigma on each axis (see the package notes);
        ``correlated``: depth noise shared between neighbours, a Gaussian of
        :data:`~meshfilters.synthetic.sampling.CORRELATION_SPACINGS` vertex
        spacings (an interpolated or filtered height map).
    flank : str
        One of :data:`FLANKS`, how the relief rises from its footprint's edge
        ``d = 0`` to its top ``H = relief_height * top`` (``d`` = depth inside):
        ``smoothstep`` (default, ``3q^2 - 2q^3``, ``q = d / 0.4``),
        ``smoothstep_wide`` (``q = d / 1.2``), ``bevel`` (a straight ramp,
        ``d / 1.2``), ``quarter_round`` (``sqrt(H^2 - (H - d)^2)`` for
        ``d <= H``: vertical at the foot, tangent to the top), ``wall``
        (``d / 0.02``, narrower than a vertex spacing) or ``bas_relief``
        (``H (1 - exp(-d / 2))``: slope ``H / 2`` at the foot, 78 % of the top
        at 3 mm, 92 % at 5 mm, no plateau).  The label is the footprint for
        every flank.
    coverage : float, optional
        Crop the background patch to a rectangle around the relief's box, with
        an equal background ring on every side, so that the footprint covers
        this share of the patch's area (and about as much of the vertices).
        Bounded by the relief's design and a ring of at least 1 mm: up to
        ~0.32 for ``figure`` and ``lettering``, ~0.90 for ``plaque`` (0.7: a
        4.7 mm ring).  ``None`` (default): the whole patch.
    cut : float or (float, float), optional
        End the patch (after ``coverage``'s crop) at this share of the relief's
        box along u, and with a pair at the second share along v too (1: at
        the box's edge, no field beyond it): the relief runs off the scan's
        edge, as on a partial scan of a large relief.  A cut that misses the
        footprint is refused.  ``hidden`` and ``outer`` stay the design's: a
        hole or pocket the cut opens onto the edge keeps its ``hidden``
        vertices; ``meta``'s ``coverage`` and ``relief_*`` keys describe the
        uncut design (``relief_vertex_share`` the scan).  ``None`` (default):
        the relief lies inside the scan.
    rim : (float, float), optional
        ``turned_up`` only: its rims' rise and width in mm (``None``: 6 and
        15; a rise up to 20 mm, a width up to 40).  A gentler tray (4 over 20,
        3 over 25) is as much a lid as the default, and reads differently
        (see the README's *Less noise than the generator's*).
    aspect : float
        Rows of samples this many times as far apart as the samples along
        them (default 1, an even jittered grid): a line scanner's lines, dense
        along ``s`` and stepped along ``t``; below 1 the lines run along ``t``
        (:data:`~meshfilters.synthetic.sampling.ASPECT_RANGE`).  The jitter
        is a share of the finer spacing on both axes, so the lines stay about
        straight.  The vertex count stays ``n_vertices``.

    Returns
    -------
    SyntheticScan
        ``vertices`` (n, 3), ``faces`` (f, 3) int32, ``truth`` dict (see
        :class:`SyntheticScan`; ``ignore`` equals ``outer``) and ``meta``.
    """
    scan, _ = _build("scan", background, relief, n_vertices, noise, seed, engraved, relief_height, noise_model,
                     flank, coverage, cut, rim, aspect)
    return scan


def _star_polygon(rng, radius):
    """A random star-shaped polygon about (0, 0), corners (k, 2) in angular order."""
    k = int(rng.integers(*_STAR_CORNERS))
    jitter = rng.uniform(-_STAR_ANGLE_JITTER, _STAR_ANGLE_JITTER, k)
    ang = (np.arange(k) + jitter) * (2.0 * math.pi / k) + rng.uniform(0, 2.0 * math.pi)
    rad = radius * rng.uniform(*_STAR_RADIUS_RANGE, k)
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def _inside_polygon(p, poly):
    """Crossing-number point-in-polygon test, vectorised over points (m, 2)."""
    inside = np.zeros(len(p), dtype=bool)
    x, y = p[:, 0], p[:, 1]
    for i in range(len(poly)):  # 7-9 edges
        (x0, y0), (x1, y1) = poly[i - 1], poly[i]
        crosses = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < xc)
    return inside


def make_background_test(background="cylinder", n_vertices=60_000, noise=0.0, seed=0,
                         noise_model="normal") -> SyntheticScan:
    """Plain background with an irregular "ignore area" (the paper's Fig. 2(a) test).

    Parameters
    ----------
    background : str
        One of :data:`BACKGROUNDS`.
    n_vertices : int
        Approximate number of vertices.
    noise : float
        Standard deviation (mm) of the Gaussian scanner noise, as in :func:`make_scan`.
    seed : int
        Seed for jitter, noise and the polygon shape.
    noise_model : str
        ``normal``, ``isotropic`` or ``correlated``, as in :func:`make_scan`.

    Returns
    -------
    SyntheticScan
        No relief (``label``, ``height``, ``hidden``, ``outer`` all zero);
        ``truth["ignore"]`` marks the vertices whose ``st`` lies inside a
        star-shaped polygon of 7-9 vertices centred on the patch, about 35%
        of the patch's smaller dimension across.  The polygon vertices are in
        ``meta["ignore_polygon_st"]`` (JSON string).
    """
    scan, rng_poly = _build("background_test", background, "none", n_vertices, noise, seed, noise_model=noise_model)
    s0, s1, t0, t1 = background_domain(background)
    radius = _IGNORE_RADIUS_FRACTION * min(s1 - s0, t1 - t0)
    poly = _star_polygon(rng_poly, radius)
    scan.truth["ignore"] = _inside_polygon(scan.truth["st"], poly)
    scan.meta.update(
        ignore_n_vertices=int(len(poly)),
        ignore_radius_mm=float(radius),
        ignore_polygon_st=json.dumps(np.round(poly, _POLYGON_DECIMALS).tolist()),
    )
    return scan


#: How :func:`with_spikes` throws a vertex: along the surface's own normal (a
#: depth map's z), or along the mesh's vertex normal in the scan's units.
SPIKE_DIRECTIONS = ("surface", "vertex_normal")


def with_spikes(scan: SyntheticScan, share: float, height: float, seed: int = 0,
                direction: str = "surface") -> SyntheticScan:
    """The scan with a ``share`` of its vertices (drawn with ``seed``) thrown
    ``height`` mm off the surface: a scanner's outliers (a glint, a bad depth
    count).  ``direction='surface'``: along the background's outward normal
    (negative ``height``: into the surface); on a coin in pixel units, along
    z by ``height`` x its counts per mm, as a depth map's wrong counts are.
    ``'vertex_normal'``: along the mesh's vertex normals by ``height`` in the
    scan's units x its counts per mm (in a height map's pixels and counts
    those normals lie nearly flat: a stray point flung across the scan, as a
    bad triangulation joins one in).  The truth is the scan's own, with
    ``truth['spike']`` (n,) bool marking the thrown vertices.
    """
    if not 0.0 <= share <= 1.0:
        raise ParameterError(f"with_spikes: share must be in [0, 1], got {share!r}")
    if not math.isfinite(height):
        raise ParameterError(f"with_spikes: height must be a finite number of mm, got {height!r}")
    if direction not in SPIKE_DIRECTIONS:
        raise ParameterError(f"with_spikes: direction must be one of {SPIKE_DIRECTIONS}, got {direction!r}")
    V = np.array(scan.vertices, dtype=np.float64)
    n = V.shape[0]
    spike = np.zeros(n, dtype=bool)
    spike[np.random.default_rng(seed).choice(n, int(round(share * n)), replace=False)] = True
    scale = scan.meta["counts_per_mm"] if scan.meta.get("units") == "pixel" else 1.0
    if direction == "vertex_normal":
        V[spike] += height * scale * vertex_normals(V, scan.faces)[spike]
    elif scale != 1.0:
        V[spike, 2] += height * scale
    else:
        V[spike] += height * scan.truth["background_normal"][spike]
    meta = dict(scan.meta, spike_share=float(share), spike_height_mm=float(height), spike_seed=int(seed),
                spike_direction=direction)
    return SyntheticScan(V, scan.faces, dict(scan.truth, spike=spike), meta)

