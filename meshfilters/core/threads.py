"""How many threads the core's parallel steps use.

Nearest-neighbour queries and the chunked numpy loops (:func:`each_chunk`:
foot points, local-linear smoothing, surface evaluation): every core for one
run; in a batch, every core only while a worker's scan is the only one
running.  numpy releases the interpreter lock inside its array operations,
so two threads on 16k-point chunks of the foot-point projection ran 1.8 x
faster at 2M points on this 2-core machine, with the same bytes (each chunk
writes only its own rows).  BLAS: one thread in our
own processes (:func:`blas_on_one_thread`): its products here are small
(16 x 16 blocks, 16k x 4 panels), and its idle threads spin, so two runs side
by side on this 2-core machine took 22 s each against 9.4 s alone (10 s with
one BLAS thread; alone it made no difference)."""
from __future__ import annotations

import contextlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor

from threadpoolctl import ThreadpoolController

#: cKDTree's ``workers`` outside a batch (-1: every core).
EVERY_CORE = -1

_running = None  # a local batch's count of scans running (a shared multiprocessing.Value)
_controller = None
_pool_thread = threading.local()  # .inside: a chunk of each_chunk runs on this thread
_scan_thread = threading.local()  # .alone: a scan without a count (a dask worker's) runs on this thread


def query_workers() -> int:
    """The ``workers`` argument of the core's KD-tree queries (1 inside a
    chunk of :func:`each_chunk`, whose threads already use the cores, and in
    a scan of :func:`batch_scan` without a count)."""
    if getattr(_pool_thread, "inside", False) or getattr(_scan_thread, "alone", False):
        return 1
    if _running is not None:
        return EVERY_CORE if _running.value <= 1 else 1
    return EVERY_CORE


def _cores() -> int:
    """The cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def chunk_threads() -> int:
    """The threads :func:`each_chunk` runs its chunks on now (callers size
    their chunks' work space by it: the memory stays that of one thread)."""
    return _cores() if query_workers() == EVERY_CORE else 1


def each_chunk(work, n: int, chunk: int) -> list:
    """``work(slice)`` for the consecutive slices of ``range(n)`` of length
    ``chunk`` (the last shorter); their results in order.  On
    :func:`chunk_threads` threads, or (nested in another :func:`each_chunk`)
    one after another.  ``work`` must write only its own slice of any shared
    output, so the result never depends on the threads."""
    parts = [slice(lo, min(n, lo + chunk)) for lo in range(0, n, max(1, int(chunk)))]
    threads = min(len(parts), chunk_threads())
    if threads <= 1:
        return [work(s) for s in parts]

    def inside(s):
        _pool_thread.inside = True
        try:
            return work(s)
        finally:
            _pool_thread.inside = False

    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(inside, parts))


def each_item(work, items) -> list:
    """``[work(x) for x in items]`` on :func:`each_chunk`'s threads, one item a
    chunk (a few coarse pieces of work: the held-out copies of the
    background's choice, its control nets); the results in order."""
    items = list(items)
    return [r for part in each_chunk(lambda s: [work(x) for x in items[s]], len(items), 1) for r in part]


def share_cores(running) -> None:
    """A local batch's worker process: ``running`` (multiprocessing.Value('i'))
    counts the scans its workers are running (:func:`batch_scan`)."""
    global _running
    _running = running


@contextlib.contextmanager
def batch_scan():
    """One scan of a batch worker: counted among the running ones in a local
    batch; without a count (a dask worker, beside others on its machine) on
    one thread, BLAS too, until the scan ends (per thread: a dask worker may
    run scans on several threads at once).  The rounding of every result is
    the same either way."""
    if _running is None:  # a host's process: its own limits are back after the scan
        _scan_thread.alone = True
        try:
            with one_blas_thread():
                yield
        finally:
            _scan_thread.alone = False
        return
    with _running.get_lock():
        _running.value += 1
    try:
        yield
    finally:
        with _running.get_lock():
            _running.value -= 1


def _threads() -> ThreadpoolController:
    """The BLAS thread-pool controller, made once: finding the libraries costs
    5 ms a call (over a hundred small solves a scan)."""
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller


_blas_lock = threading.Lock()
_blas_users = 0
_blas_limiter = None


@contextlib.contextmanager
def one_blas_thread():
    """A context with BLAS on one thread (for tiny systems, where BLAS threads
    only contend).  Counted: contexts that overlap on several threads share
    one limit, which the last one out lifts (each restoring what it found
    would leave the limit of whichever started second)."""
    global _blas_users, _blas_limiter
    with _blas_lock:
        _blas_users += 1
        if _blas_users == 1:
            _blas_limiter = _threads().limit(limits=1)
    try:
        yield
    finally:
        with _blas_lock:
            _blas_users -= 1
            if _blas_users == 0:
                _blas_limiter.restore_original_limits()
                _blas_limiter = None


_process_limit = None


def blas_on_one_thread() -> None:
    """BLAS on one thread for the rest of this process.  For our own processes
    (the command line, the batch workers), never on import: a host
    application's thread pools are its own."""
    global _process_limit
    if _process_limit is None:
        _process_limit = _threads().limit(limits=1)  # kept: the limit lasts while the limiter does
