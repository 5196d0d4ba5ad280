"""What a run will need of the machine, checked before the expensive stages."""
from __future__ import annotations

import os

from .errors import InputError

#: Peak memory of `meshfilters run relief`, measured by benchmarks/bench_speed.py
#: on the generator's scans (100k vertices: 0.38 GB; 400k: 0.72 GB; 2M: 2.38 GB):
#: a fixed part (the interpreter, pymeshlab, scipy, scikit-learn) and a part per vertex.
BASE_BYTES = 270e6
BYTES_PER_VERTEX = 1.06e3
#: The estimate is checked with this margin, for scans less regular than the generator's.
SAFETY = 1.25


def peak_bytes(n_vertices: int) -> float:
    """The estimated peak memory of the relief pipeline on ``n_vertices``."""
    return BASE_BYTES + BYTES_PER_VERTEX * n_vertices


def available_bytes() -> float | None:
    """Memory available to a new process (Linux: MemAvailable), or None where unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(n_vertices: int, what: str, available: float | None = None) -> None:
    """Refuse, in one line, a run whose estimated peak memory exceeds what the
    machine has free (instead of the kernel's out-of-memory killer half-way)."""
    free = available_bytes() if available is None else available
    need = SAFETY * peak_bytes(n_vertices)
    if free is not None and need > free:
        raise InputError(f"{what} has {n_vertices} vertices; the relief pipeline needs about {need / 1e9:.1f} GB "
                         f"at that size and {free / 1e9:.1f} GB are available; simplify the scan (MeshLab: "
                         "Simplification: Quadric Edge Collapse Decimation) or run it on a machine with more memory")


def check_memory_from_header(path: str) -> None:
    """A PLY file's vertex count is in its header: check the memory before loading it."""
    from .io import ply_vertex_count

    n = ply_vertex_count(path) if path.lower().endswith(".ply") and os.path.isfile(path) else None
    if n is not None:
        check_memory(n, f"input file '{path}'")


#: glibc's mallopt parameters (malloc.h) and what the command line sets them
#: to.  numpy frees and reallocates arrays of a few MB dozens of times a stage;
#: by default each comes from a fresh mmap whose pages fault in again (costly
#: in a virtual machine: 15.4 s -> 12.5 s for a 100k run measured here).  Kept
#: on the heap and not trimmed, the pages are reused.  The peak memory grows by
#: about the pad (373 -> 404 MB at 100k).
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's maximum on 64-bit (DEFAULT_MMAP_THRESHOLD_MAX)
TRIM_THRESHOLD = 1024 * 1024 * 1024
TOP_PAD = 64 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Ask glibc's allocator to keep freed memory for reuse (see
    :data:`M_MMAP_THRESHOLD`).  For our own processes (the command line, the
    batch workers), never on import: a host application's allocator is its
    own.  Returns whether it took effect (False off glibc)."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):
        return False
    if mallopt is None:
        return False
    done = [mallopt(k, v) == 1 for k, v in ((M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_TRIM_THRESHOLD, TRIM_THRESHOLD),
                                            (M_TOP_PAD, TOP_PAD))]  # each on its own: one refused leaves the others
    return all(done)
