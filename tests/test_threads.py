"""How many threads the core's KD-tree queries use (meshfilters.core.threads)."""
import multiprocessing
import threading

import pytest

from meshfilters.core import threads


def test_a_single_run_queries_on_every_core():
    assert threads.query_workers() == threads.EVERY_CORE


def test_a_local_batch_worker_uses_every_core_only_while_its_scan_runs_alone():
    running = multiprocessing.get_context("spawn").Value("i", 0)
    threads.share_cores(running)
    try:
        with threads.batch_scan():
            assert running.value == 1 and threads.query_workers() == threads.EVERY_CORE
            running.value += 1  # another worker's scan starts
            assert threads.query_workers() == 1
            running.value -= 1  # and ends
            assert threads.query_workers() == threads.EVERY_CORE
        assert running.value == 0
    finally:
        threads.share_cores(None)


def test_a_scan_without_a_count_runs_on_one_thread_and_restores_the_setting():
    with threads.batch_scan():
        assert threads.query_workers() == 1
    assert threads.query_workers() == threads.EVERY_CORE


@pytest.fixture
def four_cores(monkeypatch):
    """each_chunk on four threads whatever this machine has (on one core it would run serially)."""
    monkeypatch.setattr(threads, "_cores", lambda: 4)


def test_each_chunk_returns_every_chunks_result_in_order_on_any_number_of_threads(four_cores):
    import numpy as np

    out = np.zeros(1003)

    def work(part):
        out[part] = np.arange(part.start, part.stop) ** 2  # each chunk writes only its own rows
        return part.start

    assert threads.each_chunk(work, 1003, 100) == list(range(0, 1003, 100))
    assert np.array_equal(out, np.arange(1003.0) ** 2)
    with threads.batch_scan():  # one thread: the same results
        out[:] = 0
        assert threads.each_chunk(work, 1003, 100) == list(range(0, 1003, 100))
    assert np.array_equal(out, np.arange(1003.0) ** 2)
    assert threads.each_chunk(work, 0, 100) == []


def test_each_item_returns_every_items_result_in_order(four_cores):
    assert threads.each_item(lambda x: x * x, range(7)) == [x * x for x in range(7)]
    assert threads.each_item(lambda x: x, []) == []


def test_each_chunk_nested_runs_serially_and_queries_on_one_thread(four_cores):
    import threading

    seen, outer_threads = [], set()

    def inner(part):
        seen.append((threads.query_workers(), threading.get_ident()))
        return part.stop - part.start

    def outer(part):
        me = threading.get_ident()
        outer_threads.add(me)
        n = sum(threads.each_chunk(inner, part.stop - part.start, 3))
        assert threads.chunk_threads() == 1
        return n

    assert sum(threads.each_chunk(outer, 40, 10)) == 40
    assert {w for w, _ in seen} == {1}  # inside a pool's chunk the cores are taken already
    assert {t for _, t in seen} <= outer_threads  # the inner chunks ran on their outer chunk's thread
    assert threading.get_ident() not in outer_threads


def test_each_chunk_raises_a_chunks_error(four_cores):
    def work(part):
        if part.start == 20:
            raise ValueError("chunk 20")
        return part.start

    with pytest.raises(ValueError, match="chunk 20"):
        threads.each_chunk(work, 50, 10)


def test_foot_points_are_the_same_bytes_on_one_thread_and_on_every_core(four_cores):
    import numpy as np
    from meshfilters.core.bspline import BSplineSurface, foot_points

    rng = np.random.default_rng(3)
    ctrl = np.zeros((8, 8, 3))
    ctrl[..., 0], ctrl[..., 1] = np.meshgrid(np.linspace(0, 10, 8), np.linspace(0, 10, 8), indexing="ij")
    ctrl[..., 2] = rng.normal(0, 0.5, (8, 8))
    surf = BSplineSurface(ctrl)
    uv = rng.uniform(0, 1, (5000, 2))
    P = surf.evaluate(uv) + rng.normal(0, 0.1, (5000, 3))
    many = foot_points(surf, P, uv, chunk=512)
    with threads.batch_scan():
        one = foot_points(surf, P, uv, chunk=512)
    assert np.array_equal(many.uv, one.uv) and np.array_equal(many.points, one.points)
    assert np.array_equal(many.normals, one.normals) and many.iterations == one.iterations


def test_a_scan_without_a_count_is_on_one_thread_only_on_its_own_thread():
    """A dask worker may run scans on several threads: one scan's setting is its thread's own."""
    inside, release, seen = threading.Event(), threading.Event(), {}

    def scan():
        with threads.batch_scan():
            seen["scan"] = threads.query_workers()
            inside.set()
            release.wait(5)

    th = threading.Thread(target=scan)
    th.start()
    inside.wait(5)
    seen["other"] = threads.query_workers()  # another thread, while the scan runs
    release.set()
    th.join()
    assert seen == {"scan": 1, "other": threads.EVERY_CORE}


def test_overlapping_blas_limits_lift_only_when_the_last_one_ends():
    from threadpoolctl import threadpool_info

    def blas_threads():
        return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]

    before = blas_threads()
    a, b = threads.one_blas_thread(), threads.one_blas_thread()
    a.__enter__()
    b.__enter__()
    a.__exit__(None, None, None)  # the first one out: the other still needs its limit
    assert all(n == 1 for n in blas_threads()) and threads._blas_users == 1
    b.__exit__(None, None, None)
    assert blas_threads() == before and threads._blas_users == 0
