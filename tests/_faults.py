"""Running the command line in a process of its own under an injected fault (import as ``from _faults import ...``):
a file size limit (``ulimit -f``: writes fail with EFBIG), no permission bypass for root, a small or read-only
file system; and reading what it left behind. Used by tests/cli/test_faults.py and tests/cli/test_signals.py."""

from __future__ import annotations

import contextlib
import ctypes
import os
import resource
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

#: Capabilities that let root ignore permission bits (linux/capability.h).
CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH = 1, 2
_PR_CAPBSET_DROP = 24


@dataclass(frozen=True)
class Outcome:
    """How a command ended: its exit code and stderr."""

    code: int
    stderr: str

    @property
    def errors(self) -> list[str]:
        """The ``freespace: error:`` lines."""
        return [line for line in self.stderr.splitlines() if line.startswith("freespace: error:")]

    def refused(self, code: int, *words: str) -> str:
        """Assert exit ``code``, no traceback, one error line (the progress lines of the work done before it
        aside), every one of ``words`` in it; returns the line."""
        assert "Traceback" not in self.stderr, self.stderr
        assert self.code == code, (self.code, self.stderr)
        assert len(self.errors) == 1 and self.stderr.rstrip().endswith(self.errors[0]), self.stderr
        for word in words:
            assert word in self.errors[0], (word, self.errors[0])
        return self.errors[0]


def _drop_permission_bypass() -> None:
    """preexec_fn: drop root's capabilities to ignore permission bits from this process's bounding set, so the
    command it runs (root still) is held to the permission bits as any user is."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) refused")


def permission_bits_hold() -> None:
    """Skip unless a child process can be held to permission bits: any user but root, or root that may drop
    its bypass capabilities (a container's root usually can)."""
    if os.geteuid() != 0:
        return
    r = subprocess.run([sys.executable, "-c", "pass"], preexec_fn=_drop_permission_bypass, capture_output=True)
    if r.returncode != 0:
        pytest.skip("running as root without the right to drop CAP_DAC_OVERRIDE: permission bits do not hold")


def _preexec(fsize: int | None, strict_permissions: bool) -> Callable[[], None]:
    def pre() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # as a terminal's foreground job (see test_pool.py)
        if fsize is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() then fails with EFBIG instead of a kill
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
        if strict_permissions and os.geteuid() == 0:
            _drop_permission_bypass()

    return pre


def run_cli(
    argv: list[str],
    *,
    fsize: int | None = None,
    strict_permissions: bool = False,
    cwd: Path | None = None,
    timeout: float = 180,
) -> Outcome:
    """``python -m freespace argv`` in a process of its own: with files limited to ``fsize`` bytes (RLIMIT_FSIZE,
    SIGXFSZ ignored: a write past it fails with EFBIG), and with permission bits binding root too when
    ``strict_permissions``."""
    r = subprocess.run(
        [sys.executable, "-m", "freespace", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        preexec_fn=_preexec(fsize, strict_permissions),
        stdin=subprocess.DEVNULL,
    )
    return Outcome(r.returncode, r.stderr)


def popen_cli(argv: list[str], **kwargs) -> subprocess.Popen:
    """``python -m freespace argv`` started in a new process group (so that a signal can reach it and its workers
    together, as a terminal's Ctrl-C does), stderr piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "freespace", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
        preexec_fn=_preexec(None, False),
        **kwargs,
    )


def leftovers(path: Path) -> list[Path]:
    """What a failed or stopped command left of output ``path``: the path itself (a file or a folder with anything
    in it) and hidden siblings named after it (temporary files and folders: ``.<name>.*``)."""
    found = []
    if path.is_file() or (path.is_dir() and any(path.iterdir())):
        found.append(path)
    if path.parent.is_dir():
        found += sorted(path.parent.glob(f".{path.name}.*"))
    return found


def temporary_files(root: Path) -> list[Path]:
    """Files and folders under ``root`` with a temporary name (atomic_write's ``.<name>.XXXX``, a staged
    folder's ``.<name>.partial-XXXX``)."""
    return sorted(p for p in root.rglob(".*") if p.name != ".." and (".partial-" in p.name or p.is_file()))


@contextlib.contextmanager
def mounted_tmpfs(where: Path, options: str) -> Iterator[Path]:
    """A tmpfs mounted on ``where`` (created) with ``options`` ("size=64k", "ro") for the block; skips where
    mounting is not allowed (not root, no CAP_SYS_ADMIN, no mount(8))."""
    where.mkdir(parents=True, exist_ok=True)
    try:
        r = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)
