"""Fuzzing run of the readers (issue 13): the property tests of
``tests/test_fuzz.py`` with many more generated cases than CI runs.

    python benchmarks/bench_fuzz.py [--examples 2000]

Each of the six properties (PLY, .mlx and .pp: valid files round-trip, mutated
files read or are refused with one of our one-line errors) runs ``--examples``
cases; a crash of the process or any other exception fails the run.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=2000)
    a = ap.parse_args(argv)
    env = dict(os.environ, MESHFILTERS_FUZZ_EXAMPLES=str(a.examples))
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_fuzz.py"],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    tail = (r.stdout.strip().splitlines() or [""])[-1]
    print(f"# {' '.join(sys.argv)}  ({a.examples} cases per property, 6 properties)")
    print(f"exit status {r.returncode} ({'a crash' if r.returncode < 0 else 'pytest'}): {tail}; "
          f"{time.perf_counter() - t0:.1f} s")
    if r.returncode != 0:
        print(r.stdout[-4000:], r.stderr[-4000:], sep="\n")
    return 0 if r.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
