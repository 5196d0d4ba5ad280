"""The paper's Fig. 3 study (Sec. 3.3) on the synthetic ground-truth backgrounds.

Runs meshfilters.study.gamma_control_study on
  cylinder  noise 0 and 0.08 mm
  dome      noise 0.08 mm
  turned_up noise 0.08 mm
with 60,000 vertices (the paper's count), nets 6..34 and gammas 1e-5..1e-1, and
writes per case study_<background>_<noise>.{txt,json,png} into --out (default
out/study), then prints eps_I at the paper's defaults (16x16, gamma 1e-3).  The
paper reports eps_I = 0.03 mm on its (scanned-like) cylinder and 0.2-0.3 mm on
its three scanned models.  About 3 minutes on 2 cores.

    python benchmarks/bench_study.py [--out out/study] [--n-vertices 60000]
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from meshfilters.study import (PAPER_GAMMA, PAPER_NET, format_tables, gamma_control_study,  # noqa: E402
                               write_outputs)

CASES = (("cylinder", 0.0), ("cylinder", 0.08), ("dome", 0.08), ("turned_up", 0.08))
PAPER_EPS_I_CYLINDER = 0.03  # mm, Sec. 3.3


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=os.path.join("out", "study"), help="output folder (default out/study)")
    p.add_argument("--n-vertices", type=int, default=60_000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable] + sys.argv) + f"   (cwd {os.getcwd()})")
    try:
        nproc = len(os.sched_getaffinity(0))
    except AttributeError:
        nproc = os.cpu_count()
    print(f"nproc {nproc}")

    t_all = time.perf_counter()
    summary = []
    for background, noise in CASES:
        result = gamma_control_study(background, noise, args.n_vertices, seed=args.seed,
                                     progress=lambda msg: print("  " + msg, file=sys.stderr, flush=True))
        paths = write_outputs(result, args.out)
        print()
        print(format_tables(result))
        print(f"wrote {paths['txt']}, {paths['json']}, {paths['png']} ({result['seconds']:.0f} s)")
        r = result["nets"].index(PAPER_NET) if PAPER_NET in result["nets"] else None
        c = result["gammas"].index(PAPER_GAMMA) if PAPER_GAMMA in result["gammas"] else None
        at_default = result["eps_I"][r][c] if r is not None and c is not None else float("nan")
        best = min((v, n, g) for n, row in zip(result["nets"], result["eps_I"])
                   for g, v in zip(result["gammas"], row) if v == v)
        summary.append((background, noise, at_default, result["eps_B_data"][r][c] if r is not None and c is not None
                        else float("nan"), best, result["seconds"]))

    print(f"\neps_I at the paper's defaults ({PAPER_NET}x{PAPER_NET}, gamma {PAPER_GAMMA:g}); "
          f"paper: {PAPER_EPS_I_CYLINDER} mm on its cylinder")
    print(f"{'background':<11}{'noise':>6}{'eps_I':>9}{'eps_B':>9}   {'best eps_I (net, gamma)':<28}{'time':>6}")
    for background, noise, e_i, e_b, (bv, bn, bg), secs in summary:
        print(f"{background:<11}{noise:>6g}{e_i:>9.4f}{e_b:>9.4f}   {f'{bv:.4f} ({bn}x{bn}, {bg:g})':<28}{secs:>5.0f}s")
    print(f"total {time.perf_counter() - t_all:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
