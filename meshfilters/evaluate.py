"""Accuracy against ground truth (pure arrays; the synthetic scans' truth).

``iou``            IoU of the relief labels with the true relief (all vertices)
``hidden_recall``  fraction of hidden background (internal holes, pockets behind
                   narrow mouths) labelled background
``eps_I``          mean distance from the true background points inside the
                   ignore area (the coarse region, within the patch) to the fitted background
``eps_B``          the same over the fitting region (patch minus ignore area)
``height_mae``     mean |h - h_true| over true relief vertices in the patch, where
                   h_true is the true height of the *measured* vertex,
                   (vertex - true foot point) . true normal (the noiseless truth
                   'height' differs from it by the scanner noise itself)
``threshold_oracle`` the best segmentation a single threshold on h_true gives: what
                   a per-vertex classifier that knew the background could reach
"""
from __future__ import annotations

import numpy as np

from .core.bspline import BSplineSurface, foot_points


def working_truth(truth: dict, unrolled) -> dict:
    """``truth`` with its background points on the working copy the background
    was fitted on: unrolled when the scan wraps round an axis (``unrolled``,
    an :class:`~meshfilters.core.unroll.Unrolled`; None: as it is)."""
    if unrolled is None:
        return truth
    return dict(truth, background_point=unrolled.to_working(truth["background_point"]))


def segmentation_scores(pred: np.ndarray, truth_label: np.ndarray, hidden: np.ndarray) -> dict:
    """pred, truth_label, hidden : (n,) -> {'iou', 'hidden_recall', 'false_pos', 'false_neg'}."""
    p = np.asarray(pred, dtype=bool)
    t = np.asarray(truth_label, dtype=bool)
    hid = np.asarray(hidden, dtype=bool)
    union = (p | t).sum()
    return {"iou": float((p & t).sum() / union) if union else 1.0,
            "hidden_recall": float((~p[hid]).mean()) if hid.any() else 1.0,
            "false_pos": int((p & ~t).sum()), "false_neg": int((t & ~p).sum())}


#: Thresholds the oracle tries: quantiles of the heights over the exact background, fine enough that
#: the next one moves IoU by well under 0.001 on the benchmarks' 30k-150k vertices.  From 0.2 up for
#: a relief on up to ~80 % of the scan, and below it, coarser, for a plaque on a thin ring (89 % relief
#: at coverage 0.9, whose best threshold the grid from 0.2 missed: 0.895).
ORACLE_QUANTILES = np.concatenate([np.linspace(0.005, 0.2, 80, endpoint=False), np.linspace(0.2, 0.995, 400)])


def true_heights(vertices: np.ndarray, truth: dict) -> np.ndarray:
    """(n,) signed height of each measured vertex over its true background point."""
    V = np.asarray(vertices, dtype=np.float64)
    return np.einsum("ij,ij->i", V - truth["background_point"], truth["background_normal"])


def threshold_oracle(vertices: np.ndarray, truth: dict) -> dict:
    """The scores of the best single threshold on the heights over the exact background.

    The heights are turned so that the relief's median is up (an engraving
    reads as raised), then each of ORACLE_QUANTILES is tried; returns
    :func:`segmentation_scores` of the threshold with the highest IoU.
    """
    label = np.asarray(truth["label"]) == 1
    h = true_heights(vertices, truth)
    if label.any() and np.median(h[label]) < 0:
        h = -h
    best = {"iou": -1.0}
    for thr in np.quantile(h, ORACLE_QUANTILES):
        s = segmentation_scores(h > thr, label, truth["hidden"])
        if s["iou"] > best["iou"]:
            best = s
    return best


def background_scores(surface: BSplineSurface, uv: np.ndarray, truth: dict, ignore: np.ndarray,
                      patch: np.ndarray) -> dict:
    """eps_I / eps_B of ``surface`` against the true background points.

    uv : (n, 2) start parameters, ignore / patch : (n,) bool.
    """
    B = np.asarray(truth["background_point"], dtype=np.float64)
    fp = foot_points(surface, B, uv)
    ign = ignore & patch
    fit = patch & ~ignore
    return {"eps_I": float(fp.distance[ign].mean()) if ign.any() else float("nan"),
            "eps_B": float(fp.distance[fit].mean()) if fit.any() else float("nan")}


def height_scores(h: np.ndarray, vertices: np.ndarray, truth: dict, patch: np.ndarray) -> dict:
    true_h = true_heights(vertices, truth)
    rel = (np.asarray(truth["label"]) == 1) & patch
    return {"height_mae": float(np.abs(h[rel] - true_h[rel]).mean()) if rel.any() else float("nan")}
