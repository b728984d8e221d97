"""Keep freed memory in the process instead of handing it back to the system after every training step.

glibc's ``malloc`` serves a block above its mmap threshold (at most 32 MiB, however it adapts) with a fresh
``mmap`` and returns it with ``munmap`` on ``free``. torch allocates each step's large tensors anew: CGMNet's
FC 1024 gradient alone is 135 MB (34 M float32 weights), so every training step maps, page-faults (zero-fills)
and unmaps a few hundred megabytes. Measured on 2 cores of an Intel Xeon, batch 32 of paper-sized CGMs with fused
Adam: 83,000 page faults and 0.18-0.23 s of system time a step, 0.29-0.36 s a step in all; with the freed blocks
kept (:func:`retain_freed_memory`): no page faults, 0.21 s a step. A DeepLabV3+ step at 320 x 180, batch 8, loses
its 0.15 s of system time as well (about 5 % of the step).

The trade: the process's resident memory stays at its peak instead of shrinking between steps. The numbers a
run computes do not change (torch aligns its tensors the same either way). The command line keeps freed memory
for every command, and :func:`freespace.train.classifier.train_classifier` for a training run called from Python;
``FREESPACE_RETAIN_FREED_MEMORY=0`` turns both off. Elsewhere than glibc (macOS, Windows,
musl) nothing is done.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: Blocks up to this size come from the heap instead of their own mapping, bytes (glibc's ceiling for it).
MMAP_THRESHOLD = 1 << 30
#: Freed memory at the heap's top is kept up to this size, bytes.
TRIM_THRESHOLD = (1 << 31) - 1
#: The environment variable that turns the command line's call off ("0").
ENV = "FREESPACE_RETAIN_FREED_MEMORY"

_done = False


def retain_freed_memory() -> bool:
    """Make glibc's ``malloc`` keep freed blocks of up to 1 GiB for reuse instead of unmapping them.

    Process-wide and permanent; calling again does nothing more. Returns True when the setting is in effect
    (glibc on Linux), False where it does not apply or the C library refused.
    """
    global _done
    if _done:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1 and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    _done = bool(ok)
    return _done


def retain_unless_disabled(environ: dict[str, str] | None = None) -> bool:
    """:func:`retain_freed_memory` unless ``FREESPACE_RETAIN_FREED_MEMORY`` is ``0`` (or ``false`` / ``no``)."""
    env = os.environ if environ is None else environ
    if env.get(ENV, "").strip().lower() in ("0", "false", "no", "off"):
        return False
    return retain_freed_memory()
