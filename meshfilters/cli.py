"""The ``meshfilters`` command.

    meshfilters run SCRIPT INPUT OUTPUT [--set FILTER.PARAM=VALUE ...] [--quiet] [--overwrite] [--export DIR]
    meshfilters batch SCRIPT INPUT... --out-dir DIR [--jobs N] [--scheduler ADDRESS] [--set ...] [--quiet]
    meshfilters apply SOURCE OUTPUT [--base plane|cylinder|mesh] [--radius R] [--origin X,Y,Z] [--x-dir ..] [--y-dir ..]
                                    [--base-mesh FILE] [--uv-scale S] [--uv-origin U,V]
    meshfilters meshlab-part SCRIPT OUTPUT.mlx
    meshfilters list
    meshfilters info FILTER
    meshfilters synth OUTPUT.ply [--background ...] [--relief ...] [--vertices N] [--noise S] [--seed K] [--engraved]
                      [--noise-model normal|isotropic|correlated] [--flank F] [--coverage C] [--cut U[,V]] [--rim RISE,WIDTH]
                      [--relief-height MM]
                      [--coin [--units mm|pixel [--counts-per-mm N]] [--tilt DEG] [--bowl MM] [--sampling jittered|grid]]
    meshfilters demo [OUTDIR]
    meshfilters study [--background ...] [--noise S] [--out DIR]

Errors are one line on stderr (``meshfilters: error: ...``) and exit status 2;
a batch whose scans ran but some failed exits with 1 (the summary says which).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time

import numpy as np

log = logging.getLogger("meshfilters")


class _Usage(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise _Usage(f"{self.prog}: {message}")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="meshfilters", description="Reverse engineering of reliefs from 3D scans: MeshLab/pymeshlab filters.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a .mlx script (a path or a bundled name: relief, relief_from_quality) on a mesh")
    r.add_argument("script")
    r.add_argument("input")
    r.add_argument("output", help="binary PLY with quality (= height), relief_label and colours (the label in them too)")
    r.add_argument("--set", action="append", default=[], metavar="FILTER.PARAM=VALUE", help="override a parameter (repeatable)")
    r.add_argument("--quiet", action="store_true", help="no stage reports on stderr")
    r.add_argument("--overwrite", action="store_true", help="allow OUTPUT to be the INPUT file")
    r.add_argument("--export", metavar="DIR", help="also write the height map, relief and background meshes, the "
                   "flattened relief, report.json, report.png and project.mlp into DIR (generate_relief_exports)")
    b = sub.add_parser("batch", help="run a script over many scans (files, folders, globs) on N worker processes")
    b.add_argument("script")
    b.add_argument("inputs", nargs="+", help="scan files, folders of scans, or glob patterns")
    b.add_argument("--out-dir", required=True, help="existing folder; each scan is written as <name>.ply")
    b.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    b.add_argument("--scheduler", help="address of a dask.distributed scheduler to run on instead (needs meshfilters[dask])")
    b.add_argument("--set", action="append", default=[], metavar="FILTER.PARAM=VALUE", help="override a parameter (repeatable)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    ap = sub.add_parser("apply", help="put an exported relief (relief_flat.ply or heightmap.json) onto a plane, a cylinder or a parametrised mesh")
    ap.add_argument("source", help="relief_flat.ply or heightmap.json from --export")
    ap.add_argument("output", help="PLY of the relief on the new base (quality = height)")
    ap.add_argument("--base", default="plane", help="plane (default), cylinder, or mesh (--base-mesh)")
    ap.add_argument("--radius", type=float, default=0.0, help="the cylinder's radius (mesh units)")
    ap.add_argument("--origin", default="0,0,0", help="where the relief's origin lands, x,y,z (on the cylinder's surface)")
    ap.add_argument("--x-dir", default="1,0,0", help="direction of the relief's x there (on a cylinder: round the axis)")
    ap.add_argument("--y-dir", default="0,1,0", help="direction of its y (on a cylinder: the axis)")
    ap.add_argument("--base-mesh", help="--base mesh: a mesh with texture coordinates (wedge or vertex) to put it on")
    ap.add_argument("--uv-scale", type=float, default=0.0, help="--base mesh: mesh units per (u, v) unit (default: the chart's mean)")
    ap.add_argument("--uv-origin", default="", help="--base mesh: u,v where the relief's origin lands (default: centred)")
    ap.add_argument("--keep-border", action="store_true",
                    help="keep the border's heights (default: set to 0, so the relief meets the base along its border)")
    mp = sub.add_parser("meshlab-part", help="write a script's MeshLab built-in filters alone, as an .mlx MeshLab runs")
    mp.add_argument("script", help="a .mlx path or a bundled name (relief, relief_from_quality)")
    mp.add_argument("output", help="the .mlx to write")
    sub.add_parser("list", help="list our filters")
    i = sub.add_parser("info", help="describe a filter and its parameters")
    i.add_argument("filter")
    s = sub.add_parser("synth", help="write a ground-truth scan (PLY) and its truth (.truth.npz)")
    s.add_argument("output")
    s.add_argument("--background", help="plane, cylinder (default), dome, turned_up, bottle (wraps 280 degrees round)")
    s.add_argument("--relief", help="figure (default), lettering, plaque, label (bottle only), none")
    s.add_argument("--vertices", type=int, default=150_000)
    s.add_argument("--noise", type=float, help="sigma in mm (default 0.08; 0.01 with --coin)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--engraved", action="store_true")
    s.add_argument("--noise-model", default="normal",
                   help="normal: depth noise along the surface normal (default); isotropic: on all three axes; "
                        "correlated: depth noise shared between neighbours (a filtered height map)")
    s.add_argument("--flank", help="smoothstep (default), smoothstep_wide, bevel, quarter_round, wall, bas_relief")
    s.add_argument("--coverage", type=float, help="crop the patch so the relief covers this share of it")
    s.add_argument("--cut", help="end the scan inside the relief at this share of its box along u (U,V: and v)")
    s.add_argument("--rim", help="turned_up only: its rims' rise and width in mm, RISE,WIDTH (default 6,15)")
    s.add_argument("--aspect", type=float, help="rows of samples this many times as far apart as the samples along "
                                                "them, 0.1-10 (default 1; 3: a line scanner's lines)")
    s.add_argument("--relief-height", type=float, help="the relief's height in mm (default 1; not with --coin)")
    s.add_argument("--coin", action="store_true", help="a coin's face (rim, portrait, legend, date) instead")
    s.add_argument("--units", help="with --coin: mm (default) or pixel (x, y in pixels, z in depth counts)")
    s.add_argument("--counts-per-mm", type=float, help="with --units pixel: depth counts per mm (default 1000: "
                                                       "1 um counts; 1: z in mm)")
    s.add_argument("--tilt", type=float, help="with --coin: tilt in degrees, 0-10 (default 5)")
    s.add_argument("--bowl", type=float, help="with --coin: rise of the field's border in mm (default 0)")
    s.add_argument("--sampling", help="with --coin: jittered (default) or grid (a height map: every vertex on its "
                                      "pixel, z in whole depth counts with --units pixel)")
    d = sub.add_parser("demo", help="generate a ground-truth scan, run 'relief' on it, print the accuracy")
    d.add_argument("outdir", nargs="?", default="meshfilters_demo")
    d.add_argument("--vertices", type=int, default=150_000)
    d.add_argument("--background", default="cylinder")
    d.add_argument("--relief", default="figure")
    d.add_argument("--quiet", action="store_true")
    st = sub.add_parser("study", help="the paper's Fig. 3: eps_B / eps_I over gamma and control nets")
    st.add_argument("args", nargs=argparse.REMAINDER)
    return p


def _parse_overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items:
        key, eq, value = it.partition("=")
        if not eq or "." not in key:
            raise _Usage(f"--set expects FILTER.PARAM=VALUE, got '{it}'")
        out[key.strip()] = value
    return out


def _progress(name: str, seconds: float) -> None:
    log.info("%-52s %7.2f s", name, seconds)


def _check_output(a) -> None:
    """Refuse an output that is the input, in a missing folder or not a PLY, before loading anything."""
    from .errors import InputError

    if os.path.exists(a.output) and os.path.exists(a.input) and os.path.samefile(a.input, a.output) and not a.overwrite:
        raise InputError(f"output '{a.output}' is the input file; pass --overwrite to replace it")
    out_dir = os.path.dirname(os.path.abspath(a.output))
    if not os.path.isdir(out_dir):
        raise InputError(f"output directory '{out_dir}' does not exist")
    if not a.output.lower().endswith(".ply"):
        raise InputError(f"output file '{a.output}' must be a .ply file")
    if getattr(a, "export", None):
        _check_export_dir(a.export)


def _check_export_dir(path: str) -> None:
    """The --export folder can be made (it is made after the run, so a failed run leaves none)."""
    from .errors import InputError

    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(f"--export '{path}' is a file, not a folder; give a folder to write the exports into")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(path) and not os.path.isdir(parent):
        raise InputError(f"--export '{path}': its parent folder '{parent}' does not exist; give a folder in one that does")


def _checked_script(script: str, items: list[str]) -> dict:
    """The overrides, with the script and them checked before any mesh is loaded."""
    from .script import _plan, load_script

    overrides = _parse_overrides(items)
    _plan(load_script(script), overrides)
    return overrides


def cmd_run(a) -> int:
    from .batch import run_file

    _check_output(a)
    run_file(a.script, a.input, a.output, _checked_script(a.script, a.set), progress=_progress,
             export_dir=a.export)
    return 0


def cmd_batch(a) -> int:
    from .batch import expand_inputs, run_batch, summary_table
    from .errors import ParameterError

    if a.jobs is not None and a.jobs < 1:
        raise ParameterError(f"--jobs must be >= 1, got {a.jobs}")
    overrides = _checked_script(a.script, a.set)
    results = run_batch(a.script, expand_inputs(a.inputs), a.out_dir, overrides, a.jobs, a.scheduler,
                        show_progress=not a.quiet)
    print(summary_table(results))
    failed = sum(r.status != "ok" for r in results)
    if failed:
        print(f"meshfilters: {failed} of {len(results)} scans failed (see the table)", file=sys.stderr)
    return 1 if failed else 0


def cmd_list(a) -> int:
    from .registry import all_filters

    for name, spec in sorted(all_filters().items()):
        print(f"{name:52s} {spec.display_name}")
    return 0


def cmd_info(a) -> int:
    from . import print_filter_parameter_list

    print_filter_parameter_list(a.filter)
    return 0


def _check_choice(what, value, choices):
    from .errors import ParameterError

    if value not in choices:
        raise ParameterError(f"--{what} must be one of {', '.join(choices)}; got '{value}'")


def _refuse_given(a, names, why):
    """ParameterError ``--NAME why`` for the first of ``names`` given on the command line."""
    from .errors import ParameterError

    for name in names:
        if getattr(a, name) is not None:
            raise ParameterError(f"--{name.replace('_', '-')} {why}")


def _given(value, default):
    return default if value is None else value


def _synth_scan(a):
    from . import synthetic
    from .synthetic.coins import COUNTS_PER_MM

    if a.coin:
        _refuse_given(a, ("background", "relief", "flank", "coverage", "cut", "rim", "aspect", "relief_height"),
                      "does not apply to --coin")
        _check_choice("units", _given(a.units, "mm"), synthetic.COIN_UNITS)
        _check_choice("sampling", _given(a.sampling, "jittered"), synthetic.COIN_SAMPLINGS)
        if _given(a.units, "mm") != "pixel":
            _refuse_given(a, ("counts_per_mm",), "needs --units pixel")
        return synthetic.make_coin(a.vertices, _given(a.noise, 0.01), a.seed, units=_given(a.units, "mm"),
                                   tilt_deg=_given(a.tilt, 5.0), bowl=_given(a.bowl, 0.0), engraved=a.engraved,
                                   noise_model=a.noise_model, sampling=_given(a.sampling, "jittered"),
                                   counts_per_mm=_given(a.counts_per_mm, COUNTS_PER_MM))
    _refuse_given(a, ("units", "tilt", "bowl", "sampling", "counts_per_mm"), "needs --coin")
    background, relief = _given(a.background, "cylinder"), _given(a.relief, "figure")
    flank = _given(a.flank, "smoothstep")
    _check_choice("background", background, synthetic.BACKGROUNDS)
    _check_choice("relief", relief, synthetic.RELIEFS)
    _check_choice("flank", flank, synthetic.FLANKS)
    return synthetic.make_scan(background, relief, a.vertices, _given(a.noise, 0.08), a.seed, engraved=a.engraved,
                               noise_model=a.noise_model, flank=flank, coverage=a.coverage, cut=_parse_cut(a.cut),
                               rim=_parse_numbers(a.rim, "--rim", "RISE,WIDTH in mm (e.g. 4,20)"),
                               aspect=_given(a.aspect, 1.0), relief_height=_given(a.relief_height, 1.0))


def _parse_numbers(text, option, expected):
    """``option``'s comma-separated numbers as a tuple of floats, None when not given."""
    from .errors import ParameterError

    if text is None:
        return None
    try:
        return tuple(float(s) for s in text.split(","))
    except ValueError:
        raise ParameterError(f"{option} expects {expected}; got {text!r}") from None


def _parse_cut(text):
    """``--cut U[,V]`` as make_scan's ``cut`` (a share, or two), None when not given."""
    shares = _parse_numbers(text, "--cut", "a share U or two, U,V (e.g. 0.5 or 0.5,1)")
    return shares[0] if shares is not None and len(shares) == 1 else shares


def cmd_synth(a) -> int:
    from . import synthetic
    from .errors import ParameterError

    _check_choice("noise-model", a.noise_model, synthetic.NOISE_MODELS)
    if not 1_000 <= a.vertices <= 5_000_000:
        raise ParameterError(f"--vertices must be in [1000, 5000000]; got {a.vertices}")
    if a.noise is not None and not 0 <= a.noise <= 10:
        raise ParameterError(f"--noise must be in [0, 10] mm; got {a.noise}")
    if not a.output.lower().endswith(".ply"):
        raise ParameterError(f"output '{a.output}' must end in .ply")
    scan = _synth_scan(a)
    ply, truth = synthetic.save_scan(scan, a.output)
    print(f"wrote {ply} ({scan.vertices.shape[0]} vertices) and {truth}")
    return 0


def evaluate_output(ms, truth: dict) -> dict:
    """Accuracy of the results on ``ms`` (current mesh) against a synthetic truth."""
    from . import meshset as mds
    from .core.unroll import WorkingCopy
    from .evaluate import background_scores, height_scores, segmentation_scores, working_truth

    idx = mds.get_scalar(ms, mds.INPUT_INDEX)
    idx = np.arange(ms.current_mesh().vertex_number()) if idx is None else idx.astype(np.int64)
    t = {k: (np.asarray(v)[idx] if isinstance(v, np.ndarray) and v.shape[:1] == truth["label"].shape else v)
         for k, v in truth.items()}
    label = mds.get_scalar(ms, mds.LABEL) > 0.5
    coarse = mds.coarse_region(ms, "demo")[0]
    patch = mds.get_scalar(ms, mds.PATCH) > 0.5
    uv = np.column_stack([mds.get_scalar(ms, mds.FOOT_U), mds.get_scalar(ms, mds.FOOT_V)])
    roll = mds.scan_unrolling(ms)  # a wrapped scan's background is a surface on its unrolled copy
    surf, _ = mds.read_background(ms, "demo", WorkingCopy(unrolled=roll))
    out = {"svm": segmentation_scores(label, t["label"] == 1, t["hidden"]),
           "coarse": segmentation_scores(coarse, t["label"] == 1, t["hidden"])}
    out.update(background_scores(surf, uv, working_truth(t, roll), coarse, patch))
    out.update(height_scores(mds.get_quality(ms), mds.vertices(ms), t, patch))
    return out


def cmd_demo(a) -> int:
    import pymeshlab

    from . import meshset as mds
    from . import synthetic
    from .batch import load_scan
    from .export import export
    from .script import run_script
    from .io import save_output

    _check_choice("background", a.background, synthetic.BACKGROUNDS)
    _check_choice("relief", a.relief, synthetic.RELIEFS)
    os.makedirs(a.outdir, exist_ok=True)
    t0 = time.perf_counter()
    scan = synthetic.make_scan(a.background, a.relief, a.vertices, 0.08, 0)
    ply, truth_path = synthetic.save_scan(scan, os.path.join(a.outdir, "scan.ply"))
    _progress(f"ground-truth scan: {a.relief} on {a.background}, {scan.vertices.shape[0]} vertices, "
              "sigma 0.08 mm depth noise", time.perf_counter() - t0)
    ms = pymeshlab.MeshSet()
    load_scan(ms, ply)
    t1 = time.perf_counter()
    run_script(ms, "relief", progress=_progress)
    total = time.perf_counter() - t1
    out = os.path.join(a.outdir, "relief.ply")
    save_output(ms, out, overwrite=True)
    t2 = time.perf_counter()
    export_dir = os.path.join(a.outdir, "export")
    export(mds.extracted(ms, "demo", {"script": "relief", "input": os.path.abspath(ply)}), export_dir, scan_file=out)
    _progress(f"export into {export_dir}", time.perf_counter() - t2)
    res = evaluate_output(ms, scan.truth)
    res["pipeline_seconds"] = total
    print(f"scan      {ply}\ntruth     {truth_path}\nresult    {out}  (quality = height, relief_label, colours)")
    print(f"exports   {export_dir}  (report.png, height map, relief and background meshes, project.mlp)")
    print(f"relief IoU            {res['svm']['iou']:.4f}   (coarse segmentation alone: {res['coarse']['iou']:.4f})")
    print(f"hidden bg recall      {res['svm']['hidden_recall']:.4f}   (coarse: {res['coarse']['hidden_recall']:.4f})")
    print(f"eps_I                 {res['eps_I']:.4f} mm   eps_B {res['eps_B']:.4f} mm")
    print(f"relief height MAE     {res['height_mae']:.4f} mm")
    print(f"pipeline time         {total:.1f} s")
    with open(os.path.join(a.outdir, "accuracy.json"), "w") as fh:
        json.dump(res, fh, indent=1)
    return 0


def _vector(name: str, text: str) -> np.ndarray:
    from .params import numbers_from_text

    return numbers_from_text(text, 3, f"--{name}", "three numbers x,y,z")


def _mesh_base(a):
    import pymeshlab

    from . import meshset as mds
    from .errors import InputError
    from .filters.output import parse_uv_origin
    from .io import load_mesh

    if not a.base_mesh:
        raise InputError("apply: --base mesh needs --base-mesh FILE, a mesh with texture coordinates")
    ms = pymeshlab.MeshSet()
    load_mesh(ms, a.base_mesh)
    return mds.uv_base(ms, f"apply: --base-mesh '{a.base_mesh}'", a.uv_scale, parse_uv_origin(a.uv_origin, "apply: --uv-origin"))


def cmd_apply(a) -> int:
    from .core.apply import Base
    from .export import reapply, write_ply

    _check_choice("base", a.base, ("plane", "cylinder", "mesh"))
    if not a.output.lower().endswith(".ply"):
        from .errors import InputError

        raise InputError(f"output file '{a.output}' must be a .ply file")
    if a.base == "mesh":
        base = _mesh_base(a)
    else:
        base = Base(a.base, _vector("origin", a.origin), _vector("x-dir", a.x_dir), _vector("y-dir", a.y_dir), a.radius)
    V, faces, h = reapply(a.source, base, a.keep_border)
    write_ply(a.output, V, faces, h, comment=f"meshfilters relief on a {a.base}")
    print(f"{a.output}: {len(V)} vertices, {len(faces)} faces on the {a.base}")
    return 0


def cmd_meshlab_part(a) -> int:
    from . import mlx
    from .errors import InputError
    from .script import load_script

    if not a.output.lower().endswith(".mlx"):
        raise InputError(f"output file '{a.output}' must be a .mlx file")
    steps = load_script(a.script).steps
    left = [s.display_name for s in steps if mlx.is_ours(s)]
    mlx.write_script(steps, a.output, meshlab_only=True)
    kept = len(steps) - len(left)
    print(f"{a.output}: {kept} MeshLab filters" + (f"; left out {len(left)} meshfilters filters: {', '.join(left)}"
                                                   if left else ""))
    return 0


def cmd_study(a) -> int:
    from . import study

    return study.main(a.args, prog="meshfilters study")


def main(argv=None) -> int:
    import pymeshlab

    from .core.threads import blas_on_one_thread
    from .errors import MeshfiltersError
    from .resources import keep_freed_memory

    keep_freed_memory()
    blas_on_one_thread()

    try:
        a = _parser().parse_args(argv)
    except _Usage as e:
        print(f"meshfilters: error: {e}", file=sys.stderr)
        return 2
    quiet = getattr(a, "quiet", False)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(logging.WARNING if quiet else logging.INFO)
    log.propagate = False
    try:
        return {"run": cmd_run, "batch": cmd_batch, "list": cmd_list, "info": cmd_info, "synth": cmd_synth, "demo": cmd_demo,
                "apply": cmd_apply, "meshlab-part": cmd_meshlab_part,
                "study": cmd_study}[a.cmd](a)
    except _Usage as e:
        print(f"meshfilters: error: {e}", file=sys.stderr)
        return 2
    except MeshfiltersError as e:
        print(f"meshfilters: error: {e}", file=sys.stderr)
        return 2
    except pymeshlab.PyMeshLabException as e:
        print(f"meshfilters: error: pymeshlab: {str(e).strip().splitlines()[0] if str(e).strip() else e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"meshfilters: error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("meshfilters: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
