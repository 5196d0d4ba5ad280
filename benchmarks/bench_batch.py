"""Batch speed-up (issue 12): N scans one after another with ``meshfilters run``
against one ``meshfilters batch --jobs J``, file to file, and whether the
outputs are byte-identical.

    python benchmarks/bench_batch.py [--scans 3] [--vertices 100000] [--jobs 2] [--repeats 3]

Prints the median wall time of each over the repeats and their ratio.
"""
from __future__ import annotations

import argparse
import filecmp
import os
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from meshfilters import synthetic  # noqa: E402

CLI = [sys.executable, "-m", "meshfilters.cli"]


def _timed(cmds: list[list[str]]) -> float:
    t0 = time.perf_counter()
    for c in cmds:
        subprocess.run(c, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=3)
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        inputs = []
        for i, bg in zip(range(a.scans), ("plane", "cylinder", "dome", "turned_up") * a.scans):
            path = os.path.join(d, f"scan{i}.ply")
            synthetic.save_scan(synthetic.make_scan(bg, "figure", a.vertices, 0.08, i), path)
            inputs.append(path)
        seq_dir, par_dir = os.path.join(d, "seq"), os.path.join(d, "par")
        os.makedirs(seq_dir)
        os.makedirs(par_dir)
        seq = [CLI + ["run", "relief", p, os.path.join(seq_dir, os.path.basename(p)), "--quiet"] for p in inputs]
        par = [CLI + ["batch", "relief", *inputs, "--out-dir", par_dir, "--jobs", str(a.jobs), "--quiet"]]
        t_seq, t_par = [], []
        for _ in range(a.repeats):
            t_seq.append(_timed(seq))
            t_par.append(_timed(par))
        same = all(filecmp.cmp(os.path.join(seq_dir, os.path.basename(p)), os.path.join(par_dir, os.path.basename(p)),
                               shallow=False) for p in inputs)
    ms, mp = statistics.median(t_seq), statistics.median(t_par)
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()}, {a.scans} scans of {a.vertices} vertices, "
          f"{a.repeats} repeats)")
    print(f"one after another (meshfilters run): median {ms:.1f} s  (runs: {', '.join(f'{t:.1f}' for t in t_seq)})")
    print(f"batch --jobs {a.jobs}: median {mp:.1f} s  (runs: {', '.join(f'{t:.1f}' for t in t_par)})")
    print(f"ratio {mp / ms:.3f}; outputs byte-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
