"""Spikes: the relief's IoU on scans with outlier vertices, repaired and as given.

A scanner's outliers (``synthetic.with_spikes``: a share of the vertices
thrown off the surface, up or down) on coins in millimetres and in a height
map's pixels and counts, and on generator scans.  One line per scan and
spike setting: the IoU of the clean scan, of the spiked scan with the spike
repair (the default, ``ReliefOptions.spikes``) and without it
(``spikes=None``), and how many of the thrown vertices the repair found and
how many others it moved; then the medians and worst cases of the IoU lost
to the spikes, repaired and not.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from meshfilters import synthetic  # noqa: E402
from meshfilters.core import ReliefOptions, extract_relief  # noqa: E402
from meshfilters.errors import MeshfiltersError  # noqa: E402
from meshfilters.evaluate import segmentation_scores  # noqa: E402

#: (share of the vertices, height in mm): sparse tall glints, a dense field
#: of smaller ones, and pits.
SPIKES = ((0.001, 2.0), (0.01, 0.5), (0.003, -2.0))
COIN_NOISE_MM = 0.005
SCAN_NOISE_MM = 0.08
GENERATOR_SCANS = (("plane", "figure"), ("cylinder", "lettering"), ("turned_up", "figure"))


def scans(a):
    """(name, clean scan) pairs."""
    for seed in range(a.seeds):
        yield f"coin mm seed {seed}", synthetic.make_coin(a.vertices, COIN_NOISE_MM, seed)
        yield f"coin pixel grid seed {seed}", synthetic.make_coin(a.vertices, COIN_NOISE_MM, seed, units="pixel",
                                                                  sampling="grid")
    for background, relief in GENERATOR_SCANS:
        yield f"{background} {relief}", synthetic.make_scan(background, relief, a.vertices, SCAN_NOISE_MM, 0)


def iou(scan, options: ReliefOptions):
    """(IoU of the relief (0 when a stage stopped), the result or None)."""
    try:
        res = extract_relief(scan.vertices, scan.faces, options=options)
    except MeshfiltersError:
        return 0.0, None
    return segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])["iou"], res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=40_000)
    ap.add_argument("--seeds", type=int, default=4, help="coins of each unit")
    ap.add_argument("--along", choices=synthetic.SPIKE_DIRECTIONS, default="surface",
                    help="how a spike is thrown (synthetic.with_spikes' direction)")
    a = ap.parse_args(argv)
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()})")
    lost_repaired, lost_given = [], []
    for name, scan in scans(a):
        clean, _ = iou(scan, ReliefOptions())
        for share, height in SPIKES:
            s = synthetic.with_spikes(scan, share, height, seed=1, direction=a.along)
            repaired, res = iou(s, ReliefOptions())
            given, _ = iou(s, ReliefOptions(spikes=None))
            truth = s.truth["spike"]
            found = res.spikes.spike if res is not None else np.zeros_like(truth)
            lost_repaired.append(clean - repaired)
            lost_given.append(clean - given)
            print(f"{name:22s} spikes {share:.3f} x {height:+.1f} mm: IoU clean {clean:.4f} repaired {repaired:.4f} "
                  f"as given {given:.4f}; found {int((found & truth).sum())} of {int(truth.sum())}, "
                  f"{int((found & ~truth).sum())} others moved", flush=True)
    for what, lost in (("repaired", lost_repaired), ("as given", lost_given)):
        print(f"IoU lost to the spikes, {what}: median {np.median(lost):+.4f}, worst "
              f"{', '.join(f'{x:+.3f}' for x in sorted(lost, reverse=True)[:4])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
