"""Calibration numbers and files: the checks every calibration value passes, and KITTI's calibration text.

:func:`calib_number` is how a road camera's loaders (:mod:`freespace.geometry.camera`) read each number of a
calibration: a finite number within a range, or an error naming the field. JSON parsers turn ``1e999`` into
infinity, keep ``NaN``, and read a 400-digit integer as a Python int that ``float()`` cannot hold; all of them are
refused here with one line.

Kept apart from the point-cloud readers: :mod:`freespace.geometry` reads calibration and must not depend on them.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.io.jsonfile import read_json


def shown_value(value: object) -> str:
    """``repr(value)`` cut to 40 characters (a 400-digit integer is named by its size)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 100:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def calib_number(
    value: object,
    field: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> float:
    """A calibration value as a finite float in ``[low, high]`` (an open end with ``low_open`` / ``high_open``).

    Args:
        value: what the file holds (an int or float; not a bool, string or null).
        field: the field's name as the file spells it, for the message.
        low, high: the range; None: unbounded on that side.
        unit: the unit named in the message ("pixels", "metres", "degrees").

    Returns:
        The value as a float.

    Raises:
        FreespaceInputError: ``"<field> must be ..., got <value>"``: not a number, NaN, infinite, too large for a
            float, or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FreespaceInputError(f"{field} must be a finite number, got {shown_value(value)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise FreespaceInputError(f"{field} must be a finite number, got {shown_value(value)}")
    below = low is not None and (x <= low if low_open else x < low)
    above = high is not None and (x >= high if high_open else x > high)
    if below or above:
        if low is not None and high is not None:
            where = f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        elif low is not None:
            where = f"{'>' if low_open else '>='} {low:g}"
        else:
            where = f"{'<' if high_open else '<='} {high:g}"
        raise FreespaceInputError(f"{field} must be {where}{' ' + unit if unit else ''}, got {shown_value(value)}")
    return x


#: Largest calibration JSON read, bytes (a calibration is a few hundred bytes; a frame's metadata a few KB).
MAX_CALIBRATION_BYTES = 1 << 20


def read_calibration_json(path: str | os.PathLike[str]) -> Any:
    """The JSON value of a calibration file, for :meth:`freespace.geometry.camera.RoadCamera.from_dict` to check.

    Unlike the data readers, the ``NaN`` and ``Infinity`` literals parse (as floats): the camera's checks then
    refuse them naming the field they are in (``"fx must be a finite number, got nan"``), which says more than
    "not JSON".

    Raises:
        FreespaceInputError: naming the file: missing, empty, larger than :data:`MAX_CALIBRATION_BYTES`, not UTF-8,
            not valid JSON.
    """
    return read_json(path, what="calibration", max_bytes=MAX_CALIBRATION_BYTES, allow_constants=True)


def read_kitti_calib(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a KITTI calibration text file (``P0: v v v ...`` lines) into matrices.

    Twelve values become a (3, 4) matrix (``P0``..``P3``, ``Tr_velo_to_cam``, ``Tr_imu_to_velo``,
    ``Tr_cam_to_road``), nine a (3, 3) (``R0_rect``), anything else a flat vector. Projection matrices are in
    pixels, transforms in metres.

    Returns:
        name -> float64 array.

    Raises:
        FreespaceInputError: naming the file: missing, not text, a line without ``name:``, non-numeric values,
            a duplicate name, or no matrices at all.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FreespaceInputError("no such file", p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FreespaceInputError(f"cannot read calibration text ({type(exc).__name__}: {exc})", p) from exc
    out: dict[str, np.ndarray] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        name, sep, rest = line.partition(":")
        name = name.strip()
        if not sep or not name or " " in name:
            raise FreespaceInputError(f"line {number}: expected 'NAME: numbers', got {line.strip()[:60]!r}", p)
        try:
            values = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError:
            raise FreespaceInputError(f"line {number} ({name}): values must be numbers", p) from None
        if not np.isfinite(values).all():
            raise FreespaceInputError(f"line {number} ({name}): values must be finite", p)
        if name in out:
            raise FreespaceInputError(f"line {number}: {name} appears twice", p)
        out[name] = values.reshape(3, 4) if values.size == 12 else values.reshape(3, 3) if values.size == 9 else values
    if not out:
        raise FreespaceInputError("calibration file holds no matrices", p)
    return out
