"""Placing the relief boundary at the foot of its step (after the SVM).

The SVM separates "clearly relief" from "clearly background", but where
exactly the relief starts is not something its training strips can tell it:
the strips are labelled by the coarse contour, which lies a safety margin
outside the relief.  On a scan whose step rises with a tangent foot (a fillet)
the SVM's boundary sits part-way up the step, above the noise, and the lowest
part of the step is lost.  This module puts the boundary where the relief
actually leaves the background, from the data:

1. ``h_hat``: the height smoothed by a local-linear fit (Gaussian weights of
   width ``radius``) over the neighbours of each vertex on the background
   (foot points), which, unlike a plain mean, has no first-order bias on a
   slope;
2. the local step amplitude ``A`` (the plateau next to the step) and the
   **mid-height contour** ``h_hat = A / 2``, the zero set of a piecewise
   linear function on the mesh edges.  For a step whose profile is symmetric
   about its middle, blurring does not move its mid-height point, so this
   contour is located to a few hundredths of a millimetre;
3. the signed distance ``d`` of every vertex near the boundary to that
   contour, and the **step profile**: the raw heights ``h / A`` against ``d``
   are fitted (binned least squares) by a smoothstep of width ``w`` centred
   at ``offset``, blurred by the contour's own wobble ``s`` (measured by
   splitting the vertices into two random halves and comparing the two
   contours) plus any extra blur the fit needs (tangential scanner noise);
4. the foot: every vertex near the boundary with ``d > offset - w / 2`` is
   relief, the others background.

The step model (a C1 smoothstep ``3q^2 - 2q^3``: a fillet at the foot and at
the top) is the swappable piece: :func:`smoothstep` and :func:`fit_step_profile`.
Pure numpy/scipy; no pymeshlab.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from .svm import relief_height_estimate
from .topology import connected_components, vertex_adjacency

__all__ = [
    "StepFit",
    "BoundaryResult",
    "smoothstep",
    "local_linear",
    "contour_distance",
    "fit_step_profile",
    "neighbourhood_scale",
    "refine_boundary",
]


@dataclass
class StepFit:
    """The fitted step profile, in mesh units along the contour's normal
    (positive into the relief): ``offset`` of its middle from the mid-height
    contour, ``width`` (foot to top), ``blur`` (standard deviation of the
    Gaussian the data were blurred by), ``amplitude`` (plateau of h / A, ~1),
    ``rms`` residual of the binned fit and the number of ``samples``."""

    offset: float
    width: float
    blur: float
    amplitude: float
    rms: float
    samples: int

    @property
    def foot(self) -> float:
        """Signed distance of the step's foot from the mid-height contour."""
        return self.offset - 0.5 * self.width


@dataclass
class BoundaryResult:
    """label : (n,) bool, the refined relief;  changed : vertices whose label
    changed;  band : vertices re-decided;  fit : the step profile (None when
    the refinement was skipped, see ``reason``);  radius / reach : the scales
    used;  wobble : the contour's own standard deviation (split halves)."""

    label: np.ndarray
    changed: int
    band: int
    fit: StepFit | None
    radius: float
    reach: float
    wobble: float
    reason: str = ""
    seconds: float = 0.0
    width_at_limit: bool = False
    extra: dict = field(default_factory=dict)


def smoothstep(x: np.ndarray) -> np.ndarray:
    """Clamped C1 smoothstep ``3x^2 - 2x^3`` on [0, 1] (0 below, 1 above)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def neighbourhood_scale(points: np.ndarray, k: int = 16, sample: int = 5000, seed: int = 0,
                        tree: cKDTree | None = None) -> float:
    """Median distance from a vertex to its ``k``-th nearest neighbour
    (points (n, 3); a random sample of ``sample`` vertices)."""
    n = points.shape[0]
    if n < 2:
        return 0.0
    tree = tree or cKDTree(points)
    rng = np.random.default_rng(seed)
    idx = rng.choice(n, min(n, sample), replace=False)
    d, _ = tree.query(points[idx], k=[min(k, n)])
    return float(np.median(d))


def local_linear(values: np.ndarray, points: np.ndarray, coords: np.ndarray, index: np.ndarray, radius: float,
                 tree: cKDTree, k: int, usable: np.ndarray | None = None, chunk: int = 20_000) -> np.ndarray:
    """Local-linear smoothing of ``values`` at the vertices ``index``.

    values : (n,);  points : (n, 3) positions the neighbours and the Gaussian
    weights ``exp(-2 (r / radius)^2)`` are taken in (``tree`` is built on
    them);  coords : (n, 2) local surface coordinates the plane
    ``a + b . (x - x_i)`` is fitted over (any smooth parametrisation: only
    the intercept is returned, which is invariant to a local affine change);
    index : (m,) int;  k : most neighbours (within 1.5 radius);  usable :
    (n,) bool, neighbours allowed (all if None).  Returns (m,) float, NaN
    where fewer than 3 usable neighbours or a degenerate neighbourhood.
    """
    out = np.full(index.size, np.nan)
    k = int(min(k, points.shape[0]))
    for lo in range(0, index.size, chunk):
        ii = index[lo:lo + chunk]
        d, nb = tree.query(points[ii], k=k, distance_upper_bound=1.5 * radius)
        if d.ndim == 1:
            d, nb = d[:, None], nb[:, None]
        ok = np.isfinite(d)
        nb = np.where(ok, nb, 0)
        if usable is not None:
            ok &= usable[nb]
        w = np.where(ok, np.exp(-2.0 * (np.where(ok, d, 0.0) / radius) ** 2), 0.0)
        P = coords[nb] - coords[ii][:, None, :]
        X = np.concatenate([np.ones(P.shape[:2] + (1,)), P], axis=-1)
        A = np.einsum("nk,nki,nkj->nij", w, X, X)
        b = np.einsum("nk,nki,nk->ni", w, X, values[nb])
        # a tiny ridge on the slope keeps collinear neighbourhoods solvable
        scale = np.einsum("nii->n", A[:, 1:, 1:])[:, None, None] + 1e-30
        A[:, 1:, 1:] += 1e-9 * scale * np.eye(2)
        good = ok.sum(axis=1) >= 3
        sol = np.full((ii.size, 3), np.nan)
        if good.any():
            sol[good] = np.linalg.solve(A[good], b[good][..., None])[..., 0]
        out[lo:lo + chunk] = sol[:, 0]
    return out


def contour_distance(F: np.ndarray, faces: np.ndarray, points: np.ndarray, index: np.ndarray,
                     samples: int = 5) -> tuple[np.ndarray, int]:
    """Signed distance of the vertices ``index`` to the zero set of ``F``.

    F : (n,) float, NaN where undefined; faces : (f, 3) int; points : (n, 3).
    ``F`` is linear on each edge; a face with two sign changes on its edges
    holds one segment of the contour.  The distance is the exact distance to
    the nearest of the segments owning the 4 contour samples (``samples`` per
    segment) nearest to the vertex, positive where ``F > 0``.
    Returns ((m,) float, NaN where F is NaN or there is no contour;
    number of contour segments).
    """
    f = faces
    Fa = F[f]                                   # (f, 3)
    Fb = F[np.roll(f, -1, axis=1)]              # edge j: corner j -> corner j+1
    cross = np.isfinite(Fa) & np.isfinite(Fb) & ((Fa > 0) != (Fb > 0))
    two = cross.sum(axis=1) == 2
    out = np.full(index.size, np.nan)
    if not two.any():
        return out, 0
    fi = np.flatnonzero(two)
    cr = cross[fi]
    # the two crossing edges of each face, in order
    e0 = np.argmax(cr, axis=1)
    e1 = 2 - np.argmax(cr[:, ::-1], axis=1)
    pts = []
    for e in (e0, e1):
        a = f[fi, e]
        b = f[fi, (e + 1) % 3]
        t = F[a] / (F[a] - F[b])
        pts.append(points[a] + t[:, None] * (points[b] - points[a]))
    a, b = pts
    s = np.linspace(0.0, 1.0, samples)
    seg = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]
    owner = np.repeat(np.arange(fi.size), samples)
    q = points[index]
    # candidate segments: those of the nearest samples; then exact point-to-segment distances
    kk = min(4, owner.size)
    _, near = cKDTree(seg.reshape(-1, 3)).query(q, k=kk)
    near = near.reshape(index.size, kk)
    cand = owner[near]                                      # (m, kk)
    A, B = a[cand], b[cand]
    AB = B - A
    t = np.einsum("mkj,mkj->mk", q[:, None, :] - A, AB) / np.maximum(np.einsum("mkj,mkj->mk", AB, AB), 1e-300)
    foot = A + np.clip(t, 0.0, 1.0)[..., None] * AB
    dist = np.linalg.norm(q[:, None, :] - foot, axis=2).min(axis=1)
    Fi = F[index]
    out = np.where(np.isfinite(Fi), np.where(Fi > 0, dist, -dist), np.nan)
    return out, int(fi.size)


def _binned(d, y, reach, bin_width):
    edges = np.arange(-reach, reach + 0.5 * bin_width, bin_width)
    b = np.digitize(d, edges) - 1
    ok = (b >= 0) & (b < edges.size - 1)
    cnt = np.bincount(b[ok], minlength=edges.size - 1).astype(float)
    tot = np.bincount(b[ok], weights=y[ok], minlength=edges.size - 1)
    c = edges[:-1] + 0.5 * bin_width
    m = cnt > 0
    return c[m], tot[m] / cnt[m], cnt[m]


def _profile_losses(c, ym, cw, offsets, width, blur, grid, amp_range):
    """Weighted SSE of the blurred step against the binned profile, for every offset."""
    step = grid[1] - grid[0]
    prof = smoothstep(grid / width + 0.5)
    if blur > 0:
        prof = gaussian_filter1d(prof, blur / step, mode="nearest")
    M = np.interp(c[None, :] - offsets[:, None], grid, prof)
    a = np.clip((M * ym * cw).sum(1) / np.maximum((M * M * cw).sum(1), 1e-30), *amp_range)
    loss = (((a[:, None] * M - ym[None, :]) ** 2) * cw[None, :]).sum(1)
    return loss, a


def fit_step_profile(d: np.ndarray, y: np.ndarray, reach: float, blur_min: float = 0.0, blur_max: float | None = None,
                     bin_width: float | None = None, amp_range=(0.7, 1.3)) -> StepFit:
    """Fit ``y ~ a * (smoothstep((d - offset) / width + 1/2) * N(0, blur^2))(d)``.

    d : (m,) signed distances to the mid-height contour (positive into the
    relief); y : (m,) heights over the local step amplitude.  The data are
    binned over [-reach, reach]; the grid search runs coarse then fine over
    offset in [-reach/4, reach/4], width in (0, 1.5 reach] and blur in
    [blur_min, blur_max] (default blur_min + 0.15 reach); the amplitude ``a``
    is solved in closed form and clipped to ``amp_range``.
    """
    reach = float(reach)
    bin_width = bin_width or reach / 100.0
    blur_max = blur_min + 0.15 * reach if blur_max is None else max(blur_max, blur_min)
    c, ym, cw = _binned(d, y, reach, bin_width)
    if c.size < 10:
        return StepFit(0.0, 0.0, blur_min, 1.0, np.inf, int(cw.sum()))
    grid = np.arange(-2.5 * reach, 2.5 * reach, bin_width / 4.0)

    def search(offsets, widths, blurs):
        best = (np.inf, 0.0, 0.0, 0.0, 1.0)
        for s in blurs:
            for w in widths:
                loss, a = _profile_losses(c, ym, cw, offsets, w, s, grid, amp_range)
                i = int(np.argmin(loss))
                if loss[i] < best[0]:
                    best = (float(loss[i]), float(offsets[i]), float(w), float(s), float(a[i]))
        return best

    coarse = 4.0 * bin_width
    offs = np.arange(-0.25 * reach, 0.25 * reach + 1e-12, coarse)
    widths = np.arange(2.0 * bin_width, 1.5 * reach + 1e-12, coarse)
    blurs = np.arange(blur_min, blur_max + 1e-12, coarse) if blur_max > blur_min else np.array([blur_min])
    _, o0, w0, s0, _ = search(offs, widths, blurs)
    fine = bin_width / 2.0
    offs = np.arange(o0 - coarse, o0 + coarse + 1e-12, fine)
    widths = np.arange(max(w0 - coarse, 2.0 * bin_width), w0 + coarse + 1e-12, fine)
    blurs = (np.arange(max(s0 - coarse, blur_min), min(s0 + coarse, blur_max) + 1e-12, fine)
             if blur_max > blur_min else np.array([blur_min]))
    loss, o, w, s, a = search(offs, widths, blurs)
    rms = float(np.sqrt(loss / cw.sum()))
    return StepFit(o, w, s, a, rms, int(cw.sum()))


def _grow(tree_pts: np.ndarray, mask: np.ndarray, radius: float, query: np.ndarray) -> np.ndarray:
    if not mask.any():
        return np.zeros(query.shape[0], dtype=bool)
    d, _ = cKDTree(tree_pts[mask]).query(query, k=1, distance_upper_bound=radius)
    return np.isfinite(d)


def refine_boundary(points: np.ndarray, faces: np.ndarray, coords: np.ndarray, height: np.ndarray,
                    label: np.ndarray, patch: np.ndarray, radius: float, reach: float, seed: int = 0,
                    min_segments: int = 20, min_width_spacings: float = 1.0,
                    min_step_samples: int = 200, per_region: bool = True) -> BoundaryResult:
    """Re-decide the vertices near the relief boundary: relief where they lie
    inside the foot of the fitted step (module notes).

    points : (n, 3) the vertices' foot points on the background (distances
    along the surface, free of the relief's own height); faces : (f, 3);
    coords : (n, 2) surface parameters (u, v); height : (n,) signed height,
    relief positive; label : (n,) bool current relief (the SVM's); patch :
    (n,) bool; radius : smoothing width of ``h_hat``; reach : how far from the
    current boundary vertices are re-decided, and the radius the step
    amplitude is looked for in.  Vertices farther than ``reach`` from the
    current boundary keep their label.  Deterministic for a given ``seed``.

    The step must be resolved by the sampling, or the labels are kept: its
    fitted width at least ``min_width_spacings`` mean vertex spacings (the
    spacing is 0.443 x the distance to the 16th nearest vertex, the side of
    the area per vertex), and at least ``min_step_samples`` vertices on its
    rise.  A coarser scan blurs the step into the sampling, and a foot placed
    from it eats small holes.

    per_region : with several relief regions (mesh-connected components of
    ``label``), a region with at least 4 x ``min_step_samples`` vertices near
    its boundary gets its own step fit (e.g. a steep-walled groove beside a
    rounded one); the others use the fit of all of them.  The fits are in
    ``extra['regions']``.
    """
    t0 = time.perf_counter()
    n = points.shape[0]
    label = np.asarray(label, dtype=bool)
    patch = np.asarray(patch, dtype=bool)

    def skipped(reason, band=0, wobble=0.0):
        return BoundaryResult(label.copy(), 0, band, None, radius, reach, wobble, reason,
                              seconds=time.perf_counter() - t0)

    inside, outside = label & patch, ~label & patch
    if not inside.any() or not outside.any():
        return skipped("the patch has no boundary between relief and background")
    near_relief = _grow(points, inside, reach, points)
    band = patch & near_relief & _grow(points, outside, reach, points)
    ib = np.flatnonzero(band)
    if ib.size == 0:
        return skipped("no vertex near the boundary")
    near = patch & _grow(points, band, reach, points)
    i1 = np.flatnonzero(near)
    tree = cKDTree(points)
    scale = neighbourhood_scale(points[near], seed=seed)
    if scale <= 0:
        return skipped("degenerate neighbourhoods", ib.size)
    k = int(np.clip(16.0 * (1.5 * radius / scale) ** 2, 24, 200))
    hh = np.full(n, np.nan)
    hh[i1] = local_linear(height, points, coords, i1, radius, tree, k, usable=patch)

    relief_height = relief_height_estimate(height, inside)
    # The step amplitude is a smooth field: it is evaluated at anchors (a
    # random subset of the vertices, ~36 per disc of radius reach) from a
    # random subset of candidate neighbours (~150 per disc), and spread to
    # every vertex by inverse-distance weighting of the 4 nearest anchors.
    rng_a = np.random.default_rng(seed + 1)
    disc = 16.0 * (reach / scale) ** 2                 # vertices within reach of one
    anchors = i1[rng_a.random(i1.size) < min(1.0, 36.0 / disc)]
    if anchors.size < min(i1.size, 200):
        anchors = i1[rng_a.choice(i1.size, min(i1.size, 200), replace=False)]
    cand = np.flatnonzero(label & patch & (rng_a.random(n) < min(1.0, 150.0 / disc)))
    if cand.size == 0:
        cand = np.flatnonzero(label & patch)
    ctree = cKDTree(points[cand])
    k_reach = int(min(cand.size, 300))
    _, a_nb = cKDTree(points[anchors]).query(points[i1], k=min(4, anchors.size))
    a_nb = a_nb.reshape(i1.size, -1)
    a_w = 1.0 / (np.linalg.norm(points[i1][:, None, :] - points[anchors][a_nb], axis=2) + 1e-3 * radius)

    def over_reach(fn, chunk=20_000):
        """fn(nb (c, k) vertex indices, ok (c, k)) -> (c,) at the anchors, from the
        candidate neighbours within reach; spread to i1 (NaN-aware weights)."""
        vals = np.empty(anchors.size)
        for lo in range(0, anchors.size, chunk):
            d, j = ctree.query(points[anchors[lo:lo + chunk]], k=k_reach, distance_upper_bound=reach)
            if d.ndim == 1:
                d, j = d[:, None], j[:, None]
            ok = np.isfinite(d)
            nb = cand[np.where(ok, j, 0)]
            vals[lo:lo + chunk] = fn(nb, ok)
        v = vals[a_nb]
        w = np.where(np.isfinite(v), a_w, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = (w * np.where(np.isfinite(v), v, 0.0)).sum(axis=1) / w.sum(axis=1)
        return np.where(w.sum(axis=1) > 0, out, np.nan)

    # step amplitude, pass 1: the highest smoothed height of relief vertices within reach
    a1 = over_reach(lambda nb, ok: np.where(ok & np.isfinite(hh[nb]), hh[nb], -np.inf).max(axis=1))
    a1 = np.where(a1 > 0.25 * relief_height, a1, np.nan)
    A = np.full(n, np.nan)
    A[i1] = a1

    def profile(A, blur_min, blur_max=None):
        F = np.where(np.isfinite(A), hh - 0.5 * A, np.nan)
        sd = np.full(n, np.nan)
        sd[i1], nseg = contour_distance(F, faces, points, i1)
        y = np.clip(height / np.where(A > 0, A, np.nan), -0.5, 1.5)
        use = ib[np.isfinite(sd[ib]) & np.isfinite(y[ib])]
        fit = fit_step_profile(sd[use], y[use], reach, blur_min, blur_max)
        return F, sd, nseg, fit

    F, sd, nseg, fit1 = profile(A, 0.0)
    if nseg < min_segments or not np.isfinite(fit1.rms):
        return skipped(f"the mid-height contour has only {nseg} segments", ib.size)

    # pass 2: the plateau next to the step (median raw height just inside the fitted top)
    lo_, hi_ = fit1.offset + 0.6 * fit1.width, fit1.offset + 0.6 * fit1.width + 0.5 * reach

    def plateau(nb, ok):
        sel = ok & (sd[nb] > lo_) & (sd[nb] <= hi_)      # NaN distances compare False
        cnt = sel.sum(axis=1)
        vals = np.where(sel, height[nb], np.nan)
        vals[cnt < 3] = 0.0                               # rows without a plateau: no all-NaN median
        return np.where(cnt >= 3, np.nanmedian(vals, axis=1), np.nan)

    a2 = over_reach(plateau)
    a2 = np.where(a2 > 0.3 * a1, a2, a1)
    A = np.full(n, np.nan)
    A[i1] = a2

    # the contour's own wobble: two contours from two random halves of the
    # vertices (only near the contour, where they can cross)
    rng = np.random.default_rng(seed)
    half = rng.random(n) < 0.5
    zone = i1[np.isfinite(sd[i1]) & (np.abs(sd[i1]) < 0.3 * reach + 2.0 * radius)]
    query = ib[np.isfinite(sd[ib]) & (np.abs(sd[ib]) < 0.3 * reach)]
    sds = []
    Fh = np.full(n, np.nan)
    for part in (half, ~half):
        Fh[:] = np.nan
        Fh[zone] = local_linear(height, points, coords, zone, radius, tree, k, usable=patch & part) - 0.5 * A[zone]
        sds.append(contour_distance(Fh, faces, points, query)[0])
    diff = sds[0] - sds[1]
    diff = diff[np.isfinite(diff)]
    wobble = 0.0
    if diff.size >= 20:
        med = np.median(diff)
        mad = 1.4826 * np.median(np.abs(diff - med))
        diff = diff[np.abs(diff - med) <= 5.0 * mad + 1e-30]
        # each half has twice the variance of the whole: var(diff) = 4 var(whole)
        wobble = float(diff.std() / 2.0)

    # extra blur beyond the wobble: at most the scanner noise (its tangential
    # part moves samples along the surface; it is estimated from the heights
    # of the background away from the relief)
    far = outside & ~near_relief
    hf = height[far] if far.sum() >= 20 else height[outside]
    noise = float(1.4826 * np.median(np.abs(hf - np.median(hf))))
    amp = A[ib][np.isfinite(A[ib])]
    if amp.size == 0 or np.median(amp) < 4.0 * noise:
        return skipped("no step above the noise near the boundary", ib.size, wobble)
    F, sd, nseg, fit = profile(A, wobble, float(np.hypot(wobble, noise)))
    if nseg < min_segments or not np.isfinite(fit.rms):
        return skipped(f"the mid-height contour has only {nseg} segments", ib.size, wobble)
    spacing = 0.443 * scale
    y = np.clip(height / np.where(A > 0, A, np.nan), -0.5, 1.5)

    def invalid(fit, where):
        """Why ``fit`` (of the vertices ``where``) is not a usable step, or ''."""
        if fit.width >= 1.5 * reach - 1e-9 or fit.width <= 0:
            return (f"no step found in the profile (fitted width {fit.width:.3g} at the search limit "
                    f"1.5 x reach {reach:.3g})")
        if not 0.7 + 1e-9 < fit.amplitude < 1.3 - 1e-9:
            return f"the profile is not a step (fitted plateau {fit.amplitude:.3g} of the local amplitude)"
        rise = int(np.count_nonzero((np.abs(sd[where] - fit.offset) < 0.5 * fit.width)
                                    & (y[where] > 0.1) & (y[where] < 0.9)))
        if fit.width < min_width_spacings * spacing or rise < min_step_samples:
            return (f"the step is not resolved by the sampling (width {fit.width:.3g} against a vertex spacing "
                    f"of {spacing:.3g}, {rise} vertices on its rise)")
        return ""

    why = invalid(fit, ib)
    if why:
        out = skipped(why, ib.size, wobble)
        out.width_at_limit = why.startswith("no step found") and fit.width > 0
        return out

    # one step per relief region where the region has enough of its own
    # data (different grooves or motifs can have different flanks); the
    # vertices near the boundary belong to the region of their nearest relief vertex
    decide = ib[np.isfinite(sd[ib])]
    foot = np.full(n, fit.foot)
    regions = {}
    if per_region and decide.size:
        n_comp, comp = connected_components(inside, vertex_adjacency(faces, n))
        if n_comp > 1:
            rel_idx = np.flatnonzero(inside)
            _, j = cKDTree(points[rel_idx]).query(points[decide], k=1)
            owner = comp[rel_idx[j]]
            counts = np.bincount(owner, minlength=n_comp)
            for r in np.flatnonzero(counts >= 4 * min_step_samples):
                where = decide[owner == r]
                fr = fit_step_profile(sd[where], y[where], reach, wobble, float(np.hypot(wobble, noise)))
                if np.isfinite(fr.rms) and not invalid(fr, where):
                    foot[where] = fr.foot
                    regions[int(r)] = fr

    new = label.copy()
    new[decide] = sd[decide] > foot[decide]
    return BoundaryResult(new, int((new != label).sum()), int(decide.size), fit, radius, reach, wobble, "",
                          time.perf_counter() - t0,
                          extra={"segments": nseg, "pass1": fit1, "noise": noise, "regions": regions})
