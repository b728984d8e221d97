"""What the data-set writers share: their arguments, their checks, the output folder, files recorded by size and
SHA-256, the card and the progress bar.

Every writer (:func:`~freespace.synth.barn_dataset.generate_barn_dataset`,
:func:`~freespace.synth.meshbarn.generate_mesh_barn_dataset`,
:func:`~freespace.synth.road_dataset.generate_road_dataset`) takes ``out_dir``, a frame count and ``seed`` first:

* ``out_dir``: the output folder: absent or empty (created; the set appears in it whole once complete), or
  anything with ``overwrite``;
* ``seed``: an integer >= 0; every frame's seed derives from it (each writer's module notes say how), so the same
  seed gives the same bytes;

and how the set is written as the keywords of :class:`SetWriting` (``workers``, ``progress``, ``overwrite``).

A data set is written whole or not at all (:func:`dataset_folder`): into a temporary sibling folder
``.<name>.partial-XXXX`` (:func:`freespace.core.outputs.staged_folder`) that is renamed onto the output folder once
its card is written, and removed on an error, Ctrl-C or SIGTERM. An output folder that holds anything is refused
unless ``overwrite``, which replaces it whole (no file of the earlier set survives, its ``clouds/`` neither).
Inside, every file but the card goes through :func:`write_recorded` (keeping each file's ``{"bytes", "sha256"}``
for the card) and the card comes last (:func:`write_card`): a folder holds a complete set exactly when its card is
there and matches. Used by :mod:`freespace.synth.barn_dataset`, :mod:`freespace.synth.meshbarn.dataset` and
:mod:`freespace.synth.road_dataset`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
from tqdm import tqdm

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import staged_folder
from freespace.grid.spec import GridSpec

#: The card's file name.
CARD = "card.json"


def check_int(value: object, name: str, low: int, high: int | None = None) -> int:
    """``value`` (a Python or NumPy integer, not a bool) as an int in [low, high] (no upper bound when None)."""
    bad = isinstance(value, bool) or not isinstance(value, int | np.integer)
    if bad or value < low or (high is not None and value > high):  # type: ignore[operator]
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise FreespaceInputError(f"{name} must be an integer {bound}, got {value!r}")
    return int(value)  # type: ignore[arg-type]


def check_finite(value: object, name: str) -> float:
    """``value`` (a Python or NumPy number, not a bool) as a finite float."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise FreespaceInputError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise FreespaceInputError(f"{name} must be finite, got {value!r}")
    return float(value)


def check_range(value: object, name: str) -> tuple[float, float]:
    """``value`` as a ``(low, high)`` pair of finite floats with low <= high: a scene configuration's range."""
    try:
        lo, hi = (check_finite(v, name) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise FreespaceInputError(f"{name} must be a (low, high) pair, got {value!r}") from None
    if lo > hi:
        raise FreespaceInputError(f"{name} must have low <= high, got {value!r}")
    return lo, hi


def check_config(owner: str, checks: list[tuple[bool, str]], label_region: object) -> None:
    """Refuse a scene configuration ``owner`` whose first failed check says why (``(ok, message)`` pairs), or
    whose ``label_region`` is not a GridSpec."""
    for ok, message in checks:
        if not ok:
            raise FreespaceInputError(f"{owner}: {message}")
    if not isinstance(label_region, GridSpec):
        raise FreespaceInputError(f"{owner}.label_region must be a GridSpec, got {label_region!r}")


def config_record(config: Any, exclude: tuple[str, ...] = ()) -> dict[str, Any]:
    """A scene configuration's fields but ``exclude`` as the card records them: JSON-ready, tuples as lists,
    ``label_region`` as GridSpec fields."""
    out = {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.name not in exclude}
    out["label_region"] = config.label_region.to_dict()
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def check_fraction(value: object, name: str) -> float:
    """``value`` as a float if it is a number in [0, 1) (a split's share of the frames)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < 1:
        raise FreespaceInputError(f"{name} must be a number in [0, 1), got {value!r}")
    return float(value)


def check_type(value: object, cls: type, name: str) -> None:
    """Refuse ``value`` unless it is a ``cls`` (a GridSpec, a scene configuration)."""
    if not isinstance(value, cls):
        raise FreespaceInputError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")


def check_frame_args(seed: object, collision: object, config: object, cls: type) -> bool:
    """Refuse a frame generator's arguments unless ``seed`` is an integer >= 0, ``collision`` True or False (a
    NumPy bool too) and ``config`` a ``cls``, checked in that order; returns ``collision`` as a bool."""
    check_int(seed, "seed", 0)
    if not isinstance(collision, bool | np.bool_):
        raise FreespaceInputError(f"collision must be True or False, got {collision!r}")
    check_type(config, cls, "config")
    return bool(collision)


class SetWriting(TypedDict, total=False):
    """How a data set is written: the keywords every data-set writer takes, with the defaults of
    :data:`SET_WRITING`."""

    workers: int
    """Processes (spawned); the output does not depend on it. Default 1."""
    progress: bool
    """A tqdm bar on stderr (shown only on a terminal). Default True."""
    overwrite: bool
    """``out_dir`` may hold anything, which the new set replaces whole once complete. Default False."""


#: The defaults of :class:`SetWriting`.
SET_WRITING: SetWriting = {"workers": 1, "progress": True, "overwrite": False}


def writer_keywords(given: Mapping[str, Any], writer: str, more: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``given`` over the defaults of :data:`SET_WRITING` and ``more`` (a writer's own keywords and their defaults):
    a writer's keyword TypedDict filled in.

    Raises:
        TypeError: a keyword that is not one of them (as Python does for a function ``writer``'s signature).
    """
    defaults = {**SET_WRITING, **(more or {})}
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise TypeError(f"{writer}() got an unexpected keyword argument {unknown[0]!r}")
    return {**defaults, **given}


def dataset_folder(out_dir: str | os.PathLike[str], overwrite: bool = False) -> contextlib.AbstractContextManager[Path]:
    """The temporary folder to write a data set into, renamed onto ``out_dir`` when the block ends well (module
    notes).

    Raises:
        FreespaceInputError: ``out_dir`` is a file, or holds anything and not ``overwrite``.
    """
    return staged_folder(out_dir, overwrite=overwrite)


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
    "SET_WRITING",
    "SetWriting",
    "check_config",
    "check_finite",
    "check_fraction",
    "check_frame_args",
    "check_int",
    "check_range",
    "check_type",
    "config_record",
    "dataset_folder",
    "progress_bar",
    "write_card",
    "write_recorded",
    "writer_keywords",
]
