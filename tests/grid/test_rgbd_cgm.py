"""CGMs of the real RGB-D frames in ../shared/data/rgbd: each with its own depth encoding, through the readers."""

import numpy as np
import pytest

from freespace.core.camera import PRESETS
from freespace.grid import GridSpec, collision_grid_map, depth_to_cgm
from freespace.io import DEPTH_ENCODINGS, read_depth_raw, read_points, to_z16

ROOM = GridSpec(x_min=-2.0, x_max=2.0, y_min=-1.5, y_max=1.5, z_min=0.0, z_max=5.0, resolution=0.02)
FRAMES = [  # file, encoding, median depth (m) from the data card
    ("TUM_depth.png", "tum", 2.4),
    ("SUN_depth.png", "sun", 2.7),
    ("NYU_depth.pgm", "nyu-raw", 3.3),
]


@pytest.mark.shared
@pytest.mark.parametrize("name, encoding, median", FRAMES)
def test_real_frame_gives_a_sensible_cgm(shared_data, name, encoding, median):
    path = shared_data / "rgbd" / name
    cloud = read_points(path, intrinsics="primesense", depth_encoding=encoding)
    cgm = collision_grid_map(cloud.points, ROOM)
    count, mean_z = cgm
    x, y, z = cloud.points.T
    in_room = (x >= -2) & (x < 2) & (y >= -1.5) & (y < 1.5) & (z > 0) & (z <= 5)
    # most of a room-sized frame lands in a 4 x 3 x 5 m grid, every counted point exactly once
    assert count.sum() == in_room.sum() > 0.7 * len(cloud)
    # a real scene covers a good part of the map, not a few cells
    assert (count > 0).mean() > 0.1
    # the count-weighted mean depth of the map is the cloud's, and near the data card's median
    weighted = (count * mean_z).sum() / count.sum()
    assert weighted == pytest.approx(cloud.points[in_room, 2].mean(), rel=1e-5)
    assert abs(np.median(mean_z[count > 0]) - median) < 0.8
    assert mean_z[count > 0].min() > 0.3 and mean_z.max() <= 5.0


@pytest.mark.shared
@pytest.mark.parametrize("name, encoding, median", FRAMES[:2])
def test_linear_encodings_go_straight_to_the_kernel(shared_data, name, encoding, median):
    """z16 + scale through the one-pass depth kernel equals the cloud path, to the bit."""
    enc = DEPTH_ENCODINGS[encoding]
    path = shared_data / "rgbd" / name
    z16, scale = to_z16(read_depth_raw(path, byte_order=enc.byte_order), enc)
    direct = depth_to_cgm(z16, PRESETS["primesense"], ROOM, depth_scale=scale)
    cloud = read_points(path, intrinsics="primesense", depth_encoding=encoding)
    np.testing.assert_array_equal(direct, collision_grid_map(cloud.points, ROOM))


@pytest.mark.shared
def test_wrong_encoding_gives_an_implausible_map(shared_data):
    """Decoding SUN's bit-rotated depth as plain millimetres puts nearly nothing in a room-sized grid."""
    right = read_points(shared_data / "rgbd" / "SUN_depth.png", intrinsics="primesense", depth_encoding="sun")
    wrong = read_points(shared_data / "rgbd" / "SUN_depth.png", intrinsics="primesense", depth_encoding="z16")
    assert collision_grid_map(wrong.points, ROOM)[0].sum() < 0.2 * collision_grid_map(right.points, ROOM)[0].sum()
