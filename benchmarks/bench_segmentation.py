"""Segmentation benchmark (issue 4): the methods side by side on ground-truth scans.

    python benchmarks/bench_segmentation.py [--vertices 150000] [--cases all] [--noise-model normal|isotropic]

For each scan (sigma 0.08 mm): the automatic coarse segmentation alone; a plain
threshold on h over the same first background (3 and 4 robust sigmas); the SVM
(one round) with the paper's features (u, v, h, l), with h, with (h, l) and
with the default hs; and the default filter after the refit loop.  Columns:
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
import pymeshlab

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import meshfilters  # noqa: E402
from meshfilters import meshset as mds, synthetic  # noqa: E402
from meshfilters.core import svm as core  # noqa: E402
from meshfilters.core.planarity import planarity  # noqa: E402
from meshfilters.core.topology import vertex_adjacency  # noqa: E402
from meshfilters.evaluate import background_scores, segmentation_scores  # noqa: E402

CASES = {
    "figure/cylinder": ("cylinder", "figure"),
    "figure/dome": ("dome", "figure"),
    "figure/turned_up": ("turned_up", "figure"),
    "lettering/plane": ("plane", "lettering"),
    "lettering/cylinder": ("cylinder", "lettering"),
}
FIRST = ["compute_selection_by_relief_coarse_per_vertex", "compute_texcoord_by_relief_plane_per_vertex",
         "generate_relief_background_bspline", "compute_scalar_by_relief_height_per_vertex"]


def _first(scan):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=scan.vertices, face_matrix=scan.faces), "scan")
    t0 = time.perf_counter()
    for name in FIRST:
        meshfilters.apply_filter(ms, name)
    return ms, time.perf_counter() - t0


def run_case(background, relief, n, seed=0, noise_model="normal"):
    scan = synthetic.make_scan(background, relief, n, 0.08, seed, noise_model=noise_model)
    t = scan.truth
    ms, t_first = _first(scan)
    V, F, N = mds.vertices(ms), mds.faces(ms), mds.normals(ms)
    coarse = mds.get_scalar(ms, mds.COARSE) > 0.5
    patch = mds.get_scalar(ms, mds.PATCH) > 0.5
    h = mds.get_quality(ms)
    uv = np.column_stack([mds.get_scalar(ms, mds.FOOT_U), mds.get_scalar(ms, mds.FOOT_V)])
    surf, _ = mds.read_background(ms, "bench")
    eps_first = background_scores(surf, uv, t, coarse, patch)["eps_I"]
    truth = t["label"] == 1
    foot = truth & (np.abs(t["height"]) < 0.04)
    rows = []

    def add(name, pred, secs, eps):
        s = segmentation_scores(pred, truth, t["hidden"])
        keep = ~foot
        s2 = segmentation_scores(pred[keep], truth[keep], t["hidden"][keep])
        rows.append((name, s["iou"], s2["iou"], s["hidden_recall"], eps, secs))

    add("coarse segmentation", coarse, t_first, eps_first)
    sign = 1.0 if np.median(h[coarse & patch]) >= 0 else -1.0
    hs_ = sign * h
    noise = 1.4826 * np.median(np.abs(hs_[patch & ~coarse]))
    for k in (3, 4):
        add(f"threshold h > {k} sigma", (hs_ > k * noise) & patch, 0.0, eps_first)
    A = vertex_adjacency(F, V.shape[0])
    dist = core.distance_to_boundary(V, coarse, A)
    H = core.relief_height_estimate(hs_, coarse & patch)
    e = A.tocoo()
    edge = float(np.median(np.linalg.norm(V[e.row] - V[e.col], axis=1)))
    pl = sign * planarity(V, F, N, 2)
    hsm = core.smoothed(hs_, V, min(1.75 * edge, 0.6))
    for feats in (("u", "v", "h", "l"), ("h",), ("h", "l"), ("hs",)):
        t1 = time.perf_counter()
        X = core.build_features(feats, uv, hs_, pl, hsm, H, 1.0)
        res = core.train_and_classify(X, coarse, dist, 3.3 * H, patch, max_train=4000)
        add("SVM " + ",".join(feats) + " (1 round)", res.label, time.perf_counter() - t1, eps_first)
    ms_svm, _ = _first(scan)
    t1 = time.perf_counter()
    out = meshfilters.apply_filter(ms_svm, "compute_selection_by_relief_svm_per_vertex", boundary="svm")
    secs = time.perf_counter() - t1
    surf, _ = mds.read_background(ms_svm, "bench")
    uv2 = np.column_stack([mds.get_scalar(ms_svm, mds.FOOT_U), mds.get_scalar(ms_svm, mds.FOOT_V)])
    eps_loop = background_scores(surf, uv2, t, coarse, patch)["eps_I"]
    add(f"SVM default + loop ({out['rounds']} rounds)", mds.get_scalar(ms_svm, mds.LABEL) > 0.5, secs, eps_loop)
    t1 = time.perf_counter()
    out = meshfilters.apply_filter(ms, "compute_selection_by_relief_svm_per_vertex")
    secs = time.perf_counter() - t1
    b = out["boundary"]
    add("  + step boundary (the default)", mds.get_scalar(ms, mds.LABEL) > 0.5, secs, eps_loop)
    info = (f"step width {b['step_width']:.3f}, foot {b['foot']:.3f} from the mid-height contour, "
            f"contour wobble {b['wobble']:.3f}, blur {b['blur']:.3f}, reach {b['reach']:.2f}; "
            f"boundary stage {b['seconds']:.2f} s" if "skipped" not in b else "boundary skipped: " + b["skipped"])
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
