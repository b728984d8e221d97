"""Checks of settings read from configs, checkpoints and options: one wording, every error a FreespaceInputError.

Each check takes the owner (``"SegTrainConfig"``, ``"BarnConfig"``) and the field's name, returns the value in
its canonical type, and refuses booleans where numbers are meant (``True`` is an int in Python), NaN and
infinities (a NaN compares false with every bound, so it would pass a plain range test)::

    lr = number("SegTrainConfig", "lr", value, 0.0, math.inf, lo_open=True)      # (0, inf)
    workers = integer("SegTrainConfig", "workers", value, 0)                       # >= 0

Integers of any size are compared exactly and floats are never made of them unchecked, so ``10**400`` is refused
with the field's name instead of an OverflowError. Values are shown abbreviated (a 400-digit integer, a list
nested 5,000 deep) so that every message stays one short line.

:func:`check_tree` checks a whole parsed file before any field is read: nesting depth, finite floats, integers
within 64 bits (the file readers in :mod:`freespace.io.jsonfile` and :mod:`freespace.io.configfile` run it).

The limits below bound the settings that size memory (the model configs, the training configs, the grid); each
is named in the message that refuses a value past it (docs/reliability.md lists them).
"""

from __future__ import annotations

import dataclasses
import math
import os
import reprlib
from collections.abc import Callable, Collection, Mapping
from typing import Any, TypeVar

from freespace.core.errors import FreespaceInputError

T = TypeVar("T")

#: Deepest nesting of lists and tables in a settings file, a checkpoint card or a grid spec (the deepest that
#: freespace writes is 6: a training history inside a card's metadata).
MAX_NESTING = 32
#: Largest magnitude of an integer read from a file: a signed 64-bit integer, what torch and NumPy hold.
MAX_FILE_INT = 2**63 - 1
#: Pixels per side of an image size in a training config (crop, base size, input size).
MAX_IMAGE_SIDE = 8192
#: Channels or units of one layer of a model config.
MAX_CHANNELS = 8192
#: Frames per training step.
MAX_BATCH = 4096
#: Pixels of one training batch (frames x height x width): 2**28, 3 GiB of float32 RGB.
MAX_BATCH_PIXELS = 2**28
#: Training iterations, or epochs, of one run.
MAX_STEPS = 100_000_000
#: Data loader processes and torch threads.
MAX_WORKERS = 1024

_SHOW = reprlib.Repr()
_SHOW.maxlevel, _SHOW.maxlist, _SHOW.maxtuple, _SHOW.maxdict = 3, 6, 6, 6
_SHOW.maxstring, _SHOW.maxother, _SHOW.maxlong = 60, 60, 24


def show(value: object) -> str:
    """``repr(value)`` for an error message, abbreviated: long integers, strings and deep or long lists are cut
    (``reprlib``), so that a hostile value cannot make the message long or its repr recurse."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_FILE_INT:
        return f"an integer of {math.floor(math.log10(2) * (abs(value).bit_length() - 1)) + 1}+ digits"
    try:
        return _SHOW.repr(value)
    except (RecursionError, ValueError, TypeError):
        return f"a {type(value).__name__}"


def is_finite_number(value: object) -> bool:
    """Whether ``value`` is an int or float (not a bool) that is finite as a float (``10**400`` is not)."""
    return _real(value) is not None


def _real(value: object) -> float | None:
    """``value`` as a float if it is a finite int or float (not a bool), else None (integers too large for a
    float included)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        out = float(value)
    except OverflowError:
        return None
    return out if math.isfinite(out) else None


def _path_text(path: tuple[str | int, ...]) -> str:
    """``config.grid.resolution``, ``aspp_rates[2]``; a deep path as its first and last parts."""
    if len(path) > 8:
        return f"{_path_text(path[:3])}...{_path_text(path[-2:])} (depth {len(path)})"
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part.replace("_", "a").replace("-", "a").isalnum() and len(part) <= 60:
            out += f".{part}" if out else part
        else:  # a key with spaces, newlines or other characters: quoted
            out += f"[{show(part)}]"
    return out or "the top level"


def check_tree(
    data: object,
    *,
    max_depth: int = MAX_NESTING,
    allow_nonfinite: Collection[str] = (),
) -> None:
    """Refuse a parsed JSON / TOML document that no setting could hold, naming where in it the problem is.

    Walks ``data`` without recursion: lists and tables nested more than ``max_depth`` deep, a float that is NaN
    or infinite (JSON's ``NaN`` / ``Infinity`` literals, ``1e400``, TOML's ``nan`` / ``inf``), an integer beyond
    :data:`MAX_FILE_INT`.

    Args:
        data: what ``json.loads`` or ``tomllib.loads`` gave.
        max_depth: the deepest nesting allowed (the top-level table is depth 1).
        allow_nonfinite: top-level keys under which NaN and infinities are kept (a card's metrics, which may be
            undefined); every other number must be finite.

    Raises:
        FreespaceInputError: ``"<where> ..."``, e.g. ``"config.margin must be a finite number, got NaN"``.
    """
    stack: list[tuple[object, tuple[str | int, ...], bool]] = [(data, (), False)]
    while stack:
        value, path, lenient = stack.pop()
        if isinstance(value, dict | list | tuple):
            if len(path) >= max_depth:
                raise FreespaceInputError(
                    f"{_path_text(path)}: nested more than {max_depth} deep (MAX_NESTING); settings are shallow"
                )
            items = value.items() if isinstance(value, dict) else enumerate(value)
            for key, child in items:
                child_lenient = lenient or (not path and key in allow_nonfinite)
                stack.append((child, (*path, key if isinstance(key, int | str) else str(key)), child_lenient))
        elif isinstance(value, bool):
            continue
        elif isinstance(value, int):
            if abs(value) > MAX_FILE_INT:
                raise FreespaceInputError(
                    f"{_path_text(path)} must be a number within 64 bits (|n| <= 2**63 - 1, MAX_FILE_INT), got "
                    f"{show(value)}"
                )
        elif isinstance(value, float) and not math.isfinite(value) and not lenient:
            name = "NaN" if math.isnan(value) else ("-Infinity" if value < 0 else "Infinity")
            raise FreespaceInputError(f"{_path_text(path)} must be a finite number, got {name}")


def from_table(
    cls: type[T],
    data: object,
    path: str | os.PathLike[str] | None = None,
    *,
    what: str = "training config",
    prepare: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> T:
    """A frozen settings dataclass ``cls`` from a table (a parsed TOML / JSON file, or a checkpoint's copy of it).

    Keys left out keep their defaults; ``prepare`` turns the table's values into the fields' (nested tables into
    their dataclasses, ``[]`` into None: TOML has no null) before ``cls`` checks them.

    Raises:
        FreespaceInputError: naming ``path`` when given: not a table, unknown keys (listing the known ones), or
            a value ``prepare`` or ``cls`` refuses.
    """
    try:
        if not isinstance(data, Mapping):
            raise FreespaceInputError(f"a {what} must be a table / object, got {type(data).__name__}")
        known = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise FreespaceInputError(f"unknown {what} key(s) {unknown}; known keys: {known}")
        kwargs = dict(data)
        return cls(**(prepare(kwargs) if prepare is not None else kwargs))
    except FreespaceInputError as exc:
        if path is None or exc.path is not None:
            raise
        raise FreespaceInputError(exc.reason, path) from exc
    except (TypeError, OverflowError, RecursionError) as exc:  # a value of a type no check reaches
        raise FreespaceInputError(f"bad {what} value: {type(exc).__name__}: {str(exc)[:200]}", path) from None


def unknown_keys(cls: type, data: Mapping[str, Any]) -> tuple[list[str], list[str]]:
    """The keys of ``data`` that are no field of the dataclass ``cls``, and its fields, both sorted."""
    known = {f.name for f in dataclasses.fields(cls)}
    return sorted(set(data) - known), sorted(known)


def _where(owner: str, name: str) -> str:
    return f"{owner}.{name}" if owner else name


def integer(owner: str, name: str, value: object, lo: int, hi: int | None = None, *, limit: str = "") -> int:
    """``value`` as an int in [lo, hi] (no upper bound when ``hi`` is None); ``limit`` names the constant ``hi``
    comes from, for the message (``"MAX_CHANNELS"``)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        bound = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        if limit:
            bound += f" ({limit})"
        raise FreespaceInputError(f"{_where(owner, name)} must be an integer {bound}, got {show(value)}")
    return int(value)


def number(
    owner: str,
    name: str,
    value: object,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """``value`` as a finite float in the interval from ``lo`` to ``hi`` (each end open or closed)."""
    x = _real(value)
    ok = x is not None and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        interval = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
        raise FreespaceInputError(f"{_where(owner, name)} must be a number in {interval}, got {show(value)}")
    return float(x)  # type: ignore[arg-type]


def number_field(config: object, owner: str, name: str, lo: float, hi: float, **open_ends: bool) -> float:
    """:func:`number` on ``config.<name>`` (``open_ends``: its ``lo_open``, ``hi_open``), stored back as a float
    on the (frozen) dataclass ``config``."""
    value = number(owner, name, getattr(config, name), lo, hi, **open_ends)
    object.__setattr__(config, name, value)
    return value


def finite(owner: str, name: str, value: object, *, positive: bool = False) -> float:
    """``value`` as a float if it is a finite number (and > 0 with ``positive``)."""
    x = _real(value)
    if x is None or (positive and x <= 0):
        kind = "a positive finite number" if positive else "a finite number"
        raise FreespaceInputError(f"{_where(owner, name)} must be {kind}, got {show(value)}")
    return x


def numbers(owner: str, name: str, value: object, n: int, *, positive: bool = False) -> tuple[float, ...]:
    """``value`` (a tuple or JSON list of ``n`` finite numbers, each > 0 with ``positive``) as a tuple of floats."""
    if not isinstance(value, tuple | list) or len(value) != n:
        raise FreespaceInputError(f"{_where(owner, name)} must be {n} numbers, got {show(value)}")
    return tuple(finite(owner, f"{name}[{i}]", v, positive=positive) for i, v in enumerate(value))


def dropout(owner: str, name: str, value: object) -> float:
    """``value`` as a float if it is a dropout probability in [0, 1)."""
    x = _real(value)
    if x is None or not 0.0 <= x < 1.0:
        raise FreespaceInputError(f"{_where(owner, name)} must be a probability in [0, 1), got {show(value)}")
    return x


def class_names(owner: str, value: object) -> tuple[str, ...]:
    """``value`` as a tuple of at least two distinct non-empty class names."""
    if (
        not isinstance(value, tuple | list)
        or len(value) < 2
        or not all(isinstance(c, str) and c for c in value)
        or len(set(value)) != len(value)
    ):
        raise FreespaceInputError(
            f"{_where(owner, 'classes')} must be at least two distinct non-empty names, got {show(value)}"
        )
    return tuple(value)


def probability(owner: str, name: str, value: object) -> float:
    """``value`` as a float in [0, 1]."""
    x = _real(value)
    if x is None or not 0.0 <= x <= 1.0:
        raise FreespaceInputError(f"{_where(owner, name)} must be a probability in [0, 1], got {show(value)}")
    return x


def boolean(owner: str, name: str, value: object) -> bool:
    """``value`` if it is True or False (not 0 / 1, not a string)."""
    if not isinstance(value, bool):
        raise FreespaceInputError(f"{_where(owner, name)} must be true or false, got {show(value)}")
    return value


def size(owner: str, name: str, value: object, hi: int = MAX_IMAGE_SIDE) -> tuple[int, int]:
    """``value`` as (height, width) in pixels, two integers in [1, hi] (:data:`MAX_IMAGE_SIDE` by default)."""
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise FreespaceInputError(f"{_where(owner, name)} must be [height, width] in pixels, got {show(value)}")
    limit = "MAX_IMAGE_SIDE" if hi == MAX_IMAGE_SIDE else ""
    return (
        integer(owner, f"{name}[0]", value[0], 1, hi, limit=limit),
        integer(owner, f"{name}[1]", value[1], 1, hi, limit=limit),
    )


def batch_pixels(owner: str, batch_size: int, size: tuple[int, int], name: str = "crop_size") -> None:
    """Refuse a training batch of more than :data:`MAX_BATCH_PIXELS` pixels (``batch_size`` frames of ``size``
    (height, width), both already checked)."""
    pixels = batch_size * size[0] * size[1]
    if pixels > MAX_BATCH_PIXELS:
        raise FreespaceInputError(
            f"{owner}: batch_size {batch_size} x {name} {size[0]} x {size[1]} = {pixels:,} pixels per batch, more "
            f"than MAX_BATCH_PIXELS = {MAX_BATCH_PIXELS:,}"
        )


def pair(owner: str, name: str, value: object, lo: float, hi: float, *, integer: bool = False) -> tuple[Any, Any]:
    """``value`` as a (low, high) range of finite numbers (whole numbers with ``integer``), lo <= low <= high <= hi."""
    ok = isinstance(value, tuple | list) and len(value) == 2
    if ok:
        for v in value:  # type: ignore[union-attr]
            x = _real(v)
            if x is None or (integer and x != int(x)):
                ok = False
    if not ok:
        kind = "integers" if integer else "finite numbers"
        raise FreespaceInputError(f"{_where(owner, name)} must be a (low, high) pair of {kind}, got {show(value)}")
    low, high = value  # type: ignore[misc]
    if not lo <= low <= high <= hi:
        raise FreespaceInputError(f"{_where(owner, name)} must satisfy {lo} <= low <= high <= {hi}, got {show(value)}")
    return (int(low), int(high)) if integer else (float(low), float(high))


def choice(owner: str, name: str, value: object, choices: Collection[str]) -> str:
    """``value`` if it is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise FreespaceInputError(f"{_where(owner, name)} must be one of {tuple(choices)}, got {show(value)}")
    return value


__all__ = [
    "MAX_BATCH",
    "MAX_BATCH_PIXELS",
    "MAX_CHANNELS",
    "MAX_FILE_INT",
    "MAX_IMAGE_SIDE",
    "MAX_NESTING",
    "MAX_STEPS",
    "MAX_WORKERS",
    "batch_pixels",
    "boolean",
    "check_tree",
    "choice",
    "class_names",
    "dropout",
    "finite",
    "from_table",
    "integer",
    "is_finite_number",
    "number",
    "numbers",
    "pair",
    "probability",
    "show",
    "size",
]
