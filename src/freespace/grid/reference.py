"""Plain NumPy implementation of the CGM contract: the oracle the native kernel is tested against.

Both follow the same arithmetic in float64 (see ``spec.py`` for the contract), so counts agree exactly and
mean depths agree to the last bit.
"""

from __future__ import annotations

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.grid.spec import GridSpec


def _cell(values: np.ndarray, lo: float, res: float, n: int) -> np.ndarray:
    """floor((v - lo) / res) as int64, clamped to [0, n-1] (float rounding can give n at the top edge)."""
    idx = np.floor((values - lo) / res).astype(np.int64)
    np.clip(idx, 0, n - 1, out=idx)
    return idx


def cell_rows_cols(points: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """(N,) int64 row and column of the cell of each (N, 3) point inside the region (metres), by the CGM's rule:
    floor((v - lo) / resolution) in float64, clamped to the grid."""
    p = np.asarray(points, dtype=np.float64)
    return (
        _cell(p[:, 1], spec.y_min, spec.resolution, spec.height),
        _cell(p[:, 0], spec.x_min, spec.resolution, spec.width),
    )


def reference_accumulate(points: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Count, z-sum and smallest z per cell of (N, 3) points (metres, sensor frame).

    Returns:
        count: (H, W) int64; sum_z: (H, W) float64, summed in point order; min_z: (H, W) float64, +inf where
        the cell is empty.
    """
    p = np.asarray(points, dtype=np.float64)
    keep = spec.contains(p)  # NaN rows drop out here
    z = p[keep, 2]
    h, w = spec.height, spec.width
    row, col = cell_rows_cols(p[keep], spec)
    flat = row * w + col
    count = np.bincount(flat, minlength=h * w).reshape(h, w)
    sum_z = np.bincount(flat, weights=z, minlength=h * w).reshape(h, w)
    min_z = np.full(h * w, np.inf)
    np.minimum.at(min_z, flat, z)
    return count, sum_z, min_z.reshape(h, w)


def reference_finalize(
    count: np.ndarray, sum_z: np.ndarray, min_z: np.ndarray | None = None, nearest: bool = False
) -> np.ndarray:
    """(2, H, W) float32: channel 0 count, channel 1 mean z, or ``min_z`` with ``nearest`` (0 where empty)."""
    out = np.zeros((2, *count.shape), dtype=np.float32)
    out[0] = count
    hit = count > 0
    if nearest:
        if min_z is None:
            raise ValueError("nearest needs min_z")
        out[1][hit] = min_z[hit].astype(np.float32)
    else:
        out[1][hit] = (sum_z[hit] / count[hit]).astype(np.float32)
    return out


def reference_cgm(points: np.ndarray, spec: GridSpec) -> np.ndarray:
    """CGM of (N, 3) float32/float64 points (metres): (2, H, W) float32, channel 1 by ``spec.cell_depth``."""
    return reference_finalize(*reference_accumulate(points, spec), nearest=spec.nearest)


def reference_depth_points(
    depth: np.ndarray, intrinsics: PinholeIntrinsics, depth_scale: float, stride: int = 1
) -> np.ndarray:
    """Back-project a z16 depth image (H, W) uint16 to (N, 3) float64 points, row-major order, 0 = no depth.

    ``z = d * depth_scale``, ``x = z * ((u - cx) / fx)``, ``y = z * ((v - cy) / fy)`` (metres), for every
    ``stride``-th pixel along u and v.
    """
    d = depth[::stride, ::stride]
    u = np.arange(0, depth.shape[1], stride, dtype=np.float64)
    v = np.arange(0, depth.shape[0], stride, dtype=np.float64)
    ax = (u - intrinsics.cx) / intrinsics.fx
    ay = (v - intrinsics.cy) / intrinsics.fy
    valid = d != 0
    z = d.astype(np.float64) * depth_scale
    x = z * ax[None, :]
    y = z * ay[:, None]
    return np.stack([x[valid], y[valid], z[valid]], axis=1)


def reference_depth_cgm(
    depth: np.ndarray, intrinsics: PinholeIntrinsics, depth_scale: float, spec: GridSpec, stride: int = 1
) -> np.ndarray:
    """CGM of a z16 depth image through its point cloud: (2, H, W) float32."""
    return reference_cgm(reference_depth_points(depth, intrinsics, depth_scale, stride), spec)
