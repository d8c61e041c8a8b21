"""Work over worker processes that cannot hang: a worker that dies raises, a stop stops them all.

``multiprocessing.Pool`` replaces a worker killed by the kernel (out of memory) and waits forever
for the task it held; ``concurrent.futures.ProcessPoolExecutor`` notices and breaks. What the
executor lacks (before Python 3.14) is a way to stop its workers at once on Ctrl-C or SIGTERM: it
lets them finish what they hold (one run of a study can take minutes). ``map_in_processes`` kills
them, by their own handles, and its workers ignore Ctrl-C (the caller stops them) and take
SIGTERM's and SIGHUP's default action (a handler inherited through fork would not end them).
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Generator, Iterable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FuturesTimeout
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.context import BaseContext
from multiprocessing.process import BaseProcess
from typing import TypeVar

from fleetform._io import STOP_SIGNALS, stops_seen

__all__ = ["WorkerDied", "in_worker", "map_in_processes", "may_fork"]

_T = TypeVar("_T")
_R = TypeVar("_R")

_IN_WORKER = False  # set in each worker process by its initializer


class WorkerDied(MemoryError):
    """A worker process died before it answered: killed by the kernel, most often for memory."""


def in_worker() -> bool:
    """Whether this process is a worker of ``map_in_processes`` (which then does not nest)."""
    return _IN_WORKER


def may_fork(workers: int, tasks: int) -> bool:
    """Forked workers help and are safe here: more than one of each, Linux, not a worker already,
    and no other thread (a fork copies only the calling thread, and the locks the others hold)."""
    return (
        workers > 1
        and tasks > 1
        and sys.platform == "linux"
        and not in_worker()
        and threading.active_count() == 1
    )


def _start_worker(parent: int) -> None:
    global _IN_WORKER
    _IN_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
    _end_with(parent)  # a study killed by SIGKILL (the OOM killer) takes its workers with it


def _workers(pool: ProcessPoolExecutor, before: set[int | None]) -> list[BaseProcess]:
    """The pool's worker processes: its own handles (CPython has kept them in ``_processes``
    since 3.2), else the children started since ``before`` was taken."""
    own = getattr(pool, "_processes", None)
    if isinstance(own, dict):
        return list(own.values())
    return [p for p in multiprocessing.active_children() if p.pid not in before]


def _apply(fn: Callable[[_T], _R], chunk: list[_T]) -> list[_R]:
    return [fn(x) for x in chunk]


def map_in_processes(
    fn: Callable[[_T], _R],
    items: Iterable[_T],
    workers: int,
    *,
    what: str,
    chunksize: int = 1,
    context: BaseContext | None = None,
) -> Generator[_R, None, None]:
    """``fn`` over ``items`` in ``workers`` processes (forked unless ``context`` says), results
    in the order of ``items``, each as soon as it and those before it are done; at most two
    chunks of ``chunksize`` items per worker are handed out ahead (memory stays bounded).

    A worker that dies raises ``WorkerDied`` (a ``MemoryError``) naming ``what``; any exception
    here (Ctrl-C, SIGTERM turned into SystemExit, the caller leaving early) kills every worker
    before it propagates.
    """
    ctx = context if context is not None else multiprocessing.get_context("fork")
    before = {p.pid for p in multiprocessing.active_children()}
    pool = ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_start_worker, initargs=(os.getpid(),)
    )
    source = iter(items)
    ahead: deque[Future[list[_R]]] = deque()

    def hand_out() -> None:
        while len(ahead) < 2 * workers:
            chunk = list(itertools.islice(source, chunksize))
            if not chunk:
                return
            ahead.append(pool.submit(_apply, fn, chunk))

    # Nothing here cancels a future: CPython 3.11's executor, breaking when a worker dies, sets
    # an error on every pending future, and one cancelled meanwhile (``map``'s clean-up,
    # ``shutdown(cancel_futures=True)``) kills its manager thread before it stops the other
    # workers, which then keep the interpreter from exiting.
    seen = stops_seen()[0]
    try:
        hand_out()
        while ahead:
            done = _result(ahead.popleft(), seen)
            hand_out()
            yield from done
    except BaseException as exc:
        for p in _workers(pool, before):
            p.kill()
        if isinstance(exc, BrokenProcessPool):
            raise WorkerDied(f"a worker process of {what} died (killed for memory?)") from exc
        raise
    finally:
        pool.shutdown(wait=True)


# How long the main thread waits for a result before it looks at its signals again.
_SIGNAL_POLL_S = 0.1


def _result(fut: Future[_R], seen: int = 0) -> _R:
    """``fut.result()``, in short waits: a signal (SIGTERM, SIGHUP, Ctrl-C) that the kernel hands
    to one of the executor's threads only sets Python's flag, and a main thread blocked in one
    long wait would never run the handler (a study stopped by SIGTERM hung in 1 stop of 15).
    A stop signal turned into SystemExit since ``seen`` (``stops_seen``) whose SystemExit was
    lost (raised in an at-fork hook as a worker was forked: a study hung in 1 CI run) is raised
    again here."""
    while True:
        try:
            return fut.result(timeout=_SIGNAL_POLL_S)
        except FuturesTimeout:
            count, last = stops_seen()
            if count > seen and last is not None:
                raise SystemExit(128 + last) from None


# A child started with ``child_env()`` ends when the process that started it dies, even by
# SIGKILL (which leaves it no time to stop its children): Linux's parent-death signal.
_PARENT_VAR = "FLEETFORM_PARENT_PID"


def child_env(**extra: str) -> dict[str, str]:
    """The environment for a helper process (a virtual NAO server, an agent) that must not
    outlive this one: ``stop_with_parent`` in the child reads it. Linux ties the signal to the
    *thread* that starts the child: start it from a thread that lives as long as the process
    (the main thread), or it ends when that thread does."""
    return {**os.environ, _PARENT_VAR: str(os.getpid()), **extra}


def stop_with_parent() -> None:
    """In a child started with ``child_env()``: ask the kernel for SIGTERM when the parent dies
    (Linux's PR_SET_PDEATHSIG; elsewhere nothing), and end now if it is already gone."""
    parent = os.environ.pop(_PARENT_VAR, None)  # not passed on to this child's own children
    if parent is not None and parent.isdigit():
        _end_with(int(parent))


def _end_with(parent: int) -> None:
    """Ask the kernel for SIGTERM when ``parent`` dies (Linux's PR_SET_PDEATHSIG; elsewhere
    nothing), and end now if it is gone already."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the request: nobody will signal
        os.kill(os.getpid(), signal.SIGTERM)
