"""Unit tests of ``meshfilters.core.coarse`` on synthetic rasters and scans whose
answer is known by construction: a tilted plane + gentle paraboloid carrying a
box of known height, Gaussian noise of known sigma, shapes whose morphological
closing is known from their geometry."""
from __future__ import annotations

import numpy as np
import pytest

from meshfilters.core.coarse import (LocalMean, Raster, auto_threshold, coarse_segmentation, mask_with_margin,
                                     polygon_mask, relief_left_outside, robust_background_height)
from meshfilters.core.neighbours import DEPTH_TARGET_SHARE
from meshfilters.core.parametrisation import frame_all
from meshfilters.errors import FitError

UP = np.array([0.0, 0.0, 1.0])


def grid_xy(n: int, spacing: float = 1.0, jitter: float = 0.0, seed: int = 0) -> np.ndarray:
    """(n*n, 2) vertices of an n x n grid of ``spacing``, jittered by up to
    ``jitter`` spacings."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    xy = np.column_stack([i.ravel(), j.ravel()]).astype(np.float64)
    if jitter:
        xy += np.random.default_rng(seed).uniform(-jitter, jitter, xy.shape)
    return xy * spacing


def lattice_disc(r: int) -> np.ndarray:
    """(2r+1, 2r+1) bool: integer offsets (a, b) with a^2 + b^2 <= r^2."""
    a, b = np.mgrid[-r:r + 1, -r:r + 1]
    return a * a + b * b <= r * r


# ------------------------------------------------------------------ Raster
def test_raster_round_trip_with_one_vertex_a_pixel():
    """Vertices at pixel centres (jittered inside their pixel): rasterise then
    lookup gives every vertex its own value back; empty pixels (the 2-pixel
    border) take the value of the nearest occupied pixel."""
    n, px = 30, 0.5
    # offsets in [0, 0.6) pixel, none on the first row / column: the raster starts
    # 2 pixels before the minimum, so every vertex is in a pixel of its own
    u = np.random.default_rng(1).uniform(0.0, 0.6, (n * n, 2))
    u[grid_xy(n) == 0] = 0.0
    xy = grid_xy(n, px) + u * px
    ras = Raster(xy, px)
    mask = np.random.default_rng(2).random(n * n) < 0.4
    img, occ = ras.rasterise(mask)
    assert img.dtype == bool and img.shape == occ.shape == ras.shape
    assert occ.sum() == n * n  # one vertex a pixel
    assert np.array_equal(ras.lookup(img), mask)
    # an empty pixel takes the value of the nearest occupied one
    ij = np.argwhere(~occ)
    occ_ij = np.argwhere(occ)
    for p in ij[::37]:
        d = ((occ_ij - p) ** 2).sum(axis=1)
        nearest = occ_ij[d == d.min()]
        assert img[tuple(p)] in {bool(img[tuple(q)]) for q in nearest}


def test_raster_majority_vote():
    # three vertices in one pixel, two of them relief -> relief; one of three -> not
    xy = np.array([[0.1, 0.1], [0.2, 0.3], [0.3, 0.2], [5.1, 5.1], [5.2, 5.3], [5.3, 5.2]])
    ras = Raster(xy, 1.0)
    img, occ = ras.rasterise(np.array([1, 1, 0, 1, 0, 0], bool))
    assert occ.sum() == 2
    assert np.array_equal(ras.lookup(img), [True] * 3 + [False] * 3)


def test_raster_grow_is_a_disc_dilation():
    px, radius = 0.5, 1.5  # 3 pixels
    ras = Raster(np.array([[0.0, 0.0], [20.0, 20.0]]), px)
    img = np.zeros(ras.shape, bool)
    img[20, 25] = True
    grown = ras.grow(img, radius)
    expected = np.zeros(ras.shape, bool)
    expected[17:24, 22:29] = lattice_disc(3)
    assert np.array_equal(grown, expected)
    assert np.array_equal(ras.grow(img, 0.0), img)


def two_blocks(gap: int):
    """A raster with two 20 x 15 pixel blocks facing each other across ``gap``
    empty columns (pixel 1).  Returns (raster, image, (rows, gap columns))."""
    ras = Raster(np.array([[0.0, 0.0], [60.0, 60.0]]), 1.0)
    img = np.zeros(ras.shape, bool)
    img[10:30, 5:20] = True
    img[10:30, 20 + gap:35 + gap] = True
    return ras, img, (slice(10, 30), slice(20, 20 + gap))


def test_the_widest_inner_gap_leaves_out_gaps_at_the_data_edge():
    """On a 100 x 100 grid with no inliers in a disc of radius 10 at its
    centre and in a band 20 wide along one side: the widest gap is the band's
    (its middle is 20 from an inlier), the widest inner one the disc's (10,
    within a pixel); with the disc filled there is no inner gap."""
    from meshfilters.core.coarse import widest_gap, widest_inner_gap

    xy = grid_xy(100)
    ras = Raster(xy, 1.0)
    disc = np.hypot(xy[:, 0] - 45.0, xy[:, 1] - 50.0) <= 10.0
    band = xy[:, 0] >= 80.0
    assert widest_gap(ras, ~(disc | band)) == pytest.approx(20.0, abs=1.0)
    assert widest_inner_gap(ras, ~(disc | band)) == pytest.approx(10.0, abs=1.0)
    assert widest_inner_gap(ras, ~band) == 0.0


def test_raster_close_fills_a_gap_narrower_than_the_disc():
    """Radius 3: a gap of 5 empty pixels (centres of its edges 6 apart, = 2r) is
    bridged; the closing only adds pixels, and away from the blocks' ends (more
    than r rows) the whole gap is filled."""
    ras, img, (rows, cols) = two_blocks(5)
    closed = ras.close(img, 3.0)
    assert np.all(closed[img])  # extensive
    assert np.all(closed[14:26, cols])  # the bridge
    assert not closed[:6].any() and not closed[34:].any()  # nothing far away


def test_raster_close_keeps_a_gap_wider_than_the_disc():
    """Radius 3, a gap of 7 pixels (> 2r): no disc-sized bridge; the two convex
    blocks are their own closing."""
    ras, img, (rows, cols) = two_blocks(7)
    closed = ras.close(img, 3.0)
    assert not closed[:, 23].any()  # the gap's middle column stays open
    assert np.array_equal(closed, img)


def test_raster_close_has_no_border_effect():
    """A block touching the edge of the image is not eroded there."""
    ras = Raster(np.array([[0.0, 0.0], [30.0, 30.0]]), 1.0)
    img = np.zeros(ras.shape, bool)
    img[:12, :12] = True
    assert np.array_equal(ras.close(img, 4.0), img)
    full = np.ones(ras.shape, bool)
    assert ras.close(full, 4.0).all()


# ------------------------------------------------------------------ LocalMean
def test_local_mean_of_a_constant_is_the_constant():
    xy = grid_xy(40, 1.0, 0.45, seed=3)
    xy = xy[np.random.default_rng(4).random(xy.shape[0]) < 0.7]  # holes: empty pixels
    ras = Raster(xy, 1.0)
    np.testing.assert_allclose(LocalMean(ras, 2.0).mean(np.full(xy.shape[0], -1.75)), -1.75, rtol=1e-12)
    w = np.random.default_rng(5).uniform(0.0, 2.0, xy.shape[0])
    w[::5] = 0.0  # weight-0 points carry no weight but still get the local mean
    np.testing.assert_allclose(LocalMean(ras, 2.0, w).mean(np.full(xy.shape[0], 4.0)), 4.0, rtol=1e-12)


def test_local_mean_keeps_a_linear_field_in_the_interior():
    """One vertex a pixel at the pixel centre: the Gaussian is symmetric, so away
    from the edges (beyond its truncation, 4 sigma) a linear field is unchanged,
    and a step is not (the test can tell)."""
    n = 40
    xy = grid_xy(n) + 0.5
    ras = Raster(xy, 1.0)
    f = 0.3 * xy[:, 0] - 1.2 * xy[:, 1]
    lm = LocalMean(ras, 1.5)
    inner = np.all((xy > 7) & (xy < n - 7), axis=1)
    np.testing.assert_allclose(lm.mean(f)[inner], f[inner], atol=1e-9)
    step = (xy[:, 0] > n / 2).astype(float)
    assert np.abs(lm.mean(step) - step)[inner].max() > 0.2


# ------------------------------------------------------------------ auto_threshold
def test_auto_threshold_both_branches():
    hs = np.linspace(0.0, 1.0, 1001)  # 99.5th percentile exactly 0.995
    assert auto_threshold(hs, 0.1) == pytest.approx(0.4)  # noise branch: 4 sigma
    assert auto_threshold(hs, 0.01) == pytest.approx(0.15 * 0.995)  # relief branch


# ------------------------------------------------------------------ the synthetic scan
SIGMA = 0.05
BOX = (15.0, 25.0)  # the box's side, in x and y (mm)


def scan(depth: float = 1.0, hole: tuple | None = None, seed: int = 0):
    """A 40 x 40 mm jittered grid (spacing 0.4 mm, 10k vertices) over a tilted
    plane plus a gentle paraboloid (0.4 mm over the patch), a box of ``depth``
    (negative: engraved) over BOX^2, optionally with a background-level square
    hole (lo, hi) inside, and Gaussian noise of SIGMA along z.
    Returns (points, in_box (relief vertices), background)."""
    xy = grid_xy(100, 0.4, 0.3, seed)
    x, y = xy[:, 0], xy[:, 1]
    base = 0.05 * x + 0.02 * y + 0.4 * ((x - 20.0) ** 2 + (y - 20.0) ** 2) / 800.0
    inside = lambda lo, hi: (x >= lo) & (x <= hi) & (y >= lo) & (y <= hi)  # noqa: E731
    relief = inside(*BOX)
    if hole is not None:
        relief &= ~inside(*hole)
    z = base + depth * relief + np.random.default_rng(seed + 100).normal(0.0, SIGMA, x.size)
    return np.column_stack([x, y, z]), relief, ~relief


def box_distance(P, lo=BOX[0], hi=BOX[1]):
    """Distance in (x, y) from each point to the square [lo, hi]^2 (0 inside)."""
    d = np.maximum(np.maximum(lo - P[:, :2], P[:, :2] - hi), 0.0)
    return np.linalg.norm(d, axis=1)


@pytest.mark.parametrize("depth", [1.0, -1.0])
def test_robust_background_height_of_a_raised_or_engraved_box(depth):
    P, relief, bg = scan(depth)
    h, inlier, noise, s = robust_background_height(P, frame_all(P, UP))[:4]
    assert s == (1 if depth > 0 else -1)
    assert noise == pytest.approx(SIGMA, rel=0.2)
    # background heights are the noise: centred, within a few sigma
    assert abs(np.median(h[bg])) < 0.2 * SIGMA
    assert np.abs(h[bg]).max() < 5.5 * SIGMA
    assert np.std(h[bg]) == pytest.approx(SIGMA, rel=0.2)
    # the box stands at its height over the background (along the plane normal,
    # cos(tilt) ~ 0.9986), and is not a background inlier
    assert np.median(h[relief]) == pytest.approx(depth, abs=3 * SIGMA)
    assert not inlier[relief].any()
    assert inlier[bg].mean() > 0.99


def test_coarse_segmentation_is_the_box_grown_by_the_margin():
    """The mask is the set within ``margin`` of the box, up to the raster (pixel
    ~ the 0.4 mm spacing): a pixel each for the rasterised edge, the growth and
    the lookup, and the speck opening trims the jagged edge column (up to a pixel
    inwards) and rounds the corners."""
    P, relief, _ = scan()
    margin = 4.0
    res = coarse_segmentation(P, UP, margin=margin)
    assert res.sign == 1 and res.margin == margin and res.regions == 1
    assert res.noise == pytest.approx(SIGMA, rel=0.2)
    d = box_distance(P)
    px = 0.4
    assert res.mask[relief].all()
    assert res.mask[d <= margin - 3 * px].all()
    assert not res.mask[d >= margin + 2 * px].any()
    # as many vertices as lie within the margin, give or take a pixel and a half
    # inwards (the trimmed edge) and half a pixel outwards
    assert (d <= margin - 1.5 * px).sum() <= res.mask.sum() <= (d <= margin + 0.5 * px).sum()


@pytest.mark.parametrize("depth", [1.1, 3.0])
def test_coarse_segmentation_default_margin_is_the_relief_height(depth):
    """The relief height, up to DEPTH_TARGET_SHARE of the scan's size (1.2 mm
    on an 80 mm plate: a taller box is read as a depth map's relief)."""
    xy = grid_xy(200, 0.4, 0.3)
    box = (np.abs(xy - 40.0) <= 5.0).all(axis=1)
    z = 0.05 * xy[:, 0] + depth * box + np.random.default_rng(100).normal(0.0, SIGMA, box.size)
    P = np.column_stack([xy, z])
    res = coarse_segmentation(P, UP)
    assert res.margin == pytest.approx(min(depth, DEPTH_TARGET_SHARE * 80.0), abs=0.1)
    d = box_distance(P, 35.0, 45.0)
    assert res.mask[d <= res.margin - 0.8].all()
    assert not res.mask[d >= res.margin + 0.8].any()


def test_coarse_segmentation_grows_into_an_internal_hole_by_the_margin_only():
    """A ring: the box with a 6 x 6 mm hole at background level.  The region
    grows into the hole by the 1.5 mm margin from its rim and leaves the hole's
    centre as background, the field the first fit needs (an outer contour
    would hold it all)."""
    hole, margin, slack = (17.0, 23.0), 1.5, 0.8  # slack: the raster's pixel and the jitter
    P, relief, _ = scan(hole=hole)
    res = coarse_segmentation(P, UP, margin=margin)
    assert res.sign == 1
    in_hole = box_distance(P, *hole) == 0
    to_rim = np.min(np.column_stack([P[:, :2] - hole[0], hole[1] - P[:, :2]]), axis=1)
    assert res.mask[in_hole & (to_rim <= margin - slack)].all()
    centre = in_hole & (to_rim >= margin + slack)
    assert centre.sum() > 5 and not res.mask[centre].any()
    assert res.mask[relief].all()
    assert not res.mask[box_distance(P) >= margin + slack].any()


def test_a_wide_flat_plateau_is_not_read_as_a_hole():
    """A 30 mm disc 1 mm high on an 80 x 60 mm plane: the first pass's one-span
    background bulges up under it and its centre reads below the threshold.
    Filled in the first pass, it is relief over the second pass's fine
    background; unfilled, the centre was left as background (coverage 0)."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(0.0, 80.0, 0.3), np.arange(0.0, 60.0, 0.3), indexing="ij"), -1).reshape(-1, 2)
    xy = g + rng.uniform(-0.09, 0.09, g.shape)
    d = np.hypot(xy[:, 0] - 40.0, xy[:, 1] - 30.0)
    z = np.where(d < 15.0, 1.0, 0.0) + 0.002 * xy[:, 0] + rng.normal(0.0, 0.08, d.size)
    res = coarse_segmentation(np.column_stack([xy, z]), UP)
    assert res.sign == 1
    assert res.mask[d < 14.0].all()
    assert res.mask[d > 19.0].mean() < 0.02


def test_the_field_is_one_piece_on_a_grid_coarser_than_the_pixel_one_way():
    """A 0.15 x 0.4 mm grid leaves whole rows of raster pixels empty, and a thin
    field ring is a pixel or two wide: the field is still one piece."""
    from meshfilters.core.coarse import default_pixel, largest_field_share

    g = np.stack(np.meshgrid(np.arange(0.0, 80.0, 0.15), np.arange(0.0, 60.0, 0.4), indexing="ij"), -1).reshape(-1, 2)
    disc = np.hypot(g[:, 0] - 40.0, g[:, 1] - 30.0) < 15.0
    px = default_pixel(g, g.shape[0])
    assert largest_field_share(g, px, disc) == pytest.approx((~disc).mean(), abs=0.01)
    ring = (np.abs(g[:, 0] - 40.0) < 39.0) & (np.abs(g[:, 1] - 30.0) < 29.0)  # a 1 mm field ring
    assert largest_field_share(g, px, ring) == pytest.approx((~ring).mean(), abs=0.01)
    speckled = np.random.default_rng(0).random(g.shape[0]) < 0.97
    assert largest_field_share(g, px, speckled) < 0.02


# ------------------------------------------------------------------ mask_with_margin / polygon_mask
def tilted(xy: np.ndarray) -> np.ndarray:
    """Vertices on the plane z = 0.3 x - 0.2 y + 1 (an isometry of the plane
    keeps distances measured in it: use the 3-D distances)."""
    return np.column_stack([xy, 0.3 * xy[:, 0] - 0.2 * xy[:, 1] + 1.0])


def test_mask_with_margin_grows_by_the_margin():
    P = tilted(grid_xy(50, 1.0, 0.3, seed=6))
    centre = P[np.argmin(np.linalg.norm(P[:, :2] - 25.0, axis=1))]
    mask = np.linalg.norm(P - centre, axis=1) <= 4.0
    out = mask_with_margin(P, UP, mask, 5.0)
    # distance (in the plane) to the nearest mask vertex
    d = np.linalg.norm(P[:, None, :] - P[mask][None], axis=2).min(axis=1)
    assert np.all(out[mask])
    assert out[d <= 5.0 - 1.5].all()
    assert not out[d >= 5.0 + 1.5].any()
    np.testing.assert_array_equal(mask_with_margin(P, UP, mask, 0.0), mask)


def test_mask_with_margin_fills_holes():
    P = tilted(grid_xy(40, 1.0, 0.3, seed=7))
    r = np.linalg.norm(P[:, :2] - 20.0, axis=1)
    ring = (r >= 5.0) & (r <= 9.0)
    out = mask_with_margin(P, UP, ring, 0.0, fill_holes=True)
    assert out[r <= 8.5].all() and not out[r >= 9.5].any()
    # not filled without the option
    assert not mask_with_margin(P, UP, ring, 0.0)[r < 4.5].any()


def test_polygon_mask_selects_the_vertices_inside():
    xy = grid_xy(30, 1.0)
    P = tilted(xy)
    sq = np.array([[5.5, 5.5], [20.5, 5.5], [20.5, 12.5], [5.5, 12.5]])  # no vertex on an edge
    got = polygon_mask(P, UP, tilted(sq))
    inside = (xy[:, 0] > 5.5) & (xy[:, 0] < 20.5) & (xy[:, 1] > 5.5) & (xy[:, 1] < 12.5)
    assert inside.sum() == 15 * 7
    assert np.array_equal(got, inside)
    tri = np.array([[0.5, 0.5], [27.8, 0.5], [0.5, 27.8]])  # hypotenuse x + y = 28.3
    in_tri = (xy[:, 0] > 0.5) & (xy[:, 1] > 0.5) & (xy.sum(axis=1) < 28.3)
    assert np.array_equal(polygon_mask(P, UP, tilted(tri)), in_tri)


def test_polygon_mask_needs_three_points():
    P = tilted(grid_xy(5))
    with pytest.raises(FitError):
        polygon_mask(P, UP, P[:2])


# ------------------------------------------------------------------ relief_left_outside
def noisy_plane(seed: int):
    """80 x 80 unit grid, unit white noise heights, a 20 x 20 masked corner."""
    xy = grid_xy(80, 1.0, 0.3, seed)
    hs = np.random.default_rng(seed + 50).standard_normal(xy.shape[0])
    mask = (xy[:, 0] < 20) & (xy[:, 1] < 20)
    return xy, hs, mask


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_relief_left_outside_sees_a_low_bump(sign):
    """A disc of height 2 sigma, radius 6 (~110 vertices), outside the mask: per
    vertex it is lost in the noise, its local mean (noise ~ sigma / 7) is not."""
    xy, hs, mask = noisy_plane(8)
    bump = np.linalg.norm(xy - [55.0, 50.0], axis=1) <= 6.0
    assert relief_left_outside(xy, hs + sign * 2.0 * bump, mask, 1.0)
    # the same bump inside the mask is not left outside
    covered = mask | bump
    assert not relief_left_outside(xy, hs + sign * 2.0 * bump, covered, 1.0)


@pytest.mark.parametrize("seed", [9, 10, 11])
def test_relief_left_outside_pure_noise_is_not_a_relief(seed):
    xy, hs, mask = noisy_plane(seed)
    # the masked corner holds a tall relief: it is excluded
    assert not relief_left_outside(xy, hs + 10.0 * mask, mask, 1.0)


def test_a_large_scan_is_segmented_on_a_working_subset_and_spread_to_every_vertex():
    """The scale path: above working_vertices the automatic coarse stage runs on a random subset of
    that size and every vertex takes its nearest subset vertex's region.  At a third of the density
    its rasters and margin are coarser (1.29 against 0.83 here), so the region is close to the whole
    scan's, not equal to it, and still covers the relief."""
    from meshfilters import synthetic
    from meshfilters.core.pipeline import CoarseOptions, segment_coarse
    from meshfilters.errors import ParameterError

    scan = synthetic.make_scan("plane", "figure", 60_000, 0.08, 1)
    hint = np.array([0.0, 0.0, 1.0])
    full = segment_coarse(scan.vertices, hint, CoarseOptions(working_vertices=0))
    part = segment_coarse(scan.vertices, hint, CoarseOptions(working_vertices=20_000))
    assert part.mask.shape == full.mask.shape == (len(scan.vertices),) and part.sign == full.sign == 1
    agree = (part.mask & full.mask).sum() / (part.mask | full.mask).sum()
    assert 0.85 < agree < 1.0  # close to the same region, not the same computation
    truth = scan.truth["label"] == 1
    assert part.mask[truth].mean() > 0.99 and full.mask[truth].mean() > 0.99
    with pytest.raises(ParameterError, match="working_vertices"):
        CoarseOptions(working_vertices=500)


def _reading(n, region, top, sign=1):
    """A coarse reading of ``n`` points: ``region`` (slice) its relief at height ``top``."""
    from meshfilters.core.coarse import CoarseResult

    mask = np.zeros(n, dtype=bool)
    mask[region] = True
    return CoarseResult(mask, sign, np.where(mask, sign * top, 0.0), 0.1, 0.4, 1)


@pytest.mark.parametrize("sign", [1, -1])
def test_a_local_reading_of_a_much_lower_relief_replaces_the_per_vertex_one(sign):
    """The local pass loses all of the per-vertex region, which _keeps refuses; but its own
    relief is a ninth as tall, so the per-vertex region was background the local field follows
    (a tray's rims, 9 mm, against its figure's 1 mm).  Neither a taller local relief nor one
    half as tall replaces a region it loses."""
    from meshfilters.core.coarse import _local_replaces, relief_top

    vertex = _reading(1000, slice(0, 100), 9.0, sign)
    assert relief_top(vertex) == pytest.approx(9.0)
    assert _local_replaces(_reading(1000, slice(100, 150), 1.0, sign), vertex, 100.0)
    assert not _local_replaces(_reading(1000, slice(100, 150), 4.5, sign), vertex, 100.0)
    assert not _local_replaces(vertex, _reading(1000, slice(100, 150), 1.0, sign), 100.0)


def test_a_local_reading_of_a_much_taller_relief_that_is_no_longer_thin_is_refused():
    """A local reading that keeps the per-vertex region (a 1 mm figure on a 100 mm scan) and adds a
    relief five times as tall, 5 % of the scan (a gentler tray's rims), is refused; where the
    per-vertex relief is a depth map's already (z in counts, a coin's rim and legend) or the taller
    one is still thin, keeping the per-vertex region decides, as before."""
    from meshfilters.core.coarse import _local_replaces

    vertex = _reading(1000, slice(0, 100), 1.0)
    assert not _local_replaces(_reading(1000, slice(0, 300), 5.0), vertex, 100.0)
    assert _local_replaces(_reading(1000, slice(0, 300), 5.0), vertex, 10.0)  # both a depth map's
    assert _local_replaces(_reading(1000, slice(0, 300), 2.5), vertex, 100.0)  # 2.5 x: not that much taller
    assert _local_replaces(_reading(1000, slice(0, 300), 5.0), vertex, 400.0)  # 1.25 % of the scan: thin


def test_small_regions_are_dropped_at_the_datas_edge_only():
    """Of the per-vertex heights, a region under min_region of the largest is dropped where it
    comes within 2 pixels of the data's edge (the raster's border, or a gap in the data wider than
    4 pixels: a fit's extrapolation leaves blobs there), and kept inside the data (a coin's letter
    beside its bust).  Of the local means every small region is dropped."""
    from meshfilters.core.coarse import _small_regions

    occupied = np.ones((60, 60), dtype=bool)
    occupied[40:50, 5:15] = False  # a gap in the data
    occupied[20:24, 52:56] = False  # a sampling gap: data
    lab = np.zeros((60, 60), dtype=int)
    lab[10:40, 20:50] = 1  # the relief, 900 pixels
    lab[30:32, 5:7] = 2  # a letter inside the data
    lab[0:2, 55:57] = 3  # a blob at the raster's border
    lab[51:53, 8:10] = 4  # a blob at the gap
    lab[54:57, 30:32] = 5  # a letter three pixels in from the border: inside
    lab[2:4, 30:32] = 6  # two pixels in: at the edge
    lab[24:26, 52:54] = 7  # beside the sampling gap
    areas = np.bincount(lab.ravel()).astype(float)
    areas[0] = 0
    dropped = _small_regions(lab, areas, 0.02, occupied, edge_only=True)
    assert dropped.tolist() == [False, False, False, True, True, False, True, False]
    assert not _small_regions(lab, areas, 0.0, occupied, edge_only=True).any()
    assert _small_regions(lab, areas, 0.02, occupied, edge_only=False).tolist() == [False, False] + [True] * 6
    wider = occupied.copy()
    wider[20:25, 52:57] = False  # five pixels: an edge
    assert _small_regions(lab, areas, 0.02, wider, edge_only=True)[7]


def test_a_local_reading_after_an_empty_per_vertex_one_is_taken_however_tall():
    """The per-vertex pass found no region (a 50k pixel coin's working copy at 0.02 mm: its field
    took the bust in); the local pass finds the coin's relief, a depth map's height (5 % of the
    scan).  There is no per-vertex relief for it to be taller than: the guard against a local field
    climbing a tray's rims refused it, and the run stopped with "found no relief"."""
    from meshfilters.core.coarse import _local_replaces

    nothing = _reading(1000, slice(0, 0), 0.0)
    assert _local_replaces(_reading(1000, slice(0, 300), 5.0), nothing, 100.0)
    assert not _local_replaces(nothing, nothing, 100.0)  # an empty local region is still refused


def test_the_local_pass_keeps_the_per_vertex_regions_of_its_relief():
    """Both passes read one raised relief; the per-vertex one also found a small region the local
    means blurred below their threshold (a letter): it is added, grown by the local margin.  A
    per-vertex region of another sign, or of a relief over 4 x taller (a tray's rims against its
    figure), is not."""
    from dataclasses import replace

    from scipy.spatial import cKDTree

    from meshfilters.core.coarse import _with_vertex_regions

    g = np.arange(40, dtype=float)
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    bust = (xy[:, 0] < 15) & (xy[:, 1] < 15)
    letter = (np.abs(xy[:, 0] - 30) <= 1) & (np.abs(xy[:, 1] - 30) <= 1)
    local = _reading(xy.shape[0], slice(0, 0), 1.0)
    local = replace(local, mask=bust, height=np.where(bust, 1.0, 0.0), margin=1.0)
    vertex = replace(local, mask=bust | letter, height=np.where(bust | letter, 1.0, 0.0), threshold=0.4)
    merged = _with_vertex_regions(local, vertex, xy, 1.0, 0.0, 0.0)
    assert merged.mask[letter].all() and merged.mask[bust].all()
    far = cKDTree(xy[bust | letter]).query(xy)[0] > 2.5
    assert not merged.mask[far].any()  # grown by about the margin only
    assert not _with_vertex_regions(local, replace(vertex, sign=-1, height=-vertex.height), xy, 1.0, 0.0,
                                    0.0).mask[letter].any()
    taller = replace(vertex, height=5.0 * vertex.height, threshold=2.0)
    assert not _with_vertex_regions(local, taller, xy, 1.0, 0.0, 0.0).mask[letter].any()


def test_the_figure_on_a_tray_at_low_noise_is_read_without_its_rims():
    """At 0.02 mm noise the per-vertex field keeps to the tray's flat floor and its region is the
    turned-up rims (IoU 0.000 before); the local means' field climbs them and its region, the
    figure, a ninth as tall, is taken."""
    from meshfilters import synthetic

    scan = synthetic.make_scan("turned_up", "figure", 20_000, 0.02, 0)
    t = scan.truth
    res = coarse_segmentation(scan.vertices, t["background_normal"].mean(axis=0))
    rims = (t["label"] == 0) & (t["background_point"][:, 2] > np.median(t["background_point"][:, 2]) + 1.0)
    assert res.sign == 1 and res.averaging == "local"
    assert res.mask[t["label"] == 1].mean() > 0.99  # measured 1.000
    assert res.mask[rims].mean() < 0.05  # measured 0.000 (the rims: 0.28 of the scan)


def test_the_lettering_on_a_tray_at_low_noise_leaves_no_strip_along_the_edge():
    """At 0.02 mm noise (100k) the stiffer pass-2 plate flattened the rims at the data's edge
    (2.0 noise sigmas off in the edge band's median, up to 0.09 mm within 0.5 mm of it), and the
    per-vertex region ran along two edges: 1061 vertices of field, which the SVM and the refits
    kept (IoU 0.867 end to end, the oracle 0.917; 0.972 now).  There the plate is fitted again
    at the local means' tension (``EDGE_BIAS_SIGMAS``)."""
    from meshfilters import synthetic
    from meshfilters.core.coarse import border_depth

    scan = synthetic.make_scan("turned_up", "lettering", 100_000, 0.02, 0)
    t = scan.truth
    res = coarse_segmentation(scan.vertices, t["background_normal"].mean(axis=0))
    edge = border_depth(scan.vertices[:, :2]) < 0.05
    assert res.sign == 1 and res.mask[t["label"] == 1].mean() > 0.99  # measured 1.000
    assert not res.mask[edge].any()  # 1061 of the edge's 7681 vertices before


@pytest.mark.parametrize("bias, band_fitted, flattened", [
    (2.0, True, True),  # the field along the edge stands two sigmas high: the plate is flattened there
    (0.5, True, False),  # within the noise
    (5.0, False, False),  # one point of the band beside a rim is no reading of the field along the edge
])
def test_the_pass2_plate_is_flattened_at_the_edge_only_where_the_field_lines_it(bias, band_fitted, flattened):
    from meshfilters.core.coarse import _edge_band, _flattened_at_edge

    g = np.arange(60, dtype=float)
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    ras = Raster(xy, 1.0)
    band = ras.lookup(_edge_band(ras.occupied()))
    h = np.where(band, bias, 0.0) + np.random.default_rng(0).normal(0.0, 1.0, xy.shape[0])
    fit = np.flatnonzero(~band | (band_fitted | (np.arange(xy.shape[0]) == np.flatnonzero(band)[0])))
    assert _flattened_at_edge(h, fit, 0.0, 1.0, ras) == flattened


def test_the_figure_on_a_gentler_tray_keeps_the_per_vertex_reading():
    """Rims rising 4 mm over 20 (100k, 0.08 mm): the per-vertex reading is the figure, 0.97 % of the
    scan tall; the local pass the doubt check calls reads the rims, 4.8 %, and kept the figure, so it
    was taken (IoU 0.156).  A relief that tall and no longer thin is refused now."""
    from meshfilters import synthetic

    scan = synthetic.make_scan("turned_up", "figure", 100_000, 0.08, 0, rim=(4.0, 20.0))
    t = scan.truth
    res = coarse_segmentation(scan.vertices, t["background_normal"].mean(axis=0))
    rims = (t["label"] == 0) & (t["background_point"][:, 2] > np.median(t["background_point"][:, 2]) + 1.0)
    assert res.mask[t["label"] == 1].mean() > 0.99
    assert res.mask[rims].mean() < 0.05  # all of the rims before
