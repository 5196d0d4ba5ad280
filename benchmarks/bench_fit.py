"""Speed of the background B-spline fit and of the foot-point projection.

Targets (the issue):
  (a) BSplineFitter.fit of 60,000 points with 16x16 control points     <= 0.5 s
  (b) foot points of 150,000 vertices on a fitted 16x16 background,
      starting from the parametrisation                                  <= 1.0 s
For information: the same fit with 34x34 control points, and foot points of
1,000,000 vertices.

Each timing is the median of --repeats runs (default 5) after one warm-up run.
Data: make_scan('cylinder', 'figure', n, noise=0.08), parametrised like the
filters do (least-squares plane of all data, ignore = the relief's outer contour,
4x4 base surface), gamma = 1e-3.

    python benchmarks/bench_fit.py [--repeats 5] [--no-million]
"""
from __future__ import annotations

import argparse
import os
import platform
import shlex
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from meshfilters.core.bspline import BSplineFitter, foot_points  # noqa: E402
from meshfilters.core.parametrisation import frame_all, parametrise  # noqa: E402
from meshfilters.synthetic import make_scan  # noqa: E402

GAMMA = 1e-3


def timed(fn, repeats):
    """Median, min, max wall time (s) of ``repeats`` calls after one warm-up; and the last result."""
    out = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), max(times), out


def prepared(n_vertices):
    """A parametrised synthetic cylinder scan: (V, uv, fit mask, patch mask, seconds)."""
    t0 = time.perf_counter()
    scan = make_scan("cylinder", "figure", n_vertices, noise=0.08, seed=0)
    V = scan.vertices
    ignore = scan.truth["ignore"]
    frame = frame_all(V, scan.truth["background_normal"].mean(axis=0))
    par = parametrise(V, frame, fit_mask=~ignore)
    return V, par.uv, par.patch & ~ignore, par.patch, time.perf_counter() - t0


def machine_info():
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    env = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS") if k in os.environ}
    return (f"machine: {platform.node()} {platform.machine()}, nproc {affinity} (cpu_count {os.cpu_count()}), "
            f"{platform.platform()}\npython {platform.python_version()}, numpy {np.__version__}"
            + (f", {env}" if env else ""))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="timed runs per case, after one warm-up (default 5, at least 5 for the report)")
    p.add_argument("--no-million", action="store_true", help="skip the 1M-vertex foot-point case")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")

    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable] + sys.argv) + f"   (cwd {os.getcwd()})")
    print(machine_info())

    V, uv, fit, patch, prep_s = prepared(150_000)
    print(f"data: cylinder/figure, {V.shape[0]} vertices ({int(patch.sum())} in the patch, {int(fit.sum())} outside "
          f"the ignore area), noise 0.08 mm, prepared in {prep_s:.1f} s")
    rng = np.random.default_rng(0)
    idx60 = np.sort(rng.choice(np.flatnonzero(fit), 60_000, replace=False))
    uv60, P60 = uv[idx60], V[idx60]

    rows = []

    def row(name, n, stats, target=None, note=""):
        med, lo, hi = stats
        verdict = "" if target is None else ("ok" if med <= target else "MISSED")
        rows.append((name, n, med, lo, hi, target, verdict, note))

    t0 = time.perf_counter()
    f16 = BSplineFitter(16, 16)
    setup16 = time.perf_counter() - t0
    med, lo, hi, (surf16, rep16) = timed(lambda: f16.fit(uv60, P60, GAMMA), args.repeats)
    row("(a) fit 16x16", 60_000, (med, lo, hi), 0.5, f"fitter setup {setup16 * 1e3:.1f} ms, eps_B {rep16.eps_B:.4f} mm")

    t0 = time.perf_counter()
    f34 = BSplineFitter(34, 34)
    setup34 = time.perf_counter() - t0
    med, lo, hi, (_, rep34) = timed(lambda: f34.fit(uv60, P60, GAMMA), args.repeats)
    row("fit 34x34 (info)", 60_000, (med, lo, hi), None, f"fitter setup {setup34 * 1e3:.1f} ms, eps_B {rep34.eps_B:.4f} mm")

    # (b) foot points of every vertex of the 150k scan on the 16x16 background
    surf, _ = f16.fit(uv[fit], V[fit], GAMMA)
    med, lo, hi, fp = timed(lambda: foot_points(surf, V, uv), args.repeats)
    row("(b) foot points 16x16", V.shape[0], (med, lo, hi), 1.0,
        f"{fp.iterations} iterations, {np.count_nonzero(~fp.converged)} unconverged")

    if not args.no_million:
        Vm, uvm, fitm, patchm, prep_m = prepared(1_000_000)
        surfm, _ = f16.fit(uvm[fitm], Vm[fitm], GAMMA)
        med, lo, hi, fpm = timed(lambda: foot_points(surfm, Vm, uvm), args.repeats)
        row("foot points 16x16 (info)", Vm.shape[0], (med, lo, hi), None,
            f"{fpm.iterations} iterations, {np.count_nonzero(~fpm.converged)} unconverged; prepared in {prep_m:.1f} s")

    print(f"\nmedian of {args.repeats} runs after one warm-up, seconds")
    print(f"{'case':<26}{'points':>10}{'median':>9}{'min':>8}{'max':>8}{'target':>8}  {'':<7}note")
    for name, n, med, lo, hi, target, verdict, note in rows:
        tgt = f"{target:.2f}" if target is not None else "-"
        print(f"{name:<26}{n:>10}{med:>9.3f}{lo:>8.3f}{hi:>8.3f}{tgt:>8}  {verdict:<7}{note}")
    return 0 if all(r[6] != "MISSED" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
