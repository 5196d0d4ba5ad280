"""Exports benchmark (issue 11): the flattened relief and the height map
against the exact truth of a cylinder scan.

    python benchmarks/bench_export.py [--vertices 40000,100000,150000] [--background cylinder]

For each size: the figure on the background (the generator's default noise)
through ``extract_relief``; then the relief's extents in the flattened plane
against its exact arc-length extents (the truth's ``st``), the mean distance
of the flattened positions from the exact ones (after the best rigid motion),
the mean absolute error of the height map at the relief's pixels against the
exact heights, and the time of the flattening and the height map.  Markdown.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from scipy.interpolate import LinearNDInterpolator

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from meshfilters import synthetic  # noqa: E402
from meshfilters.core import extract_relief  # noqa: E402
from meshfilters.core.flatten import flatten, flattening, height_map  # noqa: E402


def rigid_fit(A, B):
    """Rotation R and centres with B ~ (A - ca) @ R + cb (least squares)."""
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    return U @ Vt, ca, cb


def measure(background: str, n: int) -> dict:
    scan = synthetic.make_scan(background, "figure", n, 0.08, 0)
    t = scan.truth
    res = extract_relief(scan.vertices, scan.faces)
    pv = res.patch
    t0 = time.perf_counter()
    fl = flattening(res.surface)
    flat = flatten(res.surface, res.scan_points(scan.vertices)[pv], res.foot_uv[pv], res.height[pv], fl)
    hm = height_map(flat, res.label[pv])
    seconds = time.perf_counter() - t0
    st, relief = t["st"][pv], t["label"][pv] == 1
    R, ca, cb = rigid_fit(flat[relief, :2], st[relief])
    moved = (flat[:, :2] - ca) @ R + cb
    ext = [100.0 * (np.ptp(moved[relief, k]) / np.ptp(st[relief, k]) - 1.0) for k in range(2)]
    q = hm.centres().reshape(-1, 2)
    true_h = LinearNDInterpolator(t["st"], t["height"])((q - ca) @ R + cb)
    img, lab = hm.image.reshape(-1).astype(float), hm.label.reshape(-1)
    m = lab & np.isfinite(img) & np.isfinite(true_h)
    return {"extents": ext, "position": float(np.linalg.norm(moved - st, axis=1).mean()),
            "mae": float(np.abs(img[m] - true_h[m]).mean()), "seconds": seconds, "mirror": np.linalg.det(R) < 0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", default="40000,100000,150000")
    ap.add_argument("--background", default="cylinder",
                    help="cylinder or plane: the backgrounds whose truth 'st' are arc lengths")
    a = ap.parse_args(argv)
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()}, figure on the {a.background})\n")
    print("| vertices | relief extents vs exact (u / v) | positions vs exact (mean) | height map error at the relief's "
          "pixels (mean abs) | flatten + height map |")
    print("|---|---|---|---|---|")
    for n in (int(v) for v in a.vertices.split(",")):
        r = measure(a.background, n)
        mirror = " MIRRORED" if r["mirror"] else ""
        print(f"| {n // 1000}k | {r['extents'][0]:+.3f} % / {r['extents'][1]:+.3f} %{mirror} | {r['position']:.4f} mm | "
              f"{r['mae']:.4f} mm | {r['seconds']:.1f} s |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
