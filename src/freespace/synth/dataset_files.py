"""What the data-set writers share: their argument checks, the output folder, files recorded by size and SHA-256,
the card and the progress bar.

A data set's folder holds a complete set exactly when its ``card.json`` is there and matches: the writers call
:func:`prepare_folder` first (which removes an earlier card), write every other file through
:func:`write_recorded` (atomically, keeping each file's ``{"bytes", "sha256"}`` for the card) and the card last
(:func:`write_card`). Used by :mod:`freespace.synth.barn_dataset`, :mod:`freespace.synth.meshbarn.dataset` and
:mod:`freespace.synth.road_dataset`.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError

#: The card's file name.
CARD = "card.json"


def check_int(value: object, name: str, low: int, high: int | None = None) -> int:
    """``value`` (a Python or NumPy integer, not a bool) as an int in [low, high] (no upper bound when None)."""
    bad = isinstance(value, bool) or not isinstance(value, int | np.integer)
    if bad or value < low or (high is not None and value > high):  # type: ignore[operator]
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise FreespaceInputError(f"{name} must be an integer {bound}, got {value!r}")
    return int(value)  # type: ignore[arg-type]


def check_fraction(value: object, name: str) -> float:
    """``value`` as a float if it is a number in [0, 1) (a split's share of the frames)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < 1:
        raise FreespaceInputError(f"{name} must be a number in [0, 1), got {value!r}")
    return float(value)


def check_type(value: object, cls: type, name: str) -> None:
    """Refuse ``value`` unless it is a ``cls`` (a GridSpec, a scene configuration)."""
    if not isinstance(value, cls):
        raise FreespaceInputError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")


def prepare_folder(out_dir: str | os.PathLike[str]) -> Path:
    """Create ``out_dir`` (and its parents) and remove its card: until the new card is written, the folder is no
    data set.

    Raises:
        FreespaceInputError: ``out_dir`` is a file.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FreespaceInputError("not a folder", out)
    out.mkdir(parents=True, exist_ok=True)
    (out / CARD).unlink(missing_ok=True)
    return out


def write_recorded(path: Path, data: bytes) -> dict[str, Any]:
    """Write ``data`` to ``path`` atomically; returns the card's record of it, ``{"bytes", "sha256"}``."""
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def write_card(out: Path, card: dict[str, Any]) -> None:
    """Write ``card`` as ``out/card.json`` (indented JSON, sorted keys): the last file of a data set."""
    write_recorded(out / CARD, (json.dumps(card, indent=2, sort_keys=True) + "\n").encode("utf-8"))


def progress_bar(total: int, desc: str, progress: bool) -> tqdm:
    """A tqdm bar of ``total`` frames on stderr, shown only on a terminal (and never without ``progress``)."""
    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, disable=None if progress else True)


__all__ = [
    "CARD",
    "check_fraction",
    "check_int",
    "check_type",
    "prepare_folder",
    "progress_bar",
    "write_card",
    "write_recorded",
]
