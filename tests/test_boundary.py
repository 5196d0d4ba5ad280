"""The step-foot boundary placement (meshfilters.core.boundary) against analytic truth."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import cKDTree

from meshfilters.core.boundary import (
    STEP_PROFILES,
    contour_distance,
    fit_best_step,
    fit_step_profile,
    StepFit,
    band_rings,
    foot_decision,
    holes_taken,
    local_linear,
    neighbourhood_scale,
    refine_boundary,
    smoothstep,
    _steep_foot,
)
from meshfilters.core.robust import row_nanmedian


def _grid(n=121, size=12.0, jitter=0.3, seed=0):
    """Jittered planar grid over [-size/2, size/2]^2, triangulated (points (m, 3), faces (f, 3))."""
    rng = np.random.default_rng(seed)
    t = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(t, t)
    step = t[1] - t[0]
    X = X + rng.uniform(-jitter, jitter, X.shape) * step
    Y = Y + rng.uniform(-jitter, jitter, Y.shape) * step
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    b, c, d = a + 1, a + n, a + n + 1
    faces = np.vstack([np.column_stack([a, b, d]), np.column_stack([a, d, c])]).astype(np.int64)
    return P, faces, step


def test_smoothstep_is_clamped_c1():
    x = np.array([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(smoothstep(x), [0, 0, 0.15625, 0.5, 1, 1])


def test_local_linear_reproduces_a_linear_field_exactly():
    P, _, step = _grid(61, 6.0)
    values = 0.3 + 0.7 * P[:, 0] - 0.2 * P[:, 1]
    idx = np.arange(0, P.shape[0], 7)
    out = local_linear(values, P, P[:, :2], idx, 3 * step, cKDTree(P), 40)
    np.testing.assert_allclose(out, values[idx], atol=1e-9)


def test_local_linear_ignores_unusable_neighbours():
    P, _, step = _grid(41, 4.0)
    values = np.where(P[:, 0] > 0, 100.0, 1.0)
    usable = P[:, 0] <= 0
    idx = np.flatnonzero(np.abs(P[:, 0]) < step)
    out = local_linear(values, P, P[:, :2], idx, 3 * step, cKDTree(P), 40, usable=usable)
    np.testing.assert_allclose(out, 1.0, atol=1e-9)


def test_contour_distance_to_a_circle():
    """F = r - 2 on the mesh: the zero set is the circle of radius 2, and the
    signed distance of every vertex to it is r - 2 (to within the segment chords)."""
    P, faces, step = _grid(161, 8.0, jitter=0.3, seed=1)
    r = np.hypot(P[:, 0], P[:, 1])
    idx = np.flatnonzero(np.abs(r - 2.0) < 1.0)
    d, nseg = contour_distance(r - 2.0, faces, P, idx)
    assert nseg > 100
    # chord sag of a segment about one edge long on a radius-2 circle is < step^2 / 16
    np.testing.assert_allclose(d, r[idx] - 2.0, atol=step ** 2 / 4)  # exact to segments: only chord sag


def test_contour_distance_is_nan_without_a_contour():
    P, faces, _ = _grid(11, 2.0)
    d, nseg = contour_distance(np.ones(P.shape[0]), faces, P, np.arange(P.shape[0]))
    assert nseg == 0 and np.all(np.isnan(d))


@pytest.mark.parametrize("width, blur", [(0.4, 0.0), (0.4, 0.05), (0.8, 0.03), (0.15, 0.02)])
def test_fit_step_profile_recovers_width_and_offset(width, blur):
    rng = np.random.default_rng(3)
    d = rng.uniform(-1.2, 1.2, 40_000)
    shift = 0.04
    # exact profile, blurred by perturbing the positions, plus height noise
    d_obs = d + rng.normal(0, blur, d.size) if blur else d
    y = smoothstep((d - shift) / width + 0.5) + rng.normal(0, 0.1, d.size)
    fit = fit_step_profile(d_obs, y, reach=1.2, blur_min=blur, blur_max=blur)
    assert fit.offset == pytest.approx(shift, abs=0.012)
    assert fit.width == pytest.approx(width, abs=0.03)
    assert fit.foot == pytest.approx(shift - width / 2, abs=0.02)
    assert fit.amplitude == pytest.approx(1.0, abs=0.03)


@pytest.mark.parametrize("profile, width", [("smoothstep", 0.4), ("smoothstep", 1.2), ("ramp", 1.2),
                                            ("ramp", 0.5), ("quarter_round", 0.6)])
def test_the_best_step_family_is_the_one_the_data_came_from(profile, width):
    """Flanks of other shapes are told apart by their fit, and each gets its own
    foot: a bevel read as a smoothstep would put the foot ~0.2 x width too far out."""
    rng = np.random.default_rng(5)
    d = rng.uniform(-1.5, 1.5, 40_000)
    foot = -0.3
    y = STEP_PROFILES[profile]((d - foot) / width) + rng.normal(0, 0.1, d.size)
    d_obs = d + rng.normal(0, 0.03, d.size)            # the contour's wobble
    fit = fit_best_step(d_obs, y, reach=1.5, blur_min=0.03, blur_max=0.05)
    assert fit.profile == profile
    assert fit.foot == pytest.approx(foot, abs=0.03)
    assert fit.width == pytest.approx(width, abs=0.06)
    assert fit.spread == pytest.approx(0.1, rel=0.15)


def test_a_narrow_blurred_step_keeps_the_preferred_family():
    """Blur makes a narrow step look alike in every family; the data cannot
    tell, so the first (the smoothstep) is kept rather than a chance winner."""
    rng = np.random.default_rng(6)
    d = rng.uniform(-1.0, 1.0, 20_000)
    y = smoothstep((d + 0.1) / 0.2 + 0.5) + rng.normal(0, 0.1, d.size)
    d_obs = d + rng.normal(0, 0.08, d.size)
    fits = {p: fit_step_profile(d_obs, y, 1.0, 0.08, 0.1, profile=p) for p in STEP_PROFILES}
    best = fit_best_step(d_obs, y, 1.0, 0.08, 0.1)
    assert best.profile == "smoothstep"
    assert best.rms <= min(f.rms for f in fits.values()) * 1.05


@pytest.mark.parametrize("wobble, floor", [(0.0, 0.05), (0.01, 0.05), (0.0, 0.08), (0.02, 0.06)])
def test_a_blur_floor_above_the_datas_blur_does_not_turn_a_smoothstep_into_a_ramp(wobble, floor):
    """A low-noise smoothstep whose contour wobbles less than the floor says: the
    families are compared with the blur free, so its soft foot is not rounded off
    further than the data show and read as a ramp (which fitted better under the
    floor: 100k figure on a plane at 0.02 mm noise, IoU 0.979 as a ramp against
    0.992); the chosen family is placed with the floor."""
    rng = np.random.default_rng(0)
    d = rng.uniform(-1.0, 1.0, 8000)
    y = smoothstep((d + rng.normal(0, wobble, d.size)) / 0.45 + 0.5) + rng.normal(0, 0.05, d.size)
    fit = fit_best_step(d, y, 1.0, floor, floor + 0.005)
    assert fit.profile == "smoothstep"
    assert fit.blur >= floor


def _disc_relief(noise=0.0, seed=0, n=181, size=12.0, radius=3.0, width=0.4, top=0.6):
    """A disc of radius ``radius`` raised ``top`` with a smoothstep step of ``width``
    on a plane; heights with Gaussian noise.  Returns points, faces, heights, true label."""
    P, faces, step = _grid(n, size, seed=seed)
    r = np.hypot(P[:, 0], P[:, 1])
    q = np.clip((radius - r) / width, 0.0, 1.0)
    h = top * smoothstep(q)
    h = h + np.random.default_rng(seed + 7).normal(0, noise, h.size) if noise else h
    return P, faces, h, r < radius, step


def _profile_samples(profile, width, blur, noise, seed, n=40_000):
    """Samples of a step of ``profile`` with its foot at 0: the true distances,
    the measured ones (blurred), the heights over the amplitude (noisy)."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(-1.0, 1.0, n)
    y = STEP_PROFILES[profile](t / width) + rng.normal(0, noise, n)
    return t, t + rng.normal(0, blur, n), y


def test_a_steep_foot_is_decided_by_the_vertex_height_too():
    """At a quarter round's vertical foot a vertex's height tells the sides
    apart better than its distance, uncertain by the blur: the posterior makes
    fewer errors than the distance rule, which it keeps far from the foot."""
    width, blur, noise = 0.6, 0.05, 0.12
    t, d, y = _profile_samples("quarter_round", width, blur, noise, seed=7)
    fit = StepFit(offset=width / 2, width=width, blur=blur, amplitude=1.0, rms=0.0, samples=t.size,
                  profile="quarter_round")
    post = foot_decision(d, y, np.full(t.size, noise), fit)
    by_distance = d > fit.foot
    assert np.count_nonzero(post != (t > 0)) < 0.6 * np.count_nonzero(by_distance != (t > 0))
    far = np.abs(d) > 5 * blur
    np.testing.assert_array_equal(post[far], by_distance[far])


@pytest.mark.parametrize("profile, width", [("smoothstep", 0.4), ("ramp", 1.2)])
def test_a_gentle_foot_is_decided_by_the_distance_alone(profile, width):
    """A fillet or a bevel rises less than the noise within a blur of its foot:
    there a height carries little and the profile's misfit more, so the
    distance decides, exactly as ``d > foot``."""
    blur, noise = 0.05, 0.12
    t, d, y = _profile_samples(profile, width, blur, noise, seed=8)
    fit = StepFit(offset=width / 2, width=width, blur=blur, amplitude=1.0, rms=0.0, samples=t.size, profile=profile)
    np.testing.assert_array_equal(foot_decision(d, y, np.full(t.size, noise), fit), d > fit.foot)


def test_refine_boundary_moves_a_shrunken_label_to_the_foot():
    """The label the SVM would give (h above ~0.1: part-way up the step) is
    moved out to the true foot of a noisy disc relief."""
    P, faces, h, truth, step = _disc_relief(noise=0.03, seed=2)
    r = np.hypot(P[:, 0], P[:, 1])
    label = r < 2.85                       # 0.15 inside the foot
    patch = np.ones(P.shape[0], bool)
    radius = 1.1 * neighbourhood_scale(P)
    res = refine_boundary(P, faces, P[:, :2], h, label, patch, radius, reach=1.0)
    assert res.fit is not None, res.reason
    assert not res.width_at_limit and res.reason == ""
    assert res.fit.width == pytest.approx(0.4, abs=0.06)
    iou_before = (label & truth).sum() / (label | truth).sum()
    iou_after = (res.label & truth).sum() / (res.label | truth).sum()
    assert iou_before < 0.91 and iou_after > 0.98
    # the new boundary is within a fraction of the vertex spacing of r = 3
    rad_in = r[res.label].max()
    rad_out = r[~res.label & (r < 4)].min()
    assert abs(rad_in - 3.0) < step and abs(rad_out - 3.0) < step
    # far from the old boundary nothing changed
    far = np.abs(r - 2.85) > 1.0
    np.testing.assert_array_equal(res.label[far], label[far])


def test_a_hole_keeps_its_size_under_the_smoothing():
    """Smoothing the heights moves the mid-height contour of a curved step
    towards its centre of curvature (kappa s^2 / 2): out into a hole, into a
    convex outline.  The distances are corrected for it, so a 1.2 mm hole in a
    ring relief keeps its radius under a 0.6 mm smoothing (uncorrected it came
    out 1.166-1.169)."""
    P, faces, _ = _grid(181, 12.0, seed=3)
    r = np.hypot(P[:, 0], P[:, 1])
    depth = np.minimum(r - 1.2, 3.5 - r)                    # inside the ring: its hole r < 1.2, outline r = 3.5
    h = 0.6 * smoothstep(depth / 0.4) + np.random.default_rng(1).normal(0, 0.02, r.size)
    res = refine_boundary(P, faces, P[:, :2], h, h > 0.3, np.ones(r.size, bool), radius=0.6, reach=1.2)
    assert res.fit is not None and res.extra["curvature_corrected"], res.reason
    cell = 144.0 / r.size                                   # area of a vertex's cell
    hole = np.sqrt(np.count_nonzero(~res.label & (r < 2.0)) * cell / np.pi)
    assert hole == pytest.approx(1.2, abs=0.015)


def test_refine_boundary_is_deterministic():
    P, faces, h, _, _ = _disc_relief(noise=0.05, seed=4, n=121)
    r = np.hypot(P[:, 0], P[:, 1])
    label = r < 2.9
    patch = np.ones(P.shape[0], bool)
    a = refine_boundary(P, faces, P[:, :2], h, label, patch, 0.4, 1.0, seed=5)
    b = refine_boundary(P, faces, P[:, :2], h, label, patch, 0.4, 1.0, seed=5)
    np.testing.assert_array_equal(a.label, b.label)
    assert a.fit.width == b.fit.width and a.wobble == b.wobble


def test_refine_boundary_without_a_step_places_none_and_keeps_only_significant_relief():
    """Flat noise with an arbitrary label: no step is placed, and no vertex of
    the label stands above the noise, so (but for a chance few) none stays
    relief; a real low relief
    (a fifth of a step, 4 noise sigmas) under the same label stays (a wall
    exactly at the label's edge: a few vertices beside it go by their noise)."""
    P, faces, _ = _grid(81, 8.0)
    h = np.random.default_rng(0).normal(0, 0.05, P.shape[0])
    label = np.hypot(P[:, 0], P[:, 1]) < 2
    res = refine_boundary(P, faces, P[:, :2], h, label, np.ones(P.shape[0], bool), 0.3, 1.0)
    assert res.fit is None and res.reason
    assert res.label.sum() < 0.01 * label.sum() and not (res.label & ~label).any()
    assert res.changed == label.sum() - res.label.sum()
    low = refine_boundary(P, faces, P[:, :2], h + 0.2 * label, label, np.ones(P.shape[0], bool), 0.3, 1.0)
    assert low.label[np.hypot(P[:, 0], P[:, 1]) < 1.5].all()
    assert (low.label != label).sum() <= 0.01 * label.sum()


def test_refine_boundary_with_no_relief_is_a_no_op():
    P, faces, _ = _grid(21, 2.0)
    label = np.zeros(P.shape[0], bool)
    res = refine_boundary(P, faces, P[:, :2], np.zeros(P.shape[0]), label, np.ones(P.shape[0], bool), 0.3, 1.0)
    assert res.fit is None and res.changed == 0


def test_a_step_narrower_than_the_sampling_is_placed_by_the_vertex_heights():
    """Vertex spacing (0.6) wider than the step (0.4): the fitted 'step' is the
    sampling's blur, and a foot placed by distance alone would eat small
    holes.  Such a step is steep against the noise, so each vertex's own
    height decides (the posterior of foot_decision): better than the labels
    it was given on every seed.  A gentle one is refused."""
    for seed in range(4):
        P, faces, h, truth, step = _disc_relief(noise=0.03, seed=seed, n=21, size=12.0)
        assert step > 0.5
        label = np.hypot(P[:, 0], P[:, 1]) < 2.85
        res = refine_boundary(P, faces, P[:, :2], h, label, np.ones(P.shape[0], bool),
                              1.1 * neighbourhood_scale(P), 2.0)
        assert res.fit is not None and res.fit.width < step, res.reason
        iou = (res.label & truth).sum() / (res.label | truth).sum()
        assert iou > (label & truth).sum() / (label | truth).sum() + 0.01
    gentle = StepFit(offset=0.0, width=0.3, blur=0.01, amplitude=1.0, rms=0.0, samples=100, profile="smoothstep")
    assert not _steep_foot(gentle, noise_y=0.2)  # rises 0.3 % in a blur: the distance decides, so it is refused


def test_a_gentle_step_about_the_vertex_spacing_is_placed_on_every_seed():
    """A 0.08 wide step at a 0.1 spacing, with enough vertices on its rise:
    its fitted width scatters about the spacing from seed to seed (steep when
    narrow, gentle when not).  It was refused when its width fell under one
    spacing and it was gentle -- on one seed of six, whose neighbours were
    placed; now every seed is placed and beats the labels it was given."""
    top, noise = 0.3, 0.07
    gentle_narrow = 0
    for seed in range(6):
        P, faces, step = _grid(161, 16.0, seed=seed)
        r = np.hypot(P[:, 0], P[:, 1])
        h = top * smoothstep(np.clip((6.0 - r) / 0.08, 0, 1)) + np.random.default_rng(seed + 7).normal(0, noise, r.size)
        truth, label = r < 6.0, r < 5.95
        res = refine_boundary(P, faces, P[:, :2], h, label, np.ones(r.size, bool), 1.1 * neighbourhood_scale(P), 1.0)
        assert res.fit is not None and res.reason == "", (seed, res.reason)
        gentle_narrow += res.fit.width < step and not _steep_foot(res.fit, noise / top)
        iou = (res.label & truth).sum() / (res.label | truth).sum()
        assert iou > (label & truth).sum() / (label | truth).sum() + 0.004, seed
    assert gentle_narrow >= 1  # the case the test is about did occur


def test_each_relief_region_gets_its_own_step():
    """Two discs, steps 0.3 and 0.8 wide: each region's fit finds its own width,
    and both boundaries land on their feet."""
    P, faces, step = _grid(241, 20.0, seed=6)
    h = np.zeros(P.shape[0])
    truth = np.zeros(P.shape[0], bool)
    label = np.zeros(P.shape[0], bool)
    for cx, width in ((-5.0, 0.3), (5.0, 0.8)):
        r = np.hypot(P[:, 0] - cx, P[:, 1])
        h += 0.6 * smoothstep((3.0 - r) / width)
        truth |= r < 3.0
        label |= r < 3.0 - 0.3 * width     # part-way up the step, like the SVM
    h += np.random.default_rng(8).normal(0, 0.02, h.size)
    patch = np.ones(P.shape[0], bool)
    res = refine_boundary(P, faces, P[:, :2], h, label, patch, 1.1 * neighbourhood_scale(P), 1.5)
    assert res.fit is not None, res.reason
    widths = sorted(f.width for f in res.extra["regions"].values())
    assert len(widths) == 2
    assert widths[0] == pytest.approx(0.3, abs=0.06) and widths[1] == pytest.approx(0.8, abs=0.1)
    iou = (res.label & truth).sum() / (res.label | truth).sum()
    assert iou > 0.985
    one = refine_boundary(P, faces, P[:, :2], h, label, patch, 1.1 * neighbourhood_scale(P), 1.5, per_region=False)
    assert (one.label & truth).sum() / (one.label | truth).sum() < iou


def _discs_with_two_steps(seed=5):
    """A disc of radius 3 with a 0.6 mm step beside nine discs of radius 0.4
    with a 0.2 mm step, each with too few vertices near its boundary (within
    a reach of 0.5) for a fit of its own.  Returns points, faces, heights,
    true label."""
    P, faces, _ = _grid(241, 16.0, seed=4)
    x, y = P[:, 0], P[:, 1]
    big = 3.0 - np.hypot(x + 3.5, y)
    cx, cy = np.meshgrid([2.5, 4.5, 6.5], [-4.0, 0.0, 4.0])
    small = (0.4 - np.hypot(x[:, None] - cx.ravel(), y[:, None] - cy.ravel())).max(axis=1)
    h = np.maximum(0.6 * smoothstep(big / 0.6), 0.6 * smoothstep(small / 0.2))
    h = h + np.random.default_rng(seed).normal(0, 0.02, h.size)
    return P, faces, h, (big > 0) | (small > 0)


def test_small_regions_share_a_fit_of_their_own_data():
    """A coin's glyphs beside its rim: the fit of the whole boundary, which the
    large region's wide step dominates, puts the small discs' foot too far
    out; their own shared fit finds their narrow step."""
    P, faces, h, truth = _discs_with_two_steps()
    patch = np.ones(P.shape[0], bool)
    radius = 1.1 * neighbourhood_scale(P)
    res = refine_boundary(P, faces, P[:, :2], h, h > 0.3, patch, radius, reach=0.5)
    assert res.fit is not None, res.reason
    (own,) = res.extra["regions"].values()
    shared = res.extra["small_regions"]
    assert own.width == pytest.approx(0.6, abs=0.05)
    assert isinstance(shared, StepFit) and shared.width == pytest.approx(0.2, abs=0.03)
    one_fit = refine_boundary(P, faces, P[:, :2], h, h > 0.3, patch, radius, reach=0.5, per_region=False)

    def iou(lab):
        return np.count_nonzero(lab & truth) / np.count_nonzero(lab | truth)

    assert iou(res.label) > 0.99 and iou(res.label) > iou(one_fit.label) + 0.01


def test_a_region_with_too_few_vertices_on_its_rise_keeps_its_own_narrower_step():
    """A coin's glyphs beside its rim at high density: each glyph has data
    enough for a fit of its own, but fewer vertices on its 0.08 wide rise than
    a step needs to count as resolved.  Its own foot is still nearer than the
    foot of the whole boundary's fit, which the 0.6 mm step makes over 1.5 x
    wider: with that fit the rings came out at IoU 0.947 (their holes kept)."""
    P, faces, _ = _grid(241, 16.0, seed=4)
    x, y = P[:, 0], P[:, 1]
    big = 3.0 - np.hypot(x + 3.5, y)
    r = np.hypot(x[:, None] - 4.0, y[:, None] - np.array([-4.5, -1.5, 1.5, 4.5]))
    ring = np.minimum(1.0 - r, r - 0.35).max(axis=1)  # four rings, each round a hole of radius 0.35
    clean = np.maximum(0.6 * smoothstep(big / 0.6), 0.6 * smoothstep(ring / 0.08))
    h = clean + np.random.default_rng(5).normal(0, 0.03, clean.size)
    truth, near = (big > 0) | (ring > 0), ring > -0.3
    res = refine_boundary(P, faces, P[:, :2], h, clean > 0.3, np.ones(P.shape[0], bool),
                          1.1 * neighbourhood_scale(P), reach=0.5)
    assert res.fit is not None, res.reason
    narrow = [f.width for f in res.extra["regions"].values() if f.width < 0.2]
    assert len(narrow) == 4 and max(narrow) < 0.12 and res.fit.width > 1.5 * max(narrow)
    iou = np.count_nonzero(res.label & truth & near) / np.count_nonzero((res.label | truth) & near)
    assert iou > 0.97
    assert not res.label[(r < 0.3).any(axis=1)].any()  # the holes stay open


def test_holes_taken_counts_only_the_background_the_relief_encloses():
    P, faces, _ = _grid(61, 12.0, seed=1)
    r = np.hypot(P[:, 0], P[:, 1])
    ring = (r > 1.5) & (r < 3.5)
    patch = np.ones(P.shape[0], bool)
    hole = r <= 1.5
    assert holes_taken(faces, ring, ring, patch) == 0.0
    assert holes_taken(faces, ring, ring | hole, patch) == 1.0
    half = ring | (hole & (P[:, 0] > 0))
    assert holes_taken(faces, ring, half, patch) == pytest.approx(0.5, abs=0.08)
    # growing into the outside background does not count
    assert holes_taken(faces, ring, ring | (r < 4.5) & ~hole, patch) == 0.0


def test_band_rings_compares_the_growth_into_holes_with_the_growth_outside():
    """A ring relief grown by one band all round gains about as many rings of
    vertices in its hole as outside it; grown three bands into the hole and
    one outside, about three times as many (the foot the step stage would
    refuse, HOLE_BAND_RATIO)."""
    P, faces, step = _grid(121, 12.0, seed=1)
    r = np.hypot(P[:, 0], P[:, 1])
    ring = (r > 2.5) & (r < 4.0)
    patch = np.ones(P.shape[0], bool)
    assert band_rings(faces, ring, ring, patch) == (0.0, 0.0)
    even = (r > 2.5 - 2 * step) & (r < 4.0 + 2 * step)
    outer, holes = band_rings(faces, ring, even, patch)
    assert outer == pytest.approx(2.0, rel=0.25) and holes == pytest.approx(2.0, rel=0.25)
    deep = (r > 2.5 - 6 * step) & (r < 4.0 + 2 * step)
    outer, holes = band_rings(faces, ring, deep, patch)
    assert holes / outer > 2.5
    assert band_rings(faces, r < 4.0, r < 5.0, patch) == (0.0, 0.0)  # no hole


def test_kept_labels_lose_relief_specks_that_do_not_stand_above_the_noise():
    """Where the stage keeps the SVM's labels (here: the contour is declared
    too short), relief vertices whose smoothed height is background noise --
    specks in the relief's hole or out on the field, each at its own boundary
    -- become background; the relief itself is kept."""
    P, faces, step = _grid(121, 12.0, seed=2)
    r = np.hypot(P[:, 0], P[:, 1])
    disc = (r > 1.0) & (r < 3.0)
    rng = np.random.default_rng(3)
    height = np.where(disc, 1.0, 0.0) + 0.05 * rng.standard_normal(r.size)
    specks = (r < 0.6) & (rng.random(r.size) < 0.2)          # in the disc's hole
    far = (r > 5.0) & (rng.random(r.size) < 0.01)              # out on the field
    label = disc | specks | far
    patch = np.ones(r.size, bool)
    res = refine_boundary(P, faces, P[:, :2], height, label, patch, radius=2 * step, reach=1.0,
                          min_segments=10 ** 9)
    assert res.fit is None and "segments" in res.reason
    assert not res.label[specks].any()
    assert not res.label[far].any() and res.label[disc & (np.abs(r - 2.0) < 0.5)].all()
    assert res.extra["insignificant"].sum() == res.changed


def test_kept_labels_keep_a_faint_tail_joined_to_the_relief_but_not_faint_specks():
    """Where the labels are kept, a relief vertex under the significance floor
    stays relief when a path of relief vertices above the continuity level
    joins it to a significant one (a bas-relief's tail running on from its
    body); vertices as faint in the relief's hole, apart from it, are cut, and
    so is a tail fainter than the continuity level."""
    import dataclasses

    from meshfilters.core.boundary import (CONTINUITY_SIGMAS, SIGNIFICANCE_SIGMAS, _band, _significance_scale,
                                           insignificant_relief)

    P, faces, step = _grid(121, 12.0, seed=4)
    r = np.hypot(P[:, 0], P[:, 1])
    rng = np.random.default_rng(5)
    disc = (r > 1.0) & (r < 3.0)
    tail, fainter, specks = (r >= 3.0) & (r < 3.3), (r >= 3.3) & (r < 3.6), r < 0.5
    label = disc | tail | fainter | specks
    height = np.where(disc, 1.0, 0.0) + 0.05 * rng.standard_normal(r.size)
    b = _band(P, faces, P[:, :2], height, label, np.ones(r.size, bool), 2 * step, 1.0, 0, tuple(STEP_PROFILES))
    assert np.isfinite(b.hh[label]).all()
    level, noise = _significance_scale(b)
    hh = b.hh.copy()
    faint = 0.5 * (CONTINUITY_SIGMAS + SIGNIFICANCE_SIGMAS)  # under the floor, over the continuity level
    hh[tail | specks] = level + faint * noise
    hh[fainter] = level + (CONTINUITY_SIGMAS - 0.5) * noise
    unjudged = disc & (P[:, 0] > 2.5)  # no smoothed height (beyond the neighbourhood): kept, and an anchor
    hh[unjudged] = np.nan
    hh[disc & ~unjudged] = level + faint * noise  # the rest of the disc is faint now, held by them
    weak = insignificant_relief(dataclasses.replace(b, hh=hh), label)
    assert not weak[disc | tail].any()
    assert weak[specks].all() and weak[fainter].all()
    assert not weak[~label].any()


def test_the_profile_losses_of_all_widths_are_each_widths_own_numbers():
    """The search evaluates every width of a blur at once; its losses and
    amplitudes are, bit for bit, those of one width at a time through
    np.interp (the fits, and the families' comparison by loss, then do not
    depend on how the search is batched)."""
    from scipy.ndimage import gaussian_filter1d
    from meshfilters.core.boundary import AMPLITUDE_RANGE, _profile_losses

    rng = np.random.default_rng(11)
    for profile, shape in STEP_PROFILES.items():
        reach, bw = 1.0, 0.01
        c = np.arange(-reach, reach, bw) + 0.5 * bw
        ym = shape(c / 0.4 + 0.5) + rng.normal(0, 0.05, c.size)
        cw = rng.integers(1, 30, c.size).astype(float)
        grid = np.arange(-2.5 * reach, 2.5 * reach, bw / 4.0)
        offsets, widths = np.arange(-0.6, 0.6, 0.04), np.arange(0.02, 1.2, 0.04)
        for blur in (0.0, 0.07):
            loss, amp = _profile_losses(c, ym, cw, offsets, widths, blur, grid, AMPLITUDE_RANGE, shape)
            for i, w in enumerate(widths):
                prof = shape(grid / w + 0.5)
                if blur > 0:
                    prof = gaussian_filter1d(prof, blur / (grid[1] - grid[0]), mode="nearest")
                M = np.interp(c[None, :] - offsets[:, None], grid, prof)
                a = np.clip((M * ym * cw).sum(1) / np.maximum((M * M * cw).sum(1), 1e-30), *AMPLITUDE_RANGE)
                ref = (((a[:, None] * M - ym[None, :]) ** 2) * cw[None, :]).sum(1)
                assert np.array_equal(loss[i], ref) and np.array_equal(amp[i], a), (profile, blur, w)


@given(st.integers(1, 400), st.integers(1, 40), st.floats(0.0, 1.0), st.integers(0, 2**32 - 1), st.booleans())
@settings(max_examples=60, deadline=None)
def test_row_nanmedian_is_numpys(rows, cols, nan_share, seed, ties):
    """The plateau's median per row: numpy's numbers, ties and empty rows included."""
    rng = np.random.default_rng(seed)
    v = rng.normal(0.0, 2.0, (rows, cols))
    if ties:
        v = np.round(v)
    v[rng.random(v.shape) < nan_share] = np.nan
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy warns of all-NaN rows
        expected = np.nanmedian(v, axis=1)
    np.testing.assert_array_equal(row_nanmedian(v), expected)
