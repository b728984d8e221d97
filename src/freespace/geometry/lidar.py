"""KITTI velodyne points -> a sparse metric depth image of the left colour camera (camera 2).

A velodyne point p (metres; KITTI's LiDAR frame: x forward, y left, z up) projects as

    (x, y, w) = P2 @ R0_rect @ Tr_velo_to_cam @ (p, 1)        (R0_rect and Tr padded to 4 x 4)

to pixel (x / w, y / w); w is the point's depth along camera 2's optical axis, metres (P2's last row is
(0, 0, 1, t_z), so w is camera 2's z). Pixel centres are at integer coordinates (the top-left pixel's centre at
(0, 0), as in freespace's intrinsics), so the point lands in pixel ``(round(y / w), round(x / w))``, halves rounded
up. This is the projection KITTI's devkit and the depth benchmarks use, minus MATLAB's one-based indexing.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import kitti_matrices


def kitti_velo_to_image(calib: Mapping[str, np.ndarray]) -> np.ndarray:
    """The (3, 4) matrix ``P2 @ R0_rect @ Tr_velo_to_cam`` taking homogeneous velodyne points (metres) to pixels.

    Args:
        calib: name -> matrix from :func:`~freespace.io.calib.read_kitti_calib` (``P2``, ``R0_rect`` or
            ``R_rect``, ``Tr_velo_to_cam`` or ``Tr_velo_cam``).

    Raises:
        FreespaceInputError: a matrix missing or malformed.
    """
    p2, rot, trans = kitti_matrices(calib)
    rigid = np.eye(4)
    rigid[:3, :3], rigid[:3, 3] = rot, trans
    return p2 @ rigid


def project_velodyne(
    points: np.ndarray | Any,
    calib: Mapping[str, np.ndarray],
    image_shape: tuple[int, int],
    *,
    min_depth_m: float = 0.0,
) -> np.ndarray:
    """A sparse depth image from a velodyne scan: the nearest point's depth per pixel.

    Args:
        points: (N, 4) (x, y, z, reflectance) or (N, 3) float32/float64 velodyne points, metres (KITTI frame),
            or the :class:`~freespace.io.cloud.PointCloud` that :func:`~freespace.io.kitti.read_kitti_bin` returns.
        calib: the KITTI calibration matrices (see :func:`kitti_velo_to_image`).
        image_shape: (H, W) of the colour image, pixels.
        min_depth_m: points with depth w <= this (metres; 0: behind the camera or on its plane) are dropped.

    Returns:
        (H, W) float32 depth along camera 2's optical axis, metres; 0 where no point lands. Where several points
        land in one pixel the nearest wins; points outside the image are dropped.

    Raises:
        FreespaceInputError: points of the wrong shape or dtype, or non-finite; a bad image shape; calibration
            matrices missing or malformed.
    """
    path = None
    if not isinstance(points, np.ndarray) and hasattr(points, "points") and hasattr(points, "frame"):
        path = getattr(points, "path", None) or None  # a PointCloud (not imported: geometry sits below io)
        if points.frame not in ("kitti_velodyne", "file"):
            raise FreespaceInputError(f"points must be in KITTI's velodyne frame, got frame {points.frame!r}", path)
        points = points.points
    if (
        not isinstance(points, np.ndarray)
        or points.ndim != 2
        or points.shape[1] not in (3, 4)
        or points.dtype not in (np.float32, np.float64)
    ):
        desc = f"{points.shape} {points.dtype}" if isinstance(points, np.ndarray) else type(points).__name__
        raise FreespaceInputError(f"velodyne points must be (N, 4) or (N, 3) float32 or float64, got {desc}", path)
    xyz = points[:, :3].astype(np.float64)
    if not np.isfinite(xyz).all():
        raise FreespaceInputError(
            f"velodyne points hold {int((~np.isfinite(xyz)).any(axis=1).sum())} non-finite rows", path
        )
    if (
        not isinstance(image_shape, tuple | list)
        or len(image_shape) != 2
        or not all(
            isinstance(s, int | np.integer) and not isinstance(s, bool) and 0 < s <= 100_000 for s in image_shape
        )
    ):
        raise FreespaceInputError(f"image_shape must be (H, W) positive pixel counts, got {image_shape!r}")
    if isinstance(min_depth_m, bool) or not isinstance(min_depth_m, int | float) or not min_depth_m >= 0:
        raise FreespaceInputError(f"min_depth_m must be a number >= 0 (metres), got {min_depth_m!r}")
    height, width = int(image_shape[0]), int(image_shape[1])
    proj = kitti_velo_to_image(calib)
    img = xyz @ proj[:, :3].T + proj[:, 3]  # (N, 3): x, y, w
    depth = img[:, 2]
    front = depth > min_depth_m
    img, depth = img[front], depth[front]
    col = np.floor(img[:, 0] / depth + 0.5)
    row = np.floor(img[:, 1] / depth + 0.5)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    flat = (row[inside] * width + col[inside]).astype(np.int64)
    depth = depth[inside]
    out = np.zeros(height * width, dtype=np.float32)
    if flat.size:
        order = np.lexsort((depth, flat))  # by pixel, nearest first within a pixel
        flat, depth = flat[order], depth[order]
        first = np.ones(flat.size, dtype=bool)
        first[1:] = flat[1:] != flat[:-1]
        out[flat[first]] = depth[first]
    return out.reshape(height, width)


__all__ = ["kitti_velo_to_image", "project_velodyne"]
