"""Voxel occupancy grids: a hand-made cloud binned by hand, the region's boundaries, NaN, errors."""

from __future__ import annotations

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec
from freespace.grid.voxel import voxel_grid

SPEC = GridSpec()  # x [-0.75, 0.75), y [-0.5, 0.5), z (0, 2]


def test_hand_made_cloud_at_size_4() -> None:
    # Voxels of 0.375 m (x) by 0.25 m (y) by 0.5 m (z); layout (z, y, x).
    points = np.array(
        [
            [-0.75, -0.5, 0.01],  # lowest corner of the region -> [0, 0, 0]
            [0.7499, 0.4999, 2.0],  # z = z_max is inside; highest corner -> [3, 3, 3]
            [0.0, 0.0, 1.0],  # on voxel faces: floor -> [2, 2, 2]
            [0.0, 0.0, 1.0],  # a second hit of the same voxel: still 1
            [-0.1, 0.3, 0.6],  # x 1, y 3, z 1 -> [1, 3, 1]
            [0.0, 0.0, 0.0],  # z = z_min is outside (the region is (z_min, z_max])
            [0.75, 0.0, 1.0],  # x = x_max is outside
            [0.0, 0.5, 1.0],  # y = y_max is outside
            [0.0, 0.0, 2.0001],  # beyond z_max
            [np.nan, 0.0, 1.0],  # NaN rows are dropped
            [0.0, np.inf, 1.0],
        ]
    )
    grid = voxel_grid(points, SPEC, size=4)
    expected = np.zeros((4, 4, 4), dtype=np.float32)
    for iz, iy, ix in ((0, 0, 0), (3, 3, 3), (2, 2, 2), (1, 3, 1)):
        expected[iz, iy, ix] = 1.0
    assert grid.dtype == np.float32 and grid.shape == (4, 4, 4)
    np.testing.assert_array_equal(grid, expected)
    np.testing.assert_array_equal(voxel_grid(points.astype(np.float32), SPEC, size=4), expected)


def test_axes_are_z_y_x() -> None:
    grid = voxel_grid(np.array([[0.74, -0.49, 1.99]]), SPEC, size=8)  # far right, top, far
    assert grid[7, 0, 7] == 1.0 and grid.sum() == 1.0


def test_default_size_and_empty_cloud() -> None:
    grid = voxel_grid(np.zeros((0, 3)))
    assert grid.shape == (32, 32, 32) and grid.dtype == np.float32 and not grid.any()


def test_region_follows_the_spec() -> None:
    spec = GridSpec(x_min=0.0, x_max=1.0, y_min=0.0, y_max=1.0, z_min=1.0, z_max=2.0, resolution=0.5)
    grid = voxel_grid(np.array([[0.5, 0.5, 1.5], [-0.1, 0.5, 1.5], [0.5, 0.5, 0.9]]), spec, size=2)
    assert grid[1, 1, 1] == 1.0 and grid.sum() == 1.0


@pytest.mark.parametrize(
    "call",
    [
        lambda: voxel_grid(np.zeros((3, 4))),
        lambda: voxel_grid(np.zeros((3, 3), dtype=np.int32)),
        lambda: voxel_grid([[0.0, 0.0, 1.0]]),  # type: ignore[arg-type]
        lambda: voxel_grid(np.zeros((1, 3)), size=0),
        lambda: voxel_grid(np.zeros((1, 3)), size=True),  # type: ignore[arg-type]
        lambda: voxel_grid(np.zeros((1, 3)), size=2000),
        lambda: voxel_grid(np.zeros((1, 3)), spec=None),  # type: ignore[arg-type]
    ],
)
def test_bad_arguments_are_refused(call: object) -> None:
    with pytest.raises(FreespaceInputError):
        call()  # type: ignore[operator]
