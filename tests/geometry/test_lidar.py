"""KITTI velodyne -> sparse depth image, on a hand-written calibration and points whose pixels are worked by hand.

Calibration: fx = fy = 500, cx = 320, cy = 240 (a 640 x 480 image); camera 2 is 0.06 m left of the rectified
origin (``P2[0, 3] = 500 * 0.06 = 30``), ``R0_rect`` identity, ``Tr_velo_to_cam`` the plain axis swap
(x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo) with no offset. So a velodyne point (x, y, z) lands at
``u = 320 + (500 * -y + 30) / x``, ``v = 240 + 500 * -z / x``, depth x.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.geometry.lidar import kitti_velo_to_image, project_velodyne
from freespace.io.calib import read_kitti_calib
from freespace.io.kitti import read_kitti_bin

CALIB_TEXT = """\
P0: 500 0 320 0 0 500 240 0 0 0 1 0
P2: 500 0 320 30 0 500 240 0 0 0 1 0
R0_rect: 1 0 0 0 1 0 0 0 1
Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0
Tr_imu_to_velo: 1 0 0 0 0 1 0 0 0 0 1 0
"""

POINTS = np.array(
    [
        [10.0, 0.0, 0.0, 0.5],  # u = 320 + 3 = 323, v = 240, depth 10
        [10.0, -1.0, 0.5, 0.1],  # u = 320 + (500 + 30) / 10 = 373, v = 240 - 25 = 215, depth 10
        [20.0, -2.06, 1.0, 0.1],  # u = 320 + (1030 + 30) / 20 = 373, v = 215: same pixel, farther: loses
        [-5.0, 0.0, 0.0, 0.9],  # behind the camera (it would land near (314, 240)): dropped
        [10.0, -10.0, 0.0, 0.2],  # u = 823: outside the image
        [4.0, -1.0, -0.5, 0.3],  # u = 320 + 530 / 4 = 452.5 -> column 453 (halves up), v = 302.5 -> row 303
    ],
    dtype=np.float32,
)


@pytest.fixture
def calib(tmp_path: Path) -> dict[str, np.ndarray]:
    path = tmp_path / "000000.txt"
    path.write_text(CALIB_TEXT)
    return read_kitti_calib(path)


def test_projection_matrix(calib: dict[str, np.ndarray]) -> None:
    m = kitti_velo_to_image(calib)
    assert m.shape == (3, 4)
    np.testing.assert_allclose(m @ [10.0, 0.0, 0.0, 1.0], [3230.0, 2400.0, 10.0])


def test_sparse_depth_hand_made(calib: dict[str, np.ndarray]) -> None:
    depth = project_velodyne(POINTS, calib, (480, 640))
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    expected = np.zeros((480, 640), np.float32)
    expected[240, 323] = 10.0
    expected[215, 373] = 10.0  # the nearer of two points wins
    expected[303, 453] = 4.0
    np.testing.assert_array_equal(depth, expected)
    # Point order does not matter: the nearest wins whichever comes first.
    np.testing.assert_array_equal(project_velodyne(POINTS[::-1].copy(), calib, (480, 640)), expected)
    # (N, 3) works as well; min_depth_m drops the near point.
    near_dropped = project_velodyne(POINTS[:, :3].astype(np.float64), calib, (480, 640), min_depth_m=5.0)
    assert near_dropped[303, 453] == 0.0 and near_dropped[240, 323] == 10.0


def test_point_cloud_input(tmp_path: Path, calib: dict[str, np.ndarray]) -> None:
    scan = tmp_path / "000000.bin"
    scan.write_bytes(POINTS.astype("<f4").tobytes())
    depth = project_velodyne(read_kitti_bin(scan), calib, (480, 640))
    assert np.count_nonzero(depth) == 3 and depth[215, 373] == 10.0


def test_empty_and_all_outside(calib: dict[str, np.ndarray]) -> None:
    assert not project_velodyne(np.zeros((0, 4), np.float32), calib, (4, 5)).any()
    assert not project_velodyne(POINTS, calib, (4, 5)).any()


def test_errors(calib: dict[str, np.ndarray]) -> None:
    with pytest.raises(FreespaceInputError, match=r"\(N, 4\) or \(N, 3\)"):
        project_velodyne(np.zeros((3, 2), np.float32), calib, (480, 640))
    with pytest.raises(FreespaceInputError, match=r"\(N, 4\) or \(N, 3\)"):
        project_velodyne(np.zeros((3, 4), np.int32), calib, (480, 640))
    bad = POINTS.copy()
    bad[0, 1] = np.nan
    with pytest.raises(FreespaceInputError, match="non-finite"):
        project_velodyne(bad, calib, (480, 640))
    with pytest.raises(FreespaceInputError, match="image_shape"):
        project_velodyne(POINTS, calib, (480,))  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="image_shape"):
        project_velodyne(POINTS, calib, (0, 640))
    with pytest.raises(FreespaceInputError, match="no P2"):
        project_velodyne(POINTS, {"R0_rect": np.eye(3)}, (480, 640))
    with pytest.raises(FreespaceInputError, match="12 values"):
        project_velodyne(POINTS, {**calib, "P2": np.eye(3)}, (480, 640))
