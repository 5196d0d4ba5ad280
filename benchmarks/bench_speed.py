"""Speed and memory of ``meshfilters run relief``, file to file (issue 12).

    python benchmarks/bench_speed.py [--sizes 100000,400000,2000000] [--repeats 3] [--big-repeats 1]

For each size: a ground-truth figure on the paper's cylinder (``synth``), then
``meshfilters run relief IN OUT`` in a fresh process ``--repeats`` times
(``--big-repeats`` above 1M vertices).  Reports the median wall time, the
median of each stage's own report (the stderr lines ``name  seconds s``), the
peak resident memory of the process (``wait4``'s ru_maxrss), and the exponent
of time against vertex count fitted over the sizes (least squares in log-log).
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

CLI = [sys.executable, "-m", "meshfilters.cli"]
STAGE = re.compile(r"^(.*?)\s+([0-9.]+) s$")
BIG = 1_000_000


def _run(args: list[str]) -> tuple[float, float, dict]:
    """(wall seconds, peak RSS in GB, {stage: seconds}) of one fresh process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(CLI + args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"meshfilters {' '.join(args)} failed: {err.strip().splitlines()[-1:]}")
    stages = {}
    for line in err.splitlines():
        m = STAGE.match(line.strip())
        if m and not line.startswith(" "):  # indented lines are a stage's own notes (svm rounds)
            name = re.sub(r"\(\d+ vertices\)|scan\d*\.ply|out\.ply", "", m.group(1)).strip()
            stages[name] = stages.get(name, 0.0) + float(m.group(2))
    return wall, usage.ru_maxrss / 1024 ** 2, stages


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,400000,2000000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--big-repeats", type=int, default=1)
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()})\n")
    rows, stage_rows = [], {}
    with tempfile.TemporaryDirectory() as d:
        for n in sizes:
            scan, out = os.path.join(d, f"scan{n}.ply"), os.path.join(d, "out.ply")
            subprocess.run(CLI + ["synth", scan, "--vertices", str(n)], check=True, capture_output=True)
            runs = [_run(["run", "relief", scan, out]) for _ in range(a.big_repeats if n > BIG else a.repeats)]
            walls = [r[0] for r in runs]
            rows.append((n, statistics.median(walls), max(r[1] for r in runs), walls))
            for name in runs[0][2]:
                stage_rows.setdefault(name, {})[n] = statistics.median(r[2].get(name, 0.0) for r in runs)
    print("| vertices | wall (median) | peak memory | runs |")
    print("|---|---|---|---|")
    for n, wall, mem, walls in rows:
        print(f"| {n} | {wall:.1f} s | {mem:.2f} GB | {', '.join(f'{w:.1f}' for w in walls)} |")
    if len(rows) > 1:
        slope = np.polyfit(np.log([r[0] for r in rows]), np.log([r[1] for r in rows]), 1)[0]
        print(f"\nexponent of wall time against vertex count: {slope:.2f}")
    print("\n| stage | " + " | ".join(f"{n}" for n in sizes) + " |")
    print("|---|" + "---|" * len(sizes))
    for name, by in stage_rows.items():
        print(f"| {name} | " + " | ".join(f"{by.get(n, 0.0):.2f} s" for n in sizes) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
