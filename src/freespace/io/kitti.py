"""KITTI files: velodyne scans (``velodyne/*.bin``: headerless little-endian float32 x, y, z, reflectance) and
calibration text (``calib/*.txt``: ``P2: v v v ...`` lines)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.io.cloud import PointCloud, read_file_bytes

_RECORD = 16  # bytes: 4 x float32
#: No LiDAR return is 100 km away; random bytes read as float32 are, or are NaN/inf, almost surely.
MAX_RANGE_M = 1.0e5


def read_kitti_bin(path: str | os.PathLike[str]) -> PointCloud:
    """Read a KITTI velodyne scan.

    The coordinates are returned as stored, in KITTI's LiDAR frame: x forward, y left, z up, metres
    (``frame="kitti_velodyne"``). They are NOT turned into freespace's sensor frame (x right, y down,
    z forward): that needs the calibration (``Tr_velo_to_cam``) and is the caller's decision.

    Args:
        path: a ``.bin`` file of float32 records (x, y, z, reflectance), 16 bytes each, little-endian.

    Returns:
        PointCloud with ``points`` (N, 3) float32 and ``fields["reflectance"]`` (N,) float32 (0..1 in KITTI).

    Raises:
        FreespaceInputError: naming the file, when it is empty, its size is not a multiple of 16 bytes (not a
            KITTI scan; nuScenes ``.pcd.bin`` files have 5 floats per point, for instance), or it holds
            non-finite values or coordinates beyond :data:`MAX_RANGE_M` (not float32 point records).
    """
    p, data = read_file_bytes(path)
    if len(data) % _RECORD:
        raise FreespaceInputError(
            f"KITTI velodyne file size {len(data)} is not a multiple of {_RECORD} bytes "
            "(float32 x, y, z, reflectance per point)",
            p,
        )
    records = np.frombuffer(data, dtype="<f4").reshape(-1, 4)
    finite = np.isfinite(records).all(axis=1)
    if not finite.all():
        k = int(np.argmin(finite))
        raise FreespaceInputError(
            f"KITTI velodyne record {k} holds a non-finite value {records[k].tolist()}: not float32 point data?",
            p,
        )
    far = np.abs(records[:, :3]).max(axis=1, initial=0.0) > MAX_RANGE_M
    if far.any():
        k = int(np.argmax(far))
        raise FreespaceInputError(
            f"KITTI velodyne record {k} lies {float(np.abs(records[k, :3]).max()):.3g} m away: not float32 point data?",
            p,
        )
    points = np.array(records[:, :3], dtype=np.float32, order="C")
    reflectance = np.array(records[:, 3], dtype=np.float32, order="C")
    return PointCloud(points=points, fields={"reflectance": reflectance}, path=str(p), frame="kitti_velodyne")


__all__ = ["MAX_RANGE_M", "read_kitti_bin"]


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
