"""Bags written with rosbags' own writers for the bag tests (import as ``from _bags import ...``): a ROS 1 bag laid
out like a RealSense recording, and ROS 2 bags of depth images and point clouds."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from freespace.core.camera import PinholeIntrinsics

DEPTH_TOPIC = "/device_0/sensor_0/Depth_0/image/data"
INFO_TOPIC = "/device_0/sensor_0/Depth_0/info/camera_info"
UNITS_TOPIC = "/device_0/sensor_0/option/Depth Units/value"
COLOR_TOPIC = "/device_0/sensor_1/Color_0/image/data"


def _typestore(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _header(ts, seq: int, stamp_s: float, frame_id: str):
    sec = int(stamp_s)
    time = ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((stamp_s - sec) * 1e9))
    fields = {"seq": seq} if "seq" in ts.types["std_msgs/msg/Header"].__dataclass_fields__ else {}
    return ts.types["std_msgs/msg/Header"](**fields, stamp=time, frame_id=frame_id)


def image_msg(ts, values: np.ndarray, encoding: str, seq: int, stamp_s: float, *, big_endian: bool = False):
    """A sensor_msgs/Image of ``values`` (H, W) uint16 or float32, rows padded by 4 bytes."""
    h, w = values.shape
    dtype = values.dtype.newbyteorder(">" if big_endian else "<")
    rows = values.astype(dtype).view(np.uint8).reshape(h, -1)
    padded = np.concatenate([rows, np.zeros((h, 4), np.uint8)], axis=1)
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, seq, stamp_s, "camera_depth_optical_frame"),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=int(big_endian),
        step=padded.shape[1],
        data=padded.ravel(),
    )


def info_msg(ts, camera: PinholeIntrinsics, ros1: bool):
    """A sensor_msgs/CameraInfo of ``camera`` (K; ROS 1 names its arrays in capitals, ROS 2 in lower case)."""
    k = np.array([camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0])
    arrays = {"D": np.zeros(5), "K": k, "R": np.eye(3).ravel(), "P": np.zeros(12)}
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return ts.types["sensor_msgs/msg/CameraInfo"](
        header=_header(ts, 0, 1.0, "camera_depth_optical_frame"),
        height=camera.height,
        width=camera.width,
        distortion_model="plumb_bob",
        **{(name if ros1 else name.lower()): value for name, value in arrays.items()},
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def cloud_msg(ts, points: np.ndarray, seq: int, stamp_s: float, frame_id: str = "camera_depth_optical_frame"):
    """A sensor_msgs/PointCloud2 of ``points`` (N, 3) float32 with an intensity field after them (16 bytes)."""
    field = ts.types["sensor_msgs/msg/PointField"]
    fields = [field(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(("x", "y", "z", "intensity"))]
    data = np.concatenate([points.astype("<f4"), np.ones((len(points), 1), "<f4")], axis=1)
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=_header(ts, seq, stamp_s, frame_id),
        height=1,
        width=len(points),
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=16 * len(points),
        data=data.view(np.uint8).ravel(),
        is_dense=True,
    )


def write_realsense_bag(
    path: Path,
    depths: Sequence[np.ndarray],
    camera: PinholeIntrinsics,
    *,
    depth_units: float | None = 0.001,
    period_s: float = 1 / 30,
    with_info: bool = True,
    with_color: bool = True,
) -> Path:
    """A ROS 1 bag laid out like a RealSense recording: z16 depth frames (mono16) on :data:`DEPTH_TOPIC`, the
    depth stream's camera_info, the depth units option, and a colour stream (rgb8, not depth)."""
    from rosbags.rosbag1 import Writer

    ts = _typestore(True)
    t0 = 1_700_000_000.0
    with Writer(path) as writer:
        if depth_units is not None:
            units = writer.add_connection(UNITS_TOPIC, "std_msgs/msg/Float32", typestore=ts)
            msg = ts.types["std_msgs/msg/Float32"](data=depth_units)
            writer.write(units, int(t0 * 1e9), ts.serialize_ros1(msg, "std_msgs/msg/Float32"))
        if with_info:
            info = writer.add_connection(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", typestore=ts)
            writer.write(info, int(t0 * 1e9), ts.serialize_ros1(info_msg(ts, camera, True), info.msgtype))
        image = writer.add_connection(DEPTH_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
        color = writer.add_connection(COLOR_TOPIC, "sensor_msgs/msg/Image", typestore=ts) if with_color else None
        for i, depth in enumerate(depths):
            stamp = t0 + i * period_s
            msg = image_msg(ts, depth, "mono16", i, stamp)
            writer.write(image, int(stamp * 1e9), ts.serialize_ros1(msg, image.msgtype))
            if color is not None:
                h, w = depth.shape
                rgb = ts.types["sensor_msgs/msg/Image"](
                    header=_header(ts, i, stamp, "color"), height=h, width=w, encoding="rgb8", is_bigendian=0,
                    step=3 * w, data=np.zeros(3 * h * w, np.uint8),
                )  # fmt: skip
                writer.write(color, int(stamp * 1e9), ts.serialize_ros1(rgb, color.msgtype))
    return path


def write_ros2_bag(
    path: Path,
    *,
    clouds: Sequence[np.ndarray] = (),
    metre_images: Sequence[np.ndarray] = (),
    camera: PinholeIntrinsics | None = None,
    cloud_frame: str = "camera_depth_optical_frame",
    storage: str = "sqlite3",
) -> Path:
    """A ROS 2 bag folder: PointCloud2 clouds on ``/camera/depth/points``, 32FC1 depth images (metres) on
    ``/camera/depth/image_rect_raw`` with ``/camera/depth/camera_info``, 10 messages a second."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore(False)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        if clouds:
            c = writer.add_connection("/camera/depth/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
            for i, points in enumerate(clouds):
                stamp = 100.0 + 0.1 * i
                writer.write(
                    c, int(stamp * 1e9), ts.serialize_cdr(cloud_msg(ts, points, i, stamp, cloud_frame), c.msgtype)
                )
        if metre_images:
            assert camera is not None
            info = writer.add_connection("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
            writer.write(info, int(100e9), ts.serialize_cdr(info_msg(ts, camera, False), info.msgtype))
            c = writer.add_connection("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image", typestore=ts)
            for i, metres in enumerate(metre_images):
                stamp = 100.0 + 0.1 * i
                msg = image_msg(ts, metres.astype(np.float32), "32FC1", i, stamp)
                writer.write(c, int(stamp * 1e9), ts.serialize_cdr(msg, c.msgtype))
    return path
