"""Camera calibration files other than our JSON: KITTI's calibration text (``calib/*.txt``).

Kept apart from the point-cloud readers: :mod:`freespace.geometry` reads calibration and must not depend on them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from freespace.core.errors import FreespaceInputError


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
