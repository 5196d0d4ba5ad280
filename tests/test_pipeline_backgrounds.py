"""The relief script on freeform backgrounds, lettering, an engraved relief and
a depth map against ground truth (the issue's targets: IoU >= 0.97 and hidden-background
recall >= 0.95 for figures, IoU >= 0.93 for lettering; sigma 0.08 mm depth
noise, 150k vertices).  A file of its own so that pytest-xdist runs it beside
test_pipeline.py."""
from __future__ import annotations

import numpy as np
import pytest

from meshfilters import meshset as mds, synthetic
from meshfilters.evaluate import segmentation_scores
from meshfilters.script import run_script


@pytest.mark.parametrize("background, seed", [("dome", 1), ("turned_up", 2)])
def test_figure_on_freeform_backgrounds_meets_targets(meshset_from, background, seed):
    scan = synthetic.make_scan(background, "figure", 150_000, 0.08, seed)
    ms = meshset_from(scan.vertices, scan.faces)
    run_script(ms, "relief")
    t = scan.truth
    s = segmentation_scores(mds.get_scalar(ms, mds.LABEL) > 0.5, t["label"] == 1, t["hidden"])
    # measured 0.987 / 0.974 (dome, seed 1) and 0.989 / 0.976 (turned-up, seed 2)
    assert s["iou"] >= 0.97 and s["hidden_recall"] >= 0.95


def test_lettering_on_plane_finds_the_counters(meshset_from):
    scan = synthetic.make_scan("plane", "lettering", 150_000, 0.08, 2)
    ms = meshset_from(scan.vertices, scan.faces)
    run_script(ms, "relief")
    t = scan.truth
    s = segmentation_scores(mds.get_scalar(ms, mds.LABEL) > 0.5, t["label"] == 1, t["hidden"])
    assert s["hidden_recall"] >= 0.95
    assert s["iou"] >= 0.93  # measured 0.973 / 0.988 (seed 2)


def test_engraved_relief_has_negative_heights_and_is_segmented(meshset_from):
    scan = synthetic.make_scan("dome", "figure", 150_000, 0.08, 4, engraved=True)
    ms = meshset_from(scan.vertices, scan.faces)
    res = run_script(ms, "relief")
    assert res[6]["sign"] == -1  # the coarse filter saw an engraved relief
    t = scan.truth
    h = mds.get_quality(ms)
    label = mds.get_scalar(ms, mds.LABEL) > 0.5
    rel = t["label"] == 1
    assert np.median(h[rel & (t["height"] < -0.3)]) < -0.3
    s = segmentation_scores(label, rel, t["hidden"])
    assert s["iou"] >= 0.97 and s["hidden_recall"] >= 0.95  # measured 0.987 / 0.961


def test_the_relief_script_works_on_the_array_pipelines_copy_of_a_depth_map(meshset_from):
    """A coin in pixels and depth counts: every filter derives the same
    working copy in one unit (meshfilters.core.depth) from the mesh and its
    coarse region, so the script gives the array pipeline's labels, and both
    give heights in counts."""
    from meshfilters.core import extract_relief

    scan = synthetic.make_coin(12_000, seed=2, units="pixel", tilt_deg=6.0, bowl=0.5)
    ms = meshset_from(scan.vertices, scan.faces)
    run_script(ms, "relief")
    res = extract_relief(scan.vertices, scan.faces)
    assert res.depth.factor > 10
    np.testing.assert_array_equal(res.label, mds.get_scalar(ms, mds.LABEL) > 0.5)
    np.testing.assert_allclose(res.height, mds.get_quality(ms), rtol=0, atol=1e-6)
