"""The robust first background on scans whose field is not the majority
(issue 9): levels found by stiff models, the sign chosen between the raised
and the engraved reading, coins and a plaque end to end, units that do not
change the labels."""
from __future__ import annotations

import numpy as np
import pytest

from meshfilters import synthetic
from meshfilters.core import CoarseOptions, extract_relief, segment_coarse
from meshfilters.core.coarse import (LOCAL_SIGMA_PX, LocalMean, Raster, _detrended_means, _local_sigma,
                                     coarse_segmentation, default_pixel, field_level, level_scale,
                                     robust_background_height)
from meshfilters.core.depth import ONE_UNIT_EDGE_RATIO, depth_scale, steep_edge_ratio
from meshfilters.core.parametrisation import frame_all, graph_frame
from meshfilters.core.topology import vertex_normals
from meshfilters.evaluate import segmentation_scores, threshold_oracle

UP = np.array([0.0, 0.0, 1.0])
SIGMA = 0.05


def _levels(shares, heights, n=20_000, seed=0):
    """Residuals drawn from levels (share, height) with noise SIGMA."""
    rng = np.random.default_rng(seed)
    counts = (np.asarray(shares) * n).astype(int)
    return np.concatenate([h + SIGMA * rng.standard_normal(c) for c, h in zip(counts, heights)])


@pytest.mark.parametrize("shares", [(0.3, 0.7), (0.5, 0.5), (0.7, 0.3)])
def test_field_level_is_the_lowest_or_highest_level_whatever_their_shares(shares):
    """Two levels 1.0 apart: the raised reading's field is the lower one and the
    engraved reading's the upper one, even where that level is the minority."""
    x = _levels(shares, (0.0, 1.0))
    scale = level_scale(x, SIGMA)
    assert SIGMA <= scale < 1.5 * SIGMA  # about the noise, not the spread of the two levels
    assert field_level(x, +1, scale) == pytest.approx(0.0, abs=0.5 * SIGMA)
    assert field_level(x, -1, scale) == pytest.approx(1.0, abs=0.5 * SIGMA)


def test_field_level_ignores_a_level_far_smaller_than_the_field():
    """A relief's plateau holding 5 % of the points is not a field."""
    x = _levels((0.95, 0.05), (0.0, 1.0))
    scale = level_scale(x, SIGMA)
    assert field_level(x, +1, scale) == pytest.approx(0.0, abs=0.5 * SIGMA)
    assert field_level(x, -1, scale) == pytest.approx(0.0, abs=0.5 * SIGMA)


def _plate(raised_share, depth=1.0, n=120, seed=1):
    """A tilted 60 x 60 plate whose centred square of ``raised_share`` of its
    area is raised by ``depth`` (negative: sunk), noise SIGMA."""
    rng = np.random.default_rng(seed)
    g = np.linspace(0.0, 60.0, n)
    x, y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    half = 30.0 * np.sqrt(raised_share)
    inside = (np.abs(x - 30.0) < half) & (np.abs(y - 30.0) < half)
    z = 0.05 * x + 0.02 * y + depth * inside + SIGMA * rng.standard_normal(x.size)
    return np.column_stack([x, y, z]), inside


@pytest.mark.parametrize("share", [0.5, 0.7])
def test_a_raised_panel_over_most_of_the_plate_leaves_the_ring_as_field(share):
    P, inside = _plate(share)
    h, inlier, noise, s = robust_background_height(P, frame_all(P, UP))[:4]
    assert s == 1
    assert inlier[~inside].mean() > 0.98 and inlier[inside].mean() < 0.02
    assert np.median(h[inside]) == pytest.approx(1.0, abs=3 * SIGMA)


def test_a_sunk_square_of_a_fifth_of_the_plate_is_engraved():
    """The engraved reading's field (the plate) is over 3 x the raised one's
    (the floor of the square): engraved."""
    P, inside = _plate(0.2, depth=-1.0)
    h, inlier, noise, s = robust_background_height(P, frame_all(P, UP))[:4]
    assert s == -1 and inlier[~inside].mean() > 0.98 and not inlier[inside].any()


def test_a_noisier_coin_keeps_its_bust_out_of_the_field():
    """At 0.02 mm noise a coin's bust (tops 0.07-0.18 mm, no plateau) lies
    largely within 3 sigmas of a single vertex, and a field refined per vertex
    followed it (the coarse region held 26 % of the relief).  In the
    local-means pass the refined field also rejects what stands out of the
    local means of its residuals: the region holds the relief (0.989) and
    leaves most of the field (0.787; 0.864 before the legend's letters were
    kept in the region, each with its margin)."""
    scan = synthetic.make_coin(60_000, noise=0.02, seed=0, tilt_deg=6.0, bowl=0.5)
    truth = scan.truth["label"] == 1
    res = coarse_segmentation(scan.vertices, UP)
    assert res.averaging == "local" and res.sign == 1
    assert res.mask[truth].mean() > 0.95 and (~res.mask[~truth]).mean() > 0.77


def test_a_coin_under_more_noise_than_its_relief_keeps_its_sign():
    """At 0.02 mm on 40k vertices the bust and the legend (0.07-0.18 mm) lie
    within the stiff models' 3-sigma band of a single vertex: both readings
    found one field, and the local pass's majority field, with the relief
    over half the face, read the coin as engraved and found no relief.  The
    local pass's stiff fields judge the local means, whose noise is several
    times lower: the field is one level and the relief another."""
    scan = synthetic.make_coin(40_000, noise=0.02, seed=0)
    truth = scan.truth["label"] == 1
    res = coarse_segmentation(scan.vertices, UP)
    assert res.averaging == "local" and res.sign == 1
    assert res.mask[truth].mean() > 0.95 and (~res.mask[~truth]).mean() > 0.75


def test_a_coins_legend_is_in_the_coarse_region():
    """A coin at 0.005 mm (40k vertices, seed 1, tilted 3 degrees) with letters 0.06 mm high, a
    wide bust and a thin rim.  Each letter is well under 2 % of the rim and bust, which dropped
    it (min_region, which now drops small per-vertex regions at the data's edge only); and the
    local pass, which a low bust calls, blurs a stroke below its threshold: the legend and date
    were left out whole (0.000 of their vertices in the region), and the later stages never
    label them.  The per-vertex pass's regions of the same relief are kept now."""
    from meshfilters.synthetic import coin_design

    design = synthetic.CoinDesign(portrait_scale=1.03, portrait_height=0.1, portrait_rise=1.09, rim_width=0.51,
                                  rim_height=0.27, letter_height=0.06)
    scan = synthetic.make_coin(40_000, noise=0.005, seed=1, tilt_deg=3.0, design=design)
    truth = scan.truth["label"] == 1
    letters = truth & (coin_design.coin_parts(scan.truth["st"], design)["lettering"][0] < 0)
    res = coarse_segmentation(scan.vertices, UP)
    assert res.sign == 1 and letters.sum() > 1000
    assert res.mask[letters].mean() > 0.95  # measured 0.999
    assert res.mask[truth].mean() > 0.95 and (~res.mask[~truth]).mean() > 0.8  # 0.969, 0.841


def test_a_coin_whose_bust_the_vertex_fits_took_in_is_redone_on_local_means():
    """At 0.015 mm on 40k vertices (seed 1) the per-vertex fits climbed the
    bust (its field held 88 % of the face, against 48 % of field) and left
    a relief outside the region of 48 pixels beyond 4 sigmas of the local
    means, under the 50 the test asked: the run went on silently with the
    rim alone (coarse region 25 % of the relief, IoU 0.26).  Beyond 3.5
    sigmas the blob has 65 pixels, and the local-means pass finds the bust."""
    scan = synthetic.make_coin(40_000, noise=0.015, seed=1)
    truth = scan.truth["label"] == 1
    res = coarse_segmentation(scan.vertices, UP)
    assert res.averaging == "local" and res.sign == 1
    assert res.mask[truth].mean() > 0.95 and (~res.mask[~truth]).mean() > 0.75  # measured 0.974, 0.84


@pytest.mark.parametrize("units", ["mm", "pixel"])
def test_a_coin_whose_relief_hides_in_one_vertexs_noise_is_read_on_local_means(units):
    """30k vertices at 0.03 mm (seed 82) in mm, 0.02 mm (seed 4, bowl 0.5) in
    pixels: the bust and legend lie within the stiff readings' band of a
    single vertex, both find one field, and the majority field climbs the
    bust whole (99 % of the face its inliers): nothing is left outside the
    region to call the local pass, and the run went on with a few specks or
    the rim (IoU 0.004 and 0.27).  The local means' readings part on 0.76 of
    the points, which now calls it; and the depth map's working copy is
    segmented with the averaging its first pass found (in pixels that pass
    found the bust on local means, the copy's per-vertex one lost it)."""
    if units == "mm":
        scan = synthetic.make_coin(30_000, noise=0.03, seed=82, tilt_deg=3.0)
    else:
        scan = synthetic.make_coin(30_000, noise=0.02, seed=4, tilt_deg=7.0, bowl=0.5, units="pixel")
    truth = scan.truth["label"] == 1
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.averaging == "local" and res.sign == 1
    assert res.mask[truth].mean() > 0.95 and (~res.mask[~truth]).mean() > 0.75  # measured 0.97, 0.84


_LOW_BUST = synthetic.CoinDesign(portrait_scale=1.08, portrait_height=0.1, portrait_rise=0.41, rim_width=1.15,
                                 rim_height=0.21, letter_height=0.13)


def test_the_stiff_readings_local_means_are_not_biased_at_a_sloped_border():
    """On a tilted bowl with no relief the means about one cubic span keep to
    the field at the disc's border; plain means, one-sided there, stand off it
    by many times their own noise."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(-12.5, 12.5, (40_000, 2))
    xy = xy[np.hypot(*xy.T) < 12.5]
    field = 0.18 * xy[:, 0] + 1.5 * (xy ** 2).sum(axis=1) / 12.5 ** 2
    z = field + 0.03 * rng.standard_normal(field.size)
    uv = (xy + 12.5) / 25.0
    lm = LocalMean(Raster(xy, default_pixel(xy, xy.shape[0])), LOCAL_SIGMA_PX)
    means_noise = 0.03 * lm.noise_gain
    border = np.hypot(*xy.T) > 12.2
    mean_err, detrended_err = (lm.mean(z) - field)[border], (_detrended_means(lm, uv, z, 1e-5) - field)[border]
    assert np.median(np.abs(mean_err)) > 5 * means_noise
    assert np.abs(detrended_err).max() < 5 * means_noise


def test_the_local_threshold_sigma_is_the_lower_sides_when_a_low_relief_spreads_the_field_upwards():
    """Local means of field points half of which are a low relief's slopes
    (upwards only): the sigma is the field's own, not the relief's spread.
    Spread both ways (a shape the fit left in the field), the robust sigma
    stays."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(0.0, 20.0, (20_000, 2))
    ras = Raster(xy, default_pixel(xy, xy.shape[0]))
    noise = 0.03 * LocalMean(ras, LOCAL_SIGMA_PX).noise_gain
    clean = noise * rng.standard_normal(10_000)
    slopes = rng.uniform(0.0, 20 * noise, 10_000)
    assert _local_sigma(clean, noise) == pytest.approx(noise, rel=0.1)
    assert _local_sigma(np.concatenate([clean, slopes]), noise) == pytest.approx(noise, rel=0.2)
    misfit = 5 * noise * rng.standard_normal(10_000)
    assert _local_sigma(misfit, noise) == pytest.approx(5 * noise, rel=0.2)
    # tails both ways (a tenth of the points 10 x wider): the lower side's RMS is 3.3 x the core's, the robust sigma stays
    tails = np.concatenate([noise * rng.standard_normal(9_000), 10 * noise * rng.standard_normal(1_000)])
    assert _local_sigma(tails, noise) < 1.5 * noise
    assert _local_sigma(np.array([]), noise) >= 0.0  # no field points: no crash


@pytest.mark.parametrize("seed", [0, 2])
def test_a_low_bust_on_a_tilted_bowl_under_noise_is_read_on_local_means(seed):
    """A bust 0.04-0.11 mm high at 0.03 mm noise, the coin tilted 10 degrees
    in a 1.5 mm bowl (``bench_coins.py --seed 19``'s coin 30, 40k here).
    Two things kept the local pass from it (coarse IoU 0.067 and 0.118):
    - the stiff readings averaged the heights themselves, one-sided at the
      border, where the field's slope biased the means by many times their
      noise: the readings cut the border off and parted on too little of the
      scan to call the pass;
    - the local threshold's sigma was read on the field's points, half of
      them the bust's low slopes, 6 x the means' noise.
    Measured 0.876 / 0.866 (recall 0.97-0.99) with both fixed."""
    scan = synthetic.make_coin(40_000, noise=0.03, seed=seed, tilt_deg=10.0, bowl=1.5, design=_LOW_BUST)
    truth = scan.truth["label"] == 1
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.averaging == "local" and res.sign == 1
    assert res.mask[truth].mean() > 0.95
    assert (res.mask & truth).sum() / (res.mask | truth).sum() > 0.8


def test_a_rough_field_round_a_smooth_raised_panel_keeps_the_panel_raised():
    """A panel 0.5 mm high over 30 % of a tilted plate (0.01 mm noise) whose
    field alone carries a texture of 0.02 mm (a stippled ring): the field's
    stiff reading spreads 0.49 noise sigmas, the panel top's 0.33.  Both are
    one level, under a vertex's noise; a 1.4-fold ratio between them is no
    sign of a mix (a review read it engraved, IoU 0.02)."""
    g = np.linspace(0.0, 60.0, 200)
    x, y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    half = 30.0 * np.sqrt(0.3)
    inside = (np.abs(x - 30.0) < half) & (np.abs(y - 30.0) < half)
    texture = 0.02 * np.sin(2 * np.pi * x / 3.0) * np.sin(2 * np.pi * y / 3.0)
    z = (0.05 * x + 0.02 * y + 0.5 * inside + np.where(inside, 0.0, texture)
         + 0.01 * np.random.default_rng(1).standard_normal(x.size))
    res = coarse_segmentation(np.column_stack([x, y, z]), UP)
    assert res.sign == 1 and res.mask[inside].mean() > 0.99


def test_a_given_sign_without_a_field_says_so(monkeypatch):
    """A given sign whose stiff reading finds no field stops with the
    no-field message (a FitError, which the per-vertex pass of the local
    pass's sign falls back from), not an AttributeError on the missing
    surface: on more than ``STIFF_POINTS`` points the inliers of all of them
    were read off that surface (a review)."""
    from meshfilters.core import coarse
    from meshfilters.errors import FitError

    scan = synthetic.make_scan("plane", "plaque", 25_000, 0.08, 0)
    N = vertex_normals(scan.vertices, scan.faces)
    frame = graph_frame(scan.vertices, N.mean(axis=0), N)
    found = coarse.stiff_field
    monkeypatch.setattr(coarse, "stiff_field", lambda fit, z, s, k, noise: (
        coarse._Field(np.zeros(z.size, dtype=bool), np.inf) if s == 1 else found(fit, z, s, k, noise)))
    assert coarse.robust_background_height(scan.vertices, frame, "auto").sign == -1
    with pytest.raises(FitError, match="found no field"):
        coarse.robust_background_height(scan.vertices, frame, "raised")


def test_a_local_pass_without_evidence_keeps_the_vertex_sign():
    """A 30k engraved pixel coin (0.01 mm, tilt 6, bowl 1 mm): on its working
    copy the per-vertex readings' spreads (0.82 against 1.43) read it
    engraved; the local means' (0.99 against 1.29) decide nothing.  Their
    sign fell to raised by default, and taking that pass gave IoU 0.16; the
    local pass now keeps the per-vertex sign for want of its own."""
    scan = synthetic.make_coin(30_000, noise=0.01, seed=3, units="pixel", tilt_deg=6.0, bowl=1.0, engraved=True)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == -1 and not res.sign_by_default and res.mask[scan.truth["label"] == 1].mean() > 0.9


@pytest.mark.parametrize("other_sign, other_guessed, guessed", [
    (1, False, False),  # another reading had evidence for the same sign: no guess
    (1, True, True),  # it guessed too
    (-1, False, True),  # its evidence was for the other sign: the sign kept is still a guess
])
def test_a_sign_is_a_guess_only_where_no_reading_had_evidence_for_it(other_sign, other_guessed, guessed):
    """A working copy or a local pass that reads the sign by default, after a
    reading of the same scan that read it from evidence, has no guess to report."""
    from meshfilters.core.coarse import CoarseResult, confirmed_sign

    def reading(sign, by_default):
        return CoarseResult(np.zeros(4, dtype=bool), sign, np.zeros(4), 0.01, 0.04, 0, sign_by_default=by_default)

    assert confirmed_sign(reading(1, True), reading(other_sign, other_guessed)).sign_by_default is guessed
    assert confirmed_sign(reading(1, False), reading(other_sign, True)).sign_by_default is False


def _reading(share, spread, first, n=1000):
    """A stiff reading (:class:`coarse._Field`) holding ``share`` of ``n``
    points, the first ones or the last ones."""
    from meshfilters.core.coarse import _Field

    i = np.arange(n) if first else np.arange(n)[::-1]
    return _Field(i < round(share * n), spread)


@pytest.mark.parametrize("up, dn, sign", [
    ((0.77, 1.46), (0.14, 0.81), (1, True)),  # the rim's top against the field's mix: no sign from the spreads
    ((0.77, 1.46), (0.60, 0.81), (-1, False)),  # a level holding most of the mix's points is the field
    ((0.63, 1.02), (0.29, 0.36), (-1, False)),  # two levels (an engraved panel over 70 %): the ring is the field
])
def test_a_flat_top_is_not_a_field_beside_a_mix(up, dn, sign):
    """Rule 2 reads the sign from the reading on one level against a mix of
    levels, unless that level holds under half the mix's points while the mix
    spreads beyond one level: on a coin whose rim is 1.1-1.5 mm wide the
    engraved reading's level is the rim's top (12-18 % of the face) and the
    raised reading's mix is the field with the bust's low parts in its band."""
    from meshfilters.core.coarse import _choose_sign

    assert _choose_sign({1: _reading(*up, first=True), -1: _reading(*dn, first=False)}, 3.0) == sign


def _disc_readings(inside_radius, ring_radius=0.92, island=0.0, bar=0.0, n_side=80):
    """Plane coordinates of points on a unit disc, the raised reading a level
    inside ``inside_radius`` (spread 1.22) and the engraved one a level beyond
    ``ring_radius`` (spread 0.57) and within ``island`` of the centre, the two
    joined by a bar ``bar`` wide; the raised level leaves a gap of 0.05 round
    the island."""
    from meshfilters.core.coarse import _Field

    g = np.linspace(-1.0, 1.0, n_side)
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    xy = xy[np.hypot(*xy.T) <= 1.0]
    r = np.hypot(*xy.T)
    level = (r > ring_radius) | (r < island) | (np.abs(xy[:, 0]) < bar / 2) if ring_radius > 0 else r < 0.5
    return xy, {1: _Field((r < inside_radius) & (r > island + 0.05) & ~level, 1.22), -1: _Field(level, 0.57)}


@pytest.mark.parametrize("inside_radius, ring_radius, island, bar, sign", [
    (0.6, 0.92, 0.0, 0.0, 1),  # the rim's top round a field from which a bust rises: raised
    (0.6, 0.92, 0.25, 0.0, 1),  # ... and the bust's top as high as the rim's: raised
    (0.6, 0.92, 0.25, 0.1, -1),  # that top joined to the ring: one field reaching in, engraved round it
    (0.9, 0.92, 0.0, 0.0, -1),  # a ring of field round an engraved panel on one level: engraved
    (0.6, 0.0, 0.0, 0.0, -1),  # the engraved reading's level is no ring (a field with engravings round a centre)
])
def test_a_rim_round_the_field_is_no_field_of_an_engraved_face(inside_radius, ring_radius, island, bar, sign):
    """Rule 2's engraved reading from a level whose pieces that reach the
    border only ring it (``RING_REACH``, :func:`border_pieces`: islands on
    that level inside are a bust's top) round the raised reading's field,
    with a third of the points on neither level (``RIM_BETWEEN_SHARE``): that
    level is the top of a coin's wide rim, the relief raised.  Without the
    plane coordinates the rule does not apply."""
    from meshfilters.core.coarse import _choose_sign

    xy, fields = _disc_readings(inside_radius, ring_radius, island, bar)
    assert _choose_sign(fields, 3.0, xy=xy) == (sign, False)
    assert _choose_sign(fields, 3.0) == (-1, False)


def test_a_coin_with_a_wide_rim_over_a_noisy_field_is_raised():
    """A coin of ``bench_coins.py --seed 20`` (80k, 0.03 mm noise, a domed
    field, a rim 1.49 mm wide and 0.38 mm high over a bust 0.13 mm high): the
    engraved reading's level was the rim's top (18 % of the face) against the
    field's mix (33 %), and the coin was read engraved (the coarse region held
    0.78 of the relief; IoU 0.555 end to end with no hidden background, now 0.929)."""
    design = synthetic.CoinDesign(portrait_scale=1.19, portrait_height=0.13, portrait_rise=0.87, rim_width=1.49,
                                  rim_height=0.38, letter_height=0.08)
    scan = synthetic.make_coin(80_000, noise=0.03, seed=13, tilt_deg=3.0, bowl=-1.0, design=design)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == 1 and res.mask[scan.truth["label"] == 1].mean() > 0.95  # measured 0.969


def test_a_coin_whose_bust_is_as_high_as_its_rim_is_raised():
    """A height-map coin of ``bench_coins.py --seed 21 --sampling grid`` (50k
    pixels, 0.02 mm noise, tilted 7 degrees in a 0.5 mm bowl, the relief 67 %
    of the face): the engraved reading's level was the rim's top and the
    bust's, an island inside the ring (:func:`border_pieces`), and the coin
    was read engraved (the coarse region held 0.56 of the relief, IoU 0.298
    end to end with no hidden background; raised, 0.46 with 0.998)."""
    design = synthetic.CoinDesign(portrait_scale=1.19, portrait_height=0.12, portrait_rise=0.42, rim_width=1.04,
                                  rim_height=0.33, letter_height=0.14)
    scan = synthetic.make_coin(50_000, noise=0.02, seed=39, units="pixel", tilt_deg=7.0, bowl=0.5, sampling="grid",
                               design=design)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == 1 and res.mask[scan.truth["label"] == 1].mean() > 0.7  # measured 0.773


@pytest.mark.parametrize("up, dn, default", [
    ((0.69, 1.45), (0.51, 1.16), 1),  # two mixes: a raised face of 70 % relief, its rim and bust over the field's band
    ((0.17, 0.48), (0.42, 0.76), -1),  # a mix under 0.8: a wide rim's floor against an engraved field with its bust
])
def test_weak_spreads_leave_the_sign_to_the_default(up, dn, default):
    """Rule 2 decides only from a reading on one level (spread at most
    ``LEVEL_MAX_SPREAD``) against a mix that spreads at least
    ``CLEAR_MIN_SPREAD``; short of that, readings that part (rule 3 does
    not apply) take the default (in the local pass, the per-vertex pass's
    sign).  Both pairs are the readings of a coin
    of ``bench_coins.py --seed 18`` read the wrong way (IoU 0.34 and 0.45)."""
    from meshfilters.core.coarse import _choose_sign

    readings = {1: _reading(*up, first=True), -1: _reading(*dn, first=False)}
    assert _choose_sign(readings, 3.0, default) == (default, True)


_SEED_18_FACES = {  # make_coin keywords, face, the share of the relief the coarse region must hold
    "raised 30k pixel, rim 1.47": (
        dict(n_vertices=30_000, noise=0.01, seed=54, units="pixel", tilt_deg=10.0, bowl=1.5),
        synthetic.CoinDesign(portrait_scale=1.13, portrait_height=0.12, portrait_rise=1.02, rim_width=1.47,
                             rim_height=0.15, letter_height=0.08), 0.98),
    "engraved 80k mm, rim 1.47": (
        dict(n_vertices=80_000, noise=0.02, seed=53, tilt_deg=3.0, bowl=-1.0, engraved=True),
        synthetic.CoinDesign(portrait_scale=1.03, portrait_height=0.12, portrait_rise=0.6, rim_width=1.47,
                             rim_height=0.31, letter_height=0.07), 0.95),
    "engraved 80k mm, sign by default per vertex": (
        dict(n_vertices=80_000, noise=0.015, seed=45, tilt_deg=7.0, bowl=1.5, engraved=True),
        synthetic.CoinDesign(portrait_scale=1.14, portrait_height=0.19, portrait_rise=0.76, rim_width=1.16,
                             rim_height=0.35, letter_height=0.12), 0.995),
}


@pytest.mark.parametrize("case", sorted(_SEED_18_FACES))
def test_coins_of_seed_18_keep_their_sign_and_relief(case):
    """Coins of ``bench_coins.py --seed 18``.  The two with a 1.47 mm rim
    were read with the wrong sign: a raised pixel coin whose face is 70 %
    relief (readings spreading 1.45 and 1.16, both over one level; IoU
    0.343 -> 0.935) and an engraved one whose local means read its rim's
    floor as the field (0.447 -> 0.939).  The third keeps its sign but now
    gets it per vertex by default and engraved from the local means: the
    per-vertex regions the local pass adds are then those of the engraved
    per-vertex pass (relief in the region 0.985 without them, 0.9997)."""
    kw, design, held = _SEED_18_FACES[case]
    scan = synthetic.make_coin(**kw, design=design)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == (-1 if kw.get("engraved") else 1)
    assert res.mask[scan.truth["label"] == 1].mean() > held


def test_the_field_does_not_climb_a_gentle_bust():
    """A raised 150k coin of ``bench_coins.py --seed 20`` (0.02 mm, tilt 7,
    bowl -1 mm, a 0.24 mm bust with a gentle rise): its stiff field holds
    the whole field, and the refinement took in the bust's low slopes round
    by round while its nets grew with them (inliers 0.49 -> 0.97 of the
    points): the coarse region held 6 % of the relief (IoU 0.053).  The nets
    stop at what the starting field's inner gap allows (IoU 0.984)."""
    design = synthetic.CoinDesign(portrait_scale=1.02, portrait_height=0.24, portrait_rise=0.64, rim_width=1.27,
                                  rim_height=0.15, letter_height=0.13)
    scan = synthetic.make_coin(150_000, noise=0.02, seed=51, tilt_deg=7.0, bowl=-1.0, design=design)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == 1 and res.mask[scan.truth["label"] == 1].mean() > 0.95


@pytest.mark.parametrize("shared", [False, True])
def test_the_majority_field_does_not_climb_a_bust_one_stiff_field_left_out(shared):
    """A raised 30k coin of ``bench_coins.py --seed 20`` (0.005 mm, tilt 10,
    its bust and legend 45 % of the face): both signs' stiff readings found
    the same field, and the majority field fitted from every point climbed
    the bust (its inliers spreading 3.3 x the noise; 17 % of the relief in
    the coarse region, IoU 0.142).  The stiff field, one level within the
    noise, is refined instead.  As a height map whose noise neighbours share
    (``sampling='grid'``, ``noise_model='correlated'``), the scan's noise as
    read from each vertex's neighbours is 0.0031 mm, under the stiff field's
    own 0.0052: that field is no longer within 1.5 x the noise read, and the
    climb is seen by the majority's spread, 4.1 x the stiff field's (coarse
    region 22 % of the relief -> 99.99 %)."""
    design = synthetic.CoinDesign(portrait_scale=0.98, portrait_height=0.29, portrait_rise=0.62, rim_width=0.55,
                                  rim_height=0.1, letter_height=0.13)
    kw = dict(sampling="grid", noise_model="correlated") if shared else {}
    scan = synthetic.make_coin(30_000, noise=0.005, seed=19, tilt_deg=10.0, bowl=0.0, design=design, **kw)
    truth = scan.truth["label"] == 1
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == 1 and res.mask[truth].mean() > 0.95 and (~res.mask[~truth]).mean() > 0.7  # measured 0.9999, 0.81


@pytest.mark.parametrize("sigma, spread, scale, noise, climbed", [
    (0.023, 0.48, 0.011, 0.0069, True),  # the coin above
    (0.009, 0.48, 0.011, 0.0069, False),  # a majority field within the noise
    (0.050, 0.37, 0.119, 0.0283, False),  # a tray at 0.02 mm: the stiff span leaves the rims in its field
    (0.0213, 0.48, 0.0108, 0.0031, True),  # the coin above with shared noise: local_noise reads too little
])
def test_the_majority_field_gives_way_to_a_common_field_it_spreads_beyond(sigma, spread, scale, noise, climbed):
    from meshfilters.core.coarse import _Field, _majority_climbed

    common = _Field(np.ones(10, dtype=bool), spread, surface=object(), level=0.0, scale=scale)
    assert _majority_climbed(sigma, common, noise, None) is climbed


_WIDE_RIM = synthetic.CoinDesign(portrait_scale=1.04, portrait_height=0.13, portrait_rise=0.94, rim_width=1.14,
                                 rim_height=0.39, letter_height=0.13)
_BIG_BUST = synthetic.CoinDesign(portrait_scale=1.17, portrait_height=0.25, portrait_rise=0.32, rim_width=1.1,
                                 rim_height=0.36, letter_height=0.12)


def _random_coin(case):
    """(scan, truth label, vertex normals) of one of the two random-face coins below."""
    if case == "wide rim":
        scan = synthetic.make_coin(30_000, noise=0.015, seed=73, units="pixel", tilt_deg=7.0, bowl=0.5,
                                   design=_WIDE_RIM)
    else:
        scan = synthetic.make_coin(30_000, noise=0.03, seed=82, tilt_deg=3.0, design=_BIG_BUST)
    return scan, scan.truth["label"] == 1, vertex_normals(scan.vertices, scan.faces)


@pytest.mark.parametrize("case", ["wide rim", "big bust"])
def test_random_coins_keep_their_sign_and_bust(case):
    """Two coins of ``bench_coins.py`` (seed 18) with faces the default coin
    does not have.  ``wide rim``: 30k pixels at 0.015 mm, a rim 1.14 mm wide
    and 0.39 mm high; the engraved reading's level was the rim's top (14 % of
    the face) against the raised reading's mix (77 %), and the run read the
    coin engraved (IoU 0.455).  ``big bust``: 30k at 0.03 mm, the relief 68 %
    of the face; raised by default from a field spreading 1.54 (76 % of the
    face against 32 % of field), the per-vertex region held a quarter of the
    relief and nothing asked the local means (IoU 0.246)."""
    scan, truth, N = _random_coin(case)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == 1 and res.averaging == "local"
    assert res.mask[truth].mean() > 0.9 and (~res.mask[~truth]).mean() > 0.6  # measured 0.953 / 0.83, 0.979 / 0.72


@pytest.mark.parametrize("case", ["wide rim", "big bust"])
def test_the_right_sign_given_keeps_what_the_automatic_reading_finds(case):
    """The two coins above with their sign given (``relief_sign=raised``, a
    user's remedy for a relief read inside out): the region is the automatic
    one.  A given sign used to skip the doubt check, so the local pass that
    finds these busts never ran: the region held 0.31 (wide rim) and 0.25
    (big bust) of the relief, against 0.95 and 0.98 read automatically."""
    scan, truth, N = _random_coin(case)
    auto = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    given = segment_coarse(scan.vertices, N.mean(axis=0), CoarseOptions(sign="raised"), normals=N)
    assert given.sign == 1 and np.array_equal(given.mask, auto.mask)
    assert given.mask[truth].mean() > 0.9


def test_a_given_sign_decides_where_the_automatic_reading_reads_the_other():
    """A raised plaque on a thin ring (coverage 0.8, beyond the issue's 70 %):
    its stiff readings read it engraved (its top is the field, 0.09 of the
    relief in the region; the automatic reading then reads it again,
    ``pipeline._unringed``); with ``sign='raised'`` the ring is the field."""
    scan = synthetic.make_scan("plane", "plaque", 20_000, 0.08, 0, coverage=0.8)
    truth = scan.truth["label"] == 1
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), CoarseOptions(sign="raised"), normals=N)
    assert res.sign == 1 and res.mask[truth].mean() > 0.99 and res.mask[~truth].mean() < 0.3  # measured 1.000 / 0.238


def test_a_given_sign_is_read_when_the_automatic_reading_stops(monkeypatch):
    """An automatic reading that stops (no field for the sign it reads) does
    not stop a given sign: the given path reads the fields for it."""
    import meshfilters.core.pipeline as pipeline
    from meshfilters.errors import FitError

    inner = pipeline._coarse_on_subset

    def stops_when_automatic(points, hint, options, normals, faces=None):
        if options.sign == "auto":
            raise FitError("no field")
        return inner(points, hint, options, normals, faces)

    monkeypatch.setattr(pipeline, "_coarse_on_subset", stops_when_automatic)
    scan = synthetic.make_scan("plane", "figure", 8_000, 0.08, 0)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), CoarseOptions(sign="raised"), normals=N)
    assert res.sign == 1 and res.mask[scan.truth["label"] == 1].mean() > 0.9


@pytest.mark.parametrize("background", ["plane", "cylinder", "turned_up"])
def test_the_local_readings_part_on_nothing_without_a_relief(background):
    """Noise alone on a plane, the R 50 cylinder and the tray (30k vertices):
    the local means' stiff readings do not part, so nothing calls the local
    pass for a relief hidden in the noise."""
    scan = synthetic.make_scan(background, "none", 30_000, 0.08, 2)
    N = vertex_normals(scan.vertices, scan.faces)
    fh = robust_background_height(scan.vertices, graph_frame(scan.vertices, N.mean(axis=0), N), check_doubt=True)
    assert not fh.doubts_field


def test_a_local_pass_that_loses_the_vertex_region_is_not_taken(monkeypatch):
    """On a figure on a tray with steep flanks (100k, seed 0) the local-means
    pass, forced, reads the turned-up rims as the relief and none of the
    figure (its fields stay on the flat floor).  A false alarm of the test
    for relief left outside must not hand that on: the per-vertex region,
    which holds the figure, is kept."""
    import meshfilters.core.coarse as coarse

    scan = synthetic.make_scan("turned_up", "figure", 100_000, 0.08, 0)
    truth = scan.truth["label"] == 1
    N = vertex_normals(scan.vertices, scan.faces)
    forced = coarse_segmentation(scan.vertices, N.mean(axis=0), averaging="local", normals=N)
    assert forced.mask[truth].mean() < 0.1  # the failure the guard is for (measured 0.000)
    monkeypatch.setattr(coarse, "relief_left_outside", lambda *a, **k: True)
    res = coarse_segmentation(scan.vertices, N.mean(axis=0), normals=N)
    assert res.averaging == "vertex" and res.mask[truth].mean() > 0.99


def test_a_few_spikes_do_not_keep_the_local_pass_from_a_low_relief():
    """Thirty spikes (pairs of vertices 0.8 mm high, 0.1 % of the scan) beside
    a lettering 0.3 mm high under 0.08 mm noise: the per-vertex pass's only
    region is a spike, which the local means average away.  Losing it is not
    losing a relief: the local pass, which finds the lettering, is taken
    (with the spikes' region kept the run stopped: 9 background points)."""
    from scipy.spatial import cKDTree

    scan = synthetic.make_scan("plane", "lettering", 60_000, 0.08, 0, relief_height=0.3)
    V = scan.vertices.copy()
    rng = np.random.default_rng(5)
    picks = rng.choice(np.flatnonzero(~scan.truth["outer"]), 30, replace=False)
    _, pairs = cKDTree(V[:, :2]).query(V[picks, :2], k=2)
    V[pairs.ravel(), 2] += 0.8
    res = coarse_segmentation(V, UP)
    assert res.averaging == "local" and res.sign == 1
    assert res.mask[scan.truth["label"] == 1].mean() > 0.99  # measured 0.999
    # the local means' small regions are dropped wherever they are: a spike's is a blob of the kernel's
    # size (0.267 of the spikes in the region; 0.900 when they were kept away from the data's edge)
    assert res.mask[pairs.ravel()].mean() < 0.5


@pytest.mark.parametrize("case", ["coin", "plaque", "coin at low noise"])
def test_an_engraved_relief_over_half_the_scan_is_read_engraved(case):
    """An engraved coin whose field is a bowl (1 mm at the rim, 60k vertices,
    seed 3): the local means' stiff field of the right reading is one level
    (spread 0.72 noise sigmas), the other a mix (1.22), under the 1.3 that
    used to be asked of a mix: the coin was read raised (coarse region 89 %
    of the face, IoU 0.19 at 100k).  A ratio of 1.4 between the two spreads
    now decides too.  An engraved plaque on the dome: the per-vertex pass
    reads it raised, the local means engraved, and a region of the other
    sign is not held against the local pass.  At 0.005 mm (150k, a bowl of
    -1 mm) the mix spreads 0.98 against the field's 0.53: under a vertex's
    noise, but a mix all the same (read raised with a floor of 1.0)."""
    if case == "coin":
        scan = synthetic.make_coin(60_000, seed=3, engraved=True, bowl=1.0, tilt_deg=6.0)
    elif case == "plaque":
        scan = synthetic.make_scan("dome", "plaque", 60_000, 0.08, 3, engraved=True)
    else:
        scan = synthetic.make_coin(150_000, noise=0.005, seed=13, tilt_deg=0.0, bowl=-1.0, engraved=True)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == -1
    assert res.mask[scan.truth["label"] == 1].mean() > 0.95


@pytest.mark.parametrize("units, engraved, seed", [("pixel", False, 1), ("pixel", True, 2), ("mm", False, 3)])
def test_a_height_map_coin_is_segmented_with_no_parameters(units, engraved, seed):
    """A coin as a depth camera gives it (``sampling='grid'``): every vertex on
    its pixel of a regular grid, the tilt and bowl in the depth, and in pixel
    units z in whole counts of 1 um.  Measured at 20k vertices, 0.01 mm noise,
    6 degrees, 0.5 mm bowl: IoU 0.971 / 0.967 (engraved) / 0.965 (mm), hidden
    recall 0.96-1.0, against the exact-background oracle's 0.915-0.932."""
    scan = synthetic.make_coin(20_000, noise=0.01, seed=seed, units=units, tilt_deg=6.0, bowl=0.5,
                               engraved=engraved, sampling="grid")
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    assert res.sign == (-1 if engraved else 1)
    s = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    assert s["iou"] >= 0.95 and s["hidden_recall"] >= 0.9


@pytest.mark.parametrize("noise, seed, engraved", [(0.01, 0, False), (0.015, 2, True)])
def test_a_height_map_whose_noise_neighbours_share_is_read_on_its_own_noise(noise, seed, engraved):
    """A 30k height-map coin whose depth noise is shared between neighbours
    (``noise_model='correlated'``: an interpolated or filtered height map).
    Its local means keep 0.56-0.76 of a vertex's noise where white noise
    would keep 0.12; judged at the white noise's, the local pass read noise as
    relief (coarse region 81 % of the face, IoU 0.883) or was refused and
    the engraved coin read raised (IoU 0.167).  Its own field's means spread
    3.6-20 x the white noise's, and the pass is read again at the noise
    measured (:func:`coarse._local_pass`): 0.960 and 0.918, against the
    exact-background oracle's 0.933 and 0.911."""
    scan = synthetic.make_coin(30_000, noise=noise, seed=seed, units="pixel", engraved=engraved, sampling="grid",
                               noise_model="correlated")
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    assert res.sign == (-1 if engraved else 1)
    s = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    assert s["iou"] >= threshold_oracle(scan.vertices, t)["iou"] - 0.01 and s["hidden_recall"] >= 0.95


def test_a_second_reading_at_the_shared_noise_keeps_the_first_ones_relief():
    """An 80k height-map coin whose relief is 72 % of the face (a 1.49 mm rim,
    ``bench_coins.py --seed 20 --sampling grid --noise-model correlated``).
    Read again at the noise measured, the local field climbed the relief:
    the region kept 0.30 of the first local reading's and held 31 % of the
    relief (IoU 0.729 -> 0.307 end to end).  The second reading must keep
    half of the first's (:data:`coarse.SHARED_NOISE_KEPT`): 91 % of the relief."""
    design = synthetic.CoinDesign(portrait_scale=1.19, portrait_height=0.13, portrait_rise=0.87, rim_width=1.49,
                                  rim_height=0.38, letter_height=0.08)
    scan = synthetic.make_coin(80_000, noise=0.03, seed=13, tilt_deg=3.0, bowl=-1.0, design=design, sampling="grid",
                               noise_model="correlated")
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == 1 and res.mask[scan.truth["label"] == 1].mean() > 0.8


def test_a_field_band_that_crept_to_its_cap_asks_the_local_means():
    """A 30k height-map coin in a 1.5 mm bowl (0.015 mm, tilted 3 degrees,
    bench_coins --seed 20 --sampling grid): the per-vertex field's band took
    in the bust's low parts round by round (inliers 0.60 -> 0.92 of the points,
    sigma 0.017 -> 0.029 mm against a noise of 0.019), the coarse region held
    22 % of the relief and IoU was 0.212; asked, the local pass reads it
    (0.961 of the relief, IoU 0.915 against the oracle's 0.910)."""
    design = synthetic.CoinDesign(portrait_scale=1.02, portrait_height=0.17, portrait_rise=0.51, rim_width=0.55,
                                  rim_height=0.4, letter_height=0.09)
    scan = synthetic.make_coin(30_000, noise=0.015, seed=64, tilt_deg=3.0, bowl=1.5, design=design, sampling="grid")
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    assert res.sign == 1 and res.coarse_report.averaging == "local"
    assert res.coarse[t["label"] == 1].mean() > 0.9
    assert segmentation_scores(res.label, t["label"] == 1, t["hidden"])["iou"] >= 0.9


@pytest.fixture(scope="module")
def coins():
    return {units: synthetic.make_coin(40_000, seed=1, units=units, tilt_deg=6.0, bowl=0.5)
            for units in ("mm", "pixel")}


@pytest.fixture(scope="module")
def coin_results(coins):
    return {units: extract_relief(scan.vertices, scan.faces) for units, scan in coins.items()}


@pytest.mark.parametrize("units", ["mm", "pixel"])
def test_a_coin_is_segmented_with_no_parameters(coins, coin_results, units):
    """A 25 mm coin, tilted 6 degrees and bowl-shaped (40k vertices): the field
    is found under a relief covering 52 % of the face, rim included.  Measured
    (seed 1): mm 0.926, pixels 0.924 (x, y in pixels and z in depth counts,
    measured on a working copy in one unit; it was 0.846 without); the old
    first background gave 0.07-0.32 at 100k.  The paper's background setting
    gave 0.946 / 0.945 at hidden-background recall 0.78 (0.98 now): its error
    under the relief (eps_I 0.006 mm against 0.002) let the boundary stage grow
    the relief into the legend's counters; at 100k both settings give 0.952."""
    scan, res = coins[units], coin_results[units]
    t = scan.truth
    assert res.sign == 1
    assert res.coarse[t["label"] == 1].mean() > 0.95  # the coarse region holds the relief (0.966 / 0.974)
    assert segmentation_scores(res.label, t["label"] == 1, t["hidden"])["iou"] >= 0.92
    assert res.depth.identity == (units == "mm")


def test_a_depth_map_works_on_a_copy_in_one_unit(coins, coin_results):
    """In pixels (30 a mm) and depth counts (1000 a mm) the relief is 33 x too
    high for a length; the working copy brings it to a coin's proportion (the
    factor is read off the relief, not the truth), and heights come back in
    counts: the millimetre coin's heights (same seed, same vertices) x 1000,
    to the few per cent the estimated factor leaves of the tilt."""
    res = coin_results["pixel"]
    assert 15 < res.depth.factor < 60
    np.testing.assert_allclose(res.depth.axis, UP, atol=1e-9)
    h_mm = coins["mm"].truth["height"]
    raised = res.label & (h_mm > 0.1)
    assert np.median(res.height[raised] / (1000.0 * h_mm[raised])) == pytest.approx(1.0, abs=0.05)


def test_a_depth_maps_steep_edges_are_longer_than_its_flat_ones(coins):
    """A 3D scan samples its surface about evenly in its own units; a depth
    map in pixels and counts stretches every edge that climbs.  The field's
    steep edges over its flat ones: under the one-unit bound on a cylinder in
    millimetres (its sides climb 50 degrees), well over it in pixels and
    counts, and unknown on a millimetre coin (tilted 6 degrees, in a 0.5 mm
    bowl: too few edges climb past 60 degrees to tell)."""
    cyl = synthetic.make_scan("cylinder", "lettering", 60_000, 0.08, 0, relief_height=3.0)
    assert steep_edge_ratio(cyl.vertices, cyl.faces, cyl.truth["label"] == 0, UP) < ONE_UNIT_EDGE_RATIO
    pixel = coins["pixel"]
    assert steep_edge_ratio(pixel.vertices, pixel.faces, pixel.truth["label"] == 0, UP) > 2 * ONE_UNIT_EDGE_RATIO
    mm = coins["mm"]
    assert np.isnan(steep_edge_ratio(mm.vertices, mm.faces, mm.truth["label"] == 0, UP))


def test_a_tall_relief_in_one_unit_is_not_read_as_a_depth_map():
    """3 mm lettering on the paper's cylinder reads 3 % of the scan's size, as a
    depth map in other units would; its field is sampled evenly in its own
    units and its field climbs 47 degrees, so the scan is its own working
    copy.  Flattened along z (before), the cylinder's sides tilted and the
    letters' foot points moved 0.75 mm sideways: IoU 0.754 at 100k, the
    letters' tops 0.14 mm too high; now 0.968 and 0.005 mm low.  The lengths
    a relief height sets (the SVM's strips, the step's reach) stay those of a
    flattened copy (:func:`~meshfilters.core.neighbours.relief_length`): the
    3 mm lettering on the plane, unflattened, 0.942 with strips and reach of
    3 mm and 0.974 with its flattened copy's."""
    scan = synthetic.make_scan("cylinder", "lettering", 60_000, 0.08, 0, relief_height=3.0)
    res = extract_relief(scan.vertices, scan.faces)
    t = scan.truth
    assert res.depth.identity
    assert segmentation_scores(res.label, t["label"] == 1, t["hidden"])["iou"] >= 0.93
    top = (t["label"] == 1) & (t["height"] > 1.5)
    assert abs(np.median(res.height[top] - t["height"][top])) < 0.03


@pytest.mark.parametrize("copy_reads, given_by_default, given_stands", [
    ("the other sign", False, True), ("the other sign", True, False),
    ("a region of half the size", True, True), ("the same region", False, False)])
def test_the_working_copy_gives_way_to_the_scan_as_given(coins, monkeypatch, copy_reads, given_by_default,
                                                         given_stands):
    """The copy of a depth map in one unit is there to measure its heights,
    not to read the relief afresh.  Where the scan as given told the sign
    from evidence, a copy read the other way gives way to it (a 150k pixel
    height-map coin at 0.03 mm: IoU 0.13 -> 0.97); where the sign as given
    came for want of evidence, the copy's reading stands.  A copy of the
    same sign whose region lost much of the given one gives way too (a 150k
    coin: 0.30 -> 0.94, its region's recall of the relief 0.32 as copied,
    1.00 as given).  The copy is scripted to read so here."""
    from dataclasses import replace

    from meshfilters.core import pipeline

    real = pipeline.coarse_segmentation
    passes = []

    def scripted(points, *args, **kw):
        res = real(points, *args, **kw)
        if kw.get("local_first") is None:  # the scan as given
            res = replace(res, sign_by_default=given_by_default)
        elif copy_reads == "the other sign":
            res = replace(res, sign=-res.sign)
        elif copy_reads == "a region of half the size":
            mask = res.mask.copy()
            mask[: mask.size // 2] = False
            res = replace(res, mask=mask)
        passes.append(res)
        return res

    monkeypatch.setattr(pipeline, "coarse_segmentation", scripted)
    scan = coins["pixel"]
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    given, copy = passes
    kept = given if given_stands else copy
    assert res.sign == kept.sign
    assert np.mean(res.mask == kept.mask) > 0.999  # (the copy's heights come back in the scan's units)
    if given_stands:
        np.testing.assert_array_equal(res.mask, given.mask)
        assert res.noise == given.noise  # in the scan's own units, as given


@pytest.mark.parametrize("units", ["mm", "pixel"])
def test_a_height_map_cut_past_the_face_onto_the_coins_side(units):
    """A height map cut 0.3 mm wide of the face takes in the coin's side,
    falling 1.5 mm (4.6 % of the vertices): neither field nor relief.  It
    used to be in every background fit (the fit bent down at the border) and
    in the relief's height the depth map's copy is scaled by (a coin in
    millimetres taken for a depth map 2.4 x exaggerated): the face's IoU
    0.26-0.63 at 30k (seeds 1, 2).  Now the points far beyond the field on
    the relief's other side join the coarse region, the area the fits
    ignore: 0.964-0.968."""
    from meshfilters.synthetic.coin_design import COIN_RADIUS

    scan = synthetic.make_coin(30_000, noise=0.01, seed=1, units=units, sampling="grid", tilt_deg=5.0, bowl=0.5,
                               side=(0.3, 1.5))
    t = scan.truth
    ppm = scan.meta["pixels_per_mm"] if units == "pixel" else 1.0
    face = np.hypot(*t["st"].T) <= COIN_RADIUS * ppm
    res = extract_relief(scan.vertices, scan.faces)
    assert res.coarse[~face].mean() > 0.99
    assert res.depth.identity == (units == "mm")
    assert segmentation_scores(res.label[face], (t["label"] == 1)[face], t["hidden"][face])["iou"] > 0.94


@pytest.mark.parametrize("factor", [3.0])
def test_depth_units_do_not_change_the_labels(coins, coin_results, factor):
    """Depth counts of another size (z alone scaled): the same labels, the
    heights scaled."""
    scan, base = coins["pixel"], coin_results["pixel"]
    res = extract_relief(scan.vertices * np.array([1.0, 1.0, factor]), scan.faces)
    np.testing.assert_array_equal(res.label, base.label)
    # to the rounding a refit amplifies (the working copy's z factor is estimated anew)
    np.testing.assert_allclose(res.height, base.height * factor, rtol=1e-5, atol=1e-5)


def test_a_depth_map_whose_relief_reads_four_percent_of_its_size(coins, coin_results):
    """z in counts 11 x coarser: the relief reads 4 % of the coin's size, just
    under the share a detection threshold once had, and the coin ran 3 x
    exaggerated (IoU 0.50 at 100k against 0.95 in finer counts; the
    benchmark's z sweep measures the whole run).  Every relief taller than
    1.5 % now gives about the same working copy: the factor follows z's
    units, and the coarse region, segmented again on that copy, is the
    finer counts' one but for its edge."""
    scan, base = coins["pixel"], coin_results["pixel"]
    N = vertex_normals(scan.vertices, scan.faces)
    coarse = segment_coarse(scan.vertices * np.array([1.0, 1.0, 1.0 / 11.0]), N.mean(axis=0), normals=N)
    depth = depth_scale(scan.vertices * np.array([1.0, 1.0, 1.0 / 11.0]), N.mean(axis=0), coarse.mask, coarse.sign, N)
    assert depth.factor == pytest.approx(base.depth.factor / 11.0, rel=0.1)
    assert np.mean(coarse.mask == base.coarse) > 0.97
    assert coarse.margin == pytest.approx(base.coarse_report.margin, rel=0.1)


def test_a_depth_map_tilted_in_its_own_units_is_a_graph_over_its_own_plane(coins):
    """In pixels and depth counts the tilt and bowl fold the coin over its
    least-squares plane; every vertex normal faces the z axis."""
    scan = coins["pixel"]
    N = vertex_normals(scan.vertices, scan.faces)
    ls = frame_all(scan.vertices, N.mean(axis=0))
    assert np.mean(N @ ls.normal > 0) < 0.99
    assert np.allclose(np.abs(graph_frame(scan.vertices, N.mean(axis=0), N).normal), UP)
    res = coarse_segmentation(scan.vertices, N.mean(axis=0), normals=N)
    assert res.mask[scan.truth["label"] == 1].mean() > 0.97


@pytest.mark.parametrize("seed", [0, 2, 3, 5])
def test_a_depth_map_whose_bowl_stands_its_least_squares_plane_on_its_side_is_a_graph_over_xy(seed):
    """An untilted 1.5 mm bowl in pixels and counts spreads z further than x
    and y: the least-squares plane is upright, across the z axis, and its
    normal's z component is a rounding error either way.  The z axis was
    oriented by that sign, so on these seeds it faced away from every normal
    and the coin was read from the side (a 50k coin at 0.005 mm: IoU 0.18)."""
    scan = synthetic.make_coin(20_000, seed=seed, units="pixel", tilt_deg=0.0, bowl=1.5)
    N = vertex_normals(scan.vertices, scan.faces)
    assert abs(frame_all(scan.vertices, N.mean(axis=0)).normal[2]) < 0.01
    assert np.allclose(graph_frame(scan.vertices, N.mean(axis=0), N).normal, UP)


def test_a_plaque_over_70_percent_of_the_scan_end_to_end():
    """Measured 0.998 / 0.985 at 100k; 40k here."""
    scan = synthetic.make_scan("plane", "plaque", 40_000, 0.08, 0, coverage=0.7)
    res = extract_relief(scan.vertices, scan.faces)
    s = segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])
    assert res.sign == 1 and s["iou"] >= 0.98 and s["hidden_recall"] >= 0.95


@pytest.mark.parametrize("engraved", [False, True])
def test_a_plaque_over_70_percent_of_the_cylinder_end_to_end(engraved):
    """Read on the cylinder's unrolled copy (one cubic span leaves 0.34 mm of
    the arc): 0.996 / 0.992 at 30k, where the stiff fields on the scan as it is
    read the ring as the relief, of the other sign (IoU 0.021 / 0.016)."""
    scan = synthetic.make_scan("cylinder", "plaque", 30_000, 0.08, 0, coverage=0.7, engraved=engraved)
    res = extract_relief(scan.vertices, scan.faces)
    s = segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])
    assert res.sign == (-1 if engraved else 1) and s["iou"] >= 0.98


def test_a_plaque_over_80_percent_of_the_plane_is_not_read_as_a_groove_round_the_border():
    """The ring of field round a raised plaque over 80 % of the scan was read
    as an engraved groove (IoU 0.017 at 30k, 0.028 at 100k): a groove along
    the border with no field beyond it is the field round a raised relief
    (``RING_REACH``)."""
    scan = synthetic.make_scan("plane", "plaque", 30_000, 0.08, 0, coverage=0.8)
    res = extract_relief(scan.vertices, scan.faces)
    s = segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])
    assert res.sign == 1 and s["iou"] >= 0.98 and s["hidden_recall"] >= 0.95


@pytest.mark.parametrize("shape", ["lettering", "figure"])
def test_an_engraving_cut_by_the_scans_edge_is_no_ring(shape):
    """Engraved reliefs that run off the scan's edge touch the border but reach
    0.65 of the way in: they stay engraved (``RING_REACH`` 0.25)."""
    from meshfilters.core import pipeline

    scan = synthetic.make_scan("plane", shape, 30_000, 0.08, 0, cut=(0.5, 1.0), engraved=True)
    N = vertex_normals(scan.vertices, scan.faces)
    res = segment_coarse(scan.vertices, N.mean(axis=0), normals=N)
    assert res.sign == -1 and not pipeline._rings_the_border(scan.vertices, N.mean(axis=0), N, res)


@pytest.mark.parametrize("shape, flank, engraved", [("lettering", "bevel", True), ("figure", "wall", False)])
def test_the_sign_on_the_cylinder_does_not_hang_on_the_flank(shape, flank, engraved):
    """On the R 50 cylinder one cubic span leaves both readings' inliers
    spread about 1.3 noise sigmas and 1-10 % apart: the sign is the majority
    field's, not a toss of which reading is a hair over the spread limit
    (before: engraved bevel lettering read raised, the raised wall figure
    engraved and segmented with IoU 0.015; both at 100k, which this needs)."""
    P = synthetic.make_scan("cylinder", shape, 100_000, 0.08, 0, flank=flank, engraved=engraved).vertices
    assert robust_background_height(P, graph_frame(P, UP, None))[3] == (-1 if engraved else 1)


def test_a_bas_relief_on_a_tray_leaves_the_rims_out_of_the_coarse_region():
    """The local means of pass 2 read no relief along the tray's curved border
    (before: 577 vertices of the rims, 45 mm from the figure, at 60k)."""
    from scipy.spatial import cKDTree

    scan = synthetic.make_scan("turned_up", "figure", 60_000, 0.08, 0, flank="bas_relief")
    truth = scan.truth["label"] == 1
    res = coarse_segmentation(scan.vertices, UP)
    far = cKDTree(scan.vertices[truth]).query(scan.vertices[res.mask & ~truth])[0] > 5.0
    assert res.averaging == "local" and not far.any() and res.mask[truth].mean() > 0.93


@pytest.fixture(scope="module")
def figure():
    scan = synthetic.make_scan("plane", "figure", 40_000, 0.08, 5)
    return scan, extract_relief(scan.vertices, scan.faces)


@pytest.mark.parametrize("factor", [0.01, 100.0])
def test_units_do_not_change_the_labels(figure, factor):
    """The same scan in other units: the same labels, the heights scaled."""
    scan, base = figure
    res = extract_relief(scan.vertices * factor, scan.faces)
    np.testing.assert_array_equal(res.label, base.label)
    np.testing.assert_allclose(res.height, base.height * factor, rtol=1e-6, atol=1e-9 * factor)
    assert res.depth.identity and base.depth.identity


def test_an_exact_plane_has_no_relief_and_no_crash():
    """No noise at all: the stiff field settles at once on the plane; the
    coarse segmentation finds nothing rather than failing."""
    g = np.linspace(0.0, 50.0, 120)
    x, y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    P = np.column_stack([x, y, 0.01 * x])
    assert not coarse_segmentation(P, UP).mask.any()


def test_the_working_copy_maps_points_normals_and_heights_back():
    """z / 25 along the axis: points and a surface's control points round-trip,
    a plane's normal maps to the working plane's normal, heights scale."""
    from meshfilters.core.depth import DepthScale

    d = DepthScale(25.0, UP, np.array([0.0, 0.0, 5.0]))
    P = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(d.from_working(d.to_working(P)), P, atol=1e-12)
    np.testing.assert_allclose(d.to_working(P)[:, :2], P[:, :2])
    n = np.array([[-0.3, 0.0, 1.0]]) / np.hypot(0.3, 1.0)          # the plane z = 0.3 x
    working = np.array([[-0.3 / 25.0, 0.0, 1.0]]) / np.hypot(0.3 / 25.0, 1.0)  # z = 0.012 x
    np.testing.assert_allclose(d.normals_to_working(n), working, atol=1e-12)
    np.testing.assert_allclose(d.heights(d.heights_to_working(P[:, 0])), P[:, 0])
    assert DepthScale().identity and DepthScale().to_working(P) is not None


def test_a_refit_loop_that_diverges_keeps_the_round_before():
    """A 50k height-map coin of ``bench_coins.py --seed 21 --sampling grid``
    (0.02 mm, tilted 7 degrees in a 0.5 mm bowl, its bust as high as its rim,
    the relief 67 % of the face): the coarse region misses the bust's low
    slopes, each refit fits them as background and the next round loses more
    relief (changed 5.9 % then 8.9 %; IoU 0.643, 0.591, 0.448 round by round,
    0.466 at the end).  The third round changes more labels than the second:
    the second's labels and background are kept (0.594 at the end)."""
    from meshfilters.synthetic.coin_design import CoinDesign

    design = CoinDesign(portrait_scale=1.19, portrait_height=0.12, portrait_rise=0.42, rim_width=1.04,
                        rim_height=0.33, letter_height=0.14)
    scan = synthetic.make_coin(50_000, noise=0.02, seed=39, units="pixel", tilt_deg=7.0, bowl=0.5, design=design,
                               sampling="grid")
    res = extract_relief(scan.vertices, scan.faces)
    ref = res.refinement
    assert ref.diverged and [r.round for r in ref.rounds] == [1, 2, 3] and ref.refitted
    assert ref.rounds[2].changed > ref.rounds[1].changed
    assert ref.label.sum() == ref.rounds[1].relief  # the second round's labels, not the third's
    assert segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])["iou"] > 0.55


@pytest.mark.parametrize("changed, before, diverges", [
    (0.089, 0.059, True), (0.006, 0.015, False), (0.02, 0.02, False),
    (0.00133, 0.00117, False)])  # a settled loop's boundary vertices moving to and fro (the 30k height map above)
def test_a_round_diverges_when_it_changes_more_labels_than_the_one_before(changed, before, diverges):
    from meshfilters.core.refine import _diverges

    assert _diverges(changed, before) is diverges
