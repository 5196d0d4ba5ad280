"""The scale path's cost and gain (issue 12): the automatic coarse segmentation
on a working subset of large scans, on and off, against the exact truth.

    python benchmarks/bench_scale.py [--sizes 400000,2000000] [--cases figure/cylinder,...]

For each size and case: the scan (the generator's default noise) through
``extract_relief`` twice, in this process - with the coarse stage on its
default working subset (``CoarseOptions.working_vertices``) and on every
vertex (``working_vertices=0``).  Reports the coarse stage's time and the
whole run's, and the accuracy of each against the truth: relief IoU, hidden
background recall, eps_I (mm, on the working copy: unrolled) and the height
MAE over the relief (mm; neither for the pixel coin, whose x, y and z are in
different units).  Markdown.

A case is ``relief/background[/flank]`` (``make_scan``; ``engraved-`` before
the relief for an engraved one) or ``coin/mm`` / ``coin/pixel`` (``make_coin``,
tilted 8 degrees).  ``--cases all`` runs :data:`FAMILIES`.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from meshfilters import synthetic  # noqa: E402
from meshfilters.core import ReliefOptions, extract_relief  # noqa: E402
from meshfilters.core.pipeline import COARSE_WORKING_VERTICES, CoarseOptions  # noqa: E402
from meshfilters.evaluate import background_scores, height_scores, segmentation_scores, working_truth  # noqa: E402


#: The families of ``--cases all``: the figure on the paper's cylinder, other
#: flanks and backgrounds, engraved lettering, the wrapped bottle and the coins.
FAMILIES = ("figure/cylinder", "lettering/plane/quarter_round", "figure/dome/bevel", "engraved-lettering/turned_up",
            "figure/bottle", "coin/mm", "coin/pixel")


def build(case: str, n: int):
    """The ground-truth scan of one case name (module notes)."""
    parts = case.split("/")
    if parts[0] == "coin":
        return synthetic.make_coin(n, seed=0, units=parts[1], tilt_deg=8.0)
    relief, engraved = parts[0].removeprefix("engraved-"), parts[0].startswith("engraved-")
    flank = parts[2] if len(parts) > 2 else "smoothstep"
    return synthetic.make_scan(parts[1], relief, n, 0.08, 0, engraved=engraved, flank=flank)


def measure(scan, working: int) -> dict:
    t = scan.truth
    t0 = time.perf_counter()
    res = extract_relief(scan.vertices, scan.faces, options=ReliefOptions(coarse=CoarseOptions(working_vertices=working)))
    total = time.perf_counter() - t0
    seg = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    if res.depth.identity:  # (the surface lives on the unrolled copy of a wrapped scan)
        eps = background_scores(res.surface, res.foot_uv, working_truth(t, res.unrolled), res.coarse,
                                res.patch)["eps_I"]
        mae = height_scores(res.height, res.scan_points(scan.vertices), t, res.patch)["height_mae"]
    else:  # a depth map in other units: no length to compare
        eps = mae = float("nan")
    return {"coarse": res.seconds["coarse"], "total": total, "iou": seg["iou"], "recall": seg["hidden_recall"],
            "eps_I": eps, "mae": mae}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="400000,2000000")
    ap.add_argument("--cases", default="figure/cylinder", help="comma-separated case names, or 'all'")
    a = ap.parse_args(argv)
    cases = FAMILIES if a.cases == "all" else tuple(a.cases.split(","))
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()}; working subset {COARSE_WORKING_VERTICES})\n")
    print("| scan | vertices | coarse stage | coarse s | run s | IoU | hidden recall | eps_I | height MAE |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in (int(s) for s in a.sizes.split(",")):
        for case in cases:
            scan = build(case, n)
            for name, working in (("subset", COARSE_WORKING_VERTICES), ("every vertex", 0)):
                r = measure(scan, working)
                print(f"| {case} | {scan.vertices.shape[0]} | {name} | {r['coarse']:.1f} | {r['total']:.1f} | "
                      f"{r['iou']:.4f} | {r['recall']:.4f} | {r['eps_I']:.4f} | {r['mae']:.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
