"""Video files in and out, through PyAV (FFmpeg): frames as (H, W, 3) uint8 RGB with their index and time.

    info = probe_video("drive.mp4")                         # size, frame rate, length, codec
    for frame in read_video("drive.mp4", start_s=5, stride=2, max_frames=100):
        frame.index, frame.time_s, frame.image              # int, seconds from the first frame, (H, W, 3) uint8
    with VideoWriter("out.mp4", fps=info.fps / 2) as writer:
        writer.write(picture)                               # (H, W, 3) uint8 RGB

Reading takes any container and codec FFmpeg decodes (MP4, MKV, AVI, MOV, WebM...). A file that is missing, not a
video, holds no video stream or breaks while decoding is refused with a
:class:`~freespace.core.errors.FreespaceInputError` naming it (and the frame where decoding broke). Writing picks
the codec from the suffix (H.264 for ``.mp4 .mkv .mov .m4v``, MPEG-4 part 2 for ``.avi``, VP9 for ``.webm``) and
writes under a temporary name that is renamed when the writer closes without an error. PyAV is the ``video`` extra
(``pip install 'freespace[video]'``).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceError, FreespaceInputError, optional_module
from freespace.io.cloud import check_file

PathLike = str | os.PathLike[str]

#: Suffixes read as videos by the commands that take road images or videos (lower case).
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".m4v", ".mkv", ".avi", ".mov", ".webm", ".mpg", ".mpeg", ".ts", ".wmv")
#: Encoder per output suffix: H.264 where the container holds it, MPEG-4 part 2 in AVI, VP9 in WebM.
ENCODERS: dict[str, tuple[str, ...]] = {
    ".mp4": ("libx264", "h264", "mpeg4"),
    ".m4v": ("libx264", "h264", "mpeg4"),
    ".mov": ("libx264", "h264", "mpeg4"),
    ".mkv": ("libx264", "h264", "mpeg4"),
    ".avi": ("mpeg4",),
    ".webm": ("libvpx-vp9",),
}
#: libx264's settings: ``veryfast`` encodes a 640 x 360 frame in about 15 ms on one core; CRF 23 is its default
#: quality (lower is better, 0 lossless).
X264_OPTIONS: dict[str, str] = {"preset": "veryfast", "crf": "23"}
#: Largest frame accepted, pixels per side.
MAX_SIDE = 16_384


def _av() -> Any:
    return optional_module("av", "videos need PyAV (pip install 'freespace[video]')")


def is_video(path: PathLike) -> bool:
    """Whether ``path`` names a video by its suffix (:data:`VIDEO_SUFFIXES`, any case)."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds.

    Attributes:
        path: the file.
        width, height: frame size, pixels.
        fps: the average frame rate, frames per second (an exact fraction, e.g. 30000/1001).
        frames: the frame count the container declares, or None when it does not.
        duration_s: the length, seconds, or None when unknown.
        codec: the decoder's name (``h264``, ``mpeg4``, ``vp9``...).
    """

    path: Path
    width: int
    height: int
    fps: Fraction
    frames: int | None
    duration_s: float | None
    codec: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "width": self.width,
            "height": self.height,
            "fps": float(self.fps),
            "frames": self.frames,
            "duration_s": self.duration_s,
            "codec": self.codec,
        }


@dataclass(frozen=True)
class VideoFrame:
    """One decoded frame.

    Attributes:
        index: the frame's number in the file, 0 for its first frame (after a seek: its time times the average
            frame rate, rounded).
        time_s: its presentation time, seconds after the first frame's.
        image: (H, W, 3) uint8 RGB.
    """

    index: int
    time_s: float
    image: np.ndarray


def _open(path: PathLike) -> tuple[Any, Any, Path]:
    """(container, its first video stream, path); FreespaceInputError naming the file when it is no video."""
    av = _av()
    p = check_file(path)
    try:
        container = av.open(str(p), "r")
    except av.error.FFmpegError as exc:
        raise FreespaceInputError(f"not a readable video ({_first_line(exc)})", p) from exc
    except (OSError, ValueError) as exc:
        raise FreespaceInputError(f"not a readable video ({_first_line(exc)})", p) from exc
    if not container.streams.video:
        container.close()
        raise FreespaceInputError("holds no video stream", p)
    stream = container.streams.video[0]
    width, height = int(stream.codec_context.width or 0), int(stream.codec_context.height or 0)
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        container.close()
        raise FreespaceInputError(f"video frames of {width} x {height} pixels are empty or too large", p)
    return container, stream, p


def _rate(stream: Any) -> Fraction:
    rate = stream.average_rate or stream.guessed_rate or stream.base_rate
    return Fraction(rate) if rate else Fraction(30)


def probe_video(path: PathLike) -> VideoInfo:
    """Size, frame rate, length and codec of a video, from its header (nothing is decoded).

    Raises:
        FreespaceInputError: naming the file: missing, a folder, not a video, no video stream.
        FreespaceError: PyAV is not installed.
    """
    container, stream, p = _open(path)
    try:
        duration = None
        if stream.duration is not None and stream.time_base is not None:
            duration = float(stream.duration * stream.time_base)
        elif container.duration is not None:
            duration = container.duration / 1_000_000  # AV_TIME_BASE: microseconds
        return VideoInfo(
            path=p,
            width=int(stream.codec_context.width),
            height=int(stream.codec_context.height),
            fps=_rate(stream),
            frames=int(stream.frames) or None,
            duration_s=duration,
            codec=str(stream.codec_context.name),
        )
    finally:
        container.close()


def check_stream_options(start_s: float = 0.0, stride: int = 1, max_frames: int | None = None) -> None:
    """Refuse a start time that is negative or not finite, a stride below 1, a frame limit below 1."""
    if (
        isinstance(start_s, bool)
        or not isinstance(start_s, int | float)
        or not (math.isfinite(start_s) and start_s >= 0)
    ):
        raise FreespaceInputError(f"the start time must be a finite number of seconds >= 0, got {start_s!r}")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise FreespaceInputError(f"the frame stride must be an integer >= 1, got {stride!r}")
    if max_frames is not None and (isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 1):
        raise FreespaceInputError(f"the frame limit must be an integer >= 1, got {max_frames!r}")


def read_video(
    path: PathLike, *, start_s: float = 0.0, stride: int = 1, max_frames: int | None = None, threads: int = 0
) -> Iterator[VideoFrame]:
    """The frames of a video, decoded one by one (a generator: the file is open while it runs).

    Args:
        path: the video file.
        start_s: skip the frames before this time, seconds after the first frame (the reader seeks to the key
            frame before it and decodes from there).
        stride: keep every ``stride``-th frame from the first kept one (1: every frame).
        max_frames: stop after this many frames kept; None: to the end.
        threads: FFmpeg decoder threads (0: FFmpeg's choice).

    Yields:
        :class:`VideoFrame` in presentation order.

    Raises:
        FreespaceInputError: naming the file: missing, not a video, no video stream, no frame at or after
            ``start_s``, or data that breaks the decoder (with the number of the last good frame).
        FreespaceError: PyAV is not installed.
    """
    check_stream_options(start_s, stride, max_frames)
    av = _av()
    container, stream, p = _open(path)
    try:
        stream.thread_type = "AUTO"
        stream.codec_context.thread_count = threads
        rate = _rate(stream)
        base = stream.time_base or Fraction(1, 1_000_000)
        first_pts = stream.start_time if stream.start_time is not None else 0
        if start_s > 0:
            target = int(first_pts + start_s / base)
            try:
                container.seek(target, stream=stream, backward=True, any_frame=False)
            except av.error.FFmpegError:
                container.seek(0, stream=stream)
        counted = start_s == 0
        decoded = kept = 0
        frames = container.decode(stream)
        while max_frames is None or kept < max_frames:
            try:
                frame = next(frames)
            except StopIteration:
                break
            except av.error.FFmpegError as exc:
                where = f"after frame {decoded - 1}" if decoded else "at its first frame"
                raise FreespaceInputError(f"video data breaks the decoder {where} ({_first_line(exc)})", p) from exc
            time_s = float((frame.pts - first_pts) * base) if frame.pts is not None else decoded / float(rate)
            if time_s < start_s - 0.5 / float(rate):
                continue  # decoded from the key frame before the start
            index = decoded if counted else round(time_s * float(rate))
            decoded += 1
            if (decoded - 1) % stride:
                continue
            kept += 1
            yield VideoFrame(index, time_s, frame.to_ndarray(format="rgb24"))
        if kept == 0:
            where = "" if start_s == 0 else f" at or after {start_s:g} s"
            raise FreespaceInputError(f"no video frame could be decoded{where}", p)
    finally:
        container.close()


def _even(image: np.ndarray) -> np.ndarray:
    """``image`` padded by repeating its last row and column where H or W is odd (4:2:0 video needs even sides)."""
    h, w = image.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return image
    return np.pad(image, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


class VideoWriter:
    """Write (H, W, 3) uint8 RGB frames to a video file, atomically, at a constant frame rate.

    Use it as a context manager: the file appears under its name when the block ends without an error, and
    nothing is left when it raises. Frames of odd width or height are padded by one repeated row or column
    (4:2:0 chroma needs even sides); every frame must have the first one's size.

    Args:
        path: the output file; its suffix picks the container and the codec (:data:`ENCODERS`).
        fps: frames per second (> 0), e.g. the input video's rate divided by the stride.
        options: encoder options; default :data:`X264_OPTIONS` for H.264, none for the others.

    Raises:
        FreespaceInputError: an unsupported suffix, a bad frame rate, a frame of another size or type.
        FreespaceError: PyAV is not installed, or it has none of the suffix's encoders.
    """

    def __init__(self, path: PathLike, fps: float | Fraction, options: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in ENCODERS:
            raise FreespaceInputError(
                f"cannot write videos with suffix {self.path.suffix!r}; use one of {', '.join(ENCODERS)}", self.path
            )
        if isinstance(fps, bool) or not isinstance(fps, int | float | Fraction) or not (0 < fps < 10_000):
            raise FreespaceInputError(f"video frame rate must be a number in (0, 10000), got {fps!r}", self.path)
        av = _av()
        self.codec = next((c for c in ENCODERS[suffix] if c in av.codecs_available), None)
        if self.codec is None:
            raise FreespaceError(f"this PyAV has no encoder for {suffix} files (tried {', '.join(ENCODERS[suffix])})")
        self.fps = Fraction(fps).limit_denominator(1001 * 1000)
        self.options = dict(X264_OPTIONS if self.codec == "libx264" and options is None else options or {})
        self.frames = 0
        self._atomic: Any = None
        self._container: Any = None
        self._stream: Any = None
        self._size: tuple[int, int] | None = None

    def __enter__(self) -> VideoWriter:
        self._atomic = atomic_write(self.path)
        tmp = self._atomic.__enter__()
        try:
            self._container = _av().open(str(tmp), "w")
        except BaseException:
            self._atomic.__exit__(*sys.exc_info())
            raise
        return self

    def write(self, image: np.ndarray) -> None:
        """Append one frame, (H, W, 3) uint8 RGB."""
        av = _av()
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            got = f"{image.shape} {image.dtype}" if isinstance(image, np.ndarray) else type(image).__name__
            raise FreespaceInputError(f"video frames must be (H, W, 3) uint8 RGB, got {got}", self.path)
        if self._container is None:
            raise FreespaceError("VideoWriter.write outside its with block")
        picture = _even(np.ascontiguousarray(image))
        if self._stream is None:
            self._size = picture.shape[:2]
            stream = self._container.add_stream(self.codec, rate=self.fps)
            stream.height, stream.width = self._size
            stream.pix_fmt = "yuv420p"
            stream.codec_context.time_base = 1 / self.fps
            if self.options:
                stream.options = self.options
            self._stream = stream
        elif picture.shape[:2] != self._size:
            raise FreespaceInputError(
                f"video frame {self.frames} is {image.shape[1]} x {image.shape[0]}, the first was "
                f"{self._size[1]} x {self._size[0]} (padded to even sides)",
                self.path,
            )
        frame = av.VideoFrame.from_ndarray(picture, format="rgb24")
        frame.pts = self.frames
        frame.time_base = 1 / self.fps
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        try:
            if kind is None:
                if self._stream is None:
                    raise FreespaceInputError("no frame was written", self.path)
                for packet in self._stream.encode():  # flush the encoder's delayed frames
                    self._container.mux(packet)
        except BaseException:
            self._container.close()
            self._atomic.__exit__(*sys.exc_info())
            raise
        self._container.close()
        self._atomic.__exit__(kind, value, traceback)


__all__ = [
    "ENCODERS",
    "VIDEO_SUFFIXES",
    "X264_OPTIONS",
    "VideoFrame",
    "VideoInfo",
    "VideoWriter",
    "check_stream_options",
    "is_video",
    "probe_video",
    "read_video",
]
