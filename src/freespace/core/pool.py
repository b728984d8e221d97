"""Worker processes that do not outlive their parent.

A :class:`~concurrent.futures.ProcessPoolExecutor`'s workers wait on a queue. When the parent ends without
shutting the pool down (SIGKILL, or SIGTERM with no handler) nothing tells them, and they wait for ever, each
holding its memory. :func:`process_pool` gives every worker a watchdog thread that ends the worker once its
parent is gone (its parent pid changes), and makes it ignore SIGINT: a Ctrl-C reaches the whole process group,
and the parent alone decides (it shuts the pool down) instead of every worker printing a traceback.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.context import BaseContext
from typing import Any

from freespace.core.errors import FreespaceError

#: Seconds between the watchdog's looks at the parent.
WATCH_INTERVAL_S: float = 0.5


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask, as torch's DataLoader counts them), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def _watch_parent(parent_pid: int) -> None:
    """Worker initializer: ignore SIGINT, and end this process once ``parent_pid`` is no longer its parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(WATCH_INTERVAL_S)
        os._exit(1)  # the parent is gone: nobody will read what this worker makes

    threading.Thread(target=watch, name="freespace-parent-watch", daemon=True).start()


def process_pool(workers: int, context: BaseContext | None = None) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes (spawned unless ``context`` says otherwise) that end with their parent.

    Args:
        workers: processes, >= 1.
        context: a multiprocessing context; None: "spawn" (fork is unsafe in a process that runs threads).
    """
    ctx = context if context is not None else multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(workers, mp_context=ctx, initializer=_watch_parent, initargs=(os.getpid(),))


@contextlib.contextmanager
def optional_pool(workers: int) -> Iterator[ProcessPoolExecutor | None]:
    """:func:`process_pool` of ``workers`` processes for the block, or None for one worker (the work then runs
    in this process); on exit the pool is shut down, work not started yet cancelled."""
    pool = process_pool(workers) if workers > 1 else None
    try:
        yield pool
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def map_jobs(
    pool: ProcessPoolExecutor | None, fn: Callable[[Any], Any], jobs: Iterable[Any], chunksize: int = 1
) -> Iterator[Any]:
    """``fn(job)`` for each of ``jobs``, in their order: in ``pool``'s workers, or here when it is None.

    Raises:
        FreespaceError: a worker process died (out of memory, or a script without a ``__main__`` guard).
    """
    stream = pool.map(fn, jobs, chunksize=chunksize) if pool is not None else map(fn, jobs)
    try:
        yield from stream
    except BrokenProcessPool as exc:
        raise FreespaceError(
            'a worker process died (out of memory, or a script without an `if __name__ == "__main__":` '
            "guard, which spawned workers need); try workers=1"
        ) from exc


__all__ = ["WATCH_INTERVAL_S", "map_jobs", "optional_pool", "process_pool"]
