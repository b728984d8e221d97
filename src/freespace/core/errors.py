"""One exception family for freespace; the CLI prints these as one line, without a traceback."""

from __future__ import annotations

from os import PathLike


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
        super().__init__(message if path is None else f"{path}: {message}")
