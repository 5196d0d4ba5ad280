"""A sweep of random coins (issue 9): the whole pipeline, no parameters, against the truth.

    python benchmarks/bench_coins.py [--seed 19] [--count 40] [--design random|default] [--sampling jittered|grid]
                                     [--noise-model normal|isotropic|correlated]

Each coin is ``meshfilters.synthetic.make_coin`` with its size, noise, units,
tilt, bowl and sign drawn from a fixed-seed generator (the same ``--seed``
gives the same coins), so that a stage tuned to the benchmark's six coin cases
meets the ones around them.  With ``--design random`` (the default) each coin's
face is drawn too (``synthetic.random_design``: the bust's size and height, the
rim's width and height, the letters' height), from a generator of its own, so
that ``--design default`` gives the same coins with the benchmarks' one face.
``--sampling grid`` makes each coin a height map (``make_coin(sampling='grid')``:
every vertex on its pixel, z in whole depth counts in pixel units).
``--noise-model correlated`` shares each coin's noise between neighbours (an
interpolated or filtered height map; the same coins, the same sigma).

One line per coin: its parameters, IoU of the relief, hidden-background
recall, the exact-background oracle's IoU (``evaluate.threshold_oracle``: what
one threshold on the true heights reaches, so a face whose bust fades into the
field below the noise shows as a low oracle, not as our failure), the sign
read, the coarse stage's averaging and region share, or the one-line error a
stage stopped with; then the lowest IoUs and the shortfalls from the oracle.
A silent failure is a low IoU with no error.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from meshfilters import synthetic  # noqa: E402
from meshfilters.core import extract_relief  # noqa: E402
from meshfilters.errors import MeshfiltersError  # noqa: E402
from meshfilters.evaluate import segmentation_scores, threshold_oracle  # noqa: E402

VERTICES = (30_000, 50_000, 80_000, 150_000)
NOISE_MM = (0.005, 0.01, 0.015, 0.02, 0.03)
TILT_DEG = (0, 3, 7, 10)
BOWL_MM = (-1.0, 0.0, 0.5, 1.5)
ENGRAVED_SHARE = 0.2
TARGET_IOU = 0.95  # issue 9's target for synthetic coins, which a random face's oracle may not reach
SHORT_OF_ORACLE = 0.02  # a coin this far under the oracle's IoU counts as one we lose, not one the face loses
DESIGN_STREAM = 1  # the faces' generator is seeded (seed, 1): drawing them leaves the other draws as they were


def draw(rng: np.random.Generator) -> dict:
    """One coin's ``make_coin`` keywords."""
    return dict(n_vertices=int(rng.choice(VERTICES)), noise=float(rng.choice(NOISE_MM)),
                seed=int(rng.integers(0, 100)), units=str(rng.choice(["mm", "pixel"])),
                tilt_deg=float(rng.choice(TILT_DEG)), bowl=float(rng.choice(BOWL_MM)),
                engraved=bool(rng.random() < ENGRAVED_SHARE))


def run(kw: dict, design=None) -> tuple[str, float, float]:
    """(the coin's line, its IoU (0 when a stage stopped), the oracle's IoU)."""
    scan = synthetic.make_coin(**kw, design=design)
    if design is not None:
        kw = dict(kw, design=vars(design))
    best = threshold_oracle(scan.vertices, scan.truth)["iou"]
    t0 = time.perf_counter()
    try:
        res = extract_relief(scan.vertices, scan.faces)
    except MeshfiltersError as e:
        return f"{kw} oracle {best:.4f} stops: {str(e)[:150]}", 0.0, best
    s = segmentation_scores(res.label, scan.truth["label"] == 1, scan.truth["hidden"])
    line = (f"{kw} IoU {s['iou']:.4f} recall {s['hidden_recall']:.3f} oracle {best:.4f} sign {res.sign:+d} "
            f"{res.coarse_report.averaging} coarse {res.coarse.mean():.3f} {time.perf_counter() - t0:.1f} s")
    return line, s["iou"], best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=19)
    ap.add_argument("--count", type=int, default=40)
    ap.add_argument("--design", choices=("random", "default"), default="random")
    ap.add_argument("--sampling", choices=synthetic.COIN_SAMPLINGS, default="jittered")
    ap.add_argument("--noise-model", choices=synthetic.NOISE_MODELS, default="normal")
    a = ap.parse_args(argv)
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()})")
    rng = np.random.default_rng(a.seed)
    rng_design = np.random.default_rng([a.seed, DESIGN_STREAM])
    ious, oracles = [], []
    for _ in range(a.count):
        kw = dict(draw(rng), sampling=a.sampling)
        if a.noise_model != "normal":  # the default's lines stay as they were
            kw["noise_model"] = a.noise_model
        design = synthetic.random_design(rng_design) if a.design == "random" else None
        line, iou, best = run(kw, design)
        ious.append(iou)
        oracles.append(best)
        print(line, flush=True)
    short = np.subtract(oracles, ious)
    print(f"IoU: median {np.median(ious):.4f}, lowest {', '.join(f'{x:.3f}' for x in sorted(ious)[:5])}; "
          f"{sum(x < 0.9 for x in ious)} of {len(ious)} under 0.9")
    print(f"oracle: median {np.median(oracles):.4f}, {sum(x < TARGET_IOU for x in oracles)} under {TARGET_IOU}; "
          f"short of it: median {np.median(short):+.4f}, {sum(short > SHORT_OF_ORACLE)} by more than "
          f"{SHORT_OF_ORACLE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
