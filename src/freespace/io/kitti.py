"""KITTI velodyne scans (``velodyne/*.bin``): headerless little-endian float32 x, y, z, reflectance.

KITTI calibration text: :func:`freespace.io.calib.read_kitti_calib`.
"""

from __future__ import annotations

import os

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import input_errors
from freespace.core.limits import MAX_POINTS
from freespace.io.cloud import PointCloud, check_file, read_file_bytes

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
            non-finite values or coordinates beyond :data:`MAX_RANGE_M` (not float32 point records), or holds
            more than :data:`~freespace.core.limits.MAX_POINTS` records.
    """
    p = check_file(path)
    with input_errors(p):
        size = p.stat().st_size
    MAX_POINTS.check(size // _RECORD, p, "KITTI scan")
    p, data = read_file_bytes(p)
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
