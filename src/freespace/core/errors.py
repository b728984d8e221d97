"""One exception family for freespace; the CLI prints these as one line, without a traceback.

Two kinds, two exit codes of the command line:

* :class:`FreespaceInputError` (exit 2): a user mistake, a bad argument or input file. A path that does not
  exist, runs through a file, names a folder where a file is needed, or is too long for the file system is one.
* :class:`FreespaceEnvironmentError` (exit 1): the machine refused what a correct command asked for: the disk is
  full, a file would pass the largest size allowed (``ulimit -f``), the permissions forbid it, the file system is
  read-only, the disk failed.

:func:`from_os_error` sorts an :class:`OSError` into one of them by its ``errno`` (:data:`USER_ERRNOS`,
:data:`ENVIRONMENT_ERRNOS`), with a message that names the path and says what went wrong.
"""

from __future__ import annotations

import errno
import importlib
import os
from os import PathLike
from types import ModuleType

#: Paths longer than this many characters are shown in messages by their head and tail.
MAX_SHOWN_PATH = 240
#: The file system limits used when ``os.pathconf`` cannot say (Linux's).
NAME_MAX, PATH_MAX = 255, 4096


def show_path(path: str | PathLike[str]) -> str:
    """``path`` as messages show it: whole, or when longer than :data:`MAX_SHOWN_PATH` characters its first and
    last 100 with the length between (a 5,000-character path does not fill the terminal)."""
    text = os.fsdecode(path)
    if len(text) <= MAX_SHOWN_PATH:
        return text
    return f"{text[:100]}...({len(text):,} characters)...{text[-100:]}"


class FreespaceError(Exception):
    """Base class of every error freespace raises on purpose."""


class FreespaceInputError(FreespaceError, ValueError):
    """An input (file, array, argument) is malformed or out of contract.

    Args:
        message: what was expected and what came.
        path: the file the problem is in, when there is one; it is put in front of the message.
    """

    def __init__(self, message: str, path: str | PathLike[str] | None = None) -> None:
        self.path = None if path is None else str(path)
        self.reason = message
        super().__init__(message if path is None else f"{show_path(path)}: {message}")


class FreespaceEnvironmentError(FreespaceError):
    """The machine refused a correct request: disk full, file too large, permission denied, read-only, I/O error,
    out of memory. The command line exits with 1 (not 2: the command was right, the machine was not).

    Args:
        message: what went wrong, ``<what> (<strerror>)``.
        path: the file or folder, put in front of the message.
        code: the ``errno`` behind it, when there is one.
    """

    def __init__(self, message: str, path: str | PathLike[str] | None = None, code: int | None = None) -> None:
        self.path = None if path is None else str(path)
        self.reason = message
        self.errno = code
        super().__init__(message if path is None else f"{show_path(path)}: {message}")


#: What ``ELOOP`` means for a path.
LINK_LOOP = "symbolic link loop (following the links never reaches a file)"
#: errnos of a path the user gave wrong, and what each means (a name too long says which: :func:`name_too_long`).
_USER_REASONS: dict[int, str] = {
    errno.ENOENT: "no such file or folder",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EISDIR: "is a folder, expected a file",
    errno.ENAMETOOLONG: "file name too long",
    errno.ELOOP: LINK_LOOP,
    errno.EEXIST: "exists, and is not a folder",
}
#: errnos of a path the user gave wrong: exit 2.
USER_ERRNOS: frozenset[int] = frozenset(_USER_REASONS)
#: errnos of the machine refusing: exit 1. What each means, before the system's own words.
ENVIRONMENT_ERRNOS: dict[int, str] = {
    errno.EACCES: "not allowed by the permissions of the file or its folder",
    errno.EPERM: "not allowed by the permissions of the file or its folder",
    errno.ENOSPC: "the disk is full",
    errno.EFBIG: "over the largest file size allowed (the file system's, or the shell's `ulimit -f`)",
    errno.EDQUOT: "over the disk quota",
    errno.EROFS: "the file system is read-only",
    errno.EIO: "the disk or network file system failed",
    errno.EMFILE: "too many open files (`ulimit -n`)",
    errno.ENFILE: "too many open files on this machine",
    errno.ENOMEM: "out of memory",
    errno.ETXTBSY: "the file is busy",
    errno.EBUSY: "the file or device is busy",
    errno.ESTALE: "the network file system lost the file",
}


def _pathconf(path: str, name: str, default: int) -> int:
    """``os.pathconf`` of the nearest existing folder above ``path``, else ``default``."""
    folder = os.path.dirname(os.path.abspath(path))
    while folder and not os.path.isdir(folder):
        parent = os.path.dirname(folder)
        folder = "" if parent == folder else parent
    try:
        return int(os.pathconf(folder or ".", name))
    except (OSError, ValueError):
        return default


def name_too_long(path: str | PathLike[str]) -> str | None:
    """Why ``path`` is too long for the file system (a name over NAME_MAX bytes, the whole over PATH_MAX), or
    None when it is not."""
    text = os.fsdecode(path)
    raw = os.fsencode(path)
    longest = max((len(part) for part in raw.split(b"/")), default=0)
    name_max = _pathconf(text, "PC_NAME_MAX", NAME_MAX)
    if longest > name_max:
        return f"a name of {longest:,} bytes in this path is over the file system's limit of {name_max} (NAME_MAX)"
    path_max = _pathconf(text, "PC_PATH_MAX", PATH_MAX)
    if len(raw) >= path_max:
        return f"a path of {len(raw):,} bytes is over the limit of {path_max - 1:,} (PATH_MAX)"
    return None


def _user_reason(code: int, path: str | None) -> str:
    if code == errno.ENAMETOOLONG:
        return (name_too_long(path) if path else None) or _USER_REASONS[code]
    return _USER_REASONS[code]


def from_os_error(
    exc: OSError, path: str | PathLike[str] | None = None, action: str = ""
) -> FreespaceInputError | FreespaceEnvironmentError | None:
    """The freespace error an OSError stands for, naming ``path`` (default: the error's own file name), or None
    for an errno neither list holds (a bug or a surprise: it keeps its traceback).

    Args:
        exc: the error.
        path: the file to name.
        action: what was being done, before the reason ("cannot write").
    """
    code = exc.errno
    if code is None:
        return None
    where = path if path is not None else exc.filename
    if not isinstance(where, str | bytes | PathLike):
        where = None  # a file descriptor
    shown = None if where is None else os.fsdecode(where)
    prefix = f"{action}: " if action else ""
    if code in USER_ERRNOS:
        return FreespaceInputError(prefix + _user_reason(code, shown), shown)
    if code in ENVIRONMENT_ERRNOS:
        strerror = exc.strerror or os.strerror(code)
        return FreespaceEnvironmentError(f"{prefix}{ENVIRONMENT_ERRNOS[code]} ({strerror})", shown, code)
    return None


def environment_cause(exc: BaseException) -> OSError | None:
    """The machine's refusal behind ``exc`` (an OSError of :data:`ENVIRONMENT_ERRNOS` that is ``exc`` itself, or
    the error it was raised from or while handling), or None. A reader that reports "cannot read the config
    (Permission denied)" as a FreespaceInputError still ends the command line with exit 1 through this."""
    for candidate in (exc, exc.__cause__, exc.__context__):
        if isinstance(candidate, OSError) and candidate.errno in ENVIRONMENT_ERRNOS:
            return candidate
    return None


def optional_module(name: str, need: str) -> ModuleType:
    """The optional package ``name`` (an extra of freespace), imported; its absence as one line.

    Args:
        name: the module ("av").
        need: what needs it and how to install it, the message's start: "videos need PyAV (pip install
            'freespace[video]')".

    Raises:
        FreespaceError: ``"<need>: <the ImportError>"`` when it cannot be imported.
    """
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise FreespaceError(f"{need}: {exc}") from exc


__all__ = [
    "ENVIRONMENT_ERRNOS",
    "LINK_LOOP",
    "USER_ERRNOS",
    "FreespaceEnvironmentError",
    "FreespaceError",
    "FreespaceInputError",
    "environment_cause",
    "from_os_error",
    "name_too_long",
    "optional_module",
    "show_path",
]
