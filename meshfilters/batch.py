"""``meshfilters batch``: one script over many scans, on every core or a dask cluster.

Each scan runs in its own worker process exactly as ``meshfilters run`` runs
it (:func:`run_file`), so ``DIR/<name>.ply`` holds the same bytes a single run
writes.  Every output is written atomically (temporary file + rename): a
killed batch, or two batches writing into one folder, leave whole files or
none.  A scan that fails is reported in the summary and the others go on.

Workers are started with ``spawn`` (no fork of a process whose BLAS threads
are running); each imports the package once and then takes scan after scan.
"""
from __future__ import annotations

import glob
import itertools
import json
import logging
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass

from .atomic import atomic_path
from .core.coarse import SIGN_NAME
from .errors import InputError

#: File extensions a folder given as input is searched for (meshes pymeshlab reads).
MESH_EXTENSIONS = (".ply", ".obj", ".stl", ".off", ".wrl", ".3ds", ".ptx", ".vmi", ".x3d", ".dae", ".gltf", ".glb")

#: Name of the summary written next to the outputs.
SUMMARY_NAME = "batch_summary.json"

@dataclass
class ScanResult:
    """One scan of a batch: ``status`` 'ok' or 'failed' (``error`` says why, in one line)."""

    input: str
    output: str
    status: str
    vertices: int = 0
    relief_share: float = float("nan")
    eps_B: float = float("nan")
    seconds: float = 0.0
    error: str = ""
    sign: str = ""  # the relief's sign as the coarse step read it: 'raised', 'engraved' ('' without one)
    sign_guessed: bool = False  # ... for want of evidence (the coarse filter's ``sign_guessed``)


def sign_read(steps: list[dict]) -> tuple[str, bool]:
    """(the relief's sign as a script's coarse step read it, 'raised' or
    'engraved' ('' without one); whether it was a guess)."""
    from .filters.coarse import GUESSED_KEY

    coarse = [r for r in steps if GUESSED_KEY in r]
    if not coarse:
        return "", False
    return SIGN_NAME.get(int(coarse[-1]["sign"]), ""), bool(coarse[-1][GUESSED_KEY])


def expand_inputs(items: list[str]) -> list[str]:
    """Files, folders (their mesh files, sorted) and glob patterns, in order, without repeats."""
    out: list[str] = []
    for it in items:
        if os.path.isdir(it):
            found = sorted(os.path.join(it, f) for f in os.listdir(it) if f.lower().endswith(MESH_EXTENSIONS))
        elif os.path.exists(it):
            found = [it]
        else:
            found = sorted(glob.glob(it))
            if not found:
                raise InputError(f"batch input '{it}' is not a file, a folder or a pattern that matches files")
        out.extend(f for f in found if f not in out)
    if not out:
        raise InputError("batch: no input scans (the folders given hold no mesh files)")
    return out


def output_paths(inputs: list[str], out_dir: str) -> list[str]:
    """``out_dir/<name>.ply`` for each input; two inputs of one name are refused."""
    if not os.path.isdir(out_dir):
        raise InputError(f"batch: output folder '{out_dir}' does not exist; create it first")
    outs, seen = [], {}
    for path in inputs:
        out = os.path.join(out_dir, os.path.splitext(os.path.basename(path))[0] + ".ply")
        if out in seen:
            raise InputError(f"batch: '{seen[out]}' and '{path}' would both write '{out}'; rename one")
        if os.path.exists(out) and os.path.samefile(out, path):
            raise InputError(f"batch: output '{out}' is the input file; choose another --out-dir")
        seen[out] = path
        outs.append(out)
    return outs


def load_scan(ms, path: str) -> None:
    """Load ``path`` into ``ms`` with each vertex's index in the file (``input_vertex``)."""
    import numpy as np

    from . import meshset as mds
    from .io import load_mesh

    load_mesh(ms, path)
    if mds.get_scalar(ms, mds.INPUT_INDEX) is None:
        mds.set_scalar(ms, mds.INPUT_INDEX, np.arange(ms.current_mesh().vertex_number(), dtype=np.float64))


def run_file(script: str, input_path: str, output_path: str, overrides: dict, progress=None,
             export_dir: str | None = None) -> list[dict]:
    """What ``meshfilters run`` does to one file: load (memory checked first),
    run the script, save atomically, and with ``export_dir`` write the
    exports there (:mod:`meshfilters.export`).  Returns the script's per-step
    results and, last, ``{"vertices", "relief_share"}``."""
    import pymeshlab

    from . import meshset as mds
    from .core.memo import clear_all
    from .io import save_output
    from .resources import check_memory, check_memory_from_header
    from .script import run_script

    check_memory_from_header(input_path)
    ms = pymeshlab.MeshSet()
    t0 = time.perf_counter()
    load_scan(ms, input_path)
    if progress:
        progress(f"load {os.path.basename(input_path)} ({ms.current_mesh().vertex_number()} vertices)",
                 time.perf_counter() - t0)
    check_memory(ms.current_mesh().vertex_number(), f"input file '{input_path}'")
    try:
        results = run_script(ms, script, overrides=overrides, progress=progress)
    finally:
        clear_all()  # what the filters shared (core.memo) is this scan's only
    t0 = time.perf_counter()
    save_output(ms, output_path, overwrite=True)
    if progress:
        progress(f"save {os.path.basename(output_path)}", time.perf_counter() - t0)
    if export_dir:
        from .export import export

        t0 = time.perf_counter()
        report = {"script": script, "input": os.path.abspath(input_path), "output": os.path.abspath(output_path),
                  "steps": results}
        meta = export(mds.extracted(ms, "--export", report), export_dir, scan_file=output_path)
        if progress:
            progress(f"export into {export_dir} (height map {meta['cols']} x {meta['rows']}, pixel "
                     f"{meta['pixel']:.3g})", time.perf_counter() - t0)
    label = mds.get_scalar(ms, mds.LABEL)
    results.append({"vertices": ms.current_mesh().vertex_number(),
                    "relief_share": float((label > 0.5).mean()) if label is not None else float("nan")})
    return results


def _one(script: str, input_path: str, output_path: str, overrides: dict) -> ScanResult:
    """A worker's job: one scan, its failure caught and said in one line."""
    import pymeshlab

    from .errors import MeshfiltersError

    from .core.threads import batch_scan

    logging.getLogger("meshfilters").setLevel(logging.WARNING)
    t0 = time.perf_counter()
    res = ScanResult(input_path, output_path, "ok")
    try:
        with batch_scan():  # the workers share the cores
            steps = run_file(script, input_path, output_path, overrides)
    except (MeshfiltersError, pymeshlab.PyMeshLabException, OSError, MemoryError) as e:
        res.status, res.error = "failed", (str(e).strip().splitlines() or [type(e).__name__])[0]
    else:
        fits = [r for r in steps if "eps_B" in r]
        res.vertices, res.relief_share = steps[-1]["vertices"], steps[-1]["relief_share"]
        res.eps_B = float(fits[-1]["eps_B"]) if fits else float("nan")
        res.sign, res.sign_guessed = sign_read(steps)
    res.seconds = time.perf_counter() - t0
    return res


def _start_worker(running) -> None:
    """A local batch's worker: freed memory kept for reuse, BLAS on one
    thread, and the count of running scans that decides its queries' threads
    shared."""
    from .core.threads import blas_on_one_thread, share_cores
    from .resources import keep_freed_memory

    keep_freed_memory()
    blas_on_one_thread()
    share_cores(running)


def _local(jobs: int, tasks):
    """The results as the worker processes finish them.  Stopped early (Ctrl-C),
    the scans not started are dropped and the running ones finish their
    files: whole outputs or none, and no temporary file left."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    running = ctx.Value("i", 0)
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_start_worker, initargs=(running,))
    pending = iter(tasks)
    try:
        # one scan per worker in flight: the pool queues whatever it is given
        # beyond its workers where no cancel reaches it
        running = {pool.submit(_one, *t) for t in itertools.islice(pending, jobs)}
        while running:
            done, running = wait(running, return_when=FIRST_COMPLETED)
            for f in done:
                nxt = next(pending, None)
                if nxt is not None:
                    running.add(pool.submit(_one, *nxt))
                yield f.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


#: Seconds to wait for a dask scheduler to answer.
SCHEDULER_TIMEOUT = 5


def _dask(address: str, tasks):
    """Connect to the scheduler now (a wrong address fails before anything is
    drawn); the results as the cluster finishes them."""
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise InputError("batch --scheduler needs dask.distributed: pip install 'meshfilters[dask]'") from None
    try:
        client = Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"batch --scheduler: no dask scheduler at '{address}' ({e})") from None

    def stream():
        with client:
            futures = [client.submit(_one, *t, pure=False) for t in tasks]
            for f in dask_completed(futures):
                yield f.result()
    return stream()


def run_batch(script: str, inputs: list[str], out_dir: str, overrides: dict, jobs: int | None = None,
              scheduler: str | None = None, show_progress: bool = True) -> list[ScanResult]:
    """Run ``script`` over ``inputs`` into ``out_dir`` (module notes).  Returns
    one :class:`ScanResult` per input, in input order, and writes them to
    ``out_dir/batch_summary.json``."""
    from tqdm import tqdm

    outs = output_paths(inputs, out_dir)
    tasks = [(script, i, o, overrides) for i, o in zip(inputs, outs)]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(tasks)))
    stream = _dask(scheduler, tasks) if scheduler else _local(jobs, tasks)
    done = {}
    with tqdm(total=len(tasks), unit="scan", disable=not show_progress, leave=False) as bar:
        for r in stream:
            done[r.input] = r
            bar.set_postfix_str(os.path.basename(r.input), refresh=False)
            bar.update(1)
    results = [done[i] for i in inputs]
    with atomic_path(os.path.join(out_dir, SUMMARY_NAME)) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump([asdict(r) for r in results], fh, indent=1)
    return results


def summary_table(results: list[ScanResult]) -> str:
    """The batch's summary as a Markdown table, failures with their reason."""
    rows = ["| scan | status | vertices | relief share | sign | eps_B | seconds |", "|---|---|---|---|---|---|---|"]
    for r in results:
        status = r.status if r.status == "ok" else f"failed: {r.error}"
        sign = f"{r.sign} (guessed)" if r.sign_guessed else r.sign
        rows.append(f"| {os.path.basename(r.input)} | {status} | {r.vertices} | {r.relief_share:.3f} | {sign} | "
                    f"{r.eps_B:.4g} | {r.seconds:.1f} |")
    return "\n".join(rows)
