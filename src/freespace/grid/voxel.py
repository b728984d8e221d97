"""Voxel occupancy grids of a point cloud: VoxNet's "hit" grid (Maturana & Scherer 2015).

A voxel is 1 where at least one point falls in it, else 0. The grid spans the x/y/z region of a
:class:`~freespace.grid.GridSpec` (sensor frame, metres: x right, y down, z forward) with ``size`` voxels along
each axis, so voxels are boxes of ``(x_max - x_min) / size`` by ``(y_max - y_min) / size`` by
``(z_max - z_min) / size`` metres (4.7 x 3.1 x 6.25 cm for the default spec at size 32); the spec's resolution
is not used. The array is laid out ``(z, y, x)``: index ``[iz, iy, ix]``.

Binning follows the CGM's rule (``spec.py``): a point counts when ``x_min <= x < x_max``, ``y_min <= y < y_max``
and ``z_min < z <= z_max``; its voxel is ``floor((v - v_min) / step)`` per axis, computed in float64 and clamped to
``size - 1`` (so ``z = z_max`` and float rounding at the top edge land in the last voxel).
"""

from __future__ import annotations

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.grid.cgm import check_points
from freespace.grid.spec import GridSpec

#: Voxels per axis above which a grid is refused (1024^3 float32 is 4 GiB).
MAX_VOXELS_PER_AXIS = 1024


def voxel_grid(points: np.ndarray, spec: GridSpec = GridSpec(), size: int = 32) -> np.ndarray:
    """Occupancy ("hit") grid of a point cloud over the spec's region.

    Args:
        points: (N, 3) float32 or float64, metres, sensor frame (x right, y down, z forward); rows with NaN or
            inf and points outside the region are dropped.
        spec: the region (x/y/z extents); its resolution is not used.
        size: voxels along each axis, 1..1024.

    Returns:
        (size, size, size) float32 laid out (z, y, x): 1.0 where at least one point fell, else 0.0.
    """
    points = check_points(points)
    if not isinstance(spec, GridSpec):
        raise FreespaceInputError(f"spec must be a GridSpec, got {type(spec).__name__}")
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or not 1 <= size <= MAX_VOXELS_PER_AXIS:
        raise FreespaceInputError(f"size must be an integer in [1, {MAX_VOXELS_PER_AXIS}], got {size!r}")
    size = int(size)
    p = np.asarray(points, dtype=np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    keep = spec.contains(p)  # the CGM's region test: NaN rows drop out here

    def cell(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
        idx = np.floor((values[keep] - lo) / ((hi - lo) / size)).astype(np.int64)
        np.clip(idx, 0, size - 1, out=idx)
        return idx

    flat = (cell(z, spec.z_min, spec.z_max) * size + cell(y, spec.y_min, spec.y_max)) * size + cell(
        x, spec.x_min, spec.x_max
    )
    grid = np.zeros(size**3, dtype=np.float32)
    grid[flat] = 1.0
    return grid.reshape(size, size, size)
