"""JSON files read with their errors named (missing, empty, too large, not UTF-8, not JSON).

Two readers:

* :func:`read_json` for data files that may be large (a data set's labels, up to :data:`MAX_JSON_BYTES`):
  JSON as Python reads it, but the ``NaN`` / ``Infinity`` literals (not JSON) and nesting deeper than the parser
  can follow are refused with the file's name. A calibration (:func:`freespace.io.calib.read_calibration_json`) is
  read by it too, smaller, with the literals parsed for the camera's checks to refuse naming the field.
* :func:`read_settings` (and :func:`parse_settings` for text in hand) for everything a number is believed from:
  grid specs, intrinsics, checkpoint cards, data set cards, configs. On top of the above it bounds the size
  (:data:`MAX_SETTINGS_BYTES`) and runs :func:`freespace.core.validate.check_tree`: nesting at most
  :data:`~freespace.core.validate.MAX_NESTING` deep, every float finite (except under the keys a caller allows,
  e.g. a card's metrics), every integer within 64 bits. The message names the file and where in it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any, TypeVar

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import input_os_error

#: Largest single labels JSON read (the 2018 BDD100K train file is about 1.1 GB; leave room).
MAX_JSON_BYTES = 4 << 30
#: Largest settings file, checkpoint card or data set card read (a checkpoint card with its training history is
#: about 15 KB).
MAX_SETTINGS_BYTES = 16 << 20

T = TypeVar("T")


def _refuse_constant(name: str) -> float:
    """``parse_constant`` of :func:`read_json`: JSON has no NaN or infinities; Python's reader accepts them."""
    raise ValueError(f"{name} is not JSON (JSON has no NaN or infinities)")


def _decode_error(exc: Exception, what: str) -> str:
    if isinstance(exc, json.JSONDecodeError):
        return f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
    if isinstance(exc, UnicodeDecodeError):
        return f"{what} is not UTF-8 text: {exc.reason}"
    if isinstance(exc, RecursionError):
        return f"not valid JSON: nested deeper than {validate.MAX_NESTING} levels (MAX_NESTING)"
    return f"not valid JSON: {str(exc)[:200]}"


def read_json(
    path: str | os.PathLike[str],
    *,
    what: str = "JSON file",
    max_bytes: int = MAX_JSON_BYTES,
    allow_constants: bool = False,
) -> Any:
    """Read a JSON file.

    Args:
        path: the file.
        what: what the file is, for the messages about its size and reading it ("calibration").
        max_bytes: largest file read, bytes (default :data:`MAX_JSON_BYTES`).
        allow_constants: parse the ``NaN`` and ``Infinity`` literals (as floats) for the caller's own checks to
            refuse naming the field they are in, rather than refusing the file as "not JSON".

    Raises:
        FreespaceInputError: naming the file: missing, empty, larger than ``max_bytes``, not UTF-8, not valid
            JSON (the ``NaN`` and ``Infinity`` literals included unless ``allow_constants``), or nested too deep
            to parse. The machine's refusal to read it (permissions, an I/O error) is a FreespaceEnvironmentError.
    """
    p = Path(path)
    try:
        if not p.is_file():
            raise FreespaceInputError("no such file", p)
        size = p.stat().st_size
        if size == 0:
            raise FreespaceInputError("JSON file is empty", p)
        if size > max_bytes:
            raise FreespaceInputError(f"a {what} of {size} bytes is larger than {max_bytes}", p)
        with p.open("rb") as f:
            return json.load(f, parse_constant=None if allow_constants else _refuse_constant)
    except FreespaceInputError:
        raise
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise FreespaceInputError(_decode_error(exc, "JSON"), p) from None
    except ValueError as exc:  # _refuse_constant; an integer of more than 4300 digits
        raise FreespaceInputError(f"not valid JSON: {str(exc)[:200]}", p) from None
    except OSError as exc:  # permissions, an I/O error: the machine's refusal (exit 1); else a bad path
        raise input_os_error(exc, p, f"cannot read the {what}") from None


def parse_settings(
    text: str | bytes,
    path: str | os.PathLike[str] | None = None,
    *,
    what: str = "settings file",
    allow_nonfinite: Collection[str] = (),
) -> Any:
    """Parse JSON ``text`` read from ``path`` and check it as a whole (:func:`~freespace.core.validate.check_tree`).

    Args:
        text: the file's content (bytes are decoded as UTF-8).
        path: the file, for the messages.
        what: what the file is, for the messages ("checkpoint card", "grid spec").
        allow_nonfinite: top-level keys whose values may hold NaN and infinities (a card's "metadata": metrics
            that were undefined); the literals are refused everywhere else.

    Raises:
        FreespaceInputError: naming ``path``: not UTF-8, not JSON, nested more than MAX_NESTING deep, a NaN or
            infinity outside ``allow_nonfinite``, an integer beyond 64 bits.
    """

    try:
        if isinstance(text, bytes):
            text = text.decode("utf-8")
        # NaN / Infinity literals become floats here only for check_tree to refuse them with where they are
        data = json.loads(text)
        validate.check_tree(data, allow_nonfinite=allow_nonfinite)
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, path) from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise FreespaceInputError(_decode_error(exc, what), path) from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise FreespaceInputError(f"not valid JSON: {str(exc)[:200]}", path) from None
    return data


def read_settings(
    path: str | os.PathLike[str],
    what: str = "settings file",
    *,
    allow_nonfinite: Collection[str] = (),
    max_bytes: int = MAX_SETTINGS_BYTES,
) -> Any:
    """Read a JSON settings file (a grid spec, intrinsics, a checkpoint or data set card) with :func:`parse_settings`.

    Raises:
        FreespaceInputError: naming the file: missing, unreadable, empty, larger than ``max_bytes``, or refused
            by :func:`parse_settings`.
    """
    p = Path(path)
    try:
        if not p.is_file():
            raise FreespaceInputError(f"no such {what}", p)
        size = p.stat().st_size
        if size == 0:
            raise FreespaceInputError(f"the {what} is empty", p)
        if size > max_bytes:
            raise FreespaceInputError(f"a {what} of {size} bytes is larger than {max_bytes} (MAX_SETTINGS_BYTES)", p)
        data = p.read_bytes()
    except OSError as exc:
        raise FreespaceInputError(f"cannot read the {what} ({exc.strerror or exc})", p) from None
    return parse_settings(data, p, what=what, allow_nonfinite=allow_nonfinite)


def read_settings_as(path: str | os.PathLike[str], build: Callable[[Any], T], what: str = "settings file") -> T:
    """``build`` (e.g. ``GridSpec.from_dict``) of the settings file ``path``; its errors get the file's name.

    Raises:
        FreespaceInputError: naming the file: what :func:`read_settings` or ``build`` refuses.
    """
    data = read_settings(path, what)
    try:
        return build(data)
    except FreespaceInputError as exc:
        if exc.path is not None:
            raise
        raise FreespaceInputError(exc.reason, path) from None
