"""Worker processes that cannot hang the caller: a dead worker raises, leaving early kills them."""

import multiprocessing
import os
import threading
import time

import pytest

from fleetform._parallel import WorkerDied, in_worker, map_in_processes

pytestmark = pytest.mark.skipif(
    not hasattr(os, "fork") or threading.active_count() > 1,
    reason="forked workers need a single-threaded Linux/Unix process",
)


def _square(x):
    return x * x, in_worker()


def _die_on_three(x):
    if x == 3:
        os._exit(1)  # as the kernel's out-of-memory killer would end it
    return x


def _slow_after_first(x):
    if x > 0:
        time.sleep(60)
    return x


def test_results_come_in_order_from_workers():
    got = list(map_in_processes(_square, range(20), 2, what="a test", chunksize=3))
    assert got == [(x * x, True) for x in range(20)]
    assert not in_worker()
    assert multiprocessing.active_children() == []


def test_a_dead_worker_raises_instead_of_hanging():
    with pytest.raises(WorkerDied, match="a worker process of a test died") as exc:
        list(map_in_processes(_die_on_three, range(8), 2, what="a test"))
    assert isinstance(exc.value, MemoryError)
    assert multiprocessing.active_children() == []


def test_leaving_early_kills_the_workers_at_once():
    t0 = time.monotonic()
    results = map_in_processes(_slow_after_first, range(4), 2, what="a test")
    assert next(results) == 0
    results.close()  # as Ctrl-C or SIGTERM would leave the loop: the others sleep 60 s
    assert time.monotonic() - t0 < 30  # not after their 60 s sleeps
    assert multiprocessing.active_children() == []
