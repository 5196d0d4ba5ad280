"""The scale path's cost and gain (issue 12): the automatic coarse segmentation
on a working subset of large scans, on and off, against the exact truth.

    python benchmarks/bench_scale.py [--sizes 400000,2000000] [--background cylinder]

For each size: the figure on the background (the generator's default noise)
through ``extract_relief`` twice, in this process - with the coarse stage on
its default working subset (``CoarseOptions.working_vertices``) and on every
vertex (``working_vertices=0``).  Reports the coarse stage's time and the
whole run's, and the accuracy of each against the truth: relief IoU, hidden
background recall, eps_I (mm) and the height MAE over the relief.  Markdown.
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
from meshfilters.evaluate import background_scores, height_scores, segmentation_scores  # noqa: E402


def measure(scan, working: int) -> dict:
    t = scan.truth
    t0 = time.perf_counter()
    res = extract_relief(scan.vertices, scan.faces, options=ReliefOptions(coarse=CoarseOptions(working_vertices=working)))
    total = time.perf_counter() - t0
    seg = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
    eps = background_scores(res.surface, res.foot_uv, t, res.coarse, res.patch)["eps_I"]
    mae = height_scores(res.height, scan.vertices, t, res.patch)["height_mae"]
    return {"coarse": res.seconds["coarse"], "total": total, "iou": seg["iou"], "recall": seg["hidden_recall"],
            "eps_I": eps, "mae": mae}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="400000,2000000")
    ap.add_argument("--background", default="cylinder")
    a = ap.parse_args(argv)
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()}; working subset {COARSE_WORKING_VERTICES})\n")
    print("| vertices | coarse stage | coarse s | run s | IoU | hidden recall | eps_I mm | height MAE mm |")
    print("|---|---|---|---|---|---|---|---|")
    for n in (int(s) for s in a.sizes.split(",")):
        scan = synthetic.make_scan(a.background, "figure", n, 0.08, 0)
        for name, working in (("subset", COARSE_WORKING_VERTICES), ("every vertex", 0)):
            r = measure(scan, working)
            print(f"| {n} | {name} | {r['coarse']:.1f} | {r['total']:.1f} | {r['iou']:.4f} | {r['recall']:.4f} | "
                  f"{r['eps_I']:.4f} | {r['mae']:.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
