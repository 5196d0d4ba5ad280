"""The automatic background setting (meshfilters.core.choice): held-out copies
of the ignore area and the choice they make, on surfaces with a known answer."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from meshfilters.core.background import PAPER_FIT, FitOptions, fit_background
from meshfilters.core.choice import (CANDIDATES, CHOICE_POINTS, FOOTPRINT_CELLS, NET_CANDIDATES, OVERLAP_SHARE,
                                     _occupied, choose_fit, held_out_masks)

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


def test_copies_have_the_ignore_areas_size_and_lie_apart_from_it_on_data():
    uv, _, _, ignore = _cylinder(gap=0.12)
    masks, apart = held_out_masks(uv[~ignore], uv[ignore])
    assert apart and len(masks) >= 2
    near = binary_dilation(_occupied(uv[ignore], grow=True))
    cells = np.clip((uv[~ignore] * FOOTPRINT_CELLS).astype(int), 0, FOOTPRINT_CELLS - 1)
    for held in masks:
        assert 0.8 < held.sum() / ignore.sum() < 1.6  # the footprint's points, grown by a cell
        assert near[cells[held, 0], cells[held, 1]].mean() <= 2 * OVERLAP_SHARE  # a gap of its own, not a wider one


def test_an_ignore_area_too_large_for_a_copy_falls_back_to_shifted_copies():
    uv, _, _, _ = _cylinder()
    ignore = np.all(np.abs(uv - 0.5) < 0.35, axis=1)
    masks, apart = held_out_masks(uv[~ignore], uv[ignore])
    assert not apart and masks
    assert all(m.sum() >= 0.25 * ignore.sum() for m in masks)


@pytest.mark.parametrize("gap", [0.12, 0.2])  # copies apart from the ignore area, and the fallback
def test_the_choice_continues_a_cylinder_the_thin_plate_flattens(gap):
    """Under a gap the thin plate bends as little as it can; a cylinder has to
    bend, and the third-derivative tension continues it.  The choice finds that
    from the data alone and its fit is closer to the truth under the gap."""
    uv, P, true, ignore = _cylinder(gap=gap)
    ch = choose_fit(P, uv, ~ignore, ignore)
    assert ch.tension == "third"
    assert ch.held_out_error < ch.paper_error
    assert ch.net in NET_CANDIDATES and (ch.tension, ch.gamma) in CANDIDATES
    assert len(ch.table) == len(NET_CANDIDATES) * len(CANDIDATES)

    def eps_I(options):
        surf, summary = fit_background(P, uv, ~ignore, options)
        return np.linalg.norm(surf.evaluate(uv[ignore]) - true[ignore], axis=1).mean(), summary

    auto, summary = eps_I(FitOptions())
    paper, _ = eps_I(PAPER_FIT)
    assert summary.choice.table == ch.table and summary.options.mode == "as_given"
    assert auto < 0.5 * paper


def test_the_choice_is_deterministic():
    uv, P, _, ignore = _cylinder(20_000)
    a, b = choose_fit(P, uv, ~ignore, ignore), choose_fit(P, uv, ~ignore, ignore)
    assert (a.tension, a.gamma, a.net, a.table) == (b.tension, b.gamma, b.net, b.table)


def test_nothing_to_hold_out_falls_back_to_the_papers_setting():
    uv, P, _, _ = _cylinder(20_000)
    ignore = uv[:, 0] > 0.02  # all but a sliver of background
    assert choose_fit(P, uv, ~ignore, ignore) is None
    _, summary = fit_background(P, uv, ~ignore, FitOptions())
    assert summary.choice is None and summary.options == replace(PAPER_FIT, adapt_net=True)


def test_shifted_copies_are_judged_at_the_density_they_are_counted_at():
    """Above CHOICE_POINTS fitted points the choice runs on a subset; a large
    ignore area's shifted copies must still hide enough of it (they were
    counted against the full density and never qualified above ~120k points)."""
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


def test_the_choice_bridges_a_trays_flat_floor_between_its_turned_up_edges():
    """A figure on a tray's flat floor, the background rising 6 mm within 15 mm
    of every edge: the copies of the ignore area reach onto those edges, and
    there the thin plate at 1e-4 predicted best of the old candidates, though
    under the real gap it bent the floor (eps_I 0.019 mm against the paper's
    0.017).  The third derivative at 1e-6 bridges the floor itself."""
    from meshfilters import synthetic
    from meshfilters.core.neighbours import near_mask
    from meshfilters.core.parametrisation import parametrise_patch
    from meshfilters.core.topology import vertex_normals
    from meshfilters.evaluate import background_scores

    scan = synthetic.make_scan("turned_up", "figure", 60_000, 0.08, 1)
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
