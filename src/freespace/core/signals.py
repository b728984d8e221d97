"""Stop signals (Ctrl-C's SIGINT, SIGTERM) that stop a command at a moment where an exception can be raised.

Python runs a signal's handler between two bytecodes of the main thread, wherever they are, and the handler
raises (``KeyboardInterrupt``, :class:`Terminated`). Three kinds of moment cannot take that exception:

* an import in progress: torch's C++ start-up calls Python back (pybind11), and an exception raised there goes
  through C++ code that cannot pass it on: the process aborts (``terminate called after throwing an instance of
  'pybind11::error_already_set'``, status -6) instead of exiting 130 or 143;
* a section that :func:`deferred_signals` marks: starting worker processes (an exception between a worker's
  spawn and the hand-over of its start-up data leaves it waiting for ever, holding the command's pipes);
* a ``__del__`` or weakref callback (the garbage collector, at any moment): Python prints the exception as
  "ignored" and the command goes on.

:class:`StopSignals` (the command line installs it while a command runs) takes the signal at such a moment,
returns at once, and delivers it again a moment later, from another thread, until it lands somewhere safe; a
signal still waiting when the command ends is raised then. Nothing is lost, and a Ctrl-C waits at most for the
import or section in progress (at most :data:`MAX_DEFER_S`).
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

#: Seconds between two deliveries of a signal that is waiting for a safe moment.
REDELIVER_S: float = 0.02
#: Seconds a signal waits for a safe moment at most; then it is raised wherever the program is.
MAX_DEFER_S: float = 10.0

#: Code objects of the import system: a frame of theirs on the stack means an import is in progress.
_IMPORT_FILES = ("<frozen importlib._bootstrap>", "<frozen importlib._bootstrap_external>")

_deferring = 0  # main thread's depth in deferred_signals()


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``finally`` blocks run: temporary files are removed and worker
    pools shut down, as for Ctrl-C."""


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """A section (of the main thread) that a stop signal must not interrupt: one that comes meanwhile is raised
    just after it, when :class:`StopSignals` is installed. Elsewhere (another thread, no handler) a no-op."""
    global _deferring
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1


def importing(frame: FrameType | None) -> bool:
    """Whether ``frame`` or one of its callers belongs to the import system (a module is being imported)."""
    while frame is not None:
        if frame.f_code.co_filename in _IMPORT_FILES:
            return True
        frame = frame.f_back
    return False


def _unsafe(frame: FrameType | None) -> bool:
    return _deferring > 0 or importing(frame)


#: The exception each stop signal raises.
_EXCEPTIONS: dict[int, type[BaseException]] = {signal.SIGINT: KeyboardInterrupt, signal.SIGTERM: Terminated}


class StopSignals:
    """Handlers of SIGINT and SIGTERM (and a ``sys.unraisablehook``) for the time a command runs; see the module.

    SIGINT is taken only where it has Python's own handler (a program started in the background has it ignored,
    and keeps it so); SIGTERM always (its default ends the process without running ``finally`` blocks).
    Main thread only (:meth:`install` does nothing elsewhere).
    """

    def __init__(self) -> None:
        self._previous: dict[int, Any] = {}
        self._hook: Callable[[Any], object] | None = None
        self._waiting: dict[int, float] = {}  # signal -> when it first came
        self._timers: dict[int, threading.Timer] = {}
        self._lock = threading.RLock()  # the handler runs in the main thread, maybe inside a `with` of its own
        self.installed = False

    def install(self) -> StopSignals:
        if threading.current_thread() is not threading.main_thread():
            return self
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._handle)
        self._previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, self._handle)
        self._hook = sys.unraisablehook
        sys.unraisablehook = self._unraisable
        self.installed = True
        return self

    def uninstall(self) -> None:
        """Put the previous handlers back and drop the deliveries still to come."""
        if not self.installed:
            return
        with self._lock:
            for timer in self._timers.values():
                timer.cancel()
            self._timers.clear()
            self._waiting.clear()
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        sys.unraisablehook = self._hook
        self.installed = False

    def raise_waiting(self) -> None:
        """Raise a stop signal that came and is still waiting for a safe moment (the command ended meanwhile)."""
        with self._lock:
            waiting = sorted(self._waiting)
            self._waiting.clear()
        if waiting:
            raise _EXCEPTIONS[waiting[0]]

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        with self._lock:
            first = self._waiting.setdefault(signum, time.monotonic())
        if _unsafe(frame) and time.monotonic() - first < MAX_DEFER_S:
            self._later(signum)
            return
        with self._lock:
            self._waiting.pop(signum, None)
        raise _EXCEPTIONS[signum]

    def _unraisable(self, unraisable: Any) -> None:
        exc = unraisable.exc_value
        for signum, kind in _EXCEPTIONS.items():
            if type(exc) is kind:
                with self._lock:
                    self._waiting.setdefault(signum, time.monotonic())
                self._later(signum)  # raised in this hook, it would be ignored once more
                return
        if self._hook is not None:
            self._hook(unraisable)

    def _later(self, signum: int) -> None:
        """Deliver ``signum`` to the main thread again in :data:`REDELIVER_S`, unless it landed meanwhile."""
        with self._lock:
            if signum in self._timers and self._timers[signum].is_alive():
                return
            timer = threading.Timer(REDELIVER_S, self._again, args=(signum,))
            timer.daemon = True
            self._timers[signum] = timer
        timer.start()

    def _again(self, signum: int) -> None:
        with self._lock:
            self._timers.pop(signum, None)
            if signum not in self._waiting:
                return
        _thread.interrupt_main(signum)


__all__ = ["MAX_DEFER_S", "REDELIVER_S", "StopSignals", "Terminated", "deferred_signals", "importing"]
