"""Coarse relief segmentation: what the paper's snake provides -- an outline
of the relief with a safety margin -- found automatically.

1. a robust first background: a Monge patch ``h = f(x, y)`` over the
   least-squares plane, a low-order B-spline refitted with the relief points
   rejected (iteratively, threshold from the robust noise level);
2. a (hysteresis) threshold on the signed height, on a raster of the plane
   (pixel ~ the vertex spacing); noise specks are told from relief by their
   size in vertices, not by their width in pixels (an opening only trims spurs
   off an edge), so a stroke a couple of vertex spacings wide (lettering on a
   sparse scan) survives;
3. narrow concavities closed (morphological closing with a disc), the main
   regions kept (judged after the closing, which joins the fragments of one
   relief), then grown by the safety margin;
4. looked up back per vertex;
5. the points far beyond the field on the relief's other side (a coin's
   side where a height map reaches past its face) added: neither field nor
   relief, they are left out of every background fit (:func:`_with_off_field`).

The first pass fills the region's holes (its one-span background bulges up
under a wide plateau, whose centre then reads as a hole), and so does the
ignore area of the second pass.  The region thresholded over the second
pass's fine background is not filled: a hole, or a pocket whose
mouth the closing closed, keeps its field farther than the margin from the
relief as background, the data the first background fit needs there.  A
gap no wider than about twice the margin is covered by it (or by the
closing: a figure's 2.5 mm hole at a 0.8 mm margin).  A filled counter left
the first background to the fit's tension across it: under an 'O'
(bas-relief lettering on the tray, 100k vertices, 0.08 mm noise) it erred
by up to 0.064 mm, the SVM took a third of the counter for relief, and the
refits, left with the rest of it, made the error 0.15 mm (hidden-background
recall 0.879; 0.994 unfilled).  Where the second pass is skipped (its ignore
area over 60 % of the scan, as on the coins) or its fit fails, the first
pass's filled region is the result: only holes holding a tenth of the data
(a coin's field) stay open there.

A relief whose height is comparable to the scanner noise (e.g. tops of
0.2-0.5 mm over sigma 0.08 mm) escapes per-vertex tests: the ``k`` sigma
rejection keeps most of its vertices among the background inliers, the
background follows it and the threshold finds little or nothing.  Such a
relief shows up as a spatially coherent elevation of the smoothed heights
left outside the region (:func:`relief_left_outside`); the segmentation is
then redone on local means (a Gaussian of ``LOCAL_SIGMA_PX`` pixels, noise
about 7x lower) -- in the background's rejection and in the threshold --
unless that pass loses what the per-vertex one found (but for a relief
under a quarter as tall: the per-vertex one was the background's shape) or
reads the other sign for want of evidence (:func:`_local_replaces`).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from ..errors import FitError
from .background import shared_fitter
from .bspline import Collocation
from .memo import LastResult, content_key, read_only
from .neighbours import depth_factor, fixed_subset, relief_length
from .parametrisation import PlaneFrame, frame_all, graph_frame
from .robust import robust_location_scale

#: Added to every robust sigma here, so a noise-free (synthetic or exactly
#: planar) background still gives a finite threshold ratio.
NOISE_FLOOR = 1e-12

SIGNS = ("auto", "raised", "engraved")
SIGN_VALUE = {"raised": 1, "engraved": -1}
SIGN_NAME = {v: k for k, v in SIGN_VALUE.items()}
AVERAGING = ("auto", "vertex", "local")

#: Gaussian sigma (raster pixels, ~ vertex spacings) of the local means: ~50
#: vertices under the kernel, the noise of a mean ~1/7 of a vertex's.
LOCAL_SIGMA_PX = 2.0

#: A hole of the relief region holding this share of the scan's data is
#: field, not an inside to fill (:func:`fill_holes_keeping_exterior`): a
#: figure's holes and a plaque's hold 1-5 %, a coin's field 30-50 %.
FIELD_SHARE = 0.1

#: The automatic closing radius over the square root of the data's area: mouths
#: up to 2 x 1.7 % of the scan's size are closed (3 mm on a 100 x 80 mm scan).
#: A share of the scan, so that it does not depend on the units.
CLOSING_SHARE = 0.017

#: The safety margin of a coarse region given by the user (selection,
#: quality, polygon) when none is set, as a share of the scan's size: about
#: one step width plus the noise (1 mm on the generator's 100 x 80 mm scans).
GIVEN_MARGIN_SHARE = 0.011

#: What a user can do where the automatic coarse region fails.
GIVE_THE_REGION = ("give the coarse region yourself: select the relief (source='selection'), mark it with vertex "
                   "quality > 0.5 (the relief_from_quality script) or pick its contour (source='polygon')")

#: What the robust first background says when it finds no field.
NO_FIELD = "the robust first background found no field (too few points left on one smooth level); " + GIVE_THE_REGION

#: A hysteresis seed (a connected region above the threshold) holds at least
#: this many vertices: above 4 noise sigmas a noise speck is a single vertex
#: (two adjacent ones: ~1e-9 per vertex), while a relief stroke only a couple
#: of vertex spacings wide must still seed its region.
MIN_SEED_VERTICES = 2

#: Tension of the pass-2 background (a 16 x 16 thin plate on at most
#: :data:`PASS2_POINTS` points): the paper's 1e-3 when single vertices are
#: thresholded, a tenth of it under local means.  At 1e-3 the thin plate
#: flattens a background that still curves at the data's border (a tray's
#: rim: 0.09 mm within 0.5 mm of the edge, 0.025 mm at 1e-4); a vertex's
#: noise hides that, but local means, four times less noisy, read it as
#: relief along the border.  Per vertex the stiffer plate stays (it bridges a
#: large ignore area on a small scan, a ring of data round a relief over 70 %
#: of it, without bending into the hole; at 1e-4 the region round a box on a
#: 7.7k-vertex plane reached past its margin) unless it is flattened at the
#: data's edge by more than the noise (:data:`EDGE_BIAS_SIGMAS`).
PASS2_GAMMA = {False: 1e-3, True: 1e-4}

#: Points of the pass-2 fit at most (a fixed random subset of the background).
PASS2_POINTS = 60_000


@dataclass
class CoarseResult:
    """mask : (n,) bool coarse relief (the ignore area);  sign : +1 raised / -1
    engraved;  height : (n,) robust first height estimate;  noise : robust
    noise sigma of the background;  threshold : height threshold used;
    regions : number of relief regions kept;  margin : the safety margin used;
    field_share : the share of the vertices in the largest connected piece of
    background (:func:`largest_field_share`);
    averaging : 'vertex' (per-vertex heights thresholded) or 'local' (local means
    thresholded: ``threshold`` then applies to the local-mean heights, ``noise``
    stays the per-vertex sigma);  sign_by_default : no pass read the sign
    from evidence (:func:`_choose_sign`'s rule 4: raised, or in the local
    pass the per-vertex pass's sign)."""

    mask: np.ndarray
    sign: int
    height: np.ndarray
    noise: float
    threshold: float
    regions: int
    margin: float = 0.0
    averaging: str = "vertex"
    field_share: float = 1.0
    sign_by_default: bool = False


class Raster:
    """A pixel grid over plane coordinates (x, y) for morphology on masks."""

    def __init__(self, xy: np.ndarray, pixel: float):
        self.xy = np.asarray(xy, dtype=np.float64)
        self.pixel = float(pixel)
        self.lo = self.xy.min(axis=0) - 2 * pixel
        span = self.xy.max(axis=0) + 2 * pixel - self.lo
        self.shape = tuple(int(s) for s in np.ceil(span / pixel).astype(int) + 1)
        ij = np.floor((self.xy - self.lo) / pixel).astype(np.int64)
        self.ij = np.clip(ij, 0, np.array(self.shape) - 1)
        self.flat = self.ij[:, 0] * self.shape[1] + self.ij[:, 1]

    def occupied(self) -> np.ndarray:
        """(H, W) bool: the pixels holding at least one vertex (the data)."""
        return (np.bincount(self.flat, minlength=self.shape[0] * self.shape[1]) > 0).reshape(self.shape)

    def rasterise(self, mask: np.ndarray):
        """Per pixel: majority vote of the vertices in it; pixels without vertices
        take their nearest occupied pixel's value. Returns (bool image, occupied)."""
        n_pix = self.shape[0] * self.shape[1]
        cnt = np.bincount(self.flat, minlength=n_pix)
        pos = np.bincount(self.flat, weights=mask.astype(np.float64), minlength=n_pix)
        occ = (cnt > 0).reshape(self.shape)
        img = np.zeros(n_pix, dtype=bool)
        img[cnt > 0] = pos[cnt > 0] / cnt[cnt > 0] > 0.5
        img = img.reshape(self.shape)
        if not occ.all():
            _, (ii, jj) = ndimage.distance_transform_edt(~occ, return_indices=True)
            img = img[ii, jj]
        return img, occ

    def lookup(self, img: np.ndarray) -> np.ndarray:
        return img.reshape(-1)[self.flat]

    def disc(self, radius: float) -> np.ndarray:
        r = max(int(np.ceil(radius / self.pixel)), 0)
        y, x = np.mgrid[-r:r + 1, -r:r + 1]
        return (x * x + y * y) * self.pixel ** 2 <= radius ** 2 + 1e-12

    def grow(self, img: np.ndarray, radius: float) -> np.ndarray:
        if radius <= 0:
            return img
        return ndimage.distance_transform_edt(~img) * self.pixel <= radius

    def close(self, img: np.ndarray, radius: float) -> np.ndarray:
        """Morphological closing with a disc (dilate, then erode), computed with
        distance transforms so large radii stay cheap; pads to avoid border effects."""
        if radius <= 0:
            return img
        pad = int(np.ceil(radius / self.pixel)) + 2
        big = np.pad(img, pad)
        dil = ndimage.distance_transform_edt(~big) * self.pixel <= radius
        ero = ~(ndimage.distance_transform_edt(dil) * self.pixel <= radius)
        return ero[pad:-pad, pad:-pad]


class LocalMean:
    """Gaussian-weighted local means of per-point values on a :class:`Raster`
    (normalised convolution: empty pixels and points of weight 0 carry no weight).

    sigma_px : Gaussian sigma in pixels;  weight : (n,) optional point weights;
    measured : the noise of the means measured on the scan's own field
    (:func:`means_noise`; 0: none), which :meth:`noise_of` keeps to.  It is
    measured on the scan's raster; where the rounds run on a subset with a
    coarser raster (over ``max_points``, above the scale path's 120k working
    vertices only when that is turned off) the floor is a little high."""

    def __init__(self, ras: Raster, sigma_px: float, weight: np.ndarray | None = None, measured: float = 0.0):
        self.ras, self.sigma_px, self.measured = ras, float(sigma_px), float(measured)
        self.weight = None if weight is None else np.asarray(weight, dtype=np.float64)
        self.count = self._pixel_sums(self.weight)
        self.den = ndimage.gaussian_filter(self.count, self.sigma_px, mode="constant")

    def _pixel_sums(self, values):
        n_pix = self.ras.shape[0] * self.ras.shape[1]
        return np.bincount(self.ras.flat, weights=values, minlength=n_pix).astype(np.float64).reshape(self.ras.shape)

    def pixels(self, values: np.ndarray) -> np.ndarray:
        """(H, W) local means (0 where no weight is near)."""
        v = np.asarray(values, dtype=np.float64)
        num = ndimage.gaussian_filter(self._pixel_sums(v if self.weight is None else v * self.weight),
                                      self.sigma_px, mode="constant")
        return num / np.maximum(self.den, 1e-300)

    def mean(self, values: np.ndarray) -> np.ndarray:
        """(n,) the local mean at each point's pixel."""
        return self.ras.lookup(self.pixels(values))

    @functools.cached_property
    def noise_gain(self) -> float:
        """The robust sigma of the local means of unit white noise on the
        raster's points (fixed seed): how much of a vertex's noise a local
        mean keeps.  Made once (the stiff fields and the refinement both use it)."""
        return _robust_sigma(self.mean(np.random.default_rng(0).standard_normal(self.ras.flat.size)))[1]

    def noise_of(self, noise: float) -> float:
        """The noise of the means of points whose own noise is ``noise``: what
        white noise keeps through the Gaussian (:attr:`noise_gain`), or the
        noise measured on the field where that is larger.  Noise correlated
        between neighbours -- a height map interpolated, filtered or
        integrated from gradients, as a photometric sensor's is -- keeps far
        more: on the GelSight plate a vertex's noise from its neighbours'
        mean is 0.05 um and the field's roughness 2.9 um, and its local means
        keep all of that."""
        return max(noise * self.noise_gain, self.measured)


def _robust_sigma(x: np.ndarray):
    """(median, robust sigma + NOISE_FLOOR)."""
    med, sigma = robust_location_scale(x)
    return med, sigma + NOISE_FLOOR


def data_size(xy: np.ndarray, px: float) -> float:
    """The square root of the area the points ``xy`` cover (pixels of ``px``
    holding at least one): the scan's size, whatever its outline."""
    return float(np.sqrt(np.count_nonzero(Raster(xy, px).occupied())) * px)


def default_pixel(points_xy: np.ndarray, n: int) -> float:
    """About the mean vertex spacing, bounded to keep the raster under ~16M pixels."""
    span = np.ptp(points_xy, axis=0)
    area = float(max(span[0], 1e-12) * max(span[1], 1e-12))
    spacing = np.sqrt(area / max(n, 1))
    return float(max(spacing, np.sqrt(area / 16e6)))


#: A level of the residuals (a peak of their histogram) is a candidate for
#: the field if it holds at least this share of the largest level's points:
#: the ring round a plaque covering 70 % of a scan, not the floor of a few
#: engraved letters or a relief's plateau on a scan that is mostly field.
LEVEL_SHARE = 0.25

#: Bins of the residual histogram at most (its bins are half a noise sigma).
MAX_LEVEL_BINS = 20_000

#: With both signs' backgrounds found on different levels, the relief is read
#: as raised unless the engraved reading's background is this many times larger:
#: a raised relief may cover up to ~3/4 of a scan (a plaque on a thin ring, a
#: coin's face), an engraved one is a minority (grooves, lettering, a seal).
ENGRAVED_RATIO = 3.0

#: The coarsest net: one cubic span.
MIN_NET = 4

#: Rounds on the coarsest net at most (they settle in 2-6).
STIFF_ROUNDS = 12

#: A relief's height is this percentile of its sign-corrected heights (the
#: automatic threshold's and margin's, the depth map's scale and
#: :func:`relief_top`): its top, not its noisiest vertex.
TOP_PERCENTILE = 99.5

#: The stiff models are fitted to a fixed random subset of this many points:
#: 16 control points and a histogram of levels need no more.
STIFF_POINTS = 20_000

#: A stiff field whose inliers spread over this many noise sigmas is a mix of
#: levels, not a field: one level's band of +-3 sigma gives about 1.
MAX_SPREAD = 1.3

#: ... and the spreads of the two readings must differ by this factor for that
#: to decide the sign: a coin's one-level field against its mix of rim and
#: portrait differ by 1.4-1.8 x, while a strongly curved background (the R 50
#: cylinder) leaves both readings at about 1.3 within 2 %, on either side of
#: MAX_SPREAD by chance.
SPREAD_RATIO = 1.2

#: ... or by this factor, the larger at least :data:`CLEAR_MIN_SPREAD`: one
#: reading a level, the other a mix of levels.  The mix of a coin's field
#: with its low portrait and legend can stay under MAX_SPREAD (1.22-1.30
#: against the field's 0.72-0.85 on 60k coins at 0.01 mm, engraved or with a
#: bowl, one of them read the wrong way).
CLEAR_SPREAD_RATIO = 1.4

#: ... the larger spread at least this.  One level alone spreads much less
#: than a vertex's noise where the band is wider than the noise (the levels'
#: histogram at low noise: 0.24-0.50 on a plate at 0.01 mm), and there a
#: field rougher than the relief's top (a stippled ring round a smooth raised
#: panel: 0.49 against 0.33, a review) is no mix; a coin's mix at low noise
#: spreads 0.98 (150k at 0.005 mm, engraved, bowl -1 mm: 0.98 against 0.53,
#: read raised at 1.0).  Between the two, and above the one mix that read
#: the wrong way on 80 random coins' local means: an engraved 80k coin's field
#: with its bust, 0.76 against the floor of its 1.5 mm rim (0.48, 17 % of the
#: points), read raised and its relief left out (IoU 0.45); the lowest that
#: read rightly spread 0.84.
CLEAR_MIN_SPREAD = 0.8

#: ... unless that level holds under this share of the mix's points while
#: the mix spreads beyond one level (:data:`MAX_SPREAD`): the level is then a
#: relief's flat top -- a coin's wide rim, 12-18 % of the face -- and the mix
#: is the field with the relief's low parts in its band (the rim read as the
#: field of an engraved coin: 0.18-0.34 of the mix's points on random coins,
#: where the levels that were the field held 0.80 of it or more while the mix
#: spread beyond MAX_SPREAD, 0.47 or more below it).
TOP_SHARE = 0.5

#: ... and only if the level itself spreads at most this much: one level's
#: band spreads about 1 (see :data:`MAX_SPREAD`; the levels that decided a
#: sign rightly on 80 random coins and the flank matrix spread up to 1.08),
#: and between two readings that both spread beyond it, each holding some
#: relief, the smaller spread decided wrongly as often as rightly (4 of 9:
#: a 30k pixel coin whose face is 70 % relief, its rim and bust one level
#: over the field's band with the bust's low parts, read engraved).
LEVEL_MAX_SPREAD = 1.1

#: A stiff field whose inliers spread beyond one level's band (about 1, see
#: :data:`MAX_SPREAD`) holds some relief in its band: on random coins at
#: 0.015-0.03 mm noise the sign read from fields spreading 1.06-1.7 was
#: right, and the region the field left held 0.1-0.25 of the relief.  The
#: per-vertex pass then asks the local means (:func:`coarse_segmentation`).
ONE_LEVEL_SPREAD = 1.0

#: The stiff fields of both signs are one field if their inliers differ on at
#: most this share of the points.  On a plane or a dome they agree exactly; a
#: strongly curved background (the R 50 cylinder), which one cubic span cannot
#: follow, leaves residuals the two readings cut 1-10 % apart, by the relief's
#: flank more than by its sign; readings of a relief over most of the scan
#: (a plaque, a coin, a tray's rims) differ on 55-95 % of the points.
SAME_FIELD = 0.2

#: The inlier band is k times the inliers' robust sigma, but at most this many
#: times the scan's local noise (:func:`local_noise`): the band does not widen
#: round by round as the foot of a relief creeps in.
NOISE_SLACK = 1.5


def local_noise(xy: np.ndarray, z: np.ndarray, px: float) -> float:
    """Robust sigma of a scan's noise, independent of any background model: the
    residuals of the heights ``z`` from their local means (a Gaussian of 1 pixel
    of size ``px``, about the vertex spacing, which a smooth surface -- field,
    bas-relief or plateau -- follows and the noise does not).  The point's own
    weight in its mean (~1/(4 pi) of it) is corrected for."""
    lm = LocalMean(Raster(xy, px), 1.0)
    own = 1.0 / (4.0 * np.pi)
    return float(_robust_sigma(z - lm.mean(z))[1] / (1.0 - own))


def _gap_distances(ras: "Raster", inlier: np.ndarray) -> np.ndarray:
    """Per raster pixel, the distance (mesh units) to the nearest inlier's pixel."""
    holds = np.zeros(ras.shape[0] * ras.shape[1], dtype=bool)
    holds[ras.flat[inlier]] = True
    return ndimage.distance_transform_edt(~holds.reshape(ras.shape)) * ras.pixel


def widest_gap(ras: "Raster", inlier: np.ndarray) -> float:
    """The radius (mesh units) of the widest area of the data with no inlier:
    the largest distance from a pixel holding data to the nearest inlier pixel."""
    occ = ras.occupied()
    return float(_gap_distances(ras, inlier)[occ].max()) if occ.any() else 0.0


#: Pixels at least this far from every inlier are a gap in the field; nearer
#: ones are the sampling's own holes between inliers.
GAP_MIN_PX = 2


def widest_inner_gap(ras: "Raster", inlier: np.ndarray) -> float:
    """:func:`widest_gap` over the gaps that do not reach the data's edge
    (:func:`_edge_band`): a relief inside the field, not a rim at the border
    that a stiff field leaves out (0 where there is none)."""
    occ = ras.occupied()
    if not occ.any():
        return 0.0
    dist = _gap_distances(ras, inlier)
    empty = _near_data(occ) & (dist >= GAP_MIN_PX * ras.pixel)
    lab, _ = ndimage.label(empty)
    inner = occ & empty & ~np.isin(lab, np.unique(lab[_edge_band(occ) & empty]))
    return float(dist[inner].max()) if inner.any() else 0.0


def net_for_gap(n_ctrl: int, size: float, gap: float) -> int:
    """The finest net (at most ``n_ctrl``) whose knot spacing is at least the
    gap's width (twice its radius ``gap``): a cubic span spread over the relief
    it must bridge cannot bend into it."""
    spans = int(np.floor(size / max(2.0 * gap, 1e-300)))
    return int(np.clip(spans + 3, MIN_NET, n_ctrl))


def level_scale(x: np.ndarray, noise: float) -> float:
    """The width a level of residuals ``x`` is judged at: the noise sigma, or
    the histogram's own bandwidth (Silverman's rule, 0.9 min(sd, IQR/1.34)
    m^-1/5) where the stiff model leaves the field's shape in the residuals
    (a warped plate far beyond the noise), so that the histogram's peaks are
    levels and not the ripples of its sampling."""
    q1, q3 = np.percentile(x, [25, 75])
    spread = min(float(np.std(x)), (q3 - q1) / 1.34)
    return float(max(noise, 0.9 * spread * x.size ** -0.2))


def field_level(x: np.ndarray, s: int, scale: float) -> float:
    """Where the field lies among residuals ``x`` from a stiff background: of
    the levels (peaks of their histogram, smoothed at ``scale``, see
    :func:`level_scale`) holding at least :data:`LEVEL_SHARE` of the largest
    one's points (within 2 ``scale``), the lowest for a raised relief (``s`` =
    +1), the highest for an engraved one.  Unlike a median, this does not
    move onto a relief that covers more of the scan than its field does."""
    lo, hi = np.percentile(x, [0.1, 99.9])
    width = max(scale / 2.0, (hi - lo) / MAX_LEVEL_BINS, 1e-300)
    nb = int((hi - lo) / width) + 1
    hist = np.bincount(np.clip(((x - lo) / width).astype(np.int64), 0, nb - 1), minlength=nb).astype(np.float64)
    smooth = ndimage.gaussian_filter1d(hist, scale / width, mode="constant")
    pad = np.pad(smooth, 1, constant_values=-1.0)
    peaks = np.flatnonzero((smooth >= pad[:-2]) & (smooth > pad[2:]))
    half = int(np.ceil(2.0 * scale / width))
    csum = np.concatenate([[0.0], np.cumsum(hist)])
    mass = csum[np.minimum(peaks + half + 1, nb)] - csum[np.maximum(peaks - half, 0)]
    levels = peaks[mass >= LEVEL_SHARE * mass.max()]
    return float(lo + (levels.min() if s > 0 else levels.max()) * width + width / 2.0)


def _plane_fit(uv: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Least-squares plane ``z = a + b u + c v`` through all points, at the points."""
    A = np.column_stack([np.ones(z.size), uv])
    return A @ np.linalg.lstsq(A, z, rcond=None)[0]


class MongeFit:
    """Scalar Monge fits z(u, v) on one fixed point set (uv (m, 2), z (m,)):
    ``fit(n_ctrl, inlier)`` fits a cubic n_ctrl x n_ctrl B-spline to the
    inliers, ``fit.z(surface)`` evaluates one at every point.  The robust
    rounds refit the same points dozens of times, so each net's basis is
    evaluated once (:class:`~meshfilters.core.bspline.Collocation`) and the
    inliers weigh 1, the others 0."""

    def __init__(self, uv: np.ndarray, z: np.ndarray, gamma: float):
        self.uv, self.gamma = uv, gamma
        self.Z = np.column_stack([np.zeros((z.size, 2)), z])  # the 3-D fitter on (0, 0, z)
        self._design: dict = {}

    def design(self, n_u: int, n_v: int) -> Collocation:
        if (n_u, n_v) not in self._design:
            f = shared_fitter(n_u, n_v)
            self._design[(n_u, n_v)] = Collocation(self.uv, f.knots_u, f.knots_v, f.degree)
        return self._design[(n_u, n_v)]

    def __call__(self, n_ctrl: int, inlier: np.ndarray):
        return shared_fitter(n_ctrl, n_ctrl).fit(self.uv, self.Z, self.gamma, weights=np.asarray(inlier, dtype=np.float64),
                                                 design=self.design(n_ctrl, n_ctrl), measure=False)[0]

    def z(self, surface) -> np.ndarray:
        return self.design(*surface.shape).matrix @ surface.control[..., 2].ravel()


@dataclass(frozen=True)
class _Field:
    """A field found by stiff models (:func:`stiff_field`).  inlier : (m,) bool;
    spread : robust sigma of the inliers' residuals over ``scale`` (about 1
    on one level, more on a mix of two);  surface, level, scale : the last
    fit (a cubic span), the field's level over it and the width it was
    judged at (:func:`level_scale`)."""

    inlier: np.ndarray
    spread: float
    surface: object = None
    level: float = 0.0
    scale: float = 0.0


def _stiff_rounds(fit, z, s, k, noise, start) -> _Field:
    """The rounds of :func:`stiff_field` from one start ('plane' or 'cubic')."""
    inlier = np.ones(z.size, dtype=bool)
    for it in range(STIFF_ROUNDS):
        if inlier.sum() < MIN_NET * MIN_NET:  # no field at all: the other start or sign may find one
            return _Field(np.zeros(z.size, dtype=bool), np.inf)
        surf = None if it == 0 and start == "plane" else fit(MIN_NET, inlier)
        x = z - (_plane_fit(fit.uv, z) if surf is None else fit.z(surf))
        scale = level_scale(x, noise)
        level = field_level(x, s, scale)
        new = np.abs(x - level) <= k * scale
        settled = abs(level) < 0.5 * scale and np.count_nonzero(new != inlier) < 1e-3 * z.size
        inlier = new
        if settled and surf is not None:  # the last fit is a cubic span, even on an exact plane
            break
    spread = _robust_sigma(x[inlier] - level)[1] / scale if inlier.any() else np.inf
    return _Field(inlier, float(spread), surf, level, scale)


def stiff_field(fit, z, s, k, noise) -> _Field:
    """The field under a relief of sign ``s`` (+1 raised: the field below it;
    -1 engraved: above it) from stiff models, which cannot follow a relief.

    A first fit through every point -- a plane, or one cubic span (which a
    bowl- or dome-shaped field needs) -- then one cubic span through the
    inliers; each round keeps the points within ``k`` noise sigmas of the
    field's level (:func:`field_level`): a band that moves off the relief
    whatever share of the scan the relief covers.  Of the two starts, the one
    whose inliers are closer to a single level (smaller ``spread``)."""
    return min((_stiff_rounds(fit, z, s, k, noise, start) for start in ("plane", "cubic")),
               key=lambda f: f.spread)


def _choose_sign(fields: dict, k: float, default: int = 1, xy: np.ndarray | None = None) -> tuple[int, bool]:
    """+1 or -1 from the stiff fields of both signs (the one that found a
    field, if the other did not), in this order:

    1. engraved if the engraved reading's field is :data:`ENGRAVED_RATIO`
       times larger (grooves in a plate: read as raised, the plate would be
       a relief over nearly all of it);
    2. the field on one level (spread at most :data:`LEVEL_MAX_SPREAD`), if
       the other's inliers are a mix of levels (spread over
       :data:`MAX_SPREAD` and :data:`SPREAD_RATIO` times the first's, or
       :data:`CLEAR_SPREAD_RATIO` times it and over
       :data:`CLEAR_MIN_SPREAD`): a coin's field, not its rim and portrait;
       but not a level holding under :data:`TOP_SHARE` of a mix's points
       (:func:`_is_flat_top`), and raised where the engraved reading's level
       is a coin's rim (:func:`_is_raised_rim`, given the points' plane
       coordinates ``xy``);
    3. one field for both (the same inliers but for :data:`SAME_FIELD` of the
       points): 0, undecided -- the field is the majority of the scan and
       :func:`majority_field` finds it and the sign (a stiff model of a curved
       background, such as a cylinder, leaves too much in its residuals to
       tell the relief's tail from them);
    4. ``default`` (raised: a plaque on a thin ring of field), for want of
       evidence.

    Returns (sign, whether rule 4 gave it)."""
    up, dn = fields[1], fields[-1]
    if not (np.isfinite(up.spread) and np.isfinite(dn.spread)):  # a reading without a field
        return (0 if up.spread == dn.spread else (1 if np.isfinite(up.spread) else -1)), False
    if dn.inlier.mean() >= ENGRAVED_RATIO * up.inlier.mean():
        return -1, False
    level, mix = (up, dn) if dn.spread > up.spread else (dn, up)
    lo, hi = level.spread, mix.spread
    if (lo <= LEVEL_MAX_SPREAD and hi >= SPREAD_RATIO * lo
            and (hi > MAX_SPREAD or (hi >= CLEAR_SPREAD_RATIO * lo and hi >= CLEAR_MIN_SPREAD))
            and not _is_flat_top(level, mix)):
        rim = level is dn and xy is not None and _is_raised_rim(dn, up, xy)
        return (1 if level is up or rim else -1), False
    if np.mean(up.inlier != dn.inlier) <= SAME_FIELD:
        return 0, False
    return default, True


#: An engraved reading's level whose pieces at the data's border only ring it
#: (:func:`border_pieces`, :func:`rings_the_border`) round the raised reading's field is a coin's
#: rim where at least this share of the points lies in neither reading's
#: band: the bust and legend rising from the field towards the rim (0.37-0.49
#: on three random coins whose 1.5 mm rim was read as the field: IoU 0.43-0.55
#: with no hidden background, 0.60-0.93 raised).  An engraved plaque on a thin
#: ring of field, its floor on one level and its holes back on the ring's,
#: leaves 0.11 there (coverage 0.7 on the cylinder; 0.23 at 0.8 on the plane).
#: The field read then is the raised reading, a mix (spread beyond one level,
#: :data:`ONE_LEVEL_SPREAD`): the per-vertex pass asks the local means, as
#: for any field with some relief in its band.
RIM_BETWEEN_SHARE = 0.3


def _is_raised_rim(ring: _Field, inside: _Field, xy: np.ndarray) -> bool:
    """Whether the engraved reading's level ``ring`` is the flat top of a
    raised rim round the field ``inside`` (:data:`RIM_BETWEEN_SHARE`), not the
    field of an engraved relief over most of the scan.  Its pieces that reach
    the border must only ring it (:func:`border_pieces`): islands on its level
    inside are a bust's top as high as the rim's (a 50k height-map coin in a
    0.5 mm bowl, its relief 67 % of the face, was read engraved: IoU 0.298
    with no hidden background; raised, 0.462 with 0.998), while a field that
    reaches in from the border is one piece."""
    if np.mean(~ring.inlier & ~inside.inlier) < RIM_BETWEEN_SHARE:
        return False
    ras, occ, d = _border_raster(xy)  # one raster for the pieces and their depth
    return _only_rings(_depth_share(ras, d), _pieces_reaching(ras, occ, d, ring.inlier))


def _is_flat_top(level: _Field, mix: _Field) -> bool:
    """Whether a reading on one level is a relief's flat top rather than the
    field: it holds under :data:`TOP_SHARE` of the other reading's points,
    and that reading is a mix (spread over :data:`MAX_SPREAD`)."""
    return level.inlier.mean() < TOP_SHARE * mix.inlier.mean() and mix.spread > MAX_SPREAD


#: The per-vertex stiff readings found one field (:func:`_choose_sign` 0) and
#: the local means' two readings part on more than this share of the points:
#: the relief is within a vertex's noise and over much of the scan.  On the
#: noisy coins where the majority field then climbed the bust (30k-100k at
#: 0.02-0.03 mm) they part on 0.72-0.76; where one field is right they part
#: on at most 0.23 (a cylinder's misfit to one cubic span, the 100k flank
#: matrix) and mostly on none.
LOCAL_APART = 0.5


def _detrended_means(lmean: LocalMean, uv: np.ndarray, z: np.ndarray, gamma: float) -> np.ndarray:
    """Local means of the heights ``z`` about one cubic span fitted through
    all of them: a mean is one-sided at the data's border, and there the
    field's own slope biases it (a coin tilted 10 degrees in a 1.5 mm bowl:
    0.4 at its rim, a bias of 18 x the means' noise), so that the stiff
    readings cut the border off as relief; about the span only what the span
    leaves (the relief, the field's finer shape) is averaged."""
    trend = _TREND(content_key(uv, z, gamma), lambda: _cubic_through_all(uv, z, gamma))
    return trend + lmean.mean(z - trend)


#: The last trend of :func:`_detrended_means`: the per-vertex pass's doubt
#: check and the local pass ask for the same one (0.14 s at 100k points).
_TREND = LastResult()


def _cubic_through_all(uv: np.ndarray, z: np.ndarray, gamma: float) -> np.ndarray:
    """One cubic span fitted through all of ``z``, at the points (read-only)."""
    fit = MongeFit(uv, z, gamma)
    return read_only(fit.z(fit(MIN_NET, np.ones(z.size, dtype=bool))))


def _stiff_readings(uv, z, few, gamma, k, noise, signs, lmean=None):
    """The stiff fields (:func:`stiff_field`) of each sign in ``signs`` on the
    ``few`` points, of the heights ``z`` or, with ``lmean``, of their local
    means at the local means' noise (:meth:`LocalMean.noise_of`).
    Returns (the heights judged, for every point; {sign: _Field})."""
    zs = z if lmean is None else _detrended_means(lmean, uv, z, gamma)
    noise_s = noise if lmean is None else lmean.noise_of(noise)
    fit = MongeFit(uv[few], zs[few], gamma)
    return zs, {t: stiff_field(fit, zs[few], t, k, noise_s) for t in signs}


def _noise_hides_relief(ras: Raster, uv, z, few, gamma, k, noise) -> bool:
    """Whether the local means' stiff readings (:func:`stiff_field` on the
    ``few`` points) decide a sign and part on more than :data:`LOCAL_APART`
    of the points: where the per-vertex readings found one field, the relief
    hides in a vertex's noise.  Asked only on :data:`STIFF_POINTS` points
    or more: on a few hundred (a 600-vertex tray with no relief) the local
    means of a curved field part too."""
    _, fields = _stiff_readings(uv, z, few, gamma, k, noise, (1, -1), LocalMean(ras, LOCAL_SIGMA_PX))
    if not all(np.isfinite(f.spread) for f in fields.values()):  # a reading without a field parts on nothing
        return False
    return _choose_sign(fields, k)[0] != 0 and bool(np.mean(fields[1].inlier != fields[-1].inlier) > LOCAL_APART)


def heavier_tail(r: np.ndarray, lim: float) -> int:
    """+1 if the residuals ``r`` reach further above ``lim`` than below ``-lim``
    (summed excess), else -1: the side the relief is on."""
    return 1 if np.clip(r - lim, 0, None).sum() >= np.clip(-r - lim, 0, None).sum() else -1


def majority_field(fit, z, sign, schedule, k, lmean=None):
    """The field of a relief that is a minority of the scan, coarse to fine
    along ``schedule``: the first round rejects both tails beyond ``k`` robust
    sigmas, the second takes the sign from the heavier one (``sign='auto'``),
    the rest reject the relief's side; with local means (``lmean``) a point
    is also rejected by the local mean around it.  Returns (surface, offset,
    sigma, sign)."""
    inlier = np.ones(z.size, dtype=bool)
    s = -1 if sign == "engraved" else 1
    for it, n_ctrl in enumerate(schedule):
        if inlier.sum() < n_ctrl * n_ctrl:
            raise FitError(NO_FIELD)
        surf = fit(n_ctrl, inlier)
        r = z - fit.z(surf)
        med, sigma = _robust_sigma(r[inlier])
        r = r - med
        if lmean is not None:
            rm = lmean.mean(r)
            rm_med, rm_sigma = _robust_sigma(rm[inlier])
            rm = rm - rm_med
        if sign == "auto" and it == 1:
            s = heavier_tail(r, k * sigma) if lmean is None else heavier_tail(rm, k * rm_sigma)
        lim = k * sigma
        new = np.abs(r) <= lim if it == 0 else (s * r <= lim) & (s * r >= -2 * lim)
        if lmean is not None:
            new &= (np.abs(rm) <= k * rm_sigma) if it == 0 else (s * rm <= k * rm_sigma)
        settled = np.count_nonzero(new != inlier) < 1e-4 * z.size
        inlier = new
        if it >= 3 and settled:
            break
    return surf, med, sigma, s


def refine_field(fit, z, s, inlier, schedule, k, noise, ras, size, lmean=None):
    """The field refined coarse to fine along ``schedule`` from the stiff
    field's ``inlier``, each net no finer than the widest area then left
    without inliers allows (:func:`net_for_gap`), so that it follows the
    background's own shape (a rim that turns up) and not the relief, and none
    finer than the starting field's widest gap inside the data allows
    (:func:`widest_inner_gap`): the band takes in a gentle bust's low slopes
    round by round, which fill its gap, and nets that grew with them climbed
    it (a 150k coin: the inliers 0.49 -> 0.97 of the points, the coarse
    region 10 % of the face, IoU 0.053).  Gaps that reach the data's edge
    are not held against the nets: a tray's rims, which the stiff field
    leaves out, need the finest.  A round
    keeps the points within ``k`` sigma (the relief side) and ``2 k`` sigma
    (the other side), sigma the inliers' robust spread but at most
    :data:`NOISE_SLACK` x the noise; with local means (``lmean``) a point is
    also rejected where the local mean of the residuals around it stands
    beyond ``k`` robust sigmas of those means on the relief side, as in
    :func:`majority_field`, that sigma too at most :data:`NOISE_SLACK` x the
    means' noise (:meth:`LocalMean.noise_of`; a stiff field that took in a low
    relief's edges, as on a 40k-60k coin at 0.02 mm noise, spreads them).
    Returns (surface, offset, sigma)."""
    cap = net_for_gap(max(schedule), size, widest_inner_gap(ras, inlier))
    for it, n_ctrl in enumerate(schedule):
        n_ctrl = min(n_ctrl, cap, net_for_gap(n_ctrl, size, widest_gap(ras, inlier)))
        if inlier.sum() < n_ctrl * n_ctrl:
            raise FitError(NO_FIELD)
        surf = fit(n_ctrl, inlier)
        r = z - fit.z(surf)
        med, sigma = _robust_sigma(r[inlier])
        x, xs = r - med, min(sigma, NOISE_SLACK * noise)
        new = (s * x <= k * xs) & (s * x >= -2 * k * xs)
        if lmean is not None:
            rm = lmean.mean(x)
            rm_med, rm_sigma = _robust_sigma(rm[inlier])
            new &= s * (rm - rm_med) <= k * min(rm_sigma, NOISE_SLACK * lmean.noise_of(noise))
        settled = np.count_nonzero(new != inlier) < 1e-4 * z.size
        inlier = new
        if it >= 3 and settled:
            break
    return surf, med, sigma


def _beyond_band(sigma: float, noise: float) -> bool:
    """Whether a field's inliers spread (robust ``sigma``) beyond the band
    :func:`refine_field` allows, :data:`NOISE_SLACK` x the scan's ``noise``:
    the field took in a relief."""
    return sigma > NOISE_SLACK * noise


def _majority_climbed(sigma: float, common: _Field, noise: float, lmean) -> bool:
    """Whether :func:`majority_field`'s field (its inliers' robust ``sigma``)
    took in a relief that the stiff field both signs agreed on
    (``common``, :func:`_choose_sign` 0) had left out: its inliers spread
    beyond :data:`NOISE_SLACK` noise sigmas, a band :func:`refine_field`
    never allows, while ``common``'s lie within that many of the noise they
    were judged at (a vertex's, or through ``lmean``'s Gaussian), so it is
    one level the stiff model follows.  A 30k coin tilted 10 degrees, its
    bust and legend 45 % of the face at 0.005 mm noise: the majority field
    spread 0.023 mm (3.3 x the noise) over the bust, the coarse region held
    17 % of the relief (IoU 0.142); the common field, 0.005 mm, refined to
    IoU 0.965.  On a tray at 0.02 mm noise the stiff span leaves the rims in
    its field (0.044-0.055 mm against a vertex's 0.029), and the majority
    field is right.  Per vertex, ``common``'s inliers may also lie beyond
    that many of ``noise`` where the noise is shared between neighbours
    (:func:`local_noise`, from a vertex's neighbours, then reads too little
    of it: the same coin with its 0.005 mm of noise shared over 1.5
    spacings read 0.0031 mm, ``common`` spread 0.0052); the majority
    climbed too where it spreads :data:`CLIMBED_SPREAD_RATIO` times as far
    as ``common`` (there 0.021 mm, 4.1 x)."""
    judged = noise if lmean is None else lmean.noise_of(noise)
    level = common.spread * common.scale
    return (_beyond_band(sigma, noise) and common.surface is not None
            and (level <= NOISE_SLACK * judged or (lmean is None and sigma > CLIMBED_SPREAD_RATIO * level)))


#: The per-vertex majority field climbed a relief where its inliers spread
#: this many times as far as the common stiff field's (:func:`_majority_climbed`).
#: Where the majority is right it spreads about as far as that field (the
#: figure on the tray at 0.02 mm, 100k, in its local pass, the span leaving
#: the rims in its band: 0.051 against 0.044 mm, 1.17 x); where it climbed
#: the 30k coin's bust, 4.1 x.  With the rule, `bench_robustness.py`'s 72
#: rows and `bench_coins.py --seed 20 --sampling grid`'s 40 coins read as
#: without it.
CLIMBED_SPREAD_RATIO = 2.0


class FieldHeights(NamedTuple):
    """:func:`robust_background_height`'s result: signed heights (n,), inlier
    (n,) bool, noise sigma, sign +-1, whether the per-vertex readings may have
    taken a relief for field (asked only with ``check_doubt``: the local
    means read a relief where the stiff readings found one field,
    :func:`_noise_hides_relief`; or the sign was read for want of evidence,
    or from a field that spreads beyond one level, :data:`ONE_LEVEL_SPREAD`;
    or the refined field's inliers spread beyond :data:`NOISE_SLACK` noise
    sigmas, the band :func:`refine_field` allows at most, so that it took in
    a relief's low parts round by round), and whether the sign was the default for want of evidence
    (:func:`_choose_sign`'s rule 4)."""

    height: np.ndarray
    inlier: np.ndarray
    noise: float
    sign: int
    doubts_field: bool = False
    sign_by_default: bool = False


def robust_background_height(points: np.ndarray, frame: PlaneFrame, sign: str = "auto",
                             schedule: tuple = (6, 8) + (12,) * 12, gamma: float = 1e-5, k: float = 3.0,
                             max_points: int = 200_000, seed: int = 0, local: float = 0.0,
                             check_doubt: bool = False, default_sign: int = 1, means_noise: float = 0.0):
    """Signed heights over a robust background (Monge patch on ``frame``).

    The field is found by stiff models (:func:`stiff_field`; for
    ``sign='auto'`` under a raised and under an engraved relief, one picked by
    :func:`_choose_sign`), then refined coarse to fine along ``schedule``
    (:func:`refine_field`).  Where both readings find one field, the relief is
    a minority of the scan, and :func:`majority_field` finds the field and the
    sign; where its band then climbed a relief that one field left out, that
    field is refined with the sign instead (:func:`_majority_climbed`).  Rounds run on at most ``max_points`` points (a fixed random subset;
    the stiff models on :data:`STIFF_POINTS` of them); the heights of all
    points are evaluated once on the final surface.

    ``local`` > 0 (a Gaussian sigma in raster pixels of about the vertex
    spacing; in :func:`majority_field`, which a given sign also uses then, and
    :func:`refine_field`; the stiff fields then judge the local means of the
    heights, at the local means' noise): a point is
    also rejected when the local mean of the residuals around it is beyond
    ``k`` robust sigmas of those local means, and :func:`majority_field` takes
    the sign from the local means.  This keeps
    a relief out of the background fit even where it is lower than ``k``
    sigmas of the noise of a single vertex.

    ``check_doubt`` (per vertex, sign 'auto'): whether the per-vertex
    readings may have taken a relief for field (:class:`FieldHeights`).
    ``default_sign``: the sign for want of evidence (:func:`_choose_sign`'s
    rule 4), the per-vertex pass's where the local pass follows one that had
    evidence.  ``means_noise``: the local means' noise measured on a coarse
    reading's field (:func:`means_noise`), a floor under what white noise
    would keep of a vertex's (:meth:`LocalMean.noise_of`).

    Returns :class:`FieldHeights`.
    """
    P = np.asarray(points, dtype=np.float64)
    c = frame.plane_coords(P)
    uv_all = np.clip(c[:, :2] / frame.size, 0.0, 1.0)
    z_all = c[:, 2]
    n = P.shape[0]
    sub = fixed_subset(n, max_points, seed)
    uv, z, xy = uv_all[sub], z_all[sub], c[sub, :2]
    ras = Raster(xy, default_pixel(xy, sub.size))

    lmean = LocalMean(ras, local, measured=means_noise) if local > 0 else None
    noise = local_noise(xy, z, ras.pixel)
    if lmean is not None and sign != "auto":  # a given sign with local means: the majority field
        surf, med, sigma, s = majority_field(MongeFit(uv, z, gamma), z, sign, schedule, k, lmean)
        return FieldHeights(*_heights_of_all(surf, med, sigma, s, c, uv_all, z_all, k, local))
    signs = (1, -1) if sign == "auto" else ((1,) if sign == "raised" else (-1,))
    # the stiff models need few points
    few = fixed_subset(sub.size, STIFF_POINTS, seed)
    # with local means the stiff fields judge them too (the band's noise floor
    # the vertices' times noise_gain, for white noise): a coin's bust and
    # legend within 3 sigmas of one vertex's noise (40k at 0.02 mm, 100k at
    # 0.03) put both readings on one field, and the majority field of a relief
    # over half the face read it as engraved.  The means are taken about one
    # cubic span (_detrended_means): a one-sided local mean at the data's
    # border is biased by the field's slope
    zs, fields = _stiff_readings(uv, z, few, gamma, k, noise, signs, lmean)
    s, by_default = _choose_sign(fields, k, default_sign, xy[few]) if sign == "auto" else (signs[0], False)
    asks = check_doubt and lmean is None and sign == "auto" and sub.size >= STIFF_POINTS
    doubt = asks and (_noise_hides_relief(ras, uv, z, few, gamma, k, noise) if s == 0
                      else by_default or fields[s].spread > ONE_LEVEL_SPREAD)
    fit = MongeFit(uv, z, gamma)

    def refined(f: _Field):  # refine_field from the stiff field f, its inliers on every point
        inlier = f.inlier
        if few.size < sub.size:
            inlier = np.abs(zs - fit.z(f.surface) - f.level) <= k * f.scale
        return refine_field(fit, z, s, inlier, schedule, k, noise, ras, float(max(frame.size)), lmean)

    if s == 0:
        surf, med, sigma, s = majority_field(fit, z, sign, schedule, k, lmean)
        if _majority_climbed(sigma, fields[s], noise, lmean):
            surf, med, sigma = refined(fields[s])
    else:
        if fields[s].surface is None:  # a given sign whose stiff reading found no field
            raise FitError(NO_FIELD)
        surf, med, sigma = refined(fields[s])
        # a band that crept to its cap took in a relief's low parts round by round (a 30k height-map
        # coin in a 1.5 mm bowl: inliers 0.60 -> 0.92 of the points, 83 % of the relief): ask the local means
        doubt = doubt or (asks and _beyond_band(sigma, noise))
    return FieldHeights(*_heights_of_all(surf, med, sigma, s, c, uv_all, z_all, k, local), doubt, by_default)


def _heights_of_all(surf, med, sigma, s, c, uv_all, z_all, k, local):
    """:func:`robust_background_height`'s result on every point (plane
    coordinates ``c``) from the field ``surf`` found on the subset."""
    r_all = z_all - surf.evaluate(uv_all)[:, 2] - med
    lim = k * sigma
    inlier_all = (s * r_all <= lim) & (s * r_all >= -2 * lim)
    if local > 0:
        xy = c[:, :2]
        rm_all = LocalMean(Raster(xy, default_pixel(xy, xy.shape[0])), local).mean(r_all)
        rm_med, rm_sigma = _robust_sigma(rm_all[inlier_all])
        inlier_all &= s * (rm_all - rm_med) <= k * rm_sigma
    return r_all, inlier_all, float(sigma), s


def auto_threshold(hs: np.ndarray, sigma: float) -> float:
    """4 x the robust noise sigma, but at least 15 % of the relief height (the
    99.5th percentile of the sign-corrected heights): on a near noise-free scan
    (e.g. a GelSight plate, sigma ~0.2 um) background texture would otherwise
    pass the threshold."""
    return float(max(4.0 * sigma, 0.15 * np.percentile(hs, TOP_PERCENTILE)))


def _pieces(ras: Raster, img: np.ndarray):
    """The 8-connected components of ``img`` (labels, 0 outside) and the number
    of the raster's points in each (index 0: outside them)."""
    lab, nlab = ndimage.label(img, structure=np.ones((3, 3)))
    return lab, np.bincount(ras.lookup(lab), minlength=nlab + 1)


def _drop_specks(ras: Raster, img: np.ndarray, min_vertices: int) -> np.ndarray:
    """``img`` without its 8-connected components holding fewer than
    ``min_vertices`` of the raster's points."""
    lab, count = _pieces(ras, img)
    if count.size == 1:
        return img
    ok = count >= min_vertices
    ok[0] = False
    return ok[lab]


def fill_holes_keeping_exterior(img: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    """``img`` with its holes filled, as an outer contour is -- except holes that
    hold at least as much scan data as ``img`` itself, or :data:`FIELD_SHARE`
    of all of it.

    A component of the complement (4-connected) is a hole when it does not
    touch the raster's border.  A relief's own holes and counters are small; a
    "hole" holding that much data is the field a relief ring encloses (a
    coin's rim round the scan's own edge, with no data outside it, or a
    wreath's centre): it is background, not an inside to fill.
    occupied : the raster's pixels that hold vertices (the data)."""
    bg, n = ndimage.label(~img)
    if n == 0:
        return img.copy()
    data = np.bincount(bg.ravel(), weights=occupied.ravel().astype(float), minlength=n + 1)
    keep = data >= min(np.count_nonzero(img & occupied), FIELD_SHARE * np.count_nonzero(occupied))
    keep[np.unique(np.concatenate([bg[0], bg[-1], bg[:, 0], bg[:, -1]]))] = True
    keep[0] = False
    return ~keep[bg]


def _near_data(occupied: np.ndarray) -> np.ndarray:
    """The pixels within :data:`FIELD_JOIN_PX` of an ``occupied`` one: the
    data's extent on the raster, its sampling gaps filled."""
    return ndimage.binary_dilation(occupied, structure=np.ones((3, 3)), iterations=FIELD_JOIN_PX)


def _small_regions(lab: np.ndarray, areas: np.ndarray, min_region: float, occupied: np.ndarray,
                   edge_only: bool) -> np.ndarray:
    """Per region of ``lab`` (index 0: none), whether it is dropped: it holds
    under ``min_region`` of the largest one's ``areas`` and, with
    ``edge_only``, comes within :data:`FIELD_JOIN_PX` pixels of the data's
    edge (the end of :func:`_near_data`, so that gaps in the data of up to
    2 x FIELD_JOIN_PX pixels count as data; the raster's border is an edge).

    At the edge a fit extrapolates, and a tray's rims at 0.02 mm noise left
    blobs of 0.1 % of the scan there: their insides, trained as relief, taught
    the SVM that the field is relief, and the lettering's counters were filled
    (hidden recall 0.999 -> 0.697 when they were kept).  Inside the data a
    small region of single vertices above the threshold is a relief's own: a
    coin's letters and date, each well under 2 % of its rim and bust, were all
    dropped when every small region was.  The local means' regions drop every
    small one (``edge_only`` False): there a scanner's spike, a pair of
    vertices, is a blob of the kernel's size that the per-vertex opening
    removes (30 spikes on a lettering plate: IoU 0.849 with them kept, 0.864
    dropped), and the strokes the local means blur come from the per-vertex
    regions (:func:`_with_vertex_regions`)."""
    small = areas < min_region * areas.max()
    small[0] = False
    if not (edge_only and small.any()):
        return small
    at_edge = np.zeros(areas.size, dtype=bool)
    at_edge[np.unique(lab[_edge_band(occupied)])] = True
    return small & at_edge


def _edge_band(occupied: np.ndarray) -> np.ndarray:
    """The pixels within :data:`FIELD_JOIN_PX` of the data's edge, the end of
    :func:`_near_data` (the raster's border is an edge)."""
    pad = FIELD_JOIN_PX + 1  # the raster's border: beyond the dilation of _near_data
    outside = ~_near_data(np.pad(occupied, pad))
    # FIELD_JOIN_PX + 1 pixels back to the last occupied one, then FIELD_JOIN_PX into the data
    near_edge = ndimage.binary_dilation(outside, structure=np.ones((3, 3)), iterations=2 * FIELD_JOIN_PX + 1)
    return near_edge[pad:-pad, pad:-pad]


def _regions_from_heights(xy: np.ndarray, hs: np.ndarray, t: float, closing: float, margin: float,
                          min_region: float, px: float, within: np.ndarray | None = None, fill: bool = True,
                          local: bool = False):
    """Hysteresis threshold of the sign-corrected heights ``hs`` on a raster
    (regions above t/2 that reach above t with at least ``MIN_SEED_VERTICES``
    vertices; the low set limited to ``within`` if given), narrow concavities
    closed, small regions dropped (judged after the closing; of per-vertex
    heights only at the data's edge, of ``local`` means everywhere:
    :func:`_small_regions`), holes filled (``fill``;
    :func:`fill_holes_keeping_exterior`),
    grown by ``margin``.  Returns (mask, number of hysteresis regions kept)."""
    ras = Raster(xy, px)
    high, occupied = ras.rasterise(hs > t)
    low, _ = ras.rasterise(hs > 0.5 * t if within is None else (hs > 0.5 * t) & within)
    # Specks are told by their size in vertices, not by their width: the pixel
    # is about the vertex spacing, so an opening (the former speck removal, a disc
    # of 1.5 pixels on both sets) erased every structure less than ~3 vertex
    # spacings wide -- on a sparse scan whole letters (2 mm strokes at 0.6-0.9 mm
    # spacing).  A noise speck above t (>= 4 sigma) is a single vertex; seeds
    # need more.  The low set's isolated specks need no removal (hysteresis keeps
    # only seeded regions), only the spurs on its edges (below).
    high = _drop_specks(ras, high, MIN_SEED_VERTICES)
    lab, nlab = ndimage.label(low, structure=np.ones((3, 3)))
    if nlab == 0 or not high.any():
        return np.zeros(xy.shape[0], bool), 0
    seeded = np.zeros(nlab + 1, dtype=bool)
    seeded[np.unique(lab[high & (lab > 0)])] = True
    seeded[0] = False
    # an opening (a disc of 1.5 pixels) trims the noise spurs off a region's
    # edge; what it takes off is put back where it is more than a speck (a narrow
    # stroke, a few vertex spacings wide, rather than a spur of a few vertices)
    speck = ras.disc(1.5 * px)
    opened = ndimage.binary_opening(low, structure=speck)
    img = seeded[lab] & (opened | _drop_specks(ras, low & ~opened, int(np.count_nonzero(speck))))
    # the small regions are judged once narrow gaps are closed: a relief sampled
    # at the limit of its stroke width falls apart into fragments on the raster,
    # and a fragment is part of its letter, not a small region of its own
    closed = ras.close(img, closing)
    lab2, nlab2 = ndimage.label(closed, structure=np.ones((3, 3)))
    areas = np.bincount(lab2.ravel(), weights=img.ravel().astype(float), minlength=nlab2 + 1)
    areas[0] = 0
    keep = np.flatnonzero(~_small_regions(lab2, areas, min_region, occupied, edge_only=not local))
    keep = keep[keep > 0]
    kept = np.isin(lab2, keep)
    regions = np.unique(lab[kept & img]).size  # hysteresis regions kept
    img = fill_holes_keeping_exterior(kept, occupied) if fill else kept
    return ras.lookup(ras.grow(img, margin)), int(regions)


#: :func:`relief_left_outside`'s local-mean sigmas.  A low relief the pass-2
#: refit has half absorbed (bas-relief lettering on a tray, 4 noise sigmas
#: high) left blobs of 85 pixels beyond 4 sigmas and of 32 beyond 5; a coin
#: whose bust the per-vertex fits took in nearly whole (40k vertices at 0.015
#: mm noise, seed 1) leaves 65 pixels beyond 3.5 sigmas and 48 beyond 4.
#: Where there is no such relief the largest blob beyond 3.5 sigmas has 4-16
#: pixels on planes, domes and cylinders at 100k (the flank matrix, seeds 0
#: and 1), 20-43 on trays (on the rims, 6-14 pixels in from the data's
#: border), and 48-55 on a tray figure's 120k working subset (a 150k scan):
#: there the test calls.  A false alarm costs a second pass (about 3 s
#: there), and :func:`coarse_segmentation` keeps the first when the second
#: loses what the first found (:func:`_keeps`) or reads a much taller
#: relief that is no longer thin (:func:`_local_replaces`).
LEFT_OUTSIDE_SIGMAS = 3.5


def relief_left_outside(xy: np.ndarray, hs: np.ndarray, mask: np.ndarray, px: float,
                        valid: np.ndarray | None = None, sigma_px: float = LOCAL_SIGMA_PX,
                        k: float = LEFT_OUTSIDE_SIGMAS) -> bool:
    """Whether the heights outside ``mask`` still hold a relief.

    The heights of the ``valid`` points outside the mask are averaged locally
    (Gaussian of ``sigma_px`` pixels of size ``px``); noise averages out, a relief
    -- even one lower than the noise of a single vertex -- does not.  True when
    the local means depart from their median by more than ``k`` robust sigmas
    (of those local means, either side) over a connected area of at least the
    kernel's footprint (4 pi sigma_px^2 pixels, ~50 vertices): more than a noise
    blob.  Only pixels well covered by outside points count (at least half the
    typical kernel weight), so the edges of the data and of the mask add no noise.
    ``k``: :data:`LEFT_OUTSIDE_SIGMAS`.

    xy : (n, 2) plane coordinates;  hs : (n,) sign-corrected heights;  mask : (n,) bool.
    """
    out = ~np.asarray(mask, dtype=bool)
    if valid is not None:
        out &= np.asarray(valid, dtype=bool)
    if out.sum() < 4 * np.pi * sigma_px ** 2:
        return False
    lm = LocalMean(Raster(xy, px), sigma_px, weight=out.astype(np.float64))
    m = lm.pixels(np.where(out, hs, 0.0))
    occ = lm.count > 0
    use = occ & (lm.den >= 0.5 * np.median(lm.den[occ]))
    med, sig = _robust_sigma(m[use])
    lab, nlab = ndimage.label(use & (np.abs(m - med) > k * sig))
    if nlab == 0:
        return False
    return bool(np.bincount(lab.ravel())[1:].max() >= 4 * np.pi * sigma_px ** 2)


def coarse_segmentation(points: np.ndarray, normal_hint: np.ndarray, sign: str = "auto", threshold: float = 0.0,
                        closing: float = -1.0, margin: float = -1.0, min_region: float = 0.02,
                        pixel: float = 0.0, refine: bool = True, averaging: str = "auto",
                        normals: np.ndarray | None = None, local_first: bool = False) -> CoarseResult:
    """Automatic coarse segmentation (the relief's outline + safety margin; module notes).

    Pass 1 thresholds heights over a robust low-order Monge patch; pass 2
    (``refine``) refits the background as the pipeline does -- plane
    parametrisation, 4x4 base reparametrisation, a 16x16 B-spline with pass 1's
    region (holes filled, grown by 2 x margin + closing) as ignore area -- and
    thresholds again, which matters where the background turns up steeply; that
    last region's holes are left open (module notes).

    Parameters
    ----------
    points : (n, 3) float;  normal_hint : (3,) outward direction.
    sign : 'auto' | 'raised' | 'engraved'
    threshold : height threshold in mesh units; 0 = 4 x the robust noise sigma
        (regions above half of it that reach above it are kept).
    closing : radius of the disc that closes narrow concavities (mouths up to
        2 x closing wide are closed), mesh units; negative = :data:`CLOSING_SHARE`
        x the square root of the data's area.
    margin : safety margin the contour is grown by, mesh units; negative = the relief
        height estimate (the 99.5th percentile of the sign-corrected heights), so
        the margin keeps its proportion to the training strips (~3 x the height).
    min_region : regions (after the closing) smaller than this fraction of the
        largest are dropped: of the per-vertex heights where they reach the
        data's edge, of the local means everywhere (:func:`_small_regions`).
    pixel : raster pixel size; 0 = about the vertex spacing.
    averaging : 'vertex' -- per-vertex heights in the background's rejection and
        the threshold; 'local' -- local means over ``LOCAL_SIGMA_PX`` pixels in
        both (for a relief as low as a few noise sigmas; the threshold then applies
        to the local means); 'auto' -- per vertex, redone with local means when
        the heights outside the region still hold a relief (:func:`relief_left_outside`)
        or the per-vertex readings may have taken a relief for field
        (:class:`FieldHeights`: the local means read one where single vertices
        read one field, or the sign came for want of evidence or from a field
        spreading beyond one level, or the refined field's band crept to its
        widest), unless that pass loses the per-vertex
        one (but for a much lower relief), reads a much taller one that is
        no longer thin, or reads the other sign for want of evidence
        (:func:`_local_replaces`);
        where the per-vertex sign had evidence, the local pass keeps it for
        want of its own.
    local_first : the relief was read on local means before (a depth map's
        first pass, in other z units): with 'auto' the local pass runs too,
        guarded as when it is called (:func:`_local_replaces`).
    normals : (n, 3) vertex normals, optional: with them the Monge patch is
        over the plane the scan is a height field over (:func:`graph_frame`).
    """
    if averaging not in AVERAGING:
        raise FitError(f"averaging must be one of {AVERAGING}; got {averaging!r}")
    if sign not in SIGNS:
        raise FitError(f"sign must be one of {SIGNS}; got {sign!r}")
    P = np.asarray(points, dtype=np.float64)
    frame = graph_frame(P, normal_hint, normals)
    xy = frame.plane_coords(P)[:, :2]
    px = pixel if pixel > 0 else default_pixel(xy, P.shape[0])
    size = data_size(xy, px)
    closing = closing if closing >= 0 else CLOSING_SHARE * size

    def segment(sign_asked, **kw):  # one pass of _segment on this scan
        return _segment(P, normal_hint, frame, xy, px, sign_asked, threshold, closing, margin, min_region, refine,
                        size, **kw)

    res, fitted, doubt = segment(sign, local=averaging == "local", check_doubt=averaging == "auto")
    if averaging == "auto" and (local_first or doubt
                                or relief_left_outside(xy, res.sign * res.height, res.mask, px, fitted)):
        # for want of evidence of its own the local pass keeps the per-vertex sign
        loc = _local_pass(segment, sign, res, fitted, xy, px)
        if _local_replaces(loc, res, size):
            res = _with_vertex_regions(confirmed_sign(loc, res), _vertex_pass_of_sign(segment, loc.sign, res), xy, px,
                                       closing, min_region)
    return _with_off_field(res, xy, px)


def confirmed_sign(kept: CoarseResult, other: CoarseResult) -> CoarseResult:
    """``kept``, its sign no longer a guess (:attr:`CoarseResult.sign_by_default`)
    where ``other``, another reading of the same scan, read that sign from
    evidence: a guess is a sign no reading had evidence for."""
    if kept.sign_by_default and other.sign == kept.sign and not other.sign_by_default:
        return replace(kept, sign_by_default=False)
    return kept


#: The local reading's means spread this many times what white noise keeps
#: of a vertex's (:func:`means_noise` on its own field): the noise is shared
#: between neighbours, and the pass is read again at the noise measured.
#: On white noise the ratio is 1.05-1.14 (coins of 40k-100k at 0.02-0.03
#: mm, a low bust on a tilted bowl); with noise shared over 1.5 vertex
#: spacings (``noise_model='correlated'``) 3.6-20.
SHARED_NOISE_RATIO = 2.0

#: ... and that reading, if it reads the per-vertex sign, is kept only where
#: it leaves out at most this share of the per-vertex region (another sign's
#: region is no measure of it): what single vertices read several noise sigmas
#: over their field is relief, and a band widened to the noise measured
#: that leaves more of it out has climbed the relief.  Random coins whose
#: relief is 60 % of the face (80k-150k, noise shared over 1.5 spacings)
#: lost 0.38 of it (IoU 0.88-0.90 -> 0.27-0.46); where the reading again
#: was right it lost 0.03-0.16.
SHARED_NOISE_LOST = 0.25

#: ... and where the first local reading left a field, only where it keeps
#: at least this share of that reading's region.  Judged at white noise's
#: level the means read some noise as relief, round the relief, not in
#: place of it: where the second reading was right it kept 0.65-1.00 of
#: the first one's region (`bench_coins.py --seed 20 --sampling grid
#: --noise-model correlated`); where its field climbed a relief over 72 %
#: of the face, 0.30 (IoU 0.729 -> 0.307).
SHARED_NOISE_KEPT = 0.5


def _local_pass(segment, sign, vertex: CoarseResult, fitted: np.ndarray, xy: np.ndarray, px: float):
    """The local-means reading (``segment(sign, local=True, ...)``) after the
    per-vertex one ``vertex`` (its field the ``fitted`` points outside its
    region), judged at what white noise keeps of a vertex's noise through
    the Gaussian or, where its own field's means spread more than
    :data:`SHARED_NOISE_RATIO` times that or it left too little field to
    tell (noise read as relief everywhere), read again at the noise
    measured: the lower of the two fields' (:func:`means_noise`; a wrong
    reading's field -- noise taken for relief, a relief taken for field --
    spreads wider than the noise), unless, reading the same sign, that
    leaves out more than :data:`SHARED_NOISE_LOST` of the per-vertex region
    or keeps less than :data:`SHARED_NOISE_KEPT` of the first local one's."""
    loc, loc_fitted, _ = segment(sign, local=True, default_sign=vertex.sign)
    ras = Raster(xy, px)
    shared = means_noise(loc, loc_fitted, ras)  # 0: it left too little field to tell
    if 0.0 < shared <= SHARED_NOISE_RATIO * loc.noise * LocalMean(ras, LOCAL_SIGMA_PX).noise_gain:
        return loc
    measured = [x for x in (shared, means_noise(vertex, fitted, ras)) if x > 0.0]
    if not measured:
        return loc
    again = segment(sign, local=True, default_sign=vertex.sign, means_noise=min(measured))[0]
    if again.sign != vertex.sign:
        return again
    lost = np.count_nonzero(vertex.mask & ~again.mask)
    kept = np.count_nonzero(loc.mask & again.mask)
    keeps = lost <= SHARED_NOISE_LOST * np.count_nonzero(vertex.mask) and (
        shared == 0.0 or kept >= SHARED_NOISE_KEPT * np.count_nonzero(loc.mask))
    return again if keeps else loc


def means_noise(res: CoarseResult, fitted: np.ndarray, ras: Raster) -> float:
    """The noise of the local means (:data:`LOCAL_SIGMA_PX`) of the heights of
    a coarse reading ``res`` over its field (the ``fitted`` points outside
    its region, each mean over them alone), by :func:`_local_sigma`: their
    robust sigma, or the spread below the field's level where that is smaller
    (a relief's low parts left in the field spread the means upwards).  0
    where the field has under :data:`MIN_SIGMA_POINTS` points.  ``ras``: the
    raster of the points (:class:`Raster`)."""
    field = fitted & ~res.mask
    if np.count_nonzero(field) < MIN_SIGMA_POINTS:
        return 0.0
    means = LocalMean(ras, LOCAL_SIGMA_PX, field.astype(np.float64))
    return _local_sigma(means.mean(res.sign * res.height)[field], means.noise_of(res.noise))


#: A point this many noise sigmas (per vertex) beyond the field on the
#: relief's other side (below it for a raised relief) is neither field nor
#: relief: a coin's side where a height map's disc reaches past its face, a
#: scanner's dropout.  Far beyond the noise (a coin's side falls 10-100 x it)
#: and seeded by :data:`MIN_SEED_VERTICES` vertices, as the relief's regions are.
OFF_FIELD_SIGMAS = 6.0


def _with_off_field(res: CoarseResult, xy: np.ndarray, px: float) -> CoarseResult:
    """``res`` with the points far beyond the field on the relief's other
    side (:data:`OFF_FIELD_SIGMAS`; hysteresis, grown by the margin) added to
    its region, the area the background fits ignore: a coin whose height
    map reached 0.3 mm past its face onto its side, falling 1.5 mm, had
    that fall in its background fit (bent down at the border, the fit's rms
    4 x the noise) and in the depth map's reading of the relief's height (a
    working copy 2.3 x flatter), and gave IoU 0.19 against 0.98 without the
    fall."""
    t = OFF_FIELD_SIGMAS * res.noise
    other_side = -res.sign * res.height
    if not (np.isfinite(t) and t > 0 and np.count_nonzero(other_side > t) >= MIN_SEED_VERTICES):
        return res  # nothing that far (most scans): no raster
    beyond = _regions_from_heights(xy, other_side, t, 0.0, res.margin, 0.0, px, fill=False)[0]
    if not (beyond & ~res.mask).any():
        return res
    mask = res.mask | beyond
    return replace(res, mask=mask, field_share=largest_field_share(xy, px, mask))


def _vertex_pass_of_sign(segment, s: int, vertex: CoarseResult) -> CoarseResult:
    """The per-vertex pass ``vertex``, or where the local pass read the other
    sign, the per-vertex pass of that sign (``segment(sign_name, **kw)``: a
    :func:`_segment` pass of the scan), so
    that its regions are the ones :func:`_with_vertex_regions` adds: the
    local means blur a letter below their threshold whichever sign the first
    pass read (an engraved 80k coin whose per-vertex sign came by default:
    its region 0.806 -> 0.759 of the scan, IoU 0.957 -> 0.944, without them).
    The original pass where that one finds no field (FitError)."""
    if vertex.sign == s:
        return vertex
    try:
        return segment(SIGN_NAME[s], local=False)[0]
    except FitError:
        return vertex


def _with_vertex_regions(local: CoarseResult, vertex: CoarseResult, xy: np.ndarray, px: float,
                         closing: float, min_region: float) -> CoarseResult:
    """The local pass's result with the per-vertex pass's regions added
    (grown by the local pass's margin) where both read one relief: the same
    sign, and a local relief at least :data:`LOWER_RELIEF_SHARE` of the
    per-vertex one's height (below it the per-vertex region is not that
    relief: :func:`_local_replaces`).  The local means blur a stroke a few
    vertices wide below their threshold, which single vertices read many
    noise sigmas high: a coin's letters 0.06 mm high at 0.005 mm noise (80k)
    averaged 0.025 mm against the local threshold of 0.038 and were left out
    whole, while the per-vertex heights put 71 % of them over 0.041.  The
    result's threshold, heights and region count stay the local pass's (the
    added regions are the per-vertex heights over the per-vertex threshold,
    their holes left open as in pass 2)."""
    same_relief = local.sign == vertex.sign and relief_top(local) >= LOWER_RELIEF_SHARE * relief_top(vertex)
    if not (same_relief and vertex.mask.any()):
        return local
    added, _ = _regions_from_heights(xy, vertex.sign * vertex.height, vertex.threshold, closing, local.margin,
                                     min_region, px, fill=False)
    mask = local.mask | added
    return replace(local, mask=mask, field_share=largest_field_share(xy, px, mask))


def _local_replaces(local: CoarseResult, vertex: CoarseResult, size: float) -> bool:
    """Whether the local-means pass's result replaces the per-vertex one on a
    scan of ``size``: it found a region, and either reads the same sign and
    keeps the per-vertex region (:func:`_keeps`) or reads a relief under
    :data:`LOWER_RELIEF_SHARE` of its height (:func:`relief_top`), but not
    one :data:`TALLER_RELIEF_RATIO` times taller and no longer thin
    (:func:`_thin`) where the per-vertex one is; or it reads the other sign, which it
    does from evidence only (for want of it, it keeps the per-vertex sign:
    :func:`coarse_segmentation`).  An engraved plaque on the dome: raised per
    vertex (the majority field's heavier tail), engraved from the local means'
    stiff readings -- taken.  A 30k engraved pixel coin: engraved per vertex
    from its readings' spreads, and nothing decided on local means, which
    defaulted to raised before (IoU 0.86 -> 0.16 when that was taken) and
    keep it engraved now.  A local pass with an empty region (an engraved
    figure on the cylinder, forced) is refused; one after a per-vertex pass
    with an empty region is taken, whatever its height (there is nothing the
    per-vertex pass found for it to be taller than)."""
    if not local.mask.any():
        return False
    if local.sign != vertex.sign:
        return True
    low, high = relief_top(local), relief_top(vertex)
    if low < LOWER_RELIEF_SHARE * high:
        return True
    if 0 < high and TALLER_RELIEF_RATIO * high < low and _thin(high, size) and not _thin(low, size):
        return False
    return _keeps(local.mask, vertex.mask)


def _thin(height: float, size: float) -> bool:
    """Whether a relief of ``height`` has a relief's proportions on a scan of
    ``size`` in one unit: one :func:`~meshfilters.core.neighbours.depth_factor`
    does not read as a depth map's (:mod:`~meshfilters.core.depth`)."""
    return depth_factor(height, size) == 1.0


def relief_top(res: CoarseResult) -> float:
    """The height of a coarse reading's relief: :data:`TOP_PERCENTILE` of the
    sign-corrected heights in its region (0 for an empty one)."""
    return float(np.percentile(res.sign * res.height[res.mask], TOP_PERCENTILE)) if res.mask.any() else 0.0


#: The local-means pass replaces the per-vertex one, whatever of its region
#: it loses, where its own relief is under this share of the per-vertex
#: relief's height.  Averaging lowers the noise, not a relief: one found per
#: vertex, several noise sigmas high, stands as high over the local means'
#: field, unless that field follows it -- and the local fields, which reject
#: on the local means too, take in less of a relief than the per-vertex ones.
#: What the local field follows where the per-vertex field did not is the
#: background's own shape.  On a figure on the tray at 0.02 and 0.05 mm
#: noise (100k, seed 0) the per-vertex field kept to the flat floor and its
#: region was the turned-up rims, 6.6-9.0 mm high, while the local means'
#: field climbed them and its region was the figure, 1.0 mm (0.11-0.16 of
#: it; IoU 0.000 and 0.197 with the per-vertex reading; 0.106 on a 30k
#: quarter-round one at 0.005 mm, a review's).  Where both passes read one
#: relief the share is 0.50-1.42 (the coins of `bench_coins.py --seed 18`
#: and a review's random coins) and 0.9-1.2 (the flank matrix and plaques at
#: 0.08 mm); a wrong local reading of the same sign that lost a right
#: per-vertex one came at 0.385-0.47 (engraved bas-relief plaques 4 mm high
#: on the dome, 15k, a review's).  A quarter lies between, about 1.5 x from
#: either side.
LOWER_RELIEF_SHARE = 0.25

#: ... and it does not replace it, however much of it it keeps, where its
#: relief is more than this many times taller and no longer thin
#: (:func:`_thin`) while the per-vertex one is.  A local relief several
#: times the per-vertex one's was the bust on pixel coins as given (z in
#: counts: 2.7-4.8 x, right; but their per-vertex reliefs were already a
#: depth map's, 5-21 % of the face) and the rims taken by a wrong local field
#: on gentler trays (rims rising 4 mm over 20 or 3 over 25, 0.08 mm noise,
#: 100k: the per-vertex figure 0.97 % of the scan, the local rims 4.8 %,
#: 4.9 x).
TALLER_RELIEF_RATIO = 3.0


#: The local-means pass replaces the per-vertex one unless it loses this
#: share of the per-vertex region: what single vertices read as relief,
#: several noise sigmas high, is relief whatever the local means missed --
#: unless the local relief is far lower (:data:`LOWER_RELIEF_SHARE`).
#: Where the local means found what the vertices missed (a coin's bust,
#: bas-relief lettering) they hold 0.79-1.00 of it; on a figure on a tray
#: with steep flanks (100k, seed 0) the local-means fields stayed on the flat
#: floor, the region was the turned-up rims and held none of the figure
#: (IoU 0.99 -> 0.00 when the pass is forced).
LOCAL_KEEPS_SHARE = 0.5

#: ... and that lost part is at least this share of the scan's vertices: a
#: relief's, not a few spikes' (a scanner's outliers, pairs of vertices a
#: relief height high, are a per-vertex region that the local means average
#: away; 30 of them on a 60k low-relief lettering scan were its only region).
LOCAL_LOST_SHARE = 0.005


def _keeps(local: np.ndarray, vertex: np.ndarray) -> bool:
    """Whether the local-means region ``local`` keeps the per-vertex region
    ``vertex``: it loses less than :data:`LOCAL_KEEPS_SHARE` of it, or less
    than :data:`LOCAL_LOST_SHARE` of the scan (both passes reading one sign)."""
    lost = np.count_nonzero(vertex & ~local)
    return lost < LOCAL_KEEPS_SHARE * np.count_nonzero(vertex) or lost < LOCAL_LOST_SHARE * vertex.size


def _local_heights(ras: Raster, sigma_px: float, hs: np.ndarray, weight: np.ndarray | None = None):
    """Local means of the heights ``hs`` (Gaussian of ``sigma_px`` pixels) and
    where they reach half their local maximum (the maximum within 2 sigma, which
    from a step's edge sees 98 % of the plateau).  The blur moves the contour of a
    threshold below half the step outwards (by ~1.3 sigma at a tenth of it); the
    half-maximum contour of a blurred step stays on the step, whatever its height.
    Returns (local means (n,), half-maximum mask (n,) bool)."""
    img = LocalMean(ras, sigma_px, weight).pixels(hs)
    ref = ndimage.maximum_filter(img, footprint=ras.disc(2 * sigma_px * ras.pixel), mode="nearest")
    return ras.lookup(img), ras.lookup(img >= 0.5 * ref)


#: Fewer field points than this give the threshold their robust sigma alone:
#: the level of a histogram needs a few points on each side.
MIN_SIGMA_POINTS = 10


def _local_sigma(hd_field: np.ndarray, noise: float) -> float:
    """The noise of the local-mean heights ``hd_field`` (sign-corrected: the
    relief above) of the field's points: their robust sigma, or their spread
    below the field's level (:func:`field_level`, judged at ``noise``, what
    the Gaussian keeps of a vertex's noise; the RMS of the lower side, a
    half-normal's sigma) where that is smaller.  A bas-relief whose low
    slopes lie within the field's band spreads those means upwards only: on
    a coin at 0.03 mm (150k, bowl 1.5 mm, portrait 0.04-0.11 mm high) they
    gave 0.026 mm against 0.0045 mm of noise, and the threshold (4 x) stood
    over most of the bust.  A field the fit leaves some shape in (a tray's
    rims) spreads them both ways, and keeps its sigma."""
    if hd_field.size == 0:
        return NOISE_FLOOR  # no field points: the threshold is the relief's share alone (auto_threshold)
    robust = float(_robust_sigma(hd_field)[1])
    if hd_field.size < MIN_SIGMA_POINTS:
        return robust
    level = field_level(hd_field, 1, level_scale(hd_field, noise))
    below = hd_field[hd_field < level] - level
    return float(min(robust, np.sqrt(np.mean(below ** 2)))) if below.size else robust


def _segment(P, normal_hint, frame, xy, px, sign, threshold, closing, margin, min_region, refine, size, local,
             check_doubt=False, default_sign=1, means_noise=0.0):
    """The two passes of :func:`coarse_segmentation` with per-vertex (``local``
    False) or local-mean heights.  Returns (CoarseResult, fitted (n,) bool: the
    points the last background was fitted to, whose heights are residuals --
    the pass-2 patch outside its ignore area, or all points after pass 1;
    :attr:`FieldHeights.doubts_field` of its first background, asked
    with ``check_doubt``)."""
    from .parametrisation import parametrise

    sl = LOCAL_SIGMA_PX if local else 0.0
    ras = Raster(xy, px) if local else None
    means = LocalMean(ras, sl, measured=means_noise) if local else None  # the detection heights' Gaussian
    fh = robust_background_height(P, frame, sign, local=sl, check_doubt=check_doubt, default_sign=default_sign,
                                  means_noise=means_noise)
    h, inlier, sigma, s, doubt = fh[:5]
    fitted = np.ones(P.shape[0], dtype=bool)
    # detection heights: per vertex, or local means (with their own noise level)
    if local:
        hd, within = _local_heights(ras, sl, s * h)
        t_sigma = _local_sigma(hd[inlier], means.noise_of(sigma))
    else:
        hd, t_sigma, within = s * h, sigma, None
    t = threshold if threshold > 0 else auto_threshold(hd, t_sigma)
    if margin < 0:
        margin = max(relief_length(float(np.percentile(s * h, TOP_PERCENTILE)), size), 2 * px)
    mask, regions = _regions_from_heights(xy, hd, t, closing, margin, min_region, px, within, local=local)
    for _ in range(1 if refine else 0):  # pass 2 (also when pass 1 found nothing: its field may be too stiff)
        ign = _regions_from_heights(xy, hd, t, closing, 2 * margin + closing, min_region, px, within, local=local)[0]
        if ign.mean() > 0.6:
            break  # too little background left for a fine refit: keep pass 1
        par = parametrise(P, frame, fit_mask=~ign)
        fit = np.flatnonzero(par.patch & ~ign)
        rng = np.random.default_rng(0)
        sub = np.sort(rng.choice(fit, min(fit.size, PASS2_POINTS), replace=False))
        heights = _pass2_heights(P, par.uv, sub, fit, normal_hint, local, xy, px)
        if heights is not None:
            h2, med, sigma = heights
            h = np.where(par.patch, h2 - med, 0.0)
            fitted = par.patch & ~ign
            if local:
                hd, within = _local_heights(ras, sl, s * h, par.patch.astype(np.float64))
                t_sigma = _local_sigma(hd[fit], means.noise_of(sigma))
            else:
                hd, t_sigma = s * h, sigma
            t = threshold if threshold > 0 else auto_threshold(hd, t_sigma)
            new, regions = _regions_from_heights(xy, hd, t, closing, margin, min_region, px, within, fill=False,
                                                 local=local)
            grew = (new & ~mask).sum() > 0.01 * max(mask.sum(), 1)
            mask = new
            if not grew:
                break
    return CoarseResult(mask, s, h, sigma, t, regions, margin, "local" if local else "vertex",
                        largest_field_share(xy, px, mask), fh.sign_by_default), fitted, doubt


def _pass2_heights(P, uv, sub, fit, normal_hint, local: bool, xy: np.ndarray, px: float):
    """(heights (n,), their median and robust sigma on the ``fit`` points) over
    the pass-2 background fitted to the ``sub`` points: a 16 x 16 thin plate of
    :data:`PASS2_GAMMA`, per vertex at the local means' tension where the
    stiffer plate stands off at the data's edge (:func:`_flattened_at_edge`,
    on a raster of ``px`` over the plane coordinates ``xy``) and the softer
    one can be solved.  None where no fit can be solved."""
    from .background import signed_heights

    def heights(gamma):
        try:
            surf = shared_fitter(16, 16).fit(uv[sub], P[sub], gamma, measure=False)[0]
        except FitError:
            return None
        h = signed_heights(surf, P, uv, normal_hint).height
        return (h, *_robust_sigma(h[fit]))

    out = heights(PASS2_GAMMA[local])
    if out is None or local or not _flattened_at_edge(out[0], fit, out[1], out[2], Raster(xy, px)):
        return out
    softer = heights(PASS2_GAMMA[True])
    return out if softer is None else softer


#: The per-vertex pass-2 background is fitted again at the local means'
#: tension where the stiffer plate leaves its fitted points along the data's
#: edge (:func:`_edge_band`) this many noise sigmas off, in the median: it
#: flattened a background that still curves there, and single vertices read
#: the misfit as relief along the border (any misfit there counts: on an
#: engraved coin with shared noise, the rim's groove in a band 82 % fitted,
#: 2.0 sigmas low; the softer plate took the region from 0.61 to 0.95 of the
#: relief).  The lettering on the tray at
#: 0.02 mm noise (100k): 2.0, 0.5 at the softer tension (strips along two
#: edges had been taken: 613 false relief vertices end to end, IoU 0.867
#: against the oracle's 0.917); at 0.08 mm, 0.7; on the plane, the dome and
#: the cylinder 0.00-0.07.  Everywhere else the stiffer plate stays (see
#: :data:`PASS2_GAMMA`).
EDGE_BIAS_SIGMAS = 1.2

#: ... read only where the fitted points hold at least this share of the
#: edge band: the field along the edge, not a few points beside a relief
#: there (a coin's rim: 1 of the band's 4134 points, 5 sigmas high).
EDGE_FIT_SHARE = 0.5


def _flattened_at_edge(h: np.ndarray, fit: np.ndarray, med: float, sigma: float, ras: Raster) -> bool:
    """Whether the heights ``h`` of the fitted points ``fit`` (indices) stand
    :data:`EDGE_BIAS_SIGMAS` noise sigmas off their median ``med`` along the
    data's edge, in the median, where they hold :data:`EDGE_FIT_SHARE` of it."""
    band = ras.lookup(_edge_band(ras.occupied()))
    edge = band[fit]
    if not edge.any() or np.count_nonzero(edge) < EDGE_FIT_SHARE * np.count_nonzero(band):
        return False
    return bool(abs(np.median(h[fit][edge]) - med) > EDGE_BIAS_SIGMAS * sigma)


#: Pixels this far (in pixels) from one holding a vertex still join the
#: background's pieces: a sampling coarser than the pixel along one direction
#: (a 0.15 x 0.4 mm grid) leaves whole rows of pixels empty, and a thin field
#: ring a pixel or two wide.
FIELD_JOIN_PX = 2


#: The border depth's raster pixel in mean spacings of the points: about nine
#: points a pixel, so that the data leave no empty pixel inside.
BORDER_PIXEL_SPACINGS = 3.0


def _border_raster(xy: np.ndarray):
    """The raster of :func:`border_depth` (:data:`BORDER_PIXEL_SPACINGS`), the
    data on it (closed by a pixel, its holes filled: a relief's holes in the
    data are not the border) and each pixel's distance in pixels from the
    data's outer border (1 on it).  Returns (raster, data, distance)."""
    ras = Raster(xy, BORDER_PIXEL_SPACINGS * default_pixel(xy, xy.shape[0]))
    occ = ndimage.binary_fill_holes(ras.close(ras.occupied(), ras.pixel))
    return ras, occ, ndimage.distance_transform_edt(occ)  # the raster's margin leaves its edge pixels empty


def border_depth(xy: np.ndarray) -> np.ndarray:
    """(m,) each point's distance from the data's outer border over the
    largest such distance (one pixel's share at the border, 1 deepest in;
    a scan a few pixels across never reads as far in; :func:`_border_raster`)."""
    ras, _, d = _border_raster(xy)
    return _depth_share(ras, d)


def _depth_share(ras: "Raster", d: np.ndarray) -> np.ndarray:
    """:func:`border_depth` from :func:`_border_raster`'s raster and distances."""
    return ras.lookup(d) / max(float(d.max()), 1.0)


def border_pieces(xy: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """(m,) bool: the points ``inside`` (bool over the plane coordinates
    ``xy``) whose 8-connected piece of the data (the majority of each pixel of
    :func:`_border_raster`) reaches the data's outer border: a rim, not the
    islands on its level inside it (a bust's top as high as the rim's)."""
    return _pieces_reaching(*_border_raster(xy), inside)


def _pieces_reaching(ras: "Raster", occ: np.ndarray, d: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """:func:`border_pieces` on :func:`_border_raster`'s raster, data and distances."""
    img = ras.rasterise(np.asarray(inside, dtype=bool))[0] & occ
    lab, _ = _pieces(ras, img)
    touching = np.unique(lab[img & (d <= 1.0)])
    return np.asarray(inside, dtype=bool) & np.isin(ras.lookup(lab), touching[touching > 0])


#: Points all but a tenth (:data:`RING_QUANTILE`) of which lie within this
#: share of the way from the data's border to the scan's deepest point
#: (:func:`border_depth`) only ring the scan.  An engraved region round a
#: raised plaque over 80 % of the plane reached 0.185 (30k), the flat top of
#: a coin's 1.5 mm rim 0.12; engraved lettering and figures cut by the scan's
#: edge reach 0.65, a coin's field inside its rim 0.41-0.54.
RING_REACH = 0.25
RING_QUANTILE = 0.9


def rings_the_border(xy: np.ndarray, inside: np.ndarray) -> bool:
    """Whether the points ``inside`` (bool over the plane coordinates ``xy``)
    only ring the data's border (:data:`RING_REACH`)."""
    return _only_rings(border_depth(xy), inside)


def _only_rings(depth: np.ndarray, inside: np.ndarray) -> bool:
    """:func:`rings_the_border` from the points' :func:`border_depth`."""
    return bool(inside.any() and np.quantile(depth[inside], RING_QUANTILE) < RING_REACH)


def largest_field_share(xy: np.ndarray, px: float, mask: np.ndarray) -> float:
    """The share of the vertices in the largest 8-connected piece of the
    background ``~mask`` on a raster of ``px``: a field to fit is one piece (the
    field round a relief, the field a coin's rim encloses), not the specks a
    threshold at the noise leaves between its regions."""
    ras = Raster(xy, px)
    img, occ = ras.rasterise(~np.asarray(mask, dtype=bool))
    _, count = _pieces(ras, img & _near_data(occ))
    return float(count[1:].max()) / xy.shape[0] if count.size > 1 else 0.0


def given_region_margin(xy: np.ndarray, px: float) -> float:
    """The automatic safety margin of a given region: :data:`GIVEN_MARGIN_SHARE`
    of the scan's size (plane coordinates ``xy``, raster pixel ``px``)."""
    return GIVEN_MARGIN_SHARE * data_size(xy, px)


def mask_with_margin(points: np.ndarray, normal_hint: np.ndarray, mask: np.ndarray, margin: float,
                     fill_holes: bool = False, pixel: float = 0.0) -> np.ndarray:
    """Grow a given vertex mask by ``margin`` (negative: :data:`GIVEN_MARGIN_SHARE`
    of the scan's size) and optionally fill its holes, on a raster."""
    P = np.asarray(points, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if margin == 0 and not fill_holes:
        return mask.copy()
    frame = frame_all(P, normal_hint)
    xy = frame.plane_coords(P)[:, :2]
    ras = Raster(xy, pixel if pixel > 0 else default_pixel(xy, P.shape[0]))
    if margin < 0:
        margin = given_region_margin(xy, ras.pixel)
    img, _ = ras.rasterise(mask)
    if fill_holes:
        img = ndimage.binary_fill_holes(img)
    img = ras.grow(img, margin)
    return ras.lookup(img) | mask


def polygon_mask(points: np.ndarray, normal_hint: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Vertices inside a closed polygon of picked points, in the least-squares plane of the mesh.

    polygon : (k, 3) float, k >= 3, joined in order and closed.
    """
    from matplotlib.path import Path

    poly = np.asarray(polygon, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 3:
        raise FitError(f"a contour needs at least 3 picked points, got {poly.shape[0] if poly.ndim == 2 else 0}")
    P = np.asarray(points, dtype=np.float64)
    frame = frame_all(P, normal_hint)
    xy = frame.plane_coords(P)[:, :2]
    pxy = frame.plane_coords(poly)[:, :2]
    return Path(pxy, closed=False).contains_points(xy)


#: The background under a given region is judged from a Monge patch of this
#: many control points per direction: enough to follow a cylinder or a dome
#: across the scan, too few to follow a relief.
SIGN_CTRL = 4


def region_sign(points: np.ndarray, normal_hint: np.ndarray, mask: np.ndarray) -> int:
    """+1 if the ``mask`` region stands out of the background (raised), -1 if
    it is sunk into it (engraved): the median height of its points over a
    smooth Monge patch fitted to the points outside it, against the median of
    those points.  points : (n, 3);  mask : (n,) bool with points on both sides."""
    P = np.asarray(points, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if mask.all() or not mask.any():
        raise FitError("the region and the rest of the scan must both hold vertices to tell raised from engraved")
    frame = frame_all(P, normal_hint)
    c = frame.plane_coords(P)
    uv = np.clip(c[:, :2] / frame.size, 0.0, 1.0)
    Z = np.column_stack([np.zeros((P.shape[0], 2)), c[:, 2]])
    surf, _ = shared_fitter(SIGN_CTRL, SIGN_CTRL).fit(uv[~mask], Z[~mask], 1e-3, measure=False)
    r = c[:, 2] - surf.evaluate(uv)[:, 2]
    return 1 if np.median(r[mask]) >= np.median(r[~mask]) else -1
