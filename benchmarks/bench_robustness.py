"""Robustness benchmark (issue 9): flank x background x shape, coins and high coverage.

    python benchmarks/bench_robustness.py [--vertices 100000] [--backgrounds plane,dome,turned_up,cylinder]
                                          [--shapes figure,lettering] [--no-coins] [--only TEXT]

Every scan is a ground-truth scan of ``meshfilters.synthetic`` (the generator's
default noise, but for four rows at :data:`LOW_NOISE`; five rows sampled in
scan lines, :data:`LINE_CASES`; four reliefs of :data:`LOW_RELIEF`, under the
vertex spacing, at a tenth of their height in noise, :data:`LOW_RELIEF_CASES`).  Each cell reports IoU of the relief / recall of hidden
background for:

- ``oracle``: the best single threshold on the heights over the *exact*
  background (from the truth), a per-vertex classifier that knows the background;
- ``svm``: the pipeline with the SVM's own boundary (no step stage);
- ``step:smooth``: the step stage restricted to the smoothstep family (as it
  was before the families; its other guards stay);
- ``default``: the pipeline as shipped (the step family chosen by its fit).

A stage that stops says why in the cell.  The table is Markdown, for the README.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from meshfilters import synthetic  # noqa: E402
from meshfilters.core import BoundaryOptions, ReliefOptions, extract_relief, place_boundary  # noqa: E402
from meshfilters.errors import MeshfiltersError  # noqa: E402
from meshfilters.evaluate import segmentation_scores, threshold_oracle  # noqa: E402

COIN_CASES = (("mm", 0.0, 0.0), ("mm", 8.0, 0.0), ("mm", 5.0, 1.0), ("pixel", 0.0, 0.0), ("pixel", 8.0, 0.0),
              ("pixel", 5.0, 1.0))
COVERAGE_CASES = (0.5, 0.7, 0.8, 0.9)
#: The issue's largest relief share (about 70 %) on the curved backgrounds too: at 60k the plaque there
#: was read with the wrong sign on the cylinder (both ways) and the dome (engraved), where the plane's was right.
CURVED_COVERAGE = 0.7
CURVED_COVERAGE_BACKGROUNDS = ("dome", "turned_up", "cylinder")
#: Every other row is at the generator's 0.08 mm; real scanners give less.  At 0.02-0.04 mm the figure
#: on the tray gives IoU 0.000 (its rims read as the relief) and at 0.02 the smoothstep steps read as ramps.
LOW_NOISE = 0.02
LOW_NOISE_CASES = (("figure", "plane"), ("lettering", "plane"), ("figure", "turned_up"), ("lettering", "turned_up"))
#: Reliefs that run off the scan's edge (``make_scan(cut=...)``: a partial scan of a large relief), into its
#: corner: a review found the figure cut so on the plane read engraved (IoU 0.06 at 30k).
CUT_CASES = (("figure", "plane", (0.5, 1.0)), ("lettering", "plane", (0.5, 1.0)), ("plaque", "plane", (0.3, 1.0)),
             ("figure", "dome", (0.5, 1.0)))
#: Gentler trays than the generator's default (rims rising 6 mm over 15): ``make_scan(rim=(rise, width))``.
#: At 0.08 mm the figure on them gives IoU 0.16 (the local pass reads the rims as the relief).
RIM_CASES = (("figure", (4.0, 20.0)), ("figure", (3.0, 25.0)), ("lettering", (4.0, 20.0)))
#: A line scanner's sampling (``make_scan(aspect=...)``): rows 3 times as far
#: apart as the samples along them, the lines along s (3) or along t (1/3).
LINE_CASES = (("figure", "plane", 3.0), ("lettering", "plane", 3.0), ("lettering", "plane", 1 / 3),
              ("figure", "cylinder", 3.0), ("lettering", "cylinder", 3.0))

#: Reliefs lower than the vertex spacing (``make_scan(relief_height=...)``, the noise scaled with them):
#: 0.05 mm at 0.28-0.32 mm spacings (100k), where training strips 3.3 relief heights wide held no vertex.
LOW_RELIEF, LOW_RELIEF_NOISE = 0.05, 0.005
LOW_RELIEF_CASES = (("figure", "plane"), ("lettering", "cylinder"), ("figure", "dome"), ("figure", "turned_up"))


def run_scan(scan) -> dict:
    """Scores of the oracle and of each setting of the boundary stage."""
    t = scan.truth
    truth = t["label"] == 1
    out = {"oracle": threshold_oracle(scan.vertices, t)}
    t0 = time.perf_counter()
    try:
        res = extract_relief(scan.vertices, scan.faces, options=ReliefOptions(boundary=None))
    except MeshfiltersError as e:
        return dict(out, error=str(e))
    out["svm"] = segmentation_scores(res.label, truth, t["hidden"])
    ref = res.refinement
    working = res.depth.to_working(res.scan_points(scan.vertices))  # the stages' own copy (spikes repaired, a depth map's z in x's units)
    for name, profiles in (("step:smooth", ("smoothstep",)), ("default", None)):
        opts = BoundaryOptions() if profiles is None else BoundaryOptions(profiles=profiles)
        b = place_boundary(working, scan.faces, ref.surface, ref.foot_uv, res.sign * ref.height, ref.label,
                           res.patch, ref.relief_height, opts)
        out[name] = segmentation_scores(b.label, truth, t["hidden"])
        out[name]["note"] = b.fit.profile if b.fit is not None else "kept: " + b.reason.split(" (")[0]
    out["seconds"] = time.perf_counter() - t0
    return out


def cell(s: dict) -> str:
    return f"{s['iou']:.3f} / {s['hidden_recall']:.3f}"


def row(name: str, r: dict) -> str:
    if "error" in r:
        return f"| {name} | {cell(r['oracle'])} | stops: {r['error'][:110]} | | |"
    note = r["default"]["note"]
    return (f"| {name} | {cell(r['oracle'])} | {cell(r['svm'])} | {cell(r['step:smooth'])} | "
            f"**{cell(r['default'])}** ({note}) |")


def scans(a):
    """(name, a function that builds the scan) for every case of the benchmark."""
    for bg in a.backgrounds.split(","):
        for shape in a.shapes.split(","):
            for flank in synthetic.FLANKS:
                yield (f"{shape} / {bg} / {flank}",
                       lambda bg=bg, shape=shape, flank=flank: synthetic.make_scan(bg, shape, a.vertices, 0.08, a.seed,
                                                                                   flank=flank))
    for cov in COVERAGE_CASES:
        yield (f"plaque / plane / coverage {cov}",
               lambda cov=cov: synthetic.make_scan("plane", "plaque", a.vertices, 0.08, a.seed, coverage=cov))
    for bg in CURVED_COVERAGE_BACKGROUNDS:
        yield (f"plaque / {bg} / coverage {CURVED_COVERAGE}",
               lambda bg=bg: synthetic.make_scan(bg, "plaque", a.vertices, 0.08, a.seed, coverage=CURVED_COVERAGE))
    for shape, bg in LOW_NOISE_CASES:
        yield (f"{shape} / {bg} / smoothstep / noise {LOW_NOISE:g}",
               lambda shape=shape, bg=bg: synthetic.make_scan(bg, shape, a.vertices, LOW_NOISE, a.seed))
    for shape, bg, cut in CUT_CASES:
        yield (f"{shape} / {bg} / cut {cut[0]:g} x {cut[1]:g}",
               lambda shape=shape, bg=bg, cut=cut: synthetic.make_scan(bg, shape, a.vertices, 0.08, a.seed, cut=cut))
    for shape, rim in RIM_CASES:
        yield (f"{shape} / turned_up / rim {rim[0]:g} over {rim[1]:g}",
               lambda shape=shape, rim=rim: synthetic.make_scan("turned_up", shape, a.vertices, 0.08, a.seed, rim=rim))
    for shape, bg, aspect in LINE_CASES:
        yield (f"{shape} / {bg} / scan lines along {'s' if aspect > 1 else 't'}, {max(aspect, 1 / aspect):g}x apart",
               lambda shape=shape, bg=bg, aspect=aspect: synthetic.make_scan(bg, shape, a.vertices, 0.08, a.seed,
                                                                             aspect=aspect))
    for shape, bg in LOW_RELIEF_CASES:
        yield (f"{shape} / {bg} / relief {LOW_RELIEF:g} mm, noise {LOW_RELIEF_NOISE:g}",
               lambda shape=shape, bg=bg: synthetic.make_scan(bg, shape, a.vertices, LOW_RELIEF_NOISE, a.seed,
                                                              relief_height=LOW_RELIEF))
    if a.coins:
        for units, tilt, bowl in COIN_CASES:
            yield (f"coin / {units} / tilt {tilt:g} bowl {bowl:g}",
                   lambda units=units, tilt=tilt, bowl=bowl: synthetic.make_coin(a.vertices, seed=a.seed, units=units,
                                                                                 tilt_deg=tilt, bowl=bowl))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--backgrounds", default="plane,dome,turned_up,cylinder")
    ap.add_argument("--shapes", default="figure,lettering")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-coins", dest="coins", action="store_false")
    ap.add_argument("--only", default="", help="run only the scans whose name contains this (e.g. 'coin')")
    a = ap.parse_args(argv)
    print(f"# {' '.join(sys.argv)}  (nproc {os.cpu_count()}, {a.vertices} vertices, seed {a.seed})\n")
    print("| scan | oracle | svm | step: smoothstep only | default |")
    print("|---|---|---|---|---|")
    for name, build in scans(a):
        if a.only in name:
            print(row(name, run_scan(build())), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
