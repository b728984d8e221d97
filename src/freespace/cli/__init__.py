"""The ``freespace`` command line: one module per command group; the only place that reads argv.

Every command returns an exit code: 0 on success, 2 on a user mistake (bad argument or input file), printed as
one line ``freespace: error: ...`` on stderr without a traceback.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import threading
from collections.abc import Sequence

from freespace import __version__
from freespace.core.errors import FreespaceError

EXIT_OK = 0
EXIT_USAGE = 2


def error(message: str) -> None:
    """Print one error line on stderr."""
    print(f"freespace: error: {message}", file=sys.stderr)


def build_parser() -> argparse.ArgumentParser:
    from freespace.cli import barn, bench, cgm, collision, demo, depth, drive, export

    parser = argparse.ArgumentParser(
        prog="freespace",
        description="Where a machine that moves can go without hitting something, and how far.",
    )
    parser.add_argument("--version", action="version", version=f"freespace {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in (demo, cgm, collision, barn, bench, drive, depth, export):
        module.register(sub)
    return parser


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``finally`` blocks run: temporary files are removed and worker
    pools shut down, as for Ctrl-C."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated


def _stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone (``freespace ... --json | head``)."""
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll, or no real stdout (a test's capture)
        return False


def _discard_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of what is left in its buffer does not
    fail on the closed pipe once more."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (130 after Ctrl-C, 143 after SIGTERM, 141 when the reader of
    stdout went away, as for a process that SIGPIPE ended: ``freespace ... --json | head`` ends quietly)."""
    try:
        code = _main(argv)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's last flush
        return code
    except BrokenPipeError:
        if not _stdout_closed():
            raise
        _discard_stdout()
        return 141


def _main(argv: Sequence[str] | None) -> int:
    from freespace.cli.options import protect_inputs

    parser = build_parser()
    args = parser.parse_args(argv)
    from freespace.core.memory import retain_unless_disabled

    retain_unless_disabled()  # training steps reuse their large blocks instead of page-faulting them in anew
    installed, previous = threading.current_thread() is threading.main_thread(), None
    if installed:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        with protect_inputs(parser, args):  # no output may replace an input
            return int(args.run(args) or EXIT_OK)
    except FreespaceError as exc:
        error(str(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:
        error("interrupted")
        return 130
    except Terminated:
        error("terminated")
        return 143
    finally:
        if installed:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
