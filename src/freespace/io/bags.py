"""Depth frames from ROS 1 and ROS 2 bags and RealSense ``.bag`` recordings, read with rosbags (pure Python).

    with BagReader("walk.bag") as bag:                      # the only depth or cloud topic (or topic=...)
        bag.topic, bag.intrinsics, bag.depth_scale          # what was chosen and found
        for frame in bag.frames(start_s=2.0, stride=3):
            frame.index, frame.time_s, frame.cloud          # PointCloud, sensor frame for depth images

What a bag holds and how it becomes points:

* ``sensor_msgs/Image`` depth images, encoding ``16UC1`` or ``mono16`` (raw samples: metres = sample x scale, 0 =
  no depth; the scale is a given :class:`~freespace.io.depth.DepthEncoding`, else the RealSense recording's
  ``.../option/Depth Units/value``, else 1 mm, ROS's convention) or ``32FC1`` (metres; NaN or 0 = no depth),
  back-projected with pinhole intrinsics into the sensor frame (x right, y down, z forward, metres): given ones,
  else the bag's ``sensor_msgs/CameraInfo`` of that camera (``K``; its sibling topic ``.../camera_info``, a
  RealSense recording's ``.../info/camera_info``, or the bag's only CameraInfo topic). Distortion is not removed:
  RealSense depth streams are rectified.
* ``sensor_msgs/PointCloud2`` clouds, float32 or float64 ``x``, ``y``, ``z`` fields, taken as stored (NaN rows
  kept, as the file readers keep them); a cloud whose ``frame_id`` names an optical frame (``..._optical_frame``)
  is in the sensor frame, any other is marked ``frame="file"``.

A RealSense recording (the RealSense Viewer's or ``rs-record``'s ``.bag``) is a ROS 1 bag of this kind: depth on
``/device_0/sensor_0/Depth_0/image/data`` (``mono16``), intrinsics on ``.../Depth_0/info/camera_info``, depth units
on ``/device_0/sensor_0/option/Depth Units/value``. A ROS 2 bag is its folder (``metadata.yaml`` beside the
``.db3`` or ``.mcap`` files) or one of those files. rosbags is the ``ros`` extra (``pip install 'freespace[ros]'``).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.io.cloud import PointCloud
from freespace.io.depth import DepthEncoding, _back_project, decode_depth, read_intrinsics_json
from freespace.io.video import check_stream_options

PathLike = str | os.PathLike[str]

#: Files read as bags: ROS 1 ``.bag`` (RealSense recordings too), ROS 2 storage files; a folder with a
#: ``metadata.yaml`` is a ROS 2 bag as well.
BAG_SUFFIXES: tuple[str, ...] = (".bag", ".db3", ".mcap")
IMAGE_TYPE = "sensor_msgs/msg/Image"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
#: Depth image encodings: raw 16-bit samples, or float metres.
RAW_ENCODINGS: tuple[str, ...] = ("16UC1", "mono16")
METRE_ENCODINGS: tuple[str, ...] = ("32FC1",)
#: ROS's depth unit for 16-bit images (REP 118): millimetres.
ROS_DEPTH_SCALE = 0.001
#: PointField datatypes of coordinates: FLOAT32, FLOAT64.
_FLOAT_FIELDS = {7: "f4", 8: "f8"}
#: Largest image or cloud accepted, pixels or points.
MAX_ELEMENTS = 1 << 26


def _rosbags() -> tuple[Any, Any, Any]:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise FreespaceError(f"bags need rosbags (pip install 'freespace[ros]'): {exc}") from exc
    return AnyReader, Stores, get_typestore


def is_bag(path: PathLike) -> bool:
    """Whether ``path`` is a bag: a ``.bag``, ``.db3`` or ``.mcap`` file, or a folder with a ``metadata.yaml``."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix.lower() in BAG_SUFFIXES


def bag_path(path: PathLike) -> Path:
    """What rosbags opens for ``path``: a ROS 2 storage file's folder when it has a ``metadata.yaml``, else the
    path itself."""
    p = Path(path)
    if p.suffix.lower() in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
        return p.parent
    return p


@dataclass(frozen=True)
class BagTopic:
    """A topic frames can be read from.

    Attributes:
        name: the topic.
        msgtype: ``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/PointCloud2``.
        messages: how many messages it holds.
        encoding: an image topic's encoding (of its first message); "" for clouds.
    """

    name: str
    msgtype: str
    messages: int
    encoding: str = ""

    def describe(self) -> str:
        kind = f"depth image {self.encoding}" if self.msgtype == IMAGE_TYPE else "point cloud"
        return f"{self.name} ({kind}, {self.messages} messages)"


@dataclass(frozen=True)
class CloudFrame:
    """One frame of a stream of depth frames (a bag's topic, a live camera).

    Attributes:
        index: the message's number on its topic, 0 for the first (a live camera: the frame's number).
        time_s: seconds after the stream's first frame (by the messages' header stamps; the bag's receive times
            where the stamps are 0).
        stamp_s: the frame's own time stamp, seconds (ROS: since the epoch).
        cloud: its points, metres (:class:`~freespace.io.cloud.PointCloud`; ``path`` names the bag and topic).
    """

    index: int
    time_s: float
    stamp_s: float
    cloud: PointCloud


def resolve_intrinsics(intrinsics: PinholeIntrinsics | str | PathLike | None) -> PinholeIntrinsics | None:
    """Given intrinsics: a :class:`PinholeIntrinsics`, a preset name (:data:`~freespace.core.camera.PRESETS`) or
    a JSON file (:func:`~freespace.io.depth.read_intrinsics_json`); None stays None."""
    if intrinsics is None or isinstance(intrinsics, PinholeIntrinsics):
        return intrinsics
    if isinstance(intrinsics, str) and intrinsics in PRESETS:
        return PRESETS[intrinsics]
    if Path(intrinsics).suffix.lower() == ".json" or Path(intrinsics).exists():
        return read_intrinsics_json(intrinsics)[0]
    raise FreespaceInputError(
        f"intrinsics {str(intrinsics)!r} are neither a preset ({', '.join(PRESETS)}) nor a JSON file"
    )


def _stamp(msg: Any, received_ns: int) -> float:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is not None and (stamp.sec or stamp.nanosec):
        return stamp.sec + stamp.nanosec * 1e-9
    return received_ns * 1e-9


def _intrinsics_of_info(msg: Any, where: str) -> PinholeIntrinsics:
    """Pinhole intrinsics of a CameraInfo message (ROS 1 names its matrix ``K``, ROS 2 ``k``)."""
    k = np.asarray(getattr(msg, "K", getattr(msg, "k", ())), dtype=np.float64).ravel()
    if k.size != 9 or not np.isfinite(k).all() or k[0] <= 0 or k[4] <= 0:
        raise FreespaceInputError(f"camera_info {where} has no usable K matrix (got {k.tolist()})")
    return PinholeIntrinsics(
        fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5]), width=int(msg.width), height=int(msg.height)
    )


def depth_image_metres(msg: Any, encoding: DepthEncoding | None) -> np.ndarray:
    """(H, W) float64 depth in metres of a ``sensor_msgs/Image`` (NaN where there is no depth).

    Args:
        msg: the message (``height``, ``width``, ``encoding``, ``is_bigendian``, ``step``, ``data``).
        encoding: how 16-bit samples become metres; None: ROS's millimetres. A ``32FC1`` image holds metres
            and takes none.

    Raises:
        FreespaceInputError: another encoding, an encoding given for a 32FC1 image, too few bytes for the
            size and row step, an absurd size.
    """
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    kind = str(msg.encoding)
    if kind in RAW_ENCODINGS:
        dtype = np.dtype(">u2" if msg.is_bigendian else "<u2")
    elif kind in METRE_ENCODINGS:
        if encoding is not None:
            raise FreespaceInputError("a 32FC1 depth image holds metres: a depth encoding or scale does not apply")
        dtype = np.dtype(">f4" if msg.is_bigendian else "<f4")
    else:
        raise FreespaceInputError(
            f"depth images must be {', '.join(RAW_ENCODINGS + METRE_ENCODINGS)}; this one is {kind!r}"
        )
    if not (1 <= h and 1 <= w and h * w <= MAX_ELEMENTS) or step < w * dtype.itemsize:
        raise FreespaceInputError(f"image of {w} x {h} pixels with a row step of {step} bytes is malformed")
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < h * step:
        raise FreespaceInputError(
            f"image of {w} x {h} pixels at {step} bytes a row needs {h * step} bytes, has {data.size}"
        )
    rows = data[: h * step].reshape(h, step)[:, : w * dtype.itemsize]
    values = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    if kind in METRE_ENCODINGS:
        metres = values.astype(np.float64)
        metres[~(metres > 0)] = np.nan  # 0, negative and NaN: no depth
        return metres
    enc = DepthEncoding(scale=ROS_DEPTH_SCALE) if encoding is None else encoding
    # the message states its byte order (read above); an encoding's byte order is a file format's, not used here
    return decode_depth(values.astype(np.uint16), dataclasses.replace(enc, byte_order="native"), dtype=np.float64)


def cloud_points(msg: Any) -> tuple[np.ndarray, tuple[int, int] | None]:
    """(points (N, 3) float32 or float64, organized (height, width) or None) of a ``sensor_msgs/PointCloud2``.

    Raises:
        FreespaceInputError: no float ``x``, ``y``, ``z`` fields, fields past the point step, too few bytes.
    """
    h, w, step, row_step = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in "xyz" if n not in fields]
    if missing:
        names = ", ".join(sorted(fields)) or "none"
        raise FreespaceInputError(f"PointCloud2 lacks field(s) {', '.join(missing)} (it has {names})")
    formats = []
    for n in "xyz":
        f = fields[n]
        if f.datatype not in _FLOAT_FIELDS or f.count not in (0, 1):
            raise FreespaceInputError(
                f"PointCloud2 field {n!r} must be one float32 or float64, got datatype {f.datatype}"
            )
        if f.offset + int(_FLOAT_FIELDS[f.datatype][1]) > step:
            raise FreespaceInputError(f"PointCloud2 field {n!r} at offset {f.offset} runs past the point step {step}")
        formats.append((">" if msg.is_bigendian else "<") + _FLOAT_FIELDS[f.datatype])
    n_points = h * w
    if n_points > MAX_ELEMENTS or step < 1 or row_step < w * step:
        raise FreespaceInputError(
            f"PointCloud2 of {w} x {h} points, {step} bytes each, row step {row_step}, is malformed"
        )
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < h * row_step:
        raise FreespaceInputError(f"PointCloud2 of {w} x {h} points needs {h * row_step} bytes, has {data.size}")
    rows = np.ascontiguousarray(data[: h * row_step].reshape(h, row_step)[:, : w * step]).reshape(-1)
    record = np.dtype(
        {"names": list("xyz"), "formats": formats, "offsets": [fields[n].offset for n in "xyz"], "itemsize": step}
    )
    structured = rows.view(record)
    out = np.float64 if "f8" in "".join(formats) else np.float32
    points = np.empty((n_points, 3), dtype=out)
    for k, n in enumerate("xyz"):
        points[:, k] = structured[n]
    return points, ((h, w) if h > 1 else None)


class BagReader:
    """The frames of one depth or cloud topic of a bag (module docstring); use it as a context manager.

    Args:
        path: a ``.bag`` file, a ROS 2 bag folder, or one of its ``.db3`` / ``.mcap`` files.
        topic: the topic to read; None: the bag's only depth image or point cloud topic.
        intrinsics: for depth images: a :class:`PinholeIntrinsics`, a preset name or a JSON file; None: the bag's
            CameraInfo of that camera.
        depth_encoding: for 16-bit depth images: how samples become metres; None: the recording's depth units,
            else millimetres.

    Attributes (once open):
        topic: the :class:`BagTopic` read.
        candidates: every depth image and point cloud topic of the bag.
        intrinsics: the pinhole intrinsics used (depth images), or None (clouds).
        intrinsics_source: where they came from: ``"given"`` or the CameraInfo topic.
        depth_scale: metres per 16-bit sample, or None (clouds, 32FC1 images).
        depth_scale_source: ``"given"``, the RealSense depth-units topic, or ``"ROS default (mm)"``.

    Raises:
        FreespaceInputError: naming the bag: missing, unreadable or corrupt, no depth or cloud topic, several and
            none chosen, a topic it does not have (the candidates listed), no intrinsics for a depth topic.
        FreespaceError: rosbags is not installed.
    """

    def __init__(
        self,
        path: PathLike,
        topic: str | None = None,
        *,
        intrinsics: PinholeIntrinsics | str | PathLike | None = None,
        depth_encoding: DepthEncoding | None = None,
    ) -> None:
        self.path = Path(path)
        self._want = topic
        self._given_intrinsics = intrinsics
        self._encoding = depth_encoding
        self._reader: Any = None
        self.intrinsics: PinholeIntrinsics | None = None
        self.intrinsics_source = ""
        self.depth_scale: float | None = None
        self.depth_scale_source = ""
        self.candidates: list[BagTopic] = []

    # --------------------------------------------------------------------------------------------- opening

    def __enter__(self) -> BagReader:
        any_reader, stores, get_typestore = _rosbags()
        if not self.path.exists():
            raise FreespaceInputError("no such bag", self.path)
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise FreespaceInputError("is a folder without a metadata.yaml: not a ROS 2 bag", self.path)
        try:
            self._reader = any_reader([bag_path(self.path)], default_typestore=get_typestore(stores.ROS2_HUMBLE))
            self._reader.open()
        except Exception as exc:  # rosbags' AnyReaderError, ReaderError, ...; yaml, sqlite, struct errors
            self._reader = None
            raise FreespaceInputError(f"not a readable bag ({_first_line(exc)})", self.path) from exc
        try:
            self._choose()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        if self._reader is not None:
            try:
                self._reader.close()
            finally:
                self._reader = None

    def _first(self, connection: Any) -> tuple[Any, int] | None:
        """(first message, its receive time ns) of a connection, or None when it holds none."""
        for conn, received, raw in self._reader.messages(connections=[connection]):
            return self._deserialize(raw, conn), received
        return None

    def _deserialize(self, raw: bytes, connection: Any) -> Any:
        try:
            return self._reader.deserialize(raw, connection.msgtype)
        except Exception as exc:  # rosbags' SerdeError, struct and index errors of a broken message
            raise FreespaceInputError(
                f"a {connection.msgtype} message on {connection.topic} cannot be decoded ({_first_line(exc)})",
                self.path,
            ) from exc

    def _choose(self) -> None:
        """Pick the topic and find its intrinsics and depth scale."""
        by_topic: dict[str, list[Any]] = {}
        for c in self._reader.connections:
            by_topic.setdefault(c.topic, []).append(c)
        self.candidates = []
        for name, conns in sorted(by_topic.items()):
            msgtype = conns[0].msgtype
            count = sum(c.msgcount for c in conns)
            if msgtype == CLOUD_TYPE:
                self.candidates.append(BagTopic(name, msgtype, count))
            elif msgtype == IMAGE_TYPE:
                first = self._first_of(conns)
                encoding = "" if first is None else str(first[0].encoding)
                if encoding in RAW_ENCODINGS + METRE_ENCODINGS:
                    self.candidates.append(BagTopic(name, msgtype, count, encoding))
        listed = "; ".join(t.describe() for t in self.candidates) or "none"
        if self._want is not None:
            chosen = [t for t in self.candidates if t.name == self._want]
            if not chosen:
                what = (
                    "is not a depth image (16UC1, mono16, 32FC1) or point cloud topic"
                    if self._want in by_topic
                    else "is not in this bag"
                )
                raise FreespaceInputError(f"topic {self._want!r} {what}; depth and cloud topics: {listed}", self.path)
        elif len(self.candidates) != 1:
            if not self.candidates:
                topics = ", ".join(f"{n} ({c[0].msgtype})" for n, c in sorted(by_topic.items())) or "none"
                raise FreespaceInputError(
                    f"no depth image (16UC1, mono16, 32FC1) or point cloud topic; its topics: {topics}", self.path
                )
            raise FreespaceInputError(f"several depth and cloud topics, choose one (--topic): {listed}", self.path)
        else:
            chosen = self.candidates
        self.topic = chosen[0]
        self._connections = by_topic[self.topic.name]
        if self.topic.msgtype == IMAGE_TYPE:
            self._find_intrinsics(by_topic)
            if self.topic.encoding in RAW_ENCODINGS:
                self._find_depth_scale(by_topic)

    def _first_of(self, conns: list[Any]) -> tuple[Any, int] | None:
        for c in conns:
            first = self._first(c)
            if first is not None:
                return first
        return None

    def _find_intrinsics(self, by_topic: dict[str, list[Any]]) -> None:
        given = resolve_intrinsics(self._given_intrinsics)
        if given is not None:
            self.intrinsics, self.intrinsics_source = given, "given"
            return
        name = self.topic.name
        parent = name.rsplit("/", 1)[0]
        siblings = [parent + "/camera_info"]
        if name.endswith("/image/data"):  # a RealSense recording
            siblings.insert(0, name[: -len("/image/data")] + "/info/camera_info")
        infos = [n for n, c in by_topic.items() if c[0].msgtype == INFO_TYPE]
        found = next((s for s in siblings if s in infos), infos[0] if len(infos) == 1 else None)
        if found is None:
            listed = ", ".join(sorted(infos)) or "none"
            raise FreespaceInputError(
                f"no camera_info for depth topic {name} (CameraInfo topics: {listed}); give intrinsics "
                "(--intrinsics: a preset or a JSON file)",
                self.path,
            )
        first = self._first_of(by_topic[found])
        if first is None:
            raise FreespaceInputError(f"camera_info topic {found} holds no message; give intrinsics", self.path)
        try:
            self.intrinsics = _intrinsics_of_info(first[0], found)
        except FreespaceInputError as exc:
            raise FreespaceInputError(exc.reason, self.path) from exc
        self.intrinsics_source = found

    def _find_depth_scale(self, by_topic: dict[str, list[Any]]) -> None:
        if self._encoding is not None:
            self.depth_scale, self.depth_scale_source = self._encoding.scale, "given"
            return
        sensor = self.topic.name.split("/")[:3]  # ["", "device_0", "sensor_0"] of a RealSense recording
        units = "/".join(sensor) + "/option/Depth Units/value"
        if units in by_topic:
            first = self._first_of(by_topic[units])
            value = None if first is None else getattr(first[0], "data", None)
            if isinstance(value, int | float) and math.isfinite(value) and value > 0:
                # stored as float32: its shortest decimal (0.001, not 0.0010000000474974513)
                self.depth_scale, self.depth_scale_source = float(str(np.float32(value))), units
                return
        self.depth_scale, self.depth_scale_source = ROS_DEPTH_SCALE, "ROS default (mm)"

    # --------------------------------------------------------------------------------------------- reading

    def __len__(self) -> int:
        return self.topic.messages

    def frames(self, *, start_s: float = 0.0, stride: int = 1, max_frames: int | None = None) -> Iterator[CloudFrame]:
        """The topic's frames in time order (a generator), as :class:`CloudFrame`.

        Args:
            start_s: skip the frames before this many seconds after the topic's first one.
            stride: keep every ``stride``-th frame from the first kept one.
            max_frames: stop after this many frames; None: to the end.

        Raises:
            FreespaceInputError: naming the bag: a message that cannot be decoded or turned into points (with
                its number), a bag that breaks while reading.
        """
        check_stream_options(start_s, stride, max_frames)
        if self._reader is None:
            raise FreespaceError("BagReader.frames outside its with block")
        encoding = None
        if self.topic.encoding in RAW_ENCODINGS:
            encoding = dataclasses.replace(self._encoding or DepthEncoding(), scale=self.depth_scale)
        elif self._encoding is not None and self.topic.msgtype == IMAGE_TYPE:
            raise FreespaceInputError(
                f"{self.topic.name} holds 32FC1 metres: a depth encoding or scale does not apply", self.path
            )
        source = f"{self.path}:{self.topic.name}"
        first_s: float | None = None
        offset: int | None = None  # the first frame kept: the stride counts from it
        kept = 0
        index = -1
        messages = self._reader.messages(connections=self._connections)
        while max_frames is None or kept < max_frames:
            try:
                item = next(messages, None)
            except Exception as exc:  # a chunk or record that breaks while reading
                raise FreespaceInputError(
                    f"the bag breaks after message {index} of {self.topic.name} ({_first_line(exc)})", self.path
                ) from exc
            if item is None:
                break
            conn, received, raw = item
            index += 1
            msg = self._deserialize(raw, conn)
            stamp = _stamp(msg, received)
            first_s = stamp if first_s is None else first_s
            if stamp - first_s < start_s - 1e-9:
                continue
            offset = index if offset is None else offset
            if (index - offset) % stride:
                continue
            try:
                cloud = self._cloud(msg, encoding, source)
            except FreespaceInputError as exc:
                raise FreespaceInputError(f"message {index} of {self.topic.name}: {exc.reason}", self.path) from exc
            kept += 1
            yield CloudFrame(index, stamp - first_s, stamp, cloud)

    def _cloud(self, msg: Any, encoding: DepthEncoding | None, source: str) -> PointCloud:
        if self.topic.msgtype == CLOUD_TYPE:
            points, organized = cloud_points(msg)
            frame_id = str(getattr(getattr(msg, "header", None), "frame_id", ""))
            frame = "sensor" if "optical" in frame_id else "file"
            return PointCloud(points=points, path=source, frame=frame, organized=organized)
        metres = depth_image_metres(msg, encoding)
        if self.intrinsics is None:
            raise FreespaceError("BagReader: depth images without intrinsics")
        points, u, v = _back_project(metres, self.intrinsics)
        return PointCloud(points=points, fields={"u": u, "v": v}, path=source, frame="sensor")

    def frame_id(self) -> str:
        """The ``frame_id`` of the topic's first message ("" when it has none)."""
        first = self._first_of(self._connections)
        return "" if first is None else str(getattr(getattr(first[0], "header", None), "frame_id", ""))


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


__all__ = [
    "BAG_SUFFIXES",
    "BagReader",
    "BagTopic",
    "CloudFrame",
    "bag_path",
    "cloud_points",
    "depth_image_metres",
    "is_bag",
    "resolve_intrinsics",
]
