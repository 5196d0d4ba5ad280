"""Coarse relief segmentation: what the paper's snake provides -- an outer
contour of the relief with a safety margin, blind to internal holes and to
pockets behind narrow mouths -- found automatically.

1. a robust first background: a Monge patch ``h = f(x, y)`` over the
   least-squares plane, a low-order B-spline refitted with the relief points
   rejected (iteratively, threshold from the robust noise level);
2. a threshold on the signed height, the main regions kept;
3. on a raster of the plane: narrow concavities closed (morphological closing
   with a disc), holes filled, then grown by the safety margin;
4. looked up back per vertex.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import FitError
from .bspline import BSplineFitter
from .parametrisation import PlaneFrame, frame_all

SIGNS = ("auto", "raised", "engraved")


@dataclass
class CoarseResult:
    """mask : (n,) bool coarse relief (the ignore area);  sign : +1 raised / -1
    engraved;  height : (n,) robust first height estimate;  noise : robust
    noise sigma of the background;  threshold : height threshold used;
    regions : number of relief regions kept."""

    mask: np.ndarray
    sign: int
    height: np.ndarray
    noise: float
    threshold: float
    regions: int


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


def default_pixel(points_xy: np.ndarray, n: int) -> float:
    """About the mean vertex spacing, bounded to keep the raster under ~16M pixels."""
    span = np.ptp(points_xy, axis=0)
    area = float(max(span[0], 1e-12) * max(span[1], 1e-12))
    spacing = np.sqrt(area / max(n, 1))
    return float(max(spacing, np.sqrt(area / 16e6)))


def robust_background_height(points: np.ndarray, frame: PlaneFrame, sign: str = "auto", n_ctrl: int = 8,
                             gamma: float = 1e-2, k: float = 3.0, rounds: int = 6):
    """Signed heights over a robust low-order background (Monge patch on ``frame``).

    Returns (height (n,), inlier (n,) bool, noise sigma, sign +-1).
    """
    P = np.asarray(points, dtype=np.float64)
    c = frame.plane_coords(P)
    uv = np.clip(c[:, :2] / frame.size, 0.0, 1.0)
    z = c[:, 2:3]
    fitter = BSplineFitter(n_ctrl, n_ctrl)
    inlier = np.ones(P.shape[0], dtype=bool)
    s = 1 if sign in ("auto", "raised") else -1
    sigma = np.inf
    # a scalar Monge fit: reuse the 3-D fitter on (0, 0, z)
    zero = np.zeros((P.shape[0], 2))
    Z = np.hstack([zero, z])
    for it in range(rounds):
        if inlier.sum() < n_ctrl * n_ctrl:
            raise FitError("too few background points left for the robust first background")
        surf, _ = fitter.fit(uv[inlier], Z[inlier], gamma)
        r = z[:, 0] - surf.evaluate(uv)[:, 2]
        med = np.median(r[inlier])
        sigma = 1.4826 * np.median(np.abs(r[inlier] - med)) + 1e-12
        r = r - med
        if sign == "auto" and it == 1:
            # the relief is the heavier tail beyond the noise
            up = np.clip(r - k * sigma, 0, None).sum()
            dn = np.clip(-r - k * sigma, 0, None).sum()
            s = 1 if up >= dn else -1
        lim = k * sigma
        if it == 0:
            new = np.abs(r) <= lim  # first round: reject both tails
        else:
            new = (s * r <= lim) & (s * r >= -2 * lim)
        if it > 1 and np.array_equal(new, inlier):
            break
        inlier = new
    return r, inlier, float(sigma), s


def coarse_segmentation(points: np.ndarray, normal_hint: np.ndarray, sign: str = "auto", threshold: float = 0.0,
                        closing: float = 1.5, margin: float = 1.0, min_region: float = 0.02,
                        pixel: float = 0.0) -> CoarseResult:
    """Automatic coarse segmentation (outer contour + safety margin).

    Parameters
    ----------
    points : (n, 3) float;  normal_hint : (3,) outward direction.
    sign : 'auto' | 'raised' | 'engraved'
    threshold : height threshold in mesh units; 0 = 4 x the robust noise sigma.
    closing : radius of the disc that closes narrow concavities (mouths up to
        2 x closing wide are closed), mesh units.
    margin : safety margin the contour is grown by, mesh units.
    min_region : regions smaller than this fraction of the largest are dropped.
    pixel : raster pixel size; 0 = about the vertex spacing.
    """
    P = np.asarray(points, dtype=np.float64)
    frame = frame_all(P, normal_hint)
    h, inlier, sigma, s = robust_background_height(P, frame, sign)
    t = threshold if threshold > 0 else 4.0 * sigma
    cand = s * h > t
    xy = frame.plane_coords(P)[:, :2]
    px = pixel if pixel > 0 else default_pixel(xy, P.shape[0])
    ras = Raster(xy, px)
    img, _ = ras.rasterise(cand)
    img = ndimage.binary_opening(img, structure=ras.disc(1.5 * px))  # drop speckle
    lab, nlab = ndimage.label(img, structure=np.ones((3, 3)))
    if nlab == 0:
        return CoarseResult(np.zeros(P.shape[0], bool), s, h, sigma, t, 0)
    areas = np.bincount(lab.ravel())[1:]
    keep = np.flatnonzero(areas >= min_region * areas.max()) + 1
    img = np.isin(lab, keep)
    img = ras.close(img, closing)
    img = ndimage.binary_fill_holes(img)
    img = ras.grow(img, margin)
    return CoarseResult(ras.lookup(img), s, h, sigma, t, int(len(keep)))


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
