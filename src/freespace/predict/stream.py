"""Streams of frames through a model: a road video measured or segmented frame by frame, with frames/s per stage.

:func:`measure_video` and :func:`segment_video` run what ``drive measure`` and ``drive segment`` do to one image
on every frame of a video (:func:`~freespace.io.video.read_video`) and write, for each video,

    overlay video       the same picture the image path draws, one per frame, at the video's frame rate divided
                        by the stride (:class:`~freespace.io.video.VideoWriter`)
    JSON lines          one object per frame: ``path``, ``frame`` (its number in the video), ``time_s`` (seconds
                        after the first frame), then the image path's record

both under temporary names, renamed once the last frame is in (a video that breaks midway leaves neither).

With ``pipeline`` (the default) the decoder and each stage (segment, measure, draw and encode) run in threads of
their own, joined by short queues (:func:`run_stages`), so that on two cores the network, the geometry and the
encoder overlap; each stage still takes the frames in order, and the results and files are the same as one frame
at a time. :class:`StageTimes` adds up the busy time of each stage (``decode``, ``segment``, ``depth``,
``measure``, ``overlay``, ``encode``, ``json``); with the pipeline they overlap, so they add up to more than the
wall time.
"""

from __future__ import annotations

import contextlib
import json
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.drive.labels import LabelScheme, overlay
from freespace.geometry.camera import RoadCamera
from freespace.io.video import VideoFrame, VideoInfo, VideoWriter, check_stream_options, probe_video, read_video
from freespace.predict.measure import draw_measurement, measure_free_space

T = TypeVar("T")
#: Frames held between two stages of the pipeline.
QUEUE_DEPTH = 4
_END = object()


class StageTimes:
    """Busy seconds per stage, added up over a stream (each stage runs in one thread at a time)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._lock = threading.Lock()

    def add(self, stage: str, seconds: float) -> None:
        with self._lock:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + seconds

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the block as stage ``name``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - t0)


@dataclass(frozen=True)
class StreamSummary:
    """What a stream took.

    Attributes:
        source: the input (a video, a bag and topic, a camera).
        frames: frames processed.
        wall_s: seconds from the first frame asked for to the last output written.
        cpu_s: CPU seconds the process spent meanwhile, all its threads together (on an idle machine of n cores,
            the frames/s can be at most n x frames / cpu_s).
        stage_s: busy seconds per stage (:class:`StageTimes`), in the order the stages first ran.
        outputs: the files written.
    """

    source: str
    frames: int
    wall_s: float
    cpu_s: float = 0.0
    stage_s: dict[str, float] = field(default_factory=dict)
    outputs: tuple[Path, ...] = ()

    @property
    def fps(self) -> float:
        """Frames per second of wall time (0 before a frame)."""
        return self.frames / self.wall_s if self.frames and self.wall_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        per_frame = {k: 1000.0 * v / self.frames for k, v in self.stage_s.items()} if self.frames else {}
        return {
            "source": self.source,
            "frames": self.frames,
            "seconds": round(self.wall_s, 3),
            "frames_per_s": round(self.fps, 3),
            "cpu_ms_per_frame": round(1000.0 * self.cpu_s / self.frames, 2) if self.frames else None,
            "stage_ms_per_frame": {k: round(v, 2) for k, v in per_frame.items()},
            "outputs": [str(p) for p in self.outputs],
        }

    def stages_text(self) -> str:
        """``"decode 2.1, segment 40.3, measure 30.2 ms a frame"``."""
        if not self.frames or not self.stage_s:
            return ""
        parts = [f"{k} {1000.0 * v / self.frames:.1f}" for k, v in self.stage_s.items()]
        return ", ".join(parts) + " ms a frame"

    def to_text(self) -> str:
        """``"<source>: 900 frames in 75.0 s, 12.0 frames/s"``."""
        frames = f"{self.frames} frame{'' if self.frames == 1 else 's'}"
        return f"{self.source}: {frames} in {self.wall_s:.1f} s, {self.fps:.1f} frames/s"


#: A stage of a stream: ``(item, times) -> item for the next stage`` (the last stage's return is dropped).
Stage = Callable[[Any, StageTimes], Any]


@dataclass(frozen=True)
class _Failure:
    """An error travelling down the chain behind the frames read before it (so they are finished first)."""

    error: BaseException


class _Chain:
    """The reader and each stage in a thread of its own, joined by queues of :data:`QUEUE_DEPTH` items.

    An error in the reader or a stage travels down the chain as a :class:`_Failure` behind the frames before it,
    which the later stages still finish (as one frame at a time would), while the threads before it stop; the last
    stage hands it to the thread that waits (:meth:`wait`), which raises it. Ctrl-C in the waiting thread stops
    every thread at once.
    """

    def __init__(self, frames: Iterable[Any], stages: list[Stage], times: StageTimes, read_stage: str) -> None:
        self._stop = threading.Event()  # every thread: stop now (Ctrl-C, or the end)
        self._failed_at = -2  # after a failure in thread k: the threads before it stop (the reader is -1)
        self._lock = threading.Lock()
        self._error: BaseException | None = None
        self._queues: list[queue.Queue[Any]] = [queue.Queue(maxsize=QUEUE_DEPTH) for _ in stages]
        self._threads = [threading.Thread(target=self._read, args=(iter(frames), times, read_stage), daemon=True)]
        for i, stage in enumerate(stages):
            self._threads.append(threading.Thread(target=self._work, args=(i, stage, times), daemon=True))
        for t in self._threads:
            t.start()

    def _halted(self, k: int) -> bool:
        """Whether thread ``k`` (-1: the reader) is to stop: all are at the end, those before a failure at once."""
        return self._stop.is_set() or k < self._failed_at

    def _fail(self, k: int) -> None:
        with self._lock:
            self._failed_at = max(self._failed_at, k)

    def _put(self, k: int, item: Any) -> bool:
        """Thread ``k`` hands ``item`` to stage ``k + 1`` (False once thread ``k`` is to stop)."""
        while not self._halted(k):
            try:
                self._queues[k + 1].put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _read(self, items: Iterator[Any], times: StageTimes, stage: str) -> None:
        frames = _timed(items, times, stage)
        try:
            while not self._halted(-1):
                item = next(frames, _END)
                if item is _END:
                    break
                if not self._put(-1, item):
                    return
            self._put(-1, _END)
        except BaseException as exc:  # after the frames read before it
            self._put(-1, _Failure(exc))
            self._fail(-1)
        finally:
            frames.close()
            _close(items)  # a generator's files are closed in the thread that ran it (also when none was read)

    def _work(self, i: int, stage: Stage, times: StageTimes) -> None:
        last = i == len(self._queues) - 1
        while not self._stop.is_set():
            try:
                item = self._queues[i].get(timeout=0.05)
            except queue.Empty:
                if self._halted(i):
                    return
                continue
            if item is _END or isinstance(item, _Failure):
                if last:
                    self._error = item.error if isinstance(item, _Failure) else None
                else:
                    self._put(i, item)
                return
            try:
                out = stage(item, times)
            except BaseException as exc:  # the frames before this one go on down the chain
                if last:
                    self._error = exc
                else:
                    self._put(i, _Failure(exc))
                self._fail(i)
                return
            if not last and not self._put(i, out):
                return

    def wait(self) -> None:
        """Wait for the last stage to finish (Ctrl-C stops every thread); raise the first error."""
        try:
            while self._threads[-1].is_alive():
                self._threads[-1].join(timeout=0.1)
        finally:
            self._stop.set()
            for t in self._threads:
                t.join()
        if self._error is not None:
            raise self._error


def run_stages(
    frames: Iterable[Any],
    stages: list[Stage],
    *,
    source: str = "",
    total: int | None = None,
    progress: bool = False,
    pipeline: bool = True,
    read_stage: str = "decode",
    outputs: tuple[Path, ...] = (),
) -> StreamSummary:
    """Take every frame through ``stages`` in order: each stage's output is the next one's input.

    Args:
        frames: the frames (reading them is timed as ``read_stage``).
        stages: ``(item, times) -> item`` functions; each times its own work with ``times.stage(...)``.
        source: what the frames come from, for the summary and the progress bar.
        total: the number of frames expected (the progress bar's end), or None.
        progress: show a tqdm progress bar with frames/s on stderr (when it is a terminal).
        pipeline: the reader and each stage in a thread of its own, so that they overlap on several cores (each
            stage still takes the frames one at a time, in order); False: one frame through all stages at a time,
            in the calling thread.
        outputs: the files the stream writes, for the summary.

    Returns:
        :class:`StreamSummary`.
    """
    from tqdm import tqdm

    times = StageTimes()
    done = [0]
    bar = tqdm(
        total=total,
        desc=Path(source).name or source,
        unit="frame",
        file=sys.stderr,
        disable=None if progress else True,
        leave=False,
        dynamic_ncols=True,
    )

    def count(item: Any, times: StageTimes) -> None:
        done[0] += 1
        bar.update(1)

    chain = [*stages, count]
    t0, cpu0 = time.perf_counter(), time.process_time()
    try:
        if pipeline:
            _Chain(frames, chain, times, read_stage).wait()
        else:
            for item in _timed(frames, times, read_stage):
                for stage in chain:
                    item = stage(item, times)
    finally:
        bar.close()
    wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - cpu0
    return StreamSummary(source, done[0], wall_s, cpu_s, dict(times.seconds), outputs)


def _timed(frames: Iterable[T], times: StageTimes, stage: str) -> Iterator[T]:
    items = iter(frames)
    try:
        while True:
            t0 = time.perf_counter()
            try:
                item = next(items)
            except StopIteration:
                return
            times.add(stage, time.perf_counter() - t0)
            yield item
    finally:
        _close(items)


def _close(items: Any) -> None:
    """Close ``items`` where it can be closed (a generator: its files)."""
    close = getattr(items, "close", None)
    if close is not None:
        close()


@dataclass(frozen=True)
class VideoOutputs:
    """Where a video's results go: the overlay video and the JSON lines (either may be None)."""

    video: Path | None = None
    jsonl: Path | None = None

    @property
    def paths(self) -> tuple[Path, ...]:
        return tuple(p for p in (self.video, self.jsonl) if p is not None)


@dataclass(frozen=True)
class StreamOptions:
    """Which frames of a video a stream takes and how it runs: the keyword options :func:`measure_video` and
    :func:`segment_video` share (checked when the stream starts)."""

    start_s: float = 0.0
    """Skip the frames before this time, seconds after the first frame (:func:`~freespace.io.video.read_video`
    seeks to the key frame before it)."""
    stride: int = 1
    """Keep every ``stride``-th frame from the first kept one (1: every frame)."""
    max_frames: int | None = None
    """Stop after this many frames kept; None: to the end."""
    on_record: Callable[[dict[str, Any]], None] | None = None
    """Called with each frame's record (``path``, ``frame``, ``time_s``, then the image path's record), in frame
    order, from the last stage's thread."""
    progress: bool = False
    """A progress bar with frames/s on stderr."""
    pipeline: bool = True
    """Run the stages in threads (the same results and files)."""

    @classmethod
    def split(cls, options: dict[str, Any]) -> tuple[StreamOptions, dict[str, Any]]:
        """(the stream options among keyword ``options``, the others)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in options.items() if k in names}), {
            k: v for k, v in options.items() if k not in names
        }


@contextlib.contextmanager
def _video_sinks(outputs: VideoOutputs, fps: float) -> Iterator[tuple[VideoWriter | None, Any]]:
    """The overlay writer and the JSON-lines file, both under temporary names until the block ends well."""
    with contextlib.ExitStack() as stack:
        writer = stack.enter_context(VideoWriter(outputs.video, fps)) if outputs.video is not None else None
        lines = None
        if outputs.jsonl is not None:
            tmp = stack.enter_context(atomic_write(outputs.jsonl))
            lines = stack.enter_context(tmp.open("w", encoding="utf-8"))
        yield writer, lines


def _frame_count(info: VideoInfo, start_s: float, stride: int, max_frames: int | None) -> int | None:
    """The frames a read will keep, from the container's count (None when it declares none)."""
    if info.frames is None:
        return max_frames
    left = max(0, info.frames - round(start_s * float(info.fps)))
    kept = -(-left // stride)
    return kept if max_frames is None else min(kept, max_frames)


def _stream_video(
    path: Path,
    stages: list[Stage],
    draw: Callable[[VideoFrame, Any], np.ndarray],
    outputs: VideoOutputs | None,
    options: StreamOptions,
) -> StreamSummary:
    """Frames of ``path`` through ``stages`` (the last gives ``(frame, record, state)``), then a stage that draws
    ``draw(frame, state)`` into the overlay video, writes the record's JSON line and calls ``on_record``."""
    start_s, stride, max_frames, on_record = options.start_s, options.stride, options.max_frames, options.on_record
    check_stream_options(start_s, stride, max_frames)
    outputs = VideoOutputs() if outputs is None else outputs
    info = probe_video(path)
    with _video_sinks(outputs, float(info.fps) / stride) as (writer, lines):

        def write(item: tuple[VideoFrame, dict[str, Any], Any], times: StageTimes) -> None:
            frame, record, state = item
            record = {"path": str(path), "frame": frame.index, "time_s": round(frame.time_s, 6), **record}
            if writer is not None:
                with times.stage("overlay"):
                    picture = draw(frame, state)
                with times.stage("encode"):
                    writer.write(picture)
            if lines is not None:
                with times.stage("json"):
                    lines.write(json.dumps(record) + "\n")
            if on_record is not None:
                on_record(record)

        summary = run_stages(
            read_video(path, start_s=start_s, stride=stride, max_frames=max_frames),
            [*stages, write],
            source=str(path),
            total=_frame_count(info, start_s, stride, max_frames),
            progress=options.progress,
            pipeline=options.pipeline,
            outputs=outputs.paths,
        )
    return summary


def measure_video(
    path: str | Path,
    segment: Callable[[np.ndarray], tuple[np.ndarray, bool, LabelScheme]],
    camera_for_size: Callable[[tuple[int, int]], RoadCamera],
    outputs: VideoOutputs | None = None,
    *,
    depth: Callable[[np.ndarray, RoadCamera], np.ndarray] | None = None,
    draw: Callable[..., np.ndarray] = draw_measurement,
    **options: Any,
) -> StreamSummary:
    """``drive measure`` on every frame of a road video: the free distance ahead and the boundary, in metres.

    The stages, each in a thread of its own with ``pipeline``: decode; segment (and the depth network); measure;
    draw the overlay, encode it, write the JSON line.

    Args:
        path: the video.
        segment: an (H, W, 3) uint8 RGB frame -> (class map (H, W) uint8 in measure's ids, whether it has an ego
            lane, the scheme of its colours), as ``drive measure`` builds it.
        camera_for_size: the road camera for frames of (H, W) pixels.
        outputs: the overlay video (:func:`~freespace.predict.measure.draw_measurement` of each frame) and the JSON
            lines (module docstring); None: neither.
        depth: (frame, camera) -> (H, W) metric depth, metres, for the depth and fused distances; None: geometry.
        draw: (frame, class map, measurement, camera, scheme) -> (H, W, 3) uint8 picture of a frame.
        options: the stream's (:class:`StreamOptions`: ``start_s``, ``stride``, ``max_frames`` pick the frames;
            ``on_record`` is called with each frame's record, its image part
            :meth:`~freespace.predict.measure.FreeSpaceMeasurement.to_dict`; ``progress``, ``pipeline``), and
            :func:`~freespace.predict.measure.measure_free_space`'s (``corridor_m``, ``hood_rows``,
            ``max_distance_m``...), the same for every frame.

    Returns:
        :class:`StreamSummary` with the stages ``decode``, ``segment``, (``depth``,) ``measure``, ``overlay``,
        ``encode``, ``json``.

    Raises:
        FreespaceInputError: naming the video: not readable, broken while decoding, frames that do not fit the
            calibration; outputs that cannot be written.
    """
    path = Path(path)
    stream, measure_options = StreamOptions.split(options)

    def segment_stage(frame: VideoFrame, times: StageTimes) -> tuple[Any, ...]:
        image = frame.image
        try:
            camera = camera_for_size(image.shape[:2])
        except FreespaceInputError as exc:
            raise FreespaceInputError(f"frames of {image.shape[1]} x {image.shape[0]}: {exc.reason}", path) from exc
        with times.stage("segment"):
            class_map, ego, scheme = segment(image)
        depth_m = None
        if depth is not None:
            with times.stage("depth"):
                depth_m = depth(image, camera)
        return frame, camera, class_map, ego, scheme, depth_m

    def measure_stage(item: tuple[Any, ...], times: StageTimes) -> tuple[VideoFrame, dict[str, Any], Any]:
        frame, camera, class_map, ego, scheme, depth_m = item
        with times.stage("measure"):
            measurement = measure_free_space(class_map, camera, ego_available=ego, depth_m=depth_m, **measure_options)
            record = measurement.to_dict()
        return frame, record, (class_map, measurement, camera, scheme)

    def picture(frame: VideoFrame, state: Any) -> np.ndarray:
        class_map, measurement, camera, scheme = state
        return draw(frame.image, class_map, measurement, camera, scheme)

    return _stream_video(path, [segment_stage, measure_stage], picture, outputs, stream)


def class_fractions(class_map: np.ndarray, scheme: LabelScheme) -> dict[str, float]:
    """Share of the pixels of each class of ``scheme`` in an (H, W) uint8 class map, to 1e-6 (ignored pixels
    count in the total, in no class)."""
    counts = np.bincount(class_map.ravel(), minlength=len(scheme.classes))
    total = max(1, class_map.size)
    return {name: round(float(counts[i]) / total, 6) for i, name in enumerate(scheme.classes)}


def segment_video(
    path: str | Path,
    segment: Callable[[np.ndarray], np.ndarray],
    scheme: LabelScheme,
    outputs: VideoOutputs | None = None,
    *,
    draw: Callable[[np.ndarray, np.ndarray, LabelScheme], np.ndarray] = overlay,
    **options: Any,
) -> StreamSummary:
    """``drive segment`` on every frame of a road video: the class overlay video and each frame's class shares.

    Args:
        path: the video.
        segment: an (H, W, 3) uint8 RGB frame -> (H, W) uint8 class ids of ``scheme``.
        scheme: the segmenter's label scheme (colours and class names).
        outputs: the overlay video (``draw`` of each frame) and the JSON lines,
            whose records hold ``image_size`` and ``classes``: the share of the frame's pixels in each class;
            None: neither.
        draw: (frame, class ids, scheme) -> (H, W, 3) uint8 picture; default
            :func:`~freespace.drive.labels.overlay`.
        options: the stream's (:class:`StreamOptions`: ``start_s``, ``stride``, ``max_frames``, ``on_record``,
            ``progress``, ``pipeline``).

    Returns:
        :class:`StreamSummary` with the stages ``decode``, ``segment``, ``overlay``, ``encode``, ``json``.
    """
    path = Path(path)
    stream = StreamOptions(**options)

    def segment_stage(frame: VideoFrame, times: StageTimes) -> tuple[VideoFrame, dict[str, Any], Any]:
        with times.stage("segment"):
            classes = segment(frame.image)
        return frame, {"image_size": list(classes.shape), "classes": class_fractions(classes, scheme)}, classes

    def picture(frame: VideoFrame, classes: Any) -> np.ndarray:
        return draw(frame.image, classes, scheme)

    return _stream_video(path, [segment_stage], picture, outputs, stream)


__all__ = [
    "QUEUE_DEPTH",
    "Stage",
    "StageTimes",
    "StreamOptions",
    "StreamSummary",
    "VideoOutputs",
    "class_fractions",
    "measure_video",
    "run_stages",
    "segment_video",
]
