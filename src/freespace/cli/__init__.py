"""The ``freespace`` command line: one module per command group; the only place that reads argv.

Every command returns an exit code, and a failure is one line ``freespace: error: ...`` on stderr without a
traceback (docs/reliability.md, "Errors and exit codes"):

* 0: success;
* 1: the machine refused (disk full, a file over ``ulimit -f``, permission denied, a read-only file system, an
  I/O error, out of memory): :class:`~freespace.core.errors.FreespaceEnvironmentError`, and the OSErrors of
  :data:`~freespace.core.errors.ENVIRONMENT_ERRNOS`;
* 2: a user mistake (a bad argument or input file, a path that does not exist or is too long):
  :class:`~freespace.core.errors.FreespaceInputError`, and the OSErrors of
  :data:`~freespace.core.errors.USER_ERRNOS`;
* 130 after Ctrl-C (SIGINT), 143 after SIGTERM, 141 when the reader of stdout went away (as SIGPIPE).

Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import gc
import os
import re
import select
import sys
from collections.abc import Sequence
from typing import NoReturn

from freespace import __version__
from freespace.core.errors import (
    FreespaceEnvironmentError,
    FreespaceError,
    FreespaceInputError,
    environment_cause,
    from_os_error,
)
from freespace.core.signals import StopSignals, Terminated

EXIT_OK = 0
#: The machine refused (disk full, permissions, ...): the command was right.
EXIT_ENVIRONMENT = 1
#: A user mistake: a bad argument or input file.
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


def error(message: str) -> None:
    """Print one error line on stderr."""
    print(f"freespace: error: {message}", file=sys.stderr)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose refusal is one line, as every other refusal of the command line: ``freespace:
    error: cgm build: the following arguments are required: --out (see freespace cgm build --help)``, exit 2
    (argparse prints the whole usage first; ``--help`` still does). Sub-parsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix("freespace").strip()
        where = f"{command}: " if command else ""
        self.exit(EXIT_USAGE, f"freespace: error: {where}{' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from freespace.cli import barn, bench, cgm, collision, demo, depth, drive, export

    parser = _Parser(
        prog="freespace",
        description="Where a machine that moves can go without hitting something, and how far.",
    )
    parser.add_argument("--version", action="version", version=f"freespace {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in (demo, cgm, collision, barn, bench, drive, depth, export):
        module.register(sub)
    return parser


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


def program() -> NoReturn:
    """The ``freespace`` program (and ``python -m freespace``): :func:`main`, then exit with its code.

    Before the interpreter's teardown, every object still alive moves to the collector's permanent generation
    (:func:`gc.freeze`): the teardown's last collections would otherwise walk torch's whole heap, about 1-1.5 s on
    2 shared cores after a training run, which every command's exit (a Ctrl-C's included) waited for. Nothing is
    lost: the command's outputs are closed and in place by now, objects still die and finalise as their modules
    are cleared, and the memory goes back with the process."""
    code = main()
    gc.freeze()
    sys.exit(code)


def _check_path_lengths(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse a path argument (those :func:`freespace.cli.options.path_roles` marks) that the file system cannot
    take: a name over NAME_MAX bytes, or the whole over PATH_MAX; before anything is read or written.

    Raises:
        FreespaceInputError: naming the path, the limit and the option.
    """
    from freespace.cli.options import chosen_parsers
    from freespace.core.errors import name_too_long

    for p in chosen_parsers(parser, args):
        for action in p._actions:
            if not getattr(action, "path_role", None):
                continue
            value = getattr(args, action.dest, None)
            for v in value if isinstance(value, list | tuple) else [value]:
                reason = name_too_long(str(v)) if v is not None else None
                if reason:
                    option = action.option_strings[0] if action.option_strings else action.metavar or action.dest
                    raise FreespaceInputError(f"{reason} ({option})", str(v))


#: A staged output folder's temporary name inside a path (freespace.core.outputs.staged_folder).
_STAGED = re.compile(r"(^|/)\.([^/]+)\.partial-[^/]+(?=/)")


def _as_output(message: str) -> str:
    """``message`` with a staged output folder's temporary name (``.barn.partial-x1y2/train.cgm.npz``) shown as
    the output's own (``barn/train.cgm.npz``): the temporary folder is gone by the time the line is read."""
    return _STAGED.sub(r"\1\2", message)


def _refusal(exc: BaseException) -> tuple[int, str] | None:
    """(exit code, message) of an exception the command line reports in one line, or None for a bug."""
    if isinstance(exc, FreespaceEnvironmentError):
        return EXIT_ENVIRONMENT, _as_output(str(exc))
    if isinstance(exc, FreespaceError):  # a reader's refusal, unless the machine's OSError is behind it
        return (EXIT_ENVIRONMENT if environment_cause(exc) else EXIT_USAGE), _as_output(str(exc))
    if isinstance(exc, OSError):
        mapped = from_os_error(exc)
        return None if mapped is None else _refusal(mapped)
    if isinstance(exc, MemoryError):
        from freespace.core.limits import memory_advice

        return EXIT_ENVIRONMENT, f"out of memory; {memory_advice()}"
    if isinstance(exc, RecursionError):
        return EXIT_USAGE, "an input is nested too deeply to read (RecursionError)"
    return None


def _forget_unhandled_interrupt() -> None:
    """Clear CPython's note that a KeyboardInterrupt went unhandled, now that it is handled.

    CPython (3.8-3.13) notes a KeyboardInterrupt that leaves code run from a string (``exec(text)``, as
    ``dataclasses`` and ``namedtuple`` make their methods) and does not clear the note when the exception is caught
    further up; under ``python -m`` the interpreter then kills itself with SIGINT at exit, so that a Ctrl-C during
    a lazy import of such a module ended the command with the signal (status -2 to its parent) instead of 130.
    Each run of code from a string clears the note first: an empty one does that and nothing else."""
    exec("")  # a constant: see the docstring


def _main(argv: Sequence[str] | None) -> int:
    stops = StopSignals().install()
    try:
        code = _run(argv)
        stops.raise_waiting()  # a stop signal that came in the command's last moments, still waiting
        return code
    except KeyboardInterrupt:
        _forget_unhandled_interrupt()
        error("interrupted")
        return EXIT_INTERRUPTED
    except Terminated:
        error("terminated")
        return EXIT_TERMINATED
    except (FreespaceError, OSError, MemoryError, RecursionError) as exc:
        refusal = _refusal(exc)
        if refusal is None:
            raise  # an errno no list holds: a surprise worth its traceback
        code, message = refusal
        error(message)
        return code
    finally:
        stops.uninstall()


def _run(argv: Sequence[str] | None) -> int:
    from freespace.cli.options import protect_inputs
    from freespace.core.memory import retain_unless_disabled

    parser = build_parser()
    args = parser.parse_args(argv)
    _check_path_lengths(parser, args)
    retain_unless_disabled()  # training steps reuse their large blocks instead of page-faulting them in anew
    with protect_inputs(parser, args):  # no output may replace an input
        return int(args.run(args) or EXIT_OK)
