"""Worker processes that do not outlive their parent, and stop at once when it is interrupted.

A :class:`~concurrent.futures.ProcessPoolExecutor`'s workers wait on a queue. When the parent ends without
shutting the pool down (SIGKILL, or SIGTERM with no handler) nothing tells them, and they wait for ever, each
holding its memory. :func:`process_pool` gives every worker a watchdog thread that ends the worker once its
parent is gone (its parent pid changes).

Signals: a Ctrl-C reaches the whole process group (a ``docker stop`` or systemd's SIGTERM the whole cgroup), and
the parent alone decides. Workers ignore SIGINT and SIGTERM from their first instruction (they are started with
both blocked, then ignore them): no worker prints a traceback, and none dies before the parent knows why. When
the block of the pool ends with an exception (Ctrl-C, SIGTERM, an error), :meth:`WorkerPool.terminate` kills the
workers instead of waiting for the work they are doing (a chunk of frames can take seconds): Ctrl-C ends a
command with its workers in a fraction of a second.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.context import BaseContext
from typing import Any, TypeVar

from freespace.core.errors import FreespaceError
from freespace.core.signals import deferred_signals

T = TypeVar("T")

#: Seconds between the watchdog's looks at the parent.
WATCH_INTERVAL_S: float = 0.5


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask, as torch's DataLoader counts them), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


#: Signals a worker leaves to its parent.
_PARENT_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})
#: Seconds :meth:`WorkerPool.terminate` waits for a killed worker to be gone.
KILL_WAIT_S: float = 2.0


def ignore_parent_signals(worker_id: int = 0) -> None:
    """Ignore SIGINT and SIGTERM in this worker process: its parent decides (it reaches the whole process group).
    Usable as a torch DataLoader's ``worker_init_fn`` (torch's own SIGTERM handler would kill the worker, and the
    parent then fails with "DataLoader worker is killed by signal" instead of stopping cleanly)."""
    for sig in _PARENT_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _PARENT_SIGNALS)  # ignored now; blocked only while starting


@contextlib.contextmanager
def worker_batches(loader: Iterable[T]) -> Iterator[Iterator[T]]:
    """``iter(loader)`` (a torch DataLoader) for the block, its worker processes started deaf to SIGINT and
    SIGTERM (with ``worker_init_fn=ignore_parent_signals``) and shut down as the block ends, however it ends. A
    DataLoader's iterator otherwise keeps its workers until it is garbage collected: after Ctrl-C, at the
    interpreter's exit, which then waits seconds on them."""
    with _parent_signals_blocked():  # forked workers inherit the mask until ignore_parent_signals
        batches = iter(loader)
    try:
        yield batches
    finally:
        shutdown = getattr(batches, "_shutdown_workers", None)  # torch's; absent with 0 workers' iterators
        if callable(shutdown):
            shutdown()


def _watch_parent(parent_pid: int) -> None:
    """Worker initializer: ignore SIGINT and SIGTERM, and end this process once ``parent_pid`` is no longer its
    parent."""
    ignore_parent_signals()

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(WATCH_INTERVAL_S)
        os._exit(1)  # the parent is gone: nobody will read what this worker makes

    threading.Thread(target=watch, name="freespace-parent-watch", daemon=True).start()


@contextlib.contextmanager
def _parent_signals_blocked() -> Iterator[None]:
    """Block SIGINT and SIGTERM in this thread for the block: a process started in it (a worker) inherits the
    mask, so a Ctrl-C during its start-up (imports take a second or two) does not reach it. A signal that comes
    meanwhile waits for the block's end; one that another thread takes (the kernel hands a process's signal to
    any thread not blocking it) waits too (:func:`~freespace.core.signals.deferred_signals`): raised between a
    worker's spawn and the hand-over of its start-up data, it would leave that worker waiting for ever."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    with deferred_signals():
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, _PARENT_SIGNALS)
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class WorkerPool(ProcessPoolExecutor):
    """A process pool whose workers start deaf to SIGINT and SIGTERM (:func:`_parent_signals_blocked`) and are
    killed, not waited for, when its ``with`` block ends with an exception (:meth:`terminate`)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        with _parent_signals_blocked():  # workers are started here, on demand
            return super().submit(fn, *args, **kwargs)

    def terminate(self) -> None:
        """Kill the workers now (their unfinished work is dropped), then shut the pool down; returns once they
        are gone (at most :data:`KILL_WAIT_S` each)."""
        workers = list((self._processes or {}).values())  # type: ignore[attr-defined]
        for worker in workers:
            with contextlib.suppress(Exception):
                worker.kill()
        for worker in workers:
            with contextlib.suppress(Exception):
                worker.join(KILL_WAIT_S)
        # A worker killed while it wrote a result (a chunk of frames is megabytes, more than a pipe holds) leaves
        # the pool's manager thread reading the rest of it for ever, and shutdown() waiting for that thread: this
        # process holds the pipe's writing end too. Closed, with the workers dead, the read ends (EOFError), the
        # manager marks the pool broken and stops.
        results = getattr(self, "_result_queue", None)
        with contextlib.suppress(Exception):
            results._writer.close()  # type: ignore[union-attr]
        self.shutdown(wait=True, cancel_futures=True)

    def __exit__(self, exc_type: Any, exc_val: Any, exc_tb: Any) -> bool:
        if exc_type is None:
            self.shutdown(wait=True)
        else:
            self.terminate()
        return False


def process_pool(workers: int, context: BaseContext | None = None) -> WorkerPool:
    """A pool of ``workers`` processes (spawned unless ``context`` says otherwise) that end with their parent,
    leave signals to it, and are killed when the ``with`` block of the pool ends with an exception.

    Args:
        workers: processes, >= 1.
        context: a multiprocessing context; None: "spawn" (fork is unsafe in a process that runs threads).
    """
    ctx = context if context is not None else multiprocessing.get_context("spawn")
    return WorkerPool(workers, mp_context=ctx, initializer=_watch_parent, initargs=(os.getpid(),))


@contextlib.contextmanager
def optional_pool(workers: int) -> Iterator[ProcessPoolExecutor | None]:
    """:func:`process_pool` of ``workers`` processes for the block, or None for one worker (the work then runs
    in this process); on exit the pool is shut down, or its workers killed when the block raised (Ctrl-C)."""
    if workers <= 1:
        yield None
        return
    with process_pool(workers) as pool:
        yield pool


#: Seconds between the main thread's looks at a pending signal while it waits for a worker's result.
POLL_S: float = 0.2


def _run_chunk(fn: Callable[[Any], Any], chunk: list[Any]) -> list[Any]:
    return [fn(job) for job in chunk]


def _result(future: Future) -> Any:
    """``future.result()``, waited for in steps of :data:`POLL_S`: a SIGINT or SIGTERM that another thread of this
    process took (the kernel hands a process's signal to any thread not blocking it) then raises here within a
    step, where a wait without a timeout would sleep through it until the result came."""
    while True:
        try:
            return future.result(timeout=POLL_S)
        except FutureTimeout:
            continue


def map_jobs(
    pool: ProcessPoolExecutor | None, fn: Callable[[Any], Any], jobs: Iterable[Any], chunksize: int = 1
) -> Iterator[Any]:
    """``fn(job)`` for each of ``jobs``, in their order: in ``pool``'s workers, or here when it is None.

    Raises:
        FreespaceError: a worker process died (out of memory, or a script without a ``__main__`` guard).
    """
    if pool is None:
        yield from map(fn, jobs)
        return
    run = functools.partial(_run_chunk, fn)
    it = iter(jobs)
    futures = [pool.submit(run, chunk) for chunk in iter(lambda: list(itertools.islice(it, chunksize)), [])]
    try:
        for future in futures:
            yield from _result(future)
    except BrokenProcessPool as exc:
        raise FreespaceError(
            'a worker process died (out of memory, or a script without an `if __name__ == "__main__":` '
            "guard, which spawned workers need); try workers=1"
        ) from exc


__all__ = [
    "KILL_WAIT_S",
    "POLL_S",
    "WATCH_INTERVAL_S",
    "WorkerPool",
    "ignore_parent_signals",
    "map_jobs",
    "optional_pool",
    "process_pool",
    "worker_batches",
]
