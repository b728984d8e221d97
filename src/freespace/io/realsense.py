"""Live depth frames from a RealSense camera through pyrealsense2 (the ``realsense`` extra).

    with RealSenseCamera(serial=None) as camera:             # the only camera, or the one with this serial
        camera.serial, camera.intrinsics, camera.depth_scale
        for frame in camera.frames(max_frames=100):
            frame.index, frame.time_s, frame.cloud            # sensor frame: x right, y down, z forward, metres

The depth stream runs at 848 x 480, 30 frames/s, z16 (the D435 mode freespace's models are trained for); each
frame is back-projected with the stream's own intrinsics and the device's depth scale, as a depth image file is
(:func:`~freespace.io.depth.depth_to_points`). Without pyrealsense2 or without a camera the errors say so in one
line. Recordings (``.bag``) are read without pyrealsense2: :mod:`freespace.io.bags`.
"""

from __future__ import annotations

from collections.abc import Iterator
from types import TracebackType
from typing import Any

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.io.bags import CloudFrame
from freespace.io.cloud import PointCloud
from freespace.io.depth import DepthEncoding, _back_project, decode_depth
from freespace.io.video import check_stream_options

#: The depth mode: width, height (pixels), frames per second.
DEPTH_MODE: tuple[int, int, int] = (848, 480, 30)
#: How long to wait for a frame, milliseconds.
FRAME_TIMEOUT_MS = 5000


def _rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise FreespaceError(
            f"live RealSense capture needs pyrealsense2: pip install 'freespace[realsense]' ({exc})"
        ) from exc
    return rs


def realsense_serials() -> list[str]:
    """Serial numbers of the RealSense cameras connected (FreespaceError without pyrealsense2)."""
    rs = _rs()
    return [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]


class RealSenseCamera:
    """A RealSense camera's depth stream (module docstring); use it as a context manager.

    Args:
        serial: the camera's serial number; None: the only camera connected.

    Attributes (once open):
        serial: the camera's serial number.
        intrinsics: the depth stream's pinhole intrinsics, pixels.
        depth_scale: metres per z16 unit (the device's depth units, usually 0.001).

    Raises:
        FreespaceError: pyrealsense2 is not installed.
        FreespaceInputError: no camera connected, none with that serial (the serials found listed), several and
            none chosen, or the stream does not start.
    """

    def __init__(self, serial: str | None = None) -> None:
        self.want = serial or None
        self.serial = ""
        self.intrinsics: PinholeIntrinsics | None = None
        self.depth_scale = 0.001
        self._pipeline: Any = None

    def __enter__(self) -> RealSenseCamera:
        rs = _rs()
        serials = realsense_serials()
        if not serials:
            raise FreespaceInputError("no RealSense camera found (is it connected, on a USB 3 port?)")
        if self.want is not None and self.want not in serials:
            raise FreespaceInputError(f"no RealSense camera with serial {self.want}; connected: {', '.join(serials)}")
        if self.want is None and len(serials) > 1:
            raise FreespaceInputError(f"several RealSense cameras ({', '.join(serials)}): give one serial")
        self.serial = self.want or serials[0]
        width, height, fps = DEPTH_MODE
        config = rs.config()
        config.enable_device(self.serial)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(config)
        except RuntimeError as exc:
            raise FreespaceInputError(f"RealSense {self.serial}: the depth stream does not start ({exc})") from exc
        self._pipeline = pipeline
        self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        i = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        self.intrinsics = PinholeIntrinsics(i.fx, i.fy, i.ppx, i.ppy, i.width, i.height)
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        if self._pipeline is not None:
            self._pipeline.stop()
            self._pipeline = None

    def frames(self, *, start_s: float = 0.0, stride: int = 1, max_frames: int | None = None) -> Iterator[CloudFrame]:
        """Depth frames as they come (until ``max_frames``, or Ctrl-C), as :class:`~freespace.io.bags.CloudFrame`;
        ``start_s`` skips the first seconds, ``stride`` keeps every n-th frame."""
        check_stream_options(start_s, stride, max_frames)
        if self._pipeline is None or self.intrinsics is None:
            raise FreespaceError("RealSenseCamera.frames outside its with block")
        encoding = DepthEncoding(scale=self.depth_scale)
        source = f"realsense:{self.serial}"
        first_s: float | None = None
        offset: int | None = None
        kept = index = 0
        while max_frames is None or kept < max_frames:
            try:
                frames = self._pipeline.wait_for_frames(FRAME_TIMEOUT_MS)
            except RuntimeError as exc:
                raise FreespaceInputError(f"RealSense {self.serial}: no frame came ({exc})") from exc
            depth = frames.get_depth_frame()
            if not depth:
                continue
            stamp = depth.get_timestamp() / 1000.0  # milliseconds
            first_s = stamp if first_s is None else first_s
            index += 1
            if stamp - first_s < start_s:
                continue
            offset = index if offset is None else offset
            if (index - offset) % stride:
                continue
            raw = np.array(np.asanyarray(depth.get_data()), dtype=np.uint16)  # (H, W) z16, copied off the buffer
            points, u, v = _back_project(decode_depth(raw, encoding, dtype=np.float64), self.intrinsics)
            kept += 1
            cloud = PointCloud(points=points, fields={"u": u, "v": v}, path=source, frame="sensor")
            yield CloudFrame(index - 1, stamp - first_s, stamp, cloud)


__all__ = ["DEPTH_MODE", "RealSenseCamera", "realsense_serials"]
