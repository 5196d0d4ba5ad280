"""The background's automatic setting (held-out background) against the paper's
(16 x 16, gamma 1e-3, thin plate), on ground truth (issue 10's table).

For each background and relief (100k vertices, sigma 0.08 mm, seed 0; the bottle
unrolled, :mod:`meshfilters.core.unroll`, and measured on its unrolled copy):

* seeded: the coarse region is the true relief grown by 1 mm (as
  ``relief_from_quality`` with a marked relief), the background is fitted once
  to the patch outside it;
* automatic: the whole pipeline (``extract_relief``) with its own coarse region,
  after the SVM refits.

Columns: eps_I (mean distance of the true background under the ignore area to
the fitted surface, mm) and eps_B (the same over the fitted region) for each
setting, the automatic choice (tension, gamma, net), the time of the choice and
of one fit with the chosen setting (each the best of :data:`TIMING_RUNS`, as
``timeit`` reports: the run least slowed by other work on a shared machine;
one-off first-run costs, such as the tension matrices' caches, are left out);
for the automatic rows IoU and hidden-background recall of each setting.

    python benchmarks/bench_background.py [--vertices 100000] [--noise-model isotropic|correlated]
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from meshfilters import synthetic  # noqa: E402
from meshfilters.core.background import PAPER_FIT, FitOptions, fit_background  # noqa: E402
from meshfilters.core.neighbours import near_mask  # noqa: E402
from meshfilters.core.parametrisation import parametrise_patch  # noqa: E402
from meshfilters.core.pipeline import ReliefOptions, extract_relief  # noqa: E402
from meshfilters.core.topology import vertex_normals  # noqa: E402
from meshfilters.core.unroll import unrolling  # noqa: E402
from meshfilters.evaluate import background_scores, segmentation_scores, working_truth  # noqa: E402

CASES = [(bg, relief) for bg in ("plane", "cylinder", "dome", "turned_up") for relief in ("figure", "lettering")] + [
    ("bottle", "figure"), ("bottle", "lettering"), ("bottle", "label")]
SEED_GROWTH = 1.0  # mm: the seeded coarse region, the true relief grown by 1 mm
TIMING_RUNS = 3


def seeded(scan):
    """(eps_I, eps_B) paper, (eps_I, eps_B) automatic, FitSummary automatic,
    seconds of the choice and of one chosen fit (each the best of :data:`TIMING_RUNS`)."""
    V, t = scan.vertices, scan.truth
    N = vertex_normals(V, scan.faces)
    roll = unrolling(V, N)
    if roll is not None:  # the bottle: fitted on the unrolled copy, as extract_relief does
        V, N, t = roll.to_working(V), roll.normals_to_working(V, N), working_truth(t, roll)
    mask = near_mask(V, t["label"] == 1, SEED_GROWTH)
    _, par = parametrise_patch(V, N.mean(axis=0), mask)
    fit = par.patch & ~mask
    out = []
    for options in (PAPER_FIT, FitOptions()):
        surf, summary = fit_background(V, par.uv, fit, options)
        sc = background_scores(surf, par.uv, t, mask, par.patch)
        out.append(((sc["eps_I"], sc["eps_B"]), summary))
    summary = out[1][1]
    choice_s = [summary.choice.seconds if summary.choice else 0.0]
    fit_s = []
    for _ in range(TIMING_RUNS):
        t0 = time.perf_counter()
        fit_background(V, par.uv, fit, summary.options)
        fit_s.append(time.perf_counter() - t0)
    for _ in range(TIMING_RUNS - 1):
        again = fit_background(V, par.uv, fit, FitOptions())[1].choice
        choice_s.append(again.seconds if again else 0.0)
    return out[0][0], out[1][0], summary, min(choice_s), min(fit_s)


def automatic(scan):
    """Per setting: (eps_I, eps_B, IoU, hidden recall) after the whole pipeline."""
    t = scan.truth
    rows = []
    for options in (PAPER_FIT, FitOptions()):
        res = extract_relief(scan.vertices, scan.faces, options=ReliefOptions(fit=options))
        tw = working_truth(t, res.unrolled)
        sc = background_scores(res.surface, res.foot_uv, tw, res.coarse, res.patch)
        seg = segmentation_scores(res.label, t["label"] == 1, t["hidden"])
        rows.append((sc["eps_I"], sc["eps_B"], seg["iou"], seg["hidden_recall"]))
    return rows


def describe(summary):
    o = summary.options
    return f"{o.tension} {o.gamma:g} {o.n_u}x{o.n_v}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--noise-model", default="normal", choices=synthetic.NOISE_MODELS)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print("command:", shlex.join([sys.executable, *sys.argv]), f"| {os.cpu_count()} cores")
    print("\nseeded coarse region (true relief + 1 mm), one fit")
    print("| scan | eps_I paper | eps_I auto | eps_B paper | eps_B auto | choice | choice s | fit s |")
    print("|---|---|---|---|---|---|---|---|")
    ratios = []
    for bg, relief in CASES:
        scan = synthetic.make_scan(bg, relief, args.vertices, 0.08, args.seed, noise_model=args.noise_model)
        p, a, summary, secs, t_fit = seeded(scan)
        ratios.append(secs / t_fit)
        print(f"| {relief}/{bg} | {p[0]:.4f} | {a[0]:.4f} | {p[1]:.4f} | {a[1]:.4f} | {describe(summary)} "
              f"| {secs:.2f} | {t_fit:.2f} |", flush=True)
    print(f"choice / one fit: median {np.median(ratios):.2f}, max {max(ratios):.2f}")
    print("\nautomatic coarse region, whole pipeline (after the refits)")
    print("| scan | eps_I paper | eps_I auto | eps_B paper | eps_B auto | IoU paper | IoU auto | recall paper | recall auto |")
    print("|---|---|---|---|---|---|---|---|---|")
    for bg, relief in CASES:
        scan = synthetic.make_scan(bg, relief, args.vertices, 0.08, args.seed, noise_model=args.noise_model)
        (pi, pb, piou, prec), (ai, ab, aiou, arec) = automatic(scan)
        print(f"| {relief}/{bg} | {pi:.4f} | {ai:.4f} | {pb:.4f} | {ab:.4f} | {piou:.4f} | {aiou:.4f} "
              f"| {prec:.3f} | {arec:.3f} |", flush=True)


if __name__ == "__main__":
    main()
