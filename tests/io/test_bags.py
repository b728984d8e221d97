"""Bags through rosbags: a RealSense-style ROS 1 bag and ROS 2 bags written by rosbags' writers, read back as the
clouds the file readers would give; wrong topics, missing intrinsics and broken bags named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from _bags import DEPTH_TOPIC, write_realsense_bag, write_ros2_bag
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.io.bags import BagReader, bag_path, is_bag
from freespace.io.depth import DepthEncoding, decode_depth, depth_to_points

pytest.importorskip("rosbags")

CAMERA = PinholeIntrinsics(40.0, 42.0, 11.5, 7.5, 24, 16)


def _depths(n: int = 4, seed: int = 0) -> list[np.ndarray]:
    """n z16 frames (16 x 24): 500..3000 units with holes (0)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = rng.integers(500, 3000, (16, 24)).astype(np.uint16)
        d[rng.random(d.shape) < 0.1] = 0
        out.append(d)
    return out


@pytest.fixture(scope="module")
def realsense(tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    depths = _depths()
    path = write_realsense_bag(tmp_path_factory.mktemp("bag") / "walk.bag", depths, CAMERA, depth_units=0.0001)
    return path, depths


def test_a_realsense_recording_reads_as_its_depth_frames(realsense) -> None:
    path, depths = realsense
    with BagReader(path) as bag:
        assert bag.topic.name == DEPTH_TOPIC and bag.topic.encoding == "mono16" and len(bag) == 4
        assert [t.name for t in bag.candidates] == [DEPTH_TOPIC]  # the rgb8 colour stream is no candidate
        assert bag.intrinsics == CAMERA and bag.intrinsics_source.endswith("/info/camera_info")
        assert bag.depth_scale == 0.0001 and "Depth Units" in bag.depth_scale_source
        frames = list(bag.frames())
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [f.time_s for f in frames] == pytest.approx([0.0, 1 / 30, 2 / 30, 3 / 30], abs=1e-6)
    for frame, depth in zip(frames, depths, strict=True):
        expected = depth_to_points(decode_depth(depth, DepthEncoding(scale=0.0001), np.float64), CAMERA)
        np.testing.assert_array_equal(frame.cloud.points, expected)
        assert frame.cloud.frame == "sensor" and frame.cloud.path == f"{path}:{DEPTH_TOPIC}"
        assert frame.cloud.fields["u"].shape == (len(expected),)


def test_given_intrinsics_and_encoding_win(realsense, tmp_path: Path) -> None:
    path, depths = realsense
    other = PinholeIntrinsics(30.0, 30.0, 12.0, 8.0, 24, 16)
    with BagReader(path, intrinsics=other, depth_encoding=DepthEncoding(scale=0.002)) as bag:
        assert bag.intrinsics_source == "given" and bag.depth_scale == 0.002
        first = next(bag.frames())
    expected = depth_to_points(decode_depth(depths[0], DepthEncoding(scale=0.002), np.float64), other)
    np.testing.assert_array_equal(first.cloud.points, expected)
    with BagReader(path, intrinsics="d435-848x480") as bag:
        assert bag.intrinsics.width == 848


def test_without_depth_units_16_bit_images_are_millimetres(tmp_path: Path) -> None:
    path = write_realsense_bag(tmp_path / "mm.bag", _depths(1), CAMERA, depth_units=None, with_color=False)
    with BagReader(path) as bag:
        assert bag.depth_scale == 0.001 and "default" in bag.depth_scale_source


def test_start_stride_and_max_frames(realsense) -> None:
    with BagReader(realsense[0]) as bag:
        assert [f.index for f in bag.frames(stride=2)] == [0, 2]
        assert [f.index for f in bag.frames(start_s=0.05, max_frames=1)] == [2]
        assert [f.index for f in bag.frames(start_s=10.0)] == []


def test_ros2_clouds_and_metre_images(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    clouds = [rng.uniform(-1, 1, (50, 3)).astype(np.float32) for _ in range(3)]
    clouds[1][4] = np.nan  # kept, as the file readers keep NaN rows
    metres = [np.full((16, 24), 1.25, np.float32)]
    metres[0][0, :5] = np.nan
    path = write_ros2_bag(tmp_path / "rec", clouds=clouds, metre_images=metres, camera=CAMERA)
    assert is_bag(path) and bag_path(next(path.glob("*.db3"))) == path
    with pytest.raises(FreespaceInputError, match="several depth and cloud topics") as info:
        BagReader(path).__enter__()
    assert "/camera/depth/points (point cloud, 3 messages)" in str(info.value)
    with BagReader(path, "/camera/depth/points") as bag:
        got = list(bag.frames())
    assert [f.time_s for f in got] == pytest.approx([0.0, 0.1, 0.2])
    for frame, cloud in zip(got, clouds, strict=True):
        np.testing.assert_array_equal(frame.cloud.points, cloud)
        assert frame.cloud.points.dtype == np.float32 and frame.cloud.frame == "sensor"
    with BagReader(path, "/camera/depth/image_rect_raw") as bag:
        assert bag.intrinsics == CAMERA and bag.intrinsics_source == "/camera/depth/camera_info"
        assert bag.depth_scale is None
        (frame,) = bag.frames()
    assert len(frame.cloud) == 16 * 24 - 5
    np.testing.assert_allclose(frame.cloud.points[:, 2], 1.25)
    with BagReader(path, "/camera/depth/image_rect_raw", depth_encoding=DepthEncoding()) as bag:
        with pytest.raises(FreespaceInputError, match="32FC1"):
            next(bag.frames())


def test_mcap_storage_and_a_body_frame_cloud(tmp_path: Path) -> None:
    cloud = np.array([[1.0, 2.0, 3.0]], np.float32)
    path = write_ros2_bag(tmp_path / "lidar", clouds=[cloud], cloud_frame="base_link", storage="mcap")
    with BagReader(path) as bag:
        assert bag.frame_id() == "base_link"
        (frame,) = bag.frames()
    assert frame.cloud.frame == "file"
    np.testing.assert_array_equal(frame.cloud.points, cloud)


def test_wrong_topics_and_missing_intrinsics_are_named(realsense, tmp_path: Path) -> None:
    path = realsense[0]
    with pytest.raises(FreespaceInputError, match="'/nope' is not in this bag; depth and cloud topics: /device_0"):
        BagReader(path, "/nope").__enter__()
    with pytest.raises(FreespaceInputError, match="is not a depth image"):
        BagReader(path, "/device_0/sensor_1/Color_0/image/data").__enter__()
    bare = write_realsense_bag(tmp_path / "bare.bag", _depths(1), CAMERA, with_info=False, with_color=False)
    with pytest.raises(FreespaceInputError, match="no camera_info for depth topic") as info:
        BagReader(bare).__enter__()
    assert "bare.bag" in str(info.value) and "--intrinsics" in str(info.value)


def test_broken_bags_are_named(realsense, tmp_path: Path, rejects) -> None:
    def read(path: Path) -> list:
        with BagReader(path) as bag:
            return list(bag.frames())

    rejects(read, tmp_path / "missing.bag", "no such bag")
    (tmp_path / "text.bag").write_text("hello\n")
    rejects(read, tmp_path / "text.bag", "not a readable bag")
    data = realsense[0].read_bytes()
    (tmp_path / "cut.bag").write_bytes(data[: len(data) // 2])
    rejects(read, tmp_path / "cut.bag")
    (tmp_path / "folder").mkdir()
    rejects(read, tmp_path / "folder", "metadata.yaml")
    only_colour = tmp_path / "colour"
    write_ros2_bag(only_colour)  # an empty ROS 2 bag
    rejects(read, only_colour, "no depth image")
