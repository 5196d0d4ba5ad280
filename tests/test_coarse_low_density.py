"""Automatic coarse segmentation of lettering on a sparse scan.

The word "BOARD" (18 mm letters, 2 mm strokes) on a 100 x 80 mm plane scanned
with 10k-20k vertices: a stroke is only ~2-3 vertex spacings wide.  The coarse
segmentation works on a raster whose pixel is about the vertex spacing; its
speck removal used to be a morphological opening with a 3 x 3-pixel disc, which
erased every structure narrower than ~3 vertex spacings -- whole letters, not
only noise specks.  The coarse region then held 1-15 % of the relief and the
pipeline failed (IoU 0.02-0.04).  Every letter is a separate region and the
coarse region must hold them all."""
from __future__ import annotations

import numpy as np
import pymeshlab
import pytest
from scipy import ndimage

from meshfilters import meshset as mds, synthetic
from meshfilters.core.coarse import Raster, _regions_from_heights, coarse_segmentation
from meshfilters.core.parametrisation import frame_all


def _coarse(scan):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=scan.vertices, face_matrix=scan.faces), "scan")
    P, hint = mds.vertices(ms), mds.normals(ms).mean(axis=0)
    return P, hint, coarse_segmentation(P, hint)


def _letters(P, hint, relief):
    """(n,) int: the connected piece of the true relief each vertex is in (0: none),
    on a 1 mm raster of the plane."""
    xy = frame_all(P, hint).plane_coords(P)[:, :2]
    ras = Raster(xy, 1.0)
    img, _ = ras.rasterise(relief)
    lab, nlab = ndimage.label(img, structure=np.ones((3, 3)))
    return np.where(relief, ras.lookup(lab), 0), nlab


@pytest.mark.parametrize("n", [10_000, 20_000])
def test_sparse_lettering_every_letter_in_the_coarse_region(n):
    scan = synthetic.make_scan("plane", "lettering", n, 0.08, 0)
    P, hint, res = _coarse(scan)
    t = scan.truth
    relief = t["label"] == 1
    assert res.mask[relief].mean() >= 0.98  # measured 1.000 / 0.994 (was 0.044 / 0.146)
    letters, nlab = _letters(P, hint, relief)
    assert nlab >= 5  # B, O, A, R, D
    share = np.bincount(letters, weights=res.mask.astype(float), minlength=nlab + 1)[1:] / \
        np.bincount(letters, minlength=nlab + 1)[1:]
    assert share.min() >= 0.9, share  # no letter left out
    assert res.regions >= 5  # the letters are separate regions, all kept
    assert res.mask[~t["outer"]].mean() < 0.12  # the safety margin, not the plane (measured 0.06 / 0.04)
    assert res.sign == 1


def test_narrow_stroke_survives_and_single_vertex_speck_does_not():
    """On a raster one vertex per pixel: a stroke two pixels wide seeds and keeps
    its region; an isolated vertex above the threshold (a noise speck) does not."""
    g = np.mgrid[0:60, 0:40].reshape(2, -1).T.astype(float) + 0.5  # 1 mm spacing
    h = np.zeros(len(g))
    stroke = (g[:, 0] > 10) & (g[:, 0] < 50) & (g[:, 1] > 10) & (g[:, 1] < 12.5)  # 2 vertices wide
    h[stroke] = 1.0
    speck = (np.abs(g[:, 0] - 30.5) < 0.6) & (np.abs(g[:, 1] - 30.5) < 0.6)
    assert speck.sum() == 1
    h[speck] = 1.0
    mask, regions = _regions_from_heights(g, h, 0.5, 0.0, 0.0, 0.02, 1.0)
    assert mask[stroke].all()
    assert not mask[speck].any()
    assert regions == 1
