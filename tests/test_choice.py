"""The automatic background setting (meshfilters.core.choice): held-out copies
of the ignore area and the choice they make, on surfaces with a known answer."""
from dataclasses import replace

import numpy as np
import pytest

from meshfilters.core.background import PAPER_FIT, FitOptions, fit_background
from meshfilters.core.choice import (CANDIDATES, CHOICE_POINTS, FINER_NET_SETTINGS, FOOTPRINT_CELLS, INNER_SHARE,
                                     MIN_HELD_OUT, NET_CANDIDATES, choose_fit, held_out_masks)

RADIUS, HALF_ANGLE, LENGTH = 50.0, np.radians(45.0), 80.0


def _cylinder(n=40_000, noise=0.08, seed=0, gap=0.2):
    """A noisy 90 degree strip of a R 50 cylinder over (u, v) in [0, 1]^2 (u round
    the axis, v along it; the exact arc-length parametrisation) and the true
    points; the ignore area is a central disc of radius ``gap``."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0.0, 1.0, (n, 2))
    a = (2.0 * uv[:, 0] - 1.0) * HALF_ANGLE
    true = np.column_stack([RADIUS * np.sin(a), LENGTH * uv[:, 1], RADIUS * np.cos(a)])
    normal = np.column_stack([np.sin(a), np.zeros(n), np.cos(a)])
    points = true + rng.normal(0.0, noise, n)[:, None] * normal
    ignore = np.hypot(uv[:, 0] - 0.5, uv[:, 1] - 0.5) < gap
    return uv, points, true, ignore


@pytest.mark.parametrize("gap", [0.12, 0.2])
def test_copies_hide_the_background_beside_the_ignore_area(gap):
    """Each copy is the footprint moved by half its extent, one to each side:
    it hides fitted points right beside the real gap and none farther than
    that move."""
    uv, _, _, ignore = _cylinder(gap=gap)
    masks = held_out_masks(uv[~ignore], uv[ignore])
    assert len(masks) == 4
    dist = np.hypot(uv[~ignore, 0] - 0.5, uv[~ignore, 1] - 0.5)
    cell = 1.0 / FOOTPRINT_CELLS
    for held in masks:
        assert dist[held].min() < gap + 2 * cell and dist[held].max() < 2 * gap + 4 * cell
    centres = np.array([uv[~ignore][h].mean(axis=0) - 0.5 for h in masks])
    assert (np.abs(centres).max(axis=1) > 0.5 * gap).all() and np.ptp(centres, axis=0).min() > gap  # four sides


def test_copies_pushed_off_the_patch_are_dropped():
    """An ignore area on the patch's border: a copy moved off the data hides
    too few points to judge bridging by and is not used."""
    uv, _, _, _ = _cylinder()
    ignore = np.hypot(uv[:, 0], uv[:, 1] - 0.5) < 0.2  # a half disc on the u = 0 border
    masks = held_out_masks(uv[~ignore], uv[ignore])
    assert len(masks) == 3  # -u is off the patch; +u, +v and -v lie on it
    centres = np.array([uv[~ignore][h].mean(axis=0) for h in masks])
    assert (centres[:, 0] > 0.05).all() and np.sort(np.abs(centres[:, 1] - 0.5))[-2] > 0.15


@pytest.mark.parametrize("gap", [0.12, 0.2])
def test_the_choice_continues_a_cylinder_the_thin_plate_flattens(gap):
    """Under a gap the thin plate bends as little as it can; a cylinder has to
    bend, and the third-derivative tension continues it.  The choice finds that
    from the data alone and its fit is closer to the truth under the gap."""
    uv, P, true, ignore = _cylinder(gap=gap)
    ch = choose_fit(P, uv, ~ignore, ignore)
    assert ch.tension == "third"
    assert ch.held_out_error < ch.paper_error
    assert ch.net in NET_CANDIDATES and (ch.tension, ch.gamma) in CANDIDATES
    assert len(ch.table) == len(CANDIDATES) + (len(NET_CANDIDATES) - 1) * FINER_NET_SETTINGS

    def eps_I(options):
        surf, summary = fit_background(P, uv, ~ignore, options)
        return np.linalg.norm(surf.evaluate(uv[ignore]) - true[ignore], axis=1).mean(), summary

    auto, summary = eps_I(FitOptions())
    paper, _ = eps_I(PAPER_FIT)
    assert summary.choice.table == ch.table and summary.options.mode == "as_given"
    assert auto < 0.5 * paper


@pytest.mark.parametrize("gap", [0.12, 0.2])
def test_the_finer_nets_trying_the_coarsest_nets_best_settings_choose_as_trying_all(gap, monkeypatch):
    """The pruned search (:data:`FINER_NET_SETTINGS`) keeps what every candidate
    on every net would, with the same errors for what both tried."""
    from meshfilters.core import choice

    uv, P, _, ignore = _cylinder(gap=gap)
    pruned = choose_fit(P, uv, ~ignore, ignore)
    monkeypatch.setattr(choice, "FINER_NET_SETTINGS", len(CANDIDATES))
    full = choose_fit(P, uv, ~ignore, ignore)
    assert len(full.table) == len(NET_CANDIDATES) * len(CANDIDATES)
    kept = (pruned.tension, pruned.gamma, pruned.net, pruned.held_out_error)
    assert kept == (full.tension, full.gamma, full.net, full.held_out_error)
    assert set(pruned.table) <= set(full.table)


def test_the_choice_is_deterministic():
    uv, P, _, ignore = _cylinder(20_000)
    a, b = choose_fit(P, uv, ~ignore, ignore), choose_fit(P, uv, ~ignore, ignore)
    assert (a.tension, a.gamma, a.net, a.table) == (b.tension, b.gamma, b.net, b.table)


def test_the_choice_is_the_same_on_one_thread_and_on_four(monkeypatch):
    """The copies and nets are judged on threads; their errors are summed in order."""
    from meshfilters.core import threads

    uv, P, _, ignore = _cylinder(20_000)
    with threads.batch_scan():  # one thread
        one = choose_fit(P, uv, ~ignore, ignore)
    monkeypatch.setattr(threads, "_cores", lambda: 4)
    four = choose_fit(P, uv, ~ignore, ignore)
    assert one.held_out == 4 and (one.tension, one.gamma, one.net, one.table) == (four.tension, four.gamma, four.net, four.table)


def test_a_finer_net_that_predicts_as_well_is_kept_and_one_that_does_not_is_not():
    """Ties are judged point by point on the same hidden points: an excess of
    a third of a standard error ties, one of three standard errors does not."""
    from meshfilters.core.choice import TIE_SE, _ties

    rng = np.random.default_rng(0)
    best = [np.abs(rng.normal(0.0, 0.08, (5000, 1))) for _ in range(4)]
    spread = [rng.normal(0.0, 0.01, (5000, 1)) for _ in range(4)]
    se = np.sqrt(sum(float(x.var()) / x.size for x in spread)) / 4
    for excess, tied in ((TIE_SE * se / 3, True), (3 * TIE_SE * se, False)):
        other = [b + (x - x.mean()) + excess for b, x in zip(best, spread)]
        assert _ties(other, 0, best, 0) is tied


def _bowl(n=40_000, noise=0.01, seed=0, data=0.48, gap=0.38, depth=1.5, size=25.0):
    """A coin's face: data on a disc of radius ``data`` in the (u, v) square
    (25 mm across), the field a bowl ``depth (r / data)^2`` deep, and an
    ignore area covering the disc but for a ring (radius ``gap`` to ``data``)."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0.0, 1.0, (3 * n, 2))
    r = np.hypot(uv[:, 0] - 0.5, uv[:, 1] - 0.5)
    uv, r = uv[r < data][:n], r[r < data][:n]
    true = np.column_stack([size * uv, depth * (r / data) ** 2])
    points = true + rng.normal(0.0, noise, uv.shape[0])[:, None] * [0.0, 0.0, 1.0]
    return uv, points, true, r < gap


def test_a_ring_of_background_is_judged_on_its_inner_points():
    """No moved copy of an ignore area covering most of a coin lies on
    enough of its ring of field; the ring's inner quarter is held out instead,
    and what predicts it (the third derivative, which continues the bowl)
    bridges the real gap ten times closer than the paper's thin plate."""
    uv, P, true, ignore = _bowl()
    masks = held_out_masks(uv[~ignore], uv[ignore])
    assert len(masks) == 1
    r = np.hypot(uv[~ignore, 0] - 0.5, uv[~ignore, 1] - 0.5)
    assert masks[0].mean() == pytest.approx(INNER_SHARE, abs=0.01) and r[masks[0]].max() < np.quantile(r, 0.3)
    ch = choose_fit(P, uv, ~ignore, ignore)
    assert ch is not None and ch.held_out == 1 and ch.tension == "third"

    def eps_I(options):
        surf, summary = fit_background(P, uv, ~ignore, options)
        return np.abs(surf.evaluate(uv[ignore])[:, 2] - true[ignore, 2]).mean(), summary

    auto, summary = eps_I(FitOptions())
    paper, _ = eps_I(PAPER_FIT)
    assert summary.choice.table == ch.table
    assert auto < 0.2 * paper


def test_nothing_to_hold_out_falls_back_to_the_papers_setting():
    uv, P, _, _ = _cylinder(20_000)
    ignore = uv[:, 0] > 0.02  # all but a sliver of background
    assert held_out_masks(uv[~ignore], uv[ignore]) == []
    assert choose_fit(P, uv, ~ignore, ignore) is None
    _, summary = fit_background(P, uv, ~ignore, FitOptions())
    assert summary.choice is None and summary.options == replace(PAPER_FIT, adapt_net=True)


def test_a_gap_of_a_few_points_is_not_judged_by_a_quarter_of_the_patch():
    """An ignore area of a few dozen points: its copies hide too few to judge
    by, and so does the inner field, sized to the gap; the paper's setting is
    used (a quarter of the patch held out round it chose the stiffest
    candidate and fitted a wavy field eight times worse, a review)."""
    uv, P, _, _ = _cylinder(40_000)
    ignore = np.hypot(uv[:, 0] - 0.5, uv[:, 1] - 0.5) < 0.012
    assert 0 < ignore.sum() < MIN_HELD_OUT
    assert held_out_masks(uv[~ignore], uv[ignore]) == []
    assert choose_fit(P, uv, ~ignore, ignore) is None


def test_copies_are_judged_at_the_density_they_are_counted_at():
    """Above CHOICE_POINTS fitted points the choice runs on a subset; a large
    ignore area's copies must still hide enough of it (they were counted
    against the full density and never qualified above ~120k points)."""
    uv, P, _, _ = _cylinder(250_000)
    ignore = np.all(np.abs(uv - 0.5) < 0.35, axis=1)
    assert (~ignore).sum() > 2 * CHOICE_POINTS
    ch = choose_fit(P, uv, ~ignore, ignore)
    assert ch is not None and ch.held_out == 4 and ch.points == CHOICE_POINTS


@pytest.mark.parametrize("options, expected", [(FitOptions(mode="paper"), PAPER_FIT),
                                               (FitOptions(12, 12, 1e-2, "third", False, "as_given"),
                                                FitOptions(12, 12, 1e-2, "third", False, "as_given"))])
def test_paper_and_as_given_modes_fit_what_they_say(options, expected):
    uv, P, _, ignore = _cylinder(20_000)
    _, summary = fit_background(P, uv, ~ignore, options)
    assert summary.choice is None and summary.options == expected


def test_values_the_automatic_mode_would_ignore_are_refused():
    """gamma, a net or a tension given without mode='as_given' would be
    silently replaced by the choice; they are refused, naming what to do."""
    from meshfilters.errors import ParameterError

    with pytest.raises(ParameterError, match=r"^gamma=0.0001 would be ignored in mode 'automatic'.*mode='as_given'"):
        FitOptions(gamma=1e-4)
    with pytest.raises(ParameterError, match=r"n_u=24, tension='third' would be ignored in mode 'paper'"):
        FitOptions(24, tension="third", mode="paper")
    assert FitOptions(24, 24, 1e-4, "third", mode="as_given").gamma == 1e-4


@pytest.mark.parametrize("relief, seed", [("figure", 1), ("lettering", 0)])
def test_the_choice_bridges_a_trays_flat_floor_between_its_turned_up_edges(relief, seed):
    """A relief on a tray's flat floor, the background rising 6 mm within 15 mm
    of every edge.  The third derivative at 1e-6 bridges the floor; the thin
    plate at 1e-4 bends it (the figure: eps_I 0.019 mm against the paper's
    0.017).  Copies of a lettering band laid apart from it, where there was
    room, lay on the turned-up edges and chose the thin plate (eps_I 0.0114
    against 0.0072 mm); copies beside the band lie on the floor."""
    from meshfilters import synthetic
    from meshfilters.core.neighbours import near_mask
    from meshfilters.core.parametrisation import parametrise_patch
    from meshfilters.core.topology import vertex_normals
    from meshfilters.evaluate import background_scores

    scan = synthetic.make_scan("turned_up", relief, 60_000, 0.08, seed)
    V, truth = scan.vertices, scan.truth
    ignore = near_mask(V, truth["label"] == 1, 1.0)  # the true relief grown by 1 mm, as relief_from_quality
    _, par = parametrise_patch(V, vertex_normals(V, scan.faces).mean(axis=0), ignore)
    eps_I = {}
    for name, options in (("auto", FitOptions()), ("paper", PAPER_FIT)):
        surf, summary = fit_background(V, par.uv, par.patch & ~ignore, options)
        eps_I[name] = background_scores(surf, par.uv, truth, ignore, par.patch)["eps_I"]
        if name == "auto":
            assert (summary.options.tension, summary.options.gamma) == ("third", 1e-6)
    assert eps_I["auto"] <= 0.5 * eps_I["paper"]


def test_a_trays_lettering_keeps_the_finer_net_its_copies_cannot_tell_apart():
    """The tray's lettering at 100k vertices, seed 1: third 1e-6 on 16 x 16 beat
    32 x 32 by 0.3 standard errors of the held-out points (eps_I 0.0086
    against 0.0061 mm); the finer net is kept (:data:`TIE_SE`)."""
    from meshfilters import synthetic
    from meshfilters.core.neighbours import near_mask
    from meshfilters.core.parametrisation import parametrise_patch
    from meshfilters.core.topology import vertex_normals
    from meshfilters.evaluate import background_scores

    scan = synthetic.make_scan("turned_up", "lettering", 100_000, 0.08, 1)
    V, truth = scan.vertices, scan.truth
    ignore = near_mask(V, truth["label"] == 1, 1.0)
    _, par = parametrise_patch(V, vertex_normals(V, scan.faces).mean(axis=0), ignore)
    surf, summary = fit_background(V, par.uv, par.patch & ~ignore, FitOptions())
    o, table = summary.options, {row[:3]: row[3] for row in summary.choice.table}
    assert (o.tension, o.gamma, o.n_u) == ("third", 1e-6, 32)
    assert table[("third", 1e-6, 16)] < table[("third", 1e-6, 32)]  # not the lowest error: a tie
    assert background_scores(surf, par.uv, truth, ignore, par.patch)["eps_I"] <= 0.007
