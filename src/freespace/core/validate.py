"""Checks of settings read from configs, checkpoints and options: one wording, every error a FreespaceInputError.

Each check takes the owner (``"SegTrainConfig"``, ``"BarnConfig"``) and the field's name, returns the value in
its canonical type, and refuses booleans where numbers are meant (``True`` is an int in Python), NaN and
infinities (a NaN compares false with every bound, so it would pass a plain range test)::

    lr = number("SegTrainConfig", "lr", value, 0.0, math.inf, lo_open=True)      # (0, inf)
    workers = integer("SegTrainConfig", "workers", value, 0)                       # >= 0
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Collection, Mapping
from typing import Any, TypeVar

from freespace.core.errors import FreespaceInputError

T = TypeVar("T")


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
    except TypeError as exc:  # a value of a type no check reaches (e.g. a table for a number)
        raise FreespaceInputError(f"bad {what} value: {exc}", path) from None


def unknown_keys(cls: type, data: Mapping[str, Any]) -> tuple[list[str], list[str]]:
    """The keys of ``data`` that are no field of the dataclass ``cls``, and its fields, both sorted."""
    known = {f.name for f in dataclasses.fields(cls)}
    return sorted(set(data) - known), sorted(known)


def _where(owner: str, name: str) -> str:
    return f"{owner}.{name}" if owner else name


def integer(owner: str, name: str, value: object, lo: int, hi: int | None = None) -> int:
    """``value`` as an int in [lo, hi] (no upper bound when ``hi`` is None)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        bound = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise FreespaceInputError(f"{_where(owner, name)} must be an integer {bound}, got {value!r}")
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
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if ok:
        ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        interval = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
        raise FreespaceInputError(f"{_where(owner, name)} must be a number in {interval}, got {value!r}")
    return float(value)


def number_field(config: object, owner: str, name: str, lo: float, hi: float, **open_ends: bool) -> float:
    """:func:`number` on ``config.<name>`` (``open_ends``: its ``lo_open``, ``hi_open``), stored back as a float
    on the (frozen) dataclass ``config``."""
    value = number(owner, name, getattr(config, name), lo, hi, **open_ends)
    object.__setattr__(config, name, value)
    return value


def finite(owner: str, name: str, value: object, *, positive: bool = False) -> float:
    """``value`` as a float if it is a finite number (and > 0 with ``positive``)."""
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if not ok or (positive and value <= 0):
        kind = "a positive finite number" if positive else "a finite number"
        raise FreespaceInputError(f"{_where(owner, name)} must be {kind}, got {value!r}")
    return float(value)


def numbers(owner: str, name: str, value: object, n: int, *, positive: bool = False) -> tuple[float, ...]:
    """``value`` (a tuple or JSON list of ``n`` finite numbers, each > 0 with ``positive``) as a tuple of floats."""
    if not isinstance(value, tuple | list) or len(value) != n:
        raise FreespaceInputError(f"{_where(owner, name)} must be {n} numbers, got {value!r}")
    return tuple(finite(owner, f"{name}[{i}]", v, positive=positive) for i, v in enumerate(value))


def dropout(owner: str, name: str, value: object) -> float:
    """``value`` as a float if it is a dropout probability in [0, 1)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value < 1.0:
        raise FreespaceInputError(f"{_where(owner, name)} must be a probability in [0, 1), got {value!r}")
    return float(value)


def class_names(owner: str, value: object) -> tuple[str, ...]:
    """``value`` as a tuple of at least two distinct non-empty class names."""
    if (
        not isinstance(value, tuple | list)
        or len(value) < 2
        or not all(isinstance(c, str) and c for c in value)
        or len(set(value)) != len(value)
    ):
        raise FreespaceInputError(
            f"{_where(owner, 'classes')} must be at least two distinct non-empty names, got {value!r}"
        )
    return tuple(value)


def probability(owner: str, name: str, value: object) -> float:
    """``value`` as a float in [0, 1]."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        raise FreespaceInputError(f"{_where(owner, name)} must be a probability in [0, 1], got {value!r}")
    return float(value)


def boolean(owner: str, name: str, value: object) -> bool:
    """``value`` if it is True or False (not 0 / 1, not a string)."""
    if not isinstance(value, bool):
        raise FreespaceInputError(f"{_where(owner, name)} must be true or false, got {value!r}")
    return value


def size(owner: str, name: str, value: object) -> tuple[int, int]:
    """``value`` as (height, width) in pixels, two integers >= 1."""
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise FreespaceInputError(f"{_where(owner, name)} must be [height, width] in pixels, got {value!r}")
    return integer(owner, f"{name}[0]", value[0], 1), integer(owner, f"{name}[1]", value[1], 1)


def pair(owner: str, name: str, value: object, lo: float, hi: float, *, integer: bool = False) -> tuple[Any, Any]:
    """``value`` as a (low, high) range of finite numbers (whole numbers with ``integer``), lo <= low <= high <= hi."""
    ok = isinstance(value, tuple | list) and len(value) == 2
    if ok:
        for v in value:  # type: ignore[union-attr]
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or (integer and v != int(v))
            ):
                ok = False
    if not ok:
        kind = "integers" if integer else "finite numbers"
        raise FreespaceInputError(f"{_where(owner, name)} must be a (low, high) pair of {kind}, got {value!r}")
    low, high = value  # type: ignore[misc]
    if not lo <= low <= high <= hi:
        raise FreespaceInputError(f"{_where(owner, name)} must satisfy {lo} <= low <= high <= {hi}, got {value!r}")
    return (int(low), int(high)) if integer else (float(low), float(high))


def choice(owner: str, name: str, value: object, choices: Collection[str]) -> str:
    """``value`` if it is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise FreespaceInputError(f"{_where(owner, name)} must be one of {tuple(choices)}, got {value!r}")
    return value


__all__ = [
    "boolean",
    "choice",
    "class_names",
    "dropout",
    "finite",
    "from_table",
    "integer",
    "number",
    "numbers",
    "pair",
    "probability",
    "size",
]
