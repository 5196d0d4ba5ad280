"""Automatic coarse segmentation of a low relief: tops 0.35-1.1 x relief_height
(0.1-0.55 mm here) over scanner noise of sigma 0.08 mm along the normal.

Per vertex such a relief is hard to tell from noise. The k-sigma rejection keeps it
among the background inliers, the first background follows it, and the
threshold finds nothing. The coarse region used to come back empty, and the SVM
filter failed with "the coarse region has no vertex inside the patch". The
segmentation now sees the relief left in the background's heights and redoes the
segmentation on local means."""
from __future__ import annotations

import pymeshlab
import pytest

import meshfilters
from meshfilters import meshset as mds, synthetic
from meshfilters.core.coarse import coarse_segmentation
from meshfilters.evaluate import segmentation_scores

PIPE = ["compute_selection_by_relief_coarse_per_vertex", "compute_texcoord_by_relief_plane_per_vertex",
        "generate_relief_background_bspline", "compute_scalar_by_relief_height_per_vertex",
        "compute_selection_by_relief_svm_per_vertex"]


def _meshset(scan):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=scan.vertices, face_matrix=scan.faces), "scan")
    return ms


def test_low_relief_on_cylinder_runs_through_the_svm():
    """The reported failure: relief_height 0.5 on the cylinder (60k vertices)."""
    scan = synthetic.make_scan("cylinder", "figure", 60_000, 0.08, 0, relief_height=0.5)
    ms = _meshset(scan)
    reps = {name: meshfilters.apply_filter(ms, name) for name in PIPE}
    t = scan.truth
    relief = t["label"] == 1
    coarse = mds.coarse_region(ms, "test")[0]
    patch = mds.get_scalar(ms, mds.PATCH) > 0.5
    assert coarse[relief].mean() >= 0.99  # measured 0.998: the coarse region holds the relief
    assert coarse[~t["outer"]].mean() < 0.05  # and its safety margin, little else (measured 0.011)
    assert patch[coarse].mean() >= 0.99  # the rectangle is placed round it
    rep = reps[PIPE[0]]
    assert rep["sign"] == 1
    assert rep["noise"] == pytest.approx(0.08, rel=0.25)  # still the per-vertex sigma
    label = mds.get_scalar(ms, mds.LABEL) > 0.5
    assert segmentation_scores(label, relief, t["hidden"])["iou"] >= 0.85  # measured 0.95


@pytest.mark.parametrize("background, relief, height, engraved",
                         [("plane", "lettering", 0.3, False), ("dome", "figure", 0.5, True)])
def test_low_relief_coarse_region_holds_the_relief(background, relief, height, engraved):
    scan = synthetic.make_scan(background, relief, 60_000, 0.08, 0, relief_height=height, engraved=engraved)
    ms = _meshset(scan)
    res = coarse_segmentation(mds.vertices(ms), mds.normals(ms).mean(axis=0))
    t = scan.truth
    assert res.mask[t["label"] == 1].mean() >= 0.99  # measured 0.999 / 0.998
    assert res.mask[~t["outer"]].mean() < 0.05  # measured 0.028 / 0.011
    assert res.sign == (-1 if engraved else 1)
    assert res.averaging == "local"  # found on local means, not per vertex


def test_default_height_keeps_the_per_vertex_segmentation():
    """At relief_height 1 the per-vertex result leaves no relief behind, so it is
    returned as it was before local means existed."""
    scan = synthetic.make_scan("cylinder", "figure", 60_000, 0.08, 0)
    ms = _meshset(scan)
    res = coarse_segmentation(mds.vertices(ms), mds.normals(ms).mean(axis=0))
    assert res.averaging == "vertex"
    assert res.mask[scan.truth["label"] == 1].mean() >= 0.99
