"""How many threads the core's KD-tree queries use (meshfilters.core.threads)."""
import multiprocessing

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
