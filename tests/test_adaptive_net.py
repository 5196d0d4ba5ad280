"""The background's control net refined where the fit misses its own data
(meshfilters.core.background: misfit, adapt_net)."""
from __future__ import annotations

import numpy as np
import pytest

from meshfilters import synthetic
from meshfilters.core import FitOptions, extract_relief
from meshfilters.core.background import MISFIT_SHARE, fit_background, misfit, shared_fitter
from meshfilters.evaluate import segmentation_scores

NOISE = 0.02


def _wavy(cycles, n=140, seed=0):
    """A 60 x 60 sheet z = 0.5 sin(2 pi cycles x / 60) with noise NOISE:
    (points (m, 3), uv (m, 2))."""
    rng = np.random.default_rng(seed)
    g = np.linspace(0.0, 1.0, n)
    u, v = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    z = 0.5 * np.sin(2 * np.pi * cycles * u) + NOISE * rng.standard_normal(u.size)
    return np.column_stack([60.0 * u, 60.0 * v, z]), np.column_stack([u, v])


def test_noise_alone_is_no_misfit():
    """A net that follows the sheet leaves residuals that average away (~0.25)."""
    P, uv = _wavy(1)
    surf, _ = shared_fitter(16, 16).fit(uv, P, 1e-3)
    assert misfit(surf, P, uv) < MISFIT_SHARE


def test_a_net_too_stiff_for_its_field_misfits():
    """Four waves under a 4 x 4 net: the residual is the missed shape."""
    P, uv = _wavy(4)
    surf, _ = shared_fitter(4, 4).fit(uv, P, 1e-3)
    assert misfit(surf, P, uv) > 0.8


@pytest.mark.parametrize("adapt", [True, False])
def test_fit_background_refines_the_net_only_where_it_misses(adapt):
    """Three waves need more than 6 x 6 control points: the adapted fit moves
    to 9 x 9 or 12 x 12 and fits to the noise; without adapt_net it stays."""
    P, uv = _wavy(3)
    surf, summary = fit_background(P, uv, np.ones(len(P), bool), FitOptions(6, 6, 1e-6, adapt_net=adapt, mode="as_given"))
    if adapt:
        assert surf.shape in ((9, 9), (12, 12)) and summary.eps_B < 1.5 * 0.8 * NOISE
    else:
        assert surf.shape == (6, 6) and summary.eps_B > 3 * NOISE
    calm, _ = fit_background(*_wavy(1), np.ones(len(P), bool), FitOptions(16, 16, adapt_net=adapt, mode="as_given"))
    assert calm.shape == (16, 16)


def test_a_tray_whose_edges_a_16_net_cannot_follow():
    """The bas-relief figure on the turned-up tray (60k vertices) with a given
    coarse region that also takes a 2 mm strip along the scan's border (a
    selection that caught the rims): the patch reaches the rims, where the
    paper's 16 x 16 net misses the background (eps_I 0.055 mm under the
    relief); the refined 32 x 32 net gives 0.029 mm.  (The automatic coarse
    region leaves the rims out, and 16 x 16 suffices there.)"""
    scan = synthetic.make_scan("turned_up", "figure", 60_000, 0.08, 0, flank="bas_relief")
    t = scan.truth
    truth = t["label"] == 1
    P = scan.vertices
    exact = np.einsum("ij,ij->i", P - t["background_point"], t["background_normal"])
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    border = np.minimum(P[:, :2] - lo, hi - P[:, :2]).min(axis=1) < 2.0
    res = extract_relief(P, scan.faces, coarse=t["outer"] | border)
    assert res.surface.shape[0] > 16
    assert segmentation_scores(res.label, truth, t["hidden"])["hidden_recall"] >= 0.95
    assert np.mean(np.abs(res.height - exact)[truth]) < 0.04
