"""Coarse relief segmentation: what the paper's snake provides -- an outer
contour of the relief with a safety margin, blind to internal holes and to
pockets behind narrow mouths -- found automatically.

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
   relief), holes filled, then grown by the safety margin;
4. looked up back per vertex.

A relief whose height is comparable to the scanner noise (e.g. tops of
0.2-0.5 mm over sigma 0.08 mm) escapes per-vertex tests: the ``k`` sigma
rejection keeps most of its vertices among the background inliers, the
background follows it and the threshold finds little or nothing.  Such a
relief shows up as a spatially coherent elevation of the smoothed heights
left outside the region (:func:`relief_left_outside`); the segmentation is
then redone on local means (a Gaussian of ``LOCAL_SIGMA_PX`` pixels, noise
about 7x lower) -- in the background's rejection and in the threshold.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import FitError
from .bspline import BSplineFitter
from .parametrisation import PlaneFrame, frame_all
from .robust import robust_location_scale

#: Added to every robust sigma here, so a noise-free (synthetic or exactly
#: planar) background still gives a finite threshold ratio.
NOISE_FLOOR = 1e-12

SIGNS = ("auto", "raised", "engraved")
AVERAGING = ("auto", "vertex", "local")

#: Gaussian sigma (raster pixels, ~ vertex spacings) of the local means: ~50
#: vertices under the kernel, the noise of a mean ~1/7 of a vertex's.
LOCAL_SIGMA_PX = 2.0

#: A hysteresis seed (a connected region above the threshold) holds at least
#: this many vertices: above 4 noise sigmas a noise speck is a single vertex
#: (two adjacent ones: ~1e-9 per vertex), while a relief stroke only a couple
#: of vertex spacings wide must still seed its region.
MIN_SEED_VERTICES = 2


@dataclass
class CoarseResult:
    """mask : (n,) bool coarse relief (the ignore area);  sign : +1 raised / -1
    engraved;  height : (n,) robust first height estimate;  noise : robust
    noise sigma of the background;  threshold : height threshold used;
    regions : number of relief regions kept;  margin : the safety margin used;
    averaging : 'vertex' (per-vertex heights thresholded) or 'local' (local means
    thresholded: ``threshold`` then applies to the local-mean heights, ``noise``
    stays the per-vertex sigma)."""

    mask: np.ndarray
    sign: int
    height: np.ndarray
    noise: float
    threshold: float
    regions: int
    margin: float = 0.0
    averaging: str = "vertex"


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

    sigma_px : Gaussian sigma in pixels;  weight : (n,) optional point weights."""

    def __init__(self, ras: Raster, sigma_px: float, weight: np.ndarray | None = None):
        self.ras, self.sigma_px = ras, float(sigma_px)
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


def _robust_sigma(x: np.ndarray):
    """(median, robust sigma + NOISE_FLOOR)."""
    med, sigma = robust_location_scale(x)
    return med, sigma + NOISE_FLOOR


def default_pixel(points_xy: np.ndarray, n: int) -> float:
    """About the mean vertex spacing, bounded to keep the raster under ~16M pixels."""
    span = np.ptp(points_xy, axis=0)
    area = float(max(span[0], 1e-12) * max(span[1], 1e-12))
    spacing = np.sqrt(area / max(n, 1))
    return float(max(spacing, np.sqrt(area / 16e6)))


def robust_background_height(points: np.ndarray, frame: PlaneFrame, sign: str = "auto",
                             schedule: tuple = (6, 8) + (12,) * 12, gamma: float = 1e-5, k: float = 3.0,
                             max_points: int = 200_000, seed: int = 0, local: float = 0.0):
    """Signed heights over a robust background (Monge patch on ``frame``).

    Each round fits a B-spline with ``schedule[i]`` control points per direction
    to the current inliers, then rejects the points beyond ``k`` robust sigmas
    (both tails in the first round, then the relief side); coarse to fine, so the
    first rounds cannot follow the relief and the last ones follow the
    background's own shape (e.g. a rim that turns up).  The fine rounds stop
    when fewer than 0.01 % of the inliers change.  Rounds run on at most
    ``max_points`` points (a fixed random subset); the heights of all points are
    evaluated once on the final surface.

    ``local`` > 0 (a Gaussian sigma in raster pixels of about the vertex
    spacing): a point is also rejected when the local mean of the residuals
    around it is beyond ``k`` robust sigmas of those local means, and the sign
    (``sign='auto'``) is taken from the local means.  This keeps a relief out of
    the background fit even where it is lower than ``k`` sigmas of the noise
    of a single vertex.

    Returns (height (n,), inlier (n,) bool, noise sigma, sign +-1).
    """
    P = np.asarray(points, dtype=np.float64)
    c = frame.plane_coords(P)
    uv_all = np.clip(c[:, :2] / frame.size, 0.0, 1.0)
    z_all = c[:, 2]
    n = P.shape[0]
    sub = np.arange(n) if n <= max_points else np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False))
    uv, z = uv_all[sub], z_all[sub]
    fitters = {m: BSplineFitter(m, m) for m in set(schedule)}
    inlier = np.ones(sub.size, dtype=bool)
    s = 1 if sign in ("auto", "raised") else -1
    sigma = np.inf
    # a scalar Monge fit: reuse the 3-D fitter on (0, 0, z)
    Z = np.column_stack([np.zeros((sub.size, 2)), z])
    surf, med = None, 0.0
    if local > 0:
        xy = c[sub, :2]
        lmean = LocalMean(Raster(xy, default_pixel(xy, sub.size)), local)
    for it, n_ctrl in enumerate(schedule):
        if inlier.sum() < n_ctrl * n_ctrl:
            raise FitError("too few background points left for the robust first background")
        surf, _ = fitters[n_ctrl].fit(uv[inlier], Z[inlier], gamma)
        r = z - surf.evaluate(uv)[:, 2]
        med, sigma = _robust_sigma(r[inlier])
        r = r - med
        if local > 0:
            rm = lmean.mean(r)
            rm_med, rm_sigma = _robust_sigma(rm[inlier])
            rm = rm - rm_med
        if sign == "auto" and it == 1:
            # the relief is the heavier tail beyond the noise
            x, xs = (rm, rm_sigma) if local > 0 else (r, sigma)
            up = np.clip(x - k * xs, 0, None).sum()
            dn = np.clip(-x - k * xs, 0, None).sum()
            s = 1 if up >= dn else -1
        lim = k * sigma
        if it == 0:
            new = np.abs(r) <= lim  # first round: reject both tails
        else:
            new = (s * r <= lim) & (s * r >= -2 * lim)
        if local > 0:
            new &= (np.abs(rm) <= k * rm_sigma) if it == 0 else (s * rm <= k * rm_sigma)
        settled = np.count_nonzero(new != inlier) < 1e-4 * sub.size
        inlier = new
        if it >= 3 and settled:
            break
    r_all = z_all - surf.evaluate(uv_all)[:, 2] - med
    lim = k * sigma
    inlier_all = (s * r_all <= lim) & (s * r_all >= -2 * lim)
    if local > 0:
        xy = c[:, :2]
        rm_all = LocalMean(Raster(xy, default_pixel(xy, n)), local).mean(r_all)
        rm_med, rm_sigma = _robust_sigma(rm_all[inlier_all])
        inlier_all &= s * (rm_all - rm_med) <= k * rm_sigma
    return r_all, inlier_all, float(sigma), s


def auto_threshold(hs: np.ndarray, sigma: float) -> float:
    """4 x the robust noise sigma, but at least 15 % of the relief height (the
    99.5th percentile of the sign-corrected heights): on a near noise-free scan
    (e.g. a GelSight plate, sigma ~0.2 um) background texture would otherwise
    pass the threshold."""
    return float(max(4.0 * sigma, 0.15 * np.percentile(hs, 99.5)))


def _drop_specks(ras: Raster, img: np.ndarray, min_vertices: int) -> np.ndarray:
    """``img`` without its 8-connected components holding fewer than
    ``min_vertices`` of the raster's points."""
    lab, nlab = ndimage.label(img, structure=np.ones((3, 3)))
    if nlab == 0:
        return img
    ok = np.bincount(ras.lookup(lab), minlength=nlab + 1) >= min_vertices
    ok[0] = False
    return ok[lab]


def fill_holes_keeping_exterior(img: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    """``img`` with its holes filled, as an outer contour is -- except holes that
    hold at least as much scan data as ``img`` itself.

    A component of the complement (4-connected) is a hole when it does not
    touch the raster's border.  A relief's own holes and counters are smaller
    than the relief; a "hole" holding more data than the relief is the field a
    relief ring encloses (a coin's rim round the scan's own edge, with no data
    outside it, or a wreath's centre): it is background, not an inside to fill.
    occupied : the raster's pixels that hold vertices (the data)."""
    bg, n = ndimage.label(~img)
    if n == 0:
        return img.copy()
    data = np.bincount(bg.ravel(), weights=occupied.ravel().astype(float), minlength=n + 1)
    keep = data >= np.count_nonzero(img & occupied)
    keep[np.unique(np.concatenate([bg[0], bg[-1], bg[:, 0], bg[:, -1]]))] = True
    keep[0] = False
    return ~keep[bg]


def _regions_from_heights(xy: np.ndarray, hs: np.ndarray, t: float, closing: float, margin: float,
                          min_region: float, px: float, within: np.ndarray | None = None):
    """Hysteresis threshold of the sign-corrected heights ``hs`` on a raster
    (regions above t/2 that reach above t with at least ``MIN_SEED_VERTICES``
    vertices; the low set limited to ``within`` if given), narrow concavities
    closed, main regions kept (judged after the closing: ``min_region`` x the
    largest), holes filled, grown by ``margin``.  Returns (mask, number of
    hysteresis regions kept)."""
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
    # the main regions are judged once narrow gaps are closed: a relief sampled
    # at the limit of its stroke width falls apart into fragments on the raster,
    # and a fragment is part of its letter, not a small region of its own
    closed = ras.close(img, closing)
    lab2, nlab2 = ndimage.label(closed, structure=np.ones((3, 3)))
    areas = np.bincount(lab2.ravel(), weights=img.ravel().astype(float), minlength=nlab2 + 1)
    areas[0] = 0
    keep = np.flatnonzero(areas >= min_region * areas.max())
    keep = keep[keep > 0]
    kept = np.isin(lab2, keep)
    regions = np.unique(lab[kept & img]).size  # hysteresis regions kept
    img = fill_holes_keeping_exterior(kept, occupied)
    img = ras.grow(img, margin)
    return ras.lookup(img), int(regions)


def relief_left_outside(xy: np.ndarray, hs: np.ndarray, mask: np.ndarray, px: float,
                        valid: np.ndarray | None = None, sigma_px: float = LOCAL_SIGMA_PX, k: float = 5.0) -> bool:
    """Whether the heights outside ``mask`` still hold a relief.

    The heights of the ``valid`` points outside the mask are averaged locally
    (Gaussian of ``sigma_px`` pixels of size ``px``); noise averages out, a relief
    -- even one lower than the noise of a single vertex -- does not.  True when
    the local means depart from their median by more than ``k`` robust sigmas
    (of those local means, either side) over a connected area of at least the
    kernel's footprint (4 pi sigma_px^2 pixels, ~50 vertices): more than a noise
    blob.  Only pixels well covered by outside points count (at least half the
    typical kernel weight), so the edges of the data and of the mask add no noise.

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
                        closing: float = 1.5, margin: float = -1.0, min_region: float = 0.02,
                        pixel: float = 0.0, refine: bool = True, averaging: str = "auto") -> CoarseResult:
    """Automatic coarse segmentation (outer contour + safety margin).

    Pass 1 thresholds heights over a robust low-order Monge patch; pass 2
    (``refine``) refits the background as the pipeline does -- plane
    parametrisation, 4x4 base reparametrisation, a 16x16 B-spline with the pass-1
    region (grown by 2 x margin) as ignore area -- and thresholds again, which
    matters where the background turns up steeply.

    Parameters
    ----------
    points : (n, 3) float;  normal_hint : (3,) outward direction.
    sign : 'auto' | 'raised' | 'engraved'
    threshold : height threshold in mesh units; 0 = 4 x the robust noise sigma
        (regions above half of it that reach above it are kept).
    closing : radius of the disc that closes narrow concavities (mouths up to
        2 x closing wide are closed), mesh units.
    margin : safety margin the contour is grown by, mesh units; negative = the relief
        height estimate (the 99.5th percentile of the sign-corrected heights), so
        the margin keeps its proportion to the training strips (~3 x the height).
    min_region : regions (after the closing) smaller than this fraction of the
        largest are dropped.
    pixel : raster pixel size; 0 = about the vertex spacing.
    averaging : 'vertex' -- per-vertex heights in the background's rejection and
        the threshold; 'local' -- local means over ``LOCAL_SIGMA_PX`` pixels in
        both (for a relief as low as a few noise sigmas; the threshold then applies
        to the local means); 'auto' -- per vertex, redone with local means when
        the heights outside the region still hold a relief (:func:`relief_left_outside`).
    """
    if averaging not in AVERAGING:
        raise FitError(f"averaging must be one of {AVERAGING}; got {averaging!r}")
    P = np.asarray(points, dtype=np.float64)
    frame = frame_all(P, normal_hint)
    xy = frame.plane_coords(P)[:, :2]
    px = pixel if pixel > 0 else default_pixel(xy, P.shape[0])
    args = (P, normal_hint, frame, xy, px, sign, threshold, closing, margin, min_region, refine)
    res, fitted = _segment(*args, local=averaging == "local")
    if averaging == "auto" and relief_left_outside(xy, res.sign * res.height, res.mask, px, fitted):
        res, _ = _segment(*args, local=True)
    return res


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


def _segment(P, normal_hint, frame, xy, px, sign, threshold, closing, margin, min_region, refine, local):
    """The two passes of :func:`coarse_segmentation` with per-vertex (``local``
    False) or local-mean heights.  Returns (CoarseResult, fitted (n,) bool: the
    points the last background was fitted to, whose heights are residuals --
    the pass-2 patch outside its ignore area, or all points after pass 1)."""
    from .background import signed_heights
    from .parametrisation import parametrise

    sl = LOCAL_SIGMA_PX if local else 0.0
    ras = Raster(xy, px) if local else None
    h, inlier, sigma, s = robust_background_height(P, frame, sign, local=sl)
    fitted = np.ones(P.shape[0], dtype=bool)
    # detection heights: per vertex, or local means (with their own noise level)
    if local:
        hd, within = _local_heights(ras, sl, s * h)
        t_sigma = _robust_sigma(hd[inlier])[1]
    else:
        hd, t_sigma, within = s * h, sigma, None
    t = threshold if threshold > 0 else auto_threshold(hd, t_sigma)
    if margin < 0:
        margin = max(float(np.percentile(s * h, 99.5)), 2 * px)
    mask, regions = _regions_from_heights(xy, hd, t, closing, margin, min_region, px, within)
    for _ in range(1 if refine else 0):  # pass 2
        if not mask.any():
            break
        ign = _regions_from_heights(xy, hd, t, closing, 2 * margin + closing, min_region, px, within)[0]
        if ign.mean() > 0.6:
            break  # too little background left for a fine refit: keep pass 1
        par = parametrise(P, frame, fit_mask=~ign)
        fit = np.flatnonzero(par.patch & ~ign)
        rng = np.random.default_rng(0)
        sub = np.sort(rng.choice(fit, min(fit.size, 60_000), replace=False))
        try:
            surf, _ = BSplineFitter(16, 16).fit(par.uv[sub], P[sub], 1e-3)
        except FitError:
            surf = None
        if surf is not None:
            h2 = signed_heights(surf, P, par.uv, normal_hint).height
            med, sigma = _robust_sigma(h2[fit])
            h = np.where(par.patch, h2 - med, 0.0)
            fitted = par.patch & ~ign
            if local:
                hd, within = _local_heights(ras, sl, s * h, par.patch.astype(np.float64))
                t_sigma = _robust_sigma(hd[fit])[1]
            else:
                hd, t_sigma = s * h, sigma
            t = threshold if threshold > 0 else auto_threshold(hd, t_sigma)
            new, regions = _regions_from_heights(xy, hd, t, closing, margin, min_region, px, within)
            grew = (new & ~mask).sum() > 0.01 * max(mask.sum(), 1)
            mask = new
            if not grew:
                break
    return CoarseResult(mask, s, h, sigma, t, regions, margin, "local" if local else "vertex"), fitted


def mask_with_margin(points: np.ndarray, normal_hint: np.ndarray, mask: np.ndarray, margin: float,
                     fill_holes: bool = False, pixel: float = 0.0) -> np.ndarray:
    """Grow a given vertex mask by ``margin`` (and optionally fill its holes) on a raster."""
    P = np.asarray(points, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if margin <= 0 and not fill_holes:
        return mask.copy()
    frame = frame_all(P, normal_hint)
    xy = frame.plane_coords(P)[:, :2]
    ras = Raster(xy, pixel if pixel > 0 else default_pixel(xy, P.shape[0]))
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
    surf, _ = BSplineFitter(SIGN_CTRL, SIGN_CTRL).fit(uv[~mask], Z[~mask], 1e-3)
    r = c[:, 2] - surf.evaluate(uv)[:, 2]
    return 1 if np.median(r[mask]) >= np.median(r[~mask]) else -1
