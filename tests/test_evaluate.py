"""Unit tests of ``meshfilters.evaluate``: segmentation scores computed by hand,
background / height scores against an exactly known B-spline plane and points
at known offsets from it."""
from __future__ import annotations

import numpy as np
import pytest

from meshfilters.core.bspline import BSplineSurface, open_uniform_knots
from meshfilters.evaluate import background_scores, height_scores, segmentation_scores, threshold_oracle


# ------------------------------------------------------------------ segmentation_scores
def test_segmentation_scores_by_hand():
    #            0  1  2  3  4  5  6  7
    pred = np.array([1, 1, 0, 0, 1, 0, 1, 0], bool)
    truth = np.array([1, 0, 0, 1, 1, 0, 1, 0], bool)
    hidden = np.array([0, 1, 1, 0, 0, 1, 0, 0], bool)  # hidden background: 1 (labelled relief), 2, 5
    s = segmentation_scores(pred, truth, hidden)
    # intersection {0, 4, 6} = 3, union {0, 1, 3, 4, 6} = 5
    assert s["iou"] == pytest.approx(0.6)
    assert s["hidden_recall"] == pytest.approx(2.0 / 3.0)
    assert s["false_pos"] == 1 and s["false_neg"] == 1  # vertex 1 / vertex 3
    assert type(s["false_pos"]) is int and type(s["iou"]) is float


def test_segmentation_scores_perfect_and_empty():
    t = np.array([0, 1, 1, 0], bool)
    s = segmentation_scores(t, t, np.zeros(4, bool))
    assert s == {"iou": 1.0, "hidden_recall": 1.0, "false_pos": 0, "false_neg": 0}
    # nothing predicted, nothing true: the empty union counts as a perfect match
    z = np.zeros(4, bool)
    assert segmentation_scores(z, z, z)["iou"] == 1.0
    # all wrong
    s = segmentation_scores(~t, t, ~t)
    assert s["iou"] == 0.0 and s["hidden_recall"] == 0.0 and s["false_pos"] == 2 and s["false_neg"] == 2


# ------------------------------------------------------------------ the plane
SIZE = (10.0, 20.0)
ORIGIN = np.array([1.0, -2.0, 0.5])
E1 = np.array([2.0, 0.0, 1.0]) / np.sqrt(5.0)  # tilted orthonormal axes
E2 = np.array([0.0, 1.0, 0.0])
NORMAL = np.cross(E1, E2)


def plane_surface(n_u: int = 6, n_v: int = 7) -> BSplineSurface:
    """S(u, v) = ORIGIN + 10 u E1 + 20 v E2 exactly: control points at the
    Greville abscissae of the open uniform knots (linear precision)."""
    def greville(n):
        k = open_uniform_knots(n, 3)
        return np.array([k[j + 1:j + 4].mean() for j in range(n)])

    gu, gv = np.meshgrid(greville(n_u), greville(n_v), indexing="ij")
    ctrl = ORIGIN + (SIZE[0] * gu)[..., None] * E1 + (SIZE[1] * gv)[..., None] * E2
    return BSplineSurface(ctrl)


def on_plane(uv: np.ndarray) -> np.ndarray:
    return ORIGIN + SIZE[0] * uv[:, :1] * E1 + SIZE[1] * uv[:, 1:] * E2


def test_plane_surface_is_the_plane():
    """The test surface itself (so the expected scores below are exact)."""
    surf = plane_surface()
    uv = np.random.default_rng(0).uniform(size=(50, 2))
    np.testing.assert_allclose(surf.evaluate(uv), on_plane(uv), atol=1e-12)
    np.testing.assert_allclose(surf.normals(uv), np.tile(NORMAL, (50, 1)), atol=1e-12)


def test_background_scores_are_mean_distances_over_ignore_and_fit():
    rng = np.random.default_rng(1)
    m = 400
    uv = rng.uniform(0.05, 0.95, (m, 2))
    ignore = np.arange(m) % 4 == 0
    patch = np.arange(m) % 10 != 3
    off = np.where(ignore, 0.3 * np.where(np.arange(m) % 8 == 0, 1.0, -1.0),  # |d| = 0.3 in the ignore area
                   0.02 * (np.arange(m) % 5 - 2))  # |d| in {0, .02, .04}
    off[~patch] = 50.0  # outside the patch: not counted
    truth = {"background_point": on_plane(uv) + off[:, None] * NORMAL}
    uv0 = np.clip(uv + rng.normal(0.0, 0.02, uv.shape), 0, 1)  # start off the foot points
    s = background_scores(plane_surface(), uv0, truth, ignore, patch)
    fit = patch & ~ignore
    assert s["eps_I"] == pytest.approx(0.3, abs=1e-9)
    assert s["eps_B"] == pytest.approx(np.abs(off[fit]).mean(), abs=1e-9)
    assert 0.015 < s["eps_B"] < 0.03


def test_background_scores_nan_without_points():
    uv = np.full((3, 2), 0.5)
    truth = {"background_point": on_plane(uv)}
    none = np.zeros(3, bool)
    s = background_scores(plane_surface(), uv, truth, none, np.ones(3, bool))
    assert np.isnan(s["eps_I"]) and s["eps_B"] == pytest.approx(0.0, abs=1e-12)
    s = background_scores(plane_surface(), uv, truth, np.ones(3, bool), np.ones(3, bool))
    assert s["eps_I"] == pytest.approx(0.0, abs=1e-12) and np.isnan(s["eps_B"])


def test_height_scores_mean_abs_error_over_relief_in_the_patch():
    """Vertices at height t over their true foot point (plus any shift along the
    plane, which does not change the height); an estimate t + e scores mean |e|
    over true relief vertices of the patch."""
    rng = np.random.default_rng(2)
    m = 300
    uv = rng.uniform(0.1, 0.9, (m, 2))
    surf = plane_surface()
    B = surf.evaluate(uv)
    t = rng.uniform(-1.0, 2.0, m)
    shift = rng.normal(0.0, 0.5, (m, 2))
    V = B + t[:, None] * surf.normals(uv) + shift[:, :1] * E1 + shift[:, 1:] * E2
    label = (np.arange(m) % 3 == 0).astype(np.int64)
    patch = np.arange(m) % 7 != 0
    e = np.where(np.arange(m) % 2 == 0, 0.1, -0.25)
    h = t + e
    h[label == 0] += 100.0  # background vertices do not count
    h[~patch] -= 100.0  # nor vertices outside the patch
    truth = {"background_point": B, "background_normal": surf.normals(uv), "label": label}
    got = height_scores(h, V, truth, patch)["height_mae"]
    rel = (label == 1) & patch
    assert got == pytest.approx(np.abs(e[rel]).mean(), abs=1e-9)
    assert 0.1 < got < 0.25
    # no relief in the patch
    assert np.isnan(height_scores(h, V, truth, np.zeros(m, bool))["height_mae"])


# ------------------------------------------------------------------ threshold_oracle
def oracle_truth(h: np.ndarray, label: np.ndarray) -> tuple[np.ndarray, dict]:
    """Vertices at heights h over the plane z = 0 (normal +z), with their truth."""
    n = len(h)
    V = np.column_stack([np.arange(n, dtype=float), np.zeros(n), h])
    bp = V * [1.0, 1.0, 0.0]
    truth = {"label": label.astype(np.int8), "hidden": np.zeros(n, bool), "background_point": bp,
             "background_normal": np.tile([0.0, 0.0, 1.0], (n, 1))}
    return V, truth


def test_threshold_oracle_separates_what_one_threshold_can():
    rng = np.random.default_rng(0)
    h = np.concatenate([rng.uniform(-0.1, 0.1, 600), rng.uniform(0.3, 1.0, 400)])
    label = np.arange(1000) >= 600
    V, truth = oracle_truth(h, label)
    assert threshold_oracle(V, truth)["iou"] == 1.0
    # an engraving: the same heights turned down are as separable
    V, truth = oracle_truth(-h, label)
    assert threshold_oracle(V, truth)["iou"] == 1.0


def test_threshold_oracle_reaches_a_relief_over_most_of_the_scan():
    """A plaque on a thin ring: 90 % of the vertices relief, the best threshold
    at the 0.1 quantile of the heights (below the grid from 0.2, which gave 0.9)."""
    rng = np.random.default_rng(1)
    h = np.concatenate([rng.uniform(-0.1, 0.1, 100), rng.uniform(0.3, 1.0, 900)])
    V, truth = oracle_truth(h, np.arange(1000) >= 100)
    assert threshold_oracle(V, truth)["iou"] == 1.0


def test_threshold_oracle_is_the_best_threshold_not_a_perfect_one():
    # relief at heights 1, 2, 3, 4 and background at 0, 0.5, 1.5, 2.5: above 0.5 keeps four
    # relief and two background (IoU 4/6), above 1.5 three and one (3/5), above 2.5 two (2/4)
    h = np.array([1.0, 2.0, 3.0, 4.0, 0.5, 1.5, 2.5, 0.0])
    label = np.arange(8) < 4
    V, truth = oracle_truth(np.repeat(h, 50), np.repeat(label, 50))
    assert threshold_oracle(V, truth)["iou"] == pytest.approx(4.0 / 6.0)
