"""Segmentation benchmark (issue 4): the methods side by side on ground-truth scans.

    python benchmarks/bench_segmentation.py [--vertices 150000] [--cases all] [--noise-model normal|isotropic|correlated]

For each scan (sigma 0.08 mm): the automatic coarse segmentation alone; a plain
threshold on h over the same first background (3 and 4 robust sigmas); the SVM
(one round) with the paper's features (u, v, h, l), with h, with (h, l) and
with the default hs; and the default refinement after the refit loop.  Every
method is the meshfilters.core function the filters run, not a copy of it.  Columns:
IoU of the relief, recall of hidden background (holes + pockets behind 1.2 /
1.8 mm mouths), eps_I of the background in force, time.  ``IoU*`` leaves out
the true relief vertices on the sub-noise foot of the step (0 < true height <
sigma/2), which no per-vertex classifier can see: a diagnostic, not the score.
The last row is the default filter: the SVM loop, then the boundary placed at
the foot of the fitted step (meshfilters.core.boundary).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from meshfilters import synthetic  # noqa: E402
from meshfilters.core import (BoundaryOptions, RefineOptions, fit_background, parametrise_patch,  # noqa: E402
                              patch_heights, place_boundary, refine_segmentation, segment_coarse)
from meshfilters.core.robust import robust_sigma  # noqa: E402
from meshfilters.core.topology import vertex_normals  # noqa: E402
from meshfilters.evaluate import background_scores, segmentation_scores  # noqa: E402

CASES = {
    "figure/cylinder": ("cylinder", "figure"),
    "figure/dome": ("dome", "figure"),
    "figure/turned_up": ("turned_up", "figure"),
    "lettering/plane": ("plane", "lettering"),
    "lettering/cylinder": ("cylinder", "lettering"),
}
#: The paper's features and the ablation's alternatives, one SVM round each.
ONE_ROUND_FEATURES = ("u,v,h,l", "h", "h,l", "hs")


def _first_stages(scan):
    """The pipeline up to the first heights, as meshfilters.core.extract_relief runs it."""
    V, F = scan.vertices, scan.faces
    N = vertex_normals(V, F)
    t0 = time.perf_counter()
    crs = segment_coarse(V, N.mean(axis=0))
    _, par = parametrise_patch(V, N.mean(axis=0), crs.mask)
    surf, fit = fit_background(V, par.uv, par.patch & ~crs.mask)
    h, foot_uv, _ = patch_heights(surf, V, par.uv, par.patch, N)
    return dict(V=V, F=F, N=N, coarse=crs.mask, sign=crs.sign, patch=par.patch, uv=par.uv, surf=surf, h=h,
                foot_uv=foot_uv, fit=fit.options), time.perf_counter() - t0


def _refine(s, options):
    return refine_segmentation(s["V"], s["F"], s["N"], s["uv"], s["patch"], s["coarse"], s["sign"], s["surf"],
                               s["h"], s["foot_uv"], s["fit"], options)


def run_case(background, relief, n, seed=0, noise_model="normal"):
    scan = synthetic.make_scan(background, relief, n, 0.08, seed, noise_model=noise_model)
    t = scan.truth
    s, t_first = _first_stages(scan)
    coarse, patch = s["coarse"], s["patch"]
    eps_first = background_scores(s["surf"], s["foot_uv"], t, coarse, patch)["eps_I"]
    truth = t["label"] == 1
    foot = truth & (np.abs(t["height"]) < 0.04)
    rows = []

    def add(name, pred, secs, eps):
        sc = segmentation_scores(pred, truth, t["hidden"])
        sc2 = segmentation_scores(pred[~foot], truth[~foot], t["hidden"][~foot])
        rows.append((name, sc["iou"], sc2["iou"], sc["hidden_recall"], eps, secs))

    add("coarse segmentation", coarse, t_first, eps_first)
    hs_ = s["sign"] * s["h"]
    noise = robust_sigma(hs_[patch & ~coarse])
    for k in (3, 4):
        add(f"threshold h > {k} sigma", (hs_ > k * noise) & patch, 0.0, eps_first)
    for feats in ONE_ROUND_FEATURES:
        r = _refine(s, RefineOptions(features=feats, max_rounds=1, outside_coarse="keep"))
        add(f"SVM {feats} (1 round)", r.label, r.seconds, eps_first)
    ref = _refine(s, RefineOptions())
    eps_loop = background_scores(ref.surface, ref.foot_uv, t, coarse, patch)["eps_I"]
    add(f"SVM default + loop ({len(ref.rounds)} rounds)", ref.label, ref.seconds, eps_loop)
    b = place_boundary(s["V"], s["F"], ref.surface, ref.foot_uv, s["sign"] * ref.height, ref.label, patch,
                       ref.relief_height, BoundaryOptions())
    add("  + step boundary (the default)", b.label, ref.seconds + b.seconds, eps_loop)
    info = (f"step width {b.fit.width:.3f}, foot {b.fit.foot:.3f} from the mid-height contour, "
            f"contour wobble {b.wobble:.3f}, blur {b.fit.blur:.3f}, reach {b.reach:.2f}; "
            f"boundary stage {b.seconds:.2f} s" if b.fit is not None else "boundary skipped: " + b.reason)
    return rows, info


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=150_000)
    ap.add_argument("--cases", default="all", help="comma list of " + ", ".join(CASES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-model", default="normal", choices=synthetic.NOISE_MODELS,
                    help="scanner depth noise along the normal (default) or isotropic")
    a = ap.parse_args(argv)
    names = list(CASES) if a.cases == "all" else a.cases.split(",")
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()}, {a.vertices} vertices, sigma 0.08 mm "
          f"{a.noise_model} noise, seed {a.seed})")
    for name in names:
        bg, rel = CASES[name]
        rows, info = run_case(bg, rel, a.vertices, a.seed, a.noise_model)
        print(f"\n## {name}   ({info})")
        print(f"{'method':34s} {'IoU':>7s} {'IoU*':>7s} {'hidden':>7s} {'eps_I':>8s} {'time s':>7s}")
        for r in rows:
            print(f"{r[0]:34s} {r[1]:7.4f} {r[2]:7.4f} {r[3]:7.3f} {r[4]:8.4f} {r[5]:7.2f}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
