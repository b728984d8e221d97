"""Streams on the command line: road videos for ``drive segment | measure``; ROS bags, RealSense recordings and a
live RealSense camera for ``collision predict`` and ``cgm build``.

A video gives an overlay video and one JSON line per frame (:mod:`freespace.predict.stream`); a bag or a camera
gives one result per frame (``collision predict``) or one CGM file holding every frame (``cgm build``). Each shows
a progress bar with frames/s on stderr when stderr is a terminal, and ends with a summary: frames, frames/s, and
the time each stage took.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from freespace.cli import EXIT_OK, EXIT_USAGE
from freespace.cli.options import input_failed, note
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.io.bags import bag_path, is_bag
from freespace.io.video import VIDEO_SUFFIXES, is_video

#: ``drive segment | measure`` outputs per video, after its stem.
SEGMENT_VIDEO_SUFFIXES = ("_overlay.mp4", ".jsonl")
MEASURE_VIDEO_SUFFIXES = ("_measure.mp4", ".jsonl")
#: ... and per image (:class:`freespace.cli.options.EachImage`).
SEGMENT_IMAGE_SUFFIXES = (".png", "_overlay.png")
MEASURE_IMAGE_SUFFIXES = ("_measure.png", ".json")
#: Every output of an input's name: an existing one is refused without ``--overwrite``, and with it those of the
#: name a run does not write are removed (an image's outputs beside a video's of the same name).
SEGMENT_OUTPUTS = (*SEGMENT_IMAGE_SUFFIXES, *SEGMENT_VIDEO_SUFFIXES)
MEASURE_OUTPUTS = (*MEASURE_IMAGE_SUFFIXES, *MEASURE_VIDEO_SUFFIXES)
#: ``--engine``'s choices (:data:`freespace.predict.onnx_engine.ENGINES`, not imported here: the CLI starts without
#: torch).
SEGMENT_ENGINES = ("auto", "torch", "onnxruntime")
#: The destinations of the frame options (``args``), for refusing them where no stream is given.
FRAME_OPTIONS = ("start", "stride", "max_frames")


# --------------------------------------------------------------------------------------------------- options


def add_frame_options(parser: argparse.ArgumentParser, what: str) -> None:
    """``--start``, ``--stride``, ``--max-frames``: which frames of a stream (``what``: "videos", "bags ...")."""
    g = parser.add_argument_group(f"frames of {what}")
    g.add_argument(
        "--start",
        type=float,
        metavar="SECONDS",
        help="skip the frames before this many seconds after the first one (default 0)",
    )
    g.add_argument("--stride", type=int, metavar="N", help="take every N-th frame (default 1: every frame)")
    g.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames (default: all)")


def add_engine_option(parser: argparse.ArgumentParser) -> None:
    """``--engine auto|torch|onnxruntime``: what runs a segmentation checkpoint."""
    parser.add_argument(
        "--engine",
        choices=SEGMENT_ENGINES,
        default="auto",
        help="what runs a checkpoint model: its torch module, or its graph in ONNX Runtime (the same class maps to "
        "float rounding, several times faster on a CPU; exported once into the cache folder, $FREESPACE_CACHE or "
        "~/.cache/freespace; on videos one thread unless --threads; needs onnx and onnxruntime; one pass: no "
        "--flip-average, --scales); default auto: ONNX Runtime for videos on the CPU where it is installed, "
        "torch otherwise",
    )


def add_bag_options(parser: argparse.ArgumentParser) -> None:
    """``--topic`` and ``--realsense [SERIAL]``, with the frame options."""
    g = parser.add_argument_group("bags (ROS 1 .bag, RealSense recordings, ROS 2 bag folders) and live cameras")
    g.add_argument(
        "--topic",
        metavar="NAME",
        help="the bag topic to read: sensor_msgs/Image depth (16UC1, mono16, 32FC1) or sensor_msgs/PointCloud2 "
        "(default: the bag's only such topic)",
    )
    g.add_argument(
        "--realsense",
        nargs="?",
        const="",
        metavar="SERIAL",
        help="read a live RealSense camera's depth stream (848 x 480, 30 frames/s) instead of files: the only one "
        "connected, or the one with this serial (default: off; needs pyrealsense2)",
    )
    add_frame_options(parser, "bags and live cameras")


def frame_options(args: argparse.Namespace) -> dict[str, Any]:
    """``start_s``, ``stride``, ``max_frames`` of the frame options (checked; defaults 0 s, 1, all)."""
    from freespace.io.video import check_stream_options

    options = {
        "start_s": 0.0 if args.start is None else args.start,
        "stride": 1 if args.stride is None else args.stride,
        "max_frames": args.max_frames,
    }
    try:
        check_stream_options(**options)
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"--start, --stride, --max-frames: {exc.reason}") from None
    return options


def refuse_frame_options(args: argparse.Namespace, what: str) -> None:
    """Refuse frame options given where no stream is (``what`` names the streams the command takes)."""
    given = [f"--{name.replace('_', '-')}" for name in FRAME_OPTIONS if getattr(args, name, None) is not None]
    if given:
        raise FreespaceInputError(f"{', '.join(given)} only apply to {what}")


def videos_or_images(args: argparse.Namespace) -> list[Path]:
    """The videos among ``args.images`` (none: the frame options are refused); images and videos together are
    refused."""
    videos, _ = split_videos(args.images)
    if not videos:
        refuse_frame_options(args, "videos")
    return videos


def resolve_engine(args: argparse.Namespace) -> str:
    """``args.engine`` made concrete (and stored back): ``auto`` is ``onnxruntime`` for videos on the CPU with a
    one-pass checkpoint model where onnx and onnxruntime are installed, ``torch`` otherwise."""
    import importlib.util

    engine = getattr(args, "engine", "torch")
    if engine == "auto":
        videos = any(is_video(i) for i in getattr(args, "images", ()))
        one_pass = not getattr(args, "flip_average", False) and getattr(args, "scales", None) is None
        cpu = getattr(args, "device", None) in (None, "cpu")
        installed = all(importlib.util.find_spec(m) is not None for m in ("onnx", "onnxruntime"))
        checkpoint = getattr(args, "onnx", None) is None
        engine = "onnxruntime" if videos and one_pass and cpu and installed and checkpoint else "torch"
        args.engine = engine
    return engine


def check_engine_options(args: argparse.Namespace) -> None:
    """Refuse ``--engine onnxruntime`` with what it cannot do (flip averaging, scales), before a model loads."""
    resolve_engine(args)
    if getattr(args, "engine", "torch") == "onnxruntime" and (args.flip_average or args.scales is not None):
        raise FreespaceInputError("--engine onnxruntime runs one pass per image: leave out --flip-average and --scales")


def segment_engine(segmenter: Any, args: argparse.Namespace) -> Any:
    """``segmenter`` as ``--engine`` runs it: itself (torch) or on ONNX Runtime with ``--threads`` threads (on
    videos, one by default: the stream's other stages run beside it, and a second thread that waits for a busy core
    costs more than it gives)."""
    if getattr(args, "engine", "torch") != "onnxruntime":
        return segmenter
    from freespace.predict.onnx_engine import onnxruntime_segmenter

    threads = args.threads
    if threads is None and any(is_video(i) for i in getattr(args, "images", ())):
        threads = 1
    try:
        return onnxruntime_segmenter(segmenter, threads=threads)
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"--engine onnxruntime: {exc.reason}") from None


def split_videos(inputs: list[str]) -> tuple[list[Path], list[str]]:
    """(the videos among the inputs, the others); FreespaceInputError when both kinds are given."""
    videos = [Path(i) for i in inputs if is_video(i)]
    others = [i for i in inputs if not is_video(i)]
    if videos and others:
        raise FreespaceInputError(
            f"give road images or videos ({', '.join(VIDEO_SUFFIXES)}), not both in one call: {others[0]}, {videos[0]}"
        )
    return videos, others


def _targets(paths: list[Path], out: Path | None, suffixes: tuple[str, ...]) -> list[tuple[Path, ...]]:
    """Each input's outputs ``out/<stem><suffix>``, refusing two inputs of one stem (``()`` without ``out``)."""
    if out is None:
        return [() for _ in paths]
    seen: dict[str, Path] = {}
    for p in paths:
        if p.stem in seen and seen[p.stem] != p:
            raise FreespaceInputError(f"{p} and {seen[p.stem]} would both write {p.stem}{suffixes[0]}")
        seen[p.stem] = p
    return [tuple(out / f"{p.stem}{s}" for s in suffixes) for p in paths]


def refuse_existing_video_outputs(args: argparse.Namespace, videos: list[Path], family: tuple[str, ...]) -> None:
    """Refuse, before a model loads, an existing output of a video's name in ``--out`` (unless ``--overwrite``)."""
    from freespace.cli.options import refuse_existing_outputs

    if getattr(args, "out", None) is not None:
        refuse_existing_outputs(videos, Path(args.out), family, bool(getattr(args, "overwrite", False)))


def _claim(videos: list[Path], out: Path | None, family: tuple[str, ...], args: argparse.Namespace) -> Any:
    """The context of a run writing per-video outputs into ``out``: an existing output of a video's name is
    refused first (unless ``--overwrite``); the folder is made, and removed again if nothing landed in it."""
    import contextlib

    from freespace.cli.options import refuse_existing_outputs
    from freespace.core.outputs import created_folder

    if out is None:
        return contextlib.nullcontext()
    refuse_existing_outputs(videos, out, family, bool(getattr(args, "overwrite", False)))
    return created_folder(out)


def _remove_stale(path: Path, out: Path | None, suffixes: tuple[str, ...], family: tuple[str, ...]) -> None:
    """Before a video's outputs are written: remove its name's outputs this run does not write (``--overwrite``)."""
    from freespace.core.outputs import remove_stale

    if out is not None:
        remove_stale(out / f"{path.stem}{s}" for s in family if s not in suffixes)


def _engine_note(args: argparse.Namespace) -> None:
    """On videos with the torch engine (a checkpoint model), say that ONNX Runtime is faster, where it is installed."""
    import importlib.util

    if getattr(args, "engine", "torch") == "torch" and getattr(args, "onnx", None) is None:
        if importlib.util.find_spec("onnxruntime") is not None:
            note(
                "note: --engine onnxruntime runs this model several times faster (the same class maps, to float "
                "rounding)"
            )


def _stages_note(summary: Any) -> None:
    text = summary.stages_text()
    if text:
        note(f"{summary.source}: {text} (busy time of each stage; the stages run side by side)")


# --------------------------------------------------------------------------------------------------- videos


def _count_failed(inputs: Iterable[tuple[str | Path, Any]], work: Callable[[Any, Any], None]) -> int:
    """``work(name, item)`` for each ``(name, item)`` of ``inputs`` (an input's path or name, and what to work on);
    one that fails with a :class:`~freespace.core.errors.FreespaceError` is reported in one line naming it
    (:func:`~freespace.cli.options.input_failed`) and the others go on. Returns how many failed."""
    failed = 0
    for name, item in inputs:
        try:
            work(name, item)
        except FreespaceError as exc:
            input_failed(Path(name), exc)
            failed += 1
    return failed


def _each_video(
    args: argparse.Namespace,
    videos: list[Path],
    out: Path | None,
    suffixes: tuple[str, ...],
    family: tuple[str, ...],
    work: Callable[[Path, tuple[Path, ...]], None],
) -> int:
    """A command on videos, each in turn: ``work(video, its outputs)`` (``out/<stem><suffix>`` of ``suffixes``;
    none without ``out``) once the outputs of its name (of ``family``) that this run does not write are removed.
    The outputs are claimed first (:func:`_claim`); a video that fails is reported and the others go on. Returns
    the exit status: 2 when one failed, else 0."""

    def each(path: Path, targets: tuple[Path, ...]) -> None:
        _remove_stale(path, out, suffixes, family)
        work(path, targets)

    _engine_note(args)
    with _claim(videos, out, family, args):
        failed = _count_failed(zip(videos, _targets(videos, out, suffixes), strict=True), each)
    return EXIT_USAGE if failed else EXIT_OK


def segment_videos(args: argparse.Namespace, videos: list[Path], segmenter: Any, draw: Callable[..., Any]) -> int:
    """``drive segment`` on videos: ``<stem>_overlay.mp4`` and ``<stem>.jsonl`` in ``--out`` per video."""
    from freespace.predict.stream import VideoOutputs, segment_video

    options = frame_options(args)

    def segment(path: Path, targets: tuple[Path, ...]) -> None:
        outputs = VideoOutputs(*targets)
        summary = segment_video(path, segmenter.segment, segmenter.scheme, outputs, draw=draw, progress=True, **options)
        print(f"{summary.to_text()}; {', '.join(str(t) for t in targets)}", flush=True)
        _stages_note(summary)

    return _each_video(args, videos, Path(args.out), SEGMENT_VIDEO_SUFFIXES, SEGMENT_OUTPUTS, segment)


def _free_ahead_text(records: list[dict[str, Any]]) -> str:
    """``"free ahead in ego lane: median 23.4 m, shortest 8.1 m (frame 312), none in 3 frames"``."""
    seen = [(r["free_ahead_m"], r["frame"]) for r in records if r["free_ahead_m"] is not None]
    basis = "in ego lane" if records and records[0]["ego_available"] else "in the corridor"
    if not seen:
        return f"free ahead {basis}: none in any frame"
    shortest = min(seen)
    text = f"free ahead {basis}: median {statistics.median(d for d, _ in seen):.1f} m, shortest {shortest[0]:.1f} m "
    text += f"(frame {shortest[1]})"
    if len(seen) < len(records):
        text += f", none in {len(records) - len(seen)} frames"
    return text


def measure_videos(
    args: argparse.Namespace,
    videos: list[Path],
    segment: Callable[..., Any],
    cameras: Any,
    depth_model: Any,
    **measure_options: Any,
) -> int:
    """``drive measure`` on videos: ``<stem>_measure.mp4`` and ``<stem>.jsonl`` per video with ``--out``, a JSON
    line per frame on stdout with ``--json``, a summary line per video otherwise."""
    from freespace.predict.stream import VideoOutputs, measure_video

    options = {**frame_options(args), **measure_options, "progress": True}
    depth = None if depth_model is None else depth_model.predict

    def measure(path: Path, targets: tuple[Path, ...]) -> None:
        records: list[dict[str, Any]] = []

        def on_record(record: dict[str, Any]) -> None:
            if args.json:
                print(json.dumps(record), flush=True)
            records.append({k: record[k] for k in ("frame", "free_ahead_m", "ego_available")})

        outputs = VideoOutputs(*targets) if targets else None
        summary = measure_video(path, segment, cameras.for_size, outputs, depth=depth, on_record=on_record, **options)
        line = f"{summary.to_text()}; {_free_ahead_text(records)}"
        if targets:
            line += f"; {', '.join(str(t) for t in targets)}"
        if args.json:
            note(line)
        else:
            print(line, flush=True)
        _stages_note(summary)

    out = None if args.out is None else Path(args.out)
    return _each_video(args, videos, out, MEASURE_VIDEO_SUFFIXES, MEASURE_OUTPUTS, measure)


# --------------------------------------------------------------------------------------------------- bags


def split_bags(args: argparse.Namespace) -> tuple[list[Path], list[str]]:
    """(the bags among ``args.inputs``, the other inputs), with the bag options checked: ``--topic`` and the frame
    options need a bag or ``--realsense``, and ``--realsense`` takes no inputs."""
    bags = [Path(i) for i in args.inputs if is_bag(i)]
    others = [i for i in args.inputs if not is_bag(i)]
    if args.realsense is not None and (args.inputs or (args.realsense and Path(args.realsense).exists())):
        raise FreespaceInputError("--realsense [SERIAL] reads a live camera: give no input files with it")
    if not bags and args.realsense is None:
        if args.topic is not None:
            raise FreespaceInputError("--topic applies to bags (.bag, ROS 2 bag folders)")
        refuse_frame_options(args, "bags and --realsense")
        if not others:
            raise FreespaceInputError("give input files or folders, or --realsense")
    return bags, others


def _bag_encoding(args: argparse.Namespace) -> Any:
    """The DepthEncoding of ``--depth-encoding`` / ``--depth-scale``, or None (the bag's own depth units)."""
    from freespace.io import DEPTH_ENCODINGS, DepthEncoding

    if args.depth_encoding is None and args.depth_scale is None:
        return None
    base = DEPTH_ENCODINGS[args.depth_encoding] if args.depth_encoding else DepthEncoding()
    return base if args.depth_scale is None else dataclasses.replace(base, scale=args.depth_scale)


class _Sources:
    """The frame sources of a command: each bag, or the live camera; each opened in turn as a context."""

    def __init__(self, args: argparse.Namespace, bags: list[Path]) -> None:
        self.args, self.bags = args, bags

    def each(self) -> list[tuple[str, Callable[[], Any]]]:
        """``(name, open)`` per source: ``open()`` is the context of a reader with ``frames(...)``."""
        from freespace.io.bags import BagReader

        args = self.args
        if args.realsense is not None:
            from freespace.io.realsense import RealSenseCamera

            return [(f"realsense:{args.realsense or 'camera'}", lambda: RealSenseCamera(args.realsense))]
        encoding = _bag_encoding(args)
        return [
            (
                str(p),
                lambda p=p: BagReader(p, args.topic, intrinsics=args.intrinsics, depth_encoding=encoding),
            )
            for p in self.bags
        ]


def _describe_source(reader: Any) -> str:
    """What is read from a bag or camera, for a note."""
    from freespace.io.bags import BagReader

    if isinstance(reader, BagReader):
        text = f"{reader.path}: {reader.topic.describe()}"
        if reader.intrinsics is not None:
            i = reader.intrinsics
            text += f"; intrinsics fx {i.fx:.1f} fy {i.fy:.1f} cx {i.cx:.1f} cy {i.cy:.1f} ({reader.intrinsics_source})"
        if reader.depth_scale is not None:
            text += f"; {reader.depth_scale:g} m per depth unit ({reader.depth_scale_source})"
        if reader.topic.msgtype.endswith("PointCloud2") and "optical" not in reader.frame_id():
            text += (
                f"; frame {reader.frame_id() or '(none)'!r} is not a camera's optical frame (x right, y down, "
                "z forward): its points are binned as stored"
            )
        return text
    i = reader.intrinsics
    return (
        f"RealSense {reader.serial}: depth {i.width} x {i.height}, fx {i.fx:.1f} fy {i.fy:.1f}, "
        f"{reader.depth_scale:g} m per depth unit"
    )


def _total(reader: Any, options: dict[str, Any]) -> int | None:
    """The frames a bag read will give at most (its message count over the stride, capped), None live."""
    messages = len(reader) if hasattr(reader, "__len__") else None
    if messages is None:
        return options["max_frames"]
    kept = -(-messages // options["stride"])
    return kept if options["max_frames"] is None else min(kept, options["max_frames"])


def _run_on_frames(reader: Any, name: str, stages: list[Callable[..., Any]], options: dict[str, Any]) -> Any:
    """The stages run on the frames of an open bag or camera ``reader`` (source ``name``; the frame options
    ``options``), with a progress bar, once a note says what is read: the run's summary
    (:func:`freespace.predict.stream.run_stages`)."""
    from freespace.predict.stream import run_stages

    note(_describe_source(reader))
    frames = reader.frames(**options)
    return run_stages(frames, stages, source=name, total=_total(reader, options), progress=True, read_stage="read")


def collision_result(model: Any, points: np.ndarray, pose: Any) -> tuple[float, Any]:
    """(P(collision), the nearest intruding point or None) of one cloud (N, 3), sensor frame, metres."""
    from freespace.eval.intrusion import nearest_intrusion
    from freespace.grid import collision_grid_map

    x = model.inputs_from_points(points)
    p = float(model.predict_proba(x[None], poses=None if pose is None else [pose])[0])
    cgm = x if model.kind != "voxnet" else collision_grid_map(points, model.spec)
    return p, nearest_intrusion(points, cgm, model.spec)


def nearest_text(near: dict[str, float] | None) -> str:
    """``", nearest intruding point x +0.012 y -0.100 z 0.480 m (0.031 m away)"``, or "" for None."""
    if near is None:
        return ""
    return (
        f", nearest intruding point x {near['x']:+.3f} y {near['y']:+.3f} z {near['z']:.3f} m "
        f"({near['distance']:.3f} m away)"
    )


def predict_streams(args: argparse.Namespace, bags: list[Path], model: Any, pose: Any) -> int:
    """``collision predict`` on bags or a live camera: one result per frame, printed as it comes (a JSON line
    each with ``--json``), and frames/s per source."""
    options = frame_options(args)

    def predict(name: str, open_source: Callable[[], Any]) -> None:
        _predict_source(args, name, open_source, model, pose, options)

    return EXIT_USAGE if _count_failed(_Sources(args, bags).each(), predict) else EXIT_OK


def _predict_source(
    args: argparse.Namespace, name: str, open_source: Callable[[], Any], model: Any, pose: Any, options: dict
) -> None:
    collisions = 0

    def predict(frame: Any, times: Any) -> dict[str, Any]:
        with times.stage("predict"):
            p, hit = collision_result(model, frame.cloud.points, pose)
        return {
            "path": frame.cloud.path,
            "frame": frame.index,
            "time_s": round(frame.time_s, 6),
            "stamp_s": frame.stamp_s,
            "label": "collision" if p >= 0.5 else "no_collision",
            "probability": p,
            "nearest": None if hit is None else hit.to_dict(),
        }

    def emit(row: dict[str, Any], times: Any) -> None:
        nonlocal collisions
        collisions += row["label"] == "collision"
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            print(
                f"{row['path']} frame {row['frame']} ({row['time_s']:.3f} s): {row['label']} "
                f"(P(collision) {row['probability']:.3f}){nearest_text(row['nearest'])}",
                flush=True,
            )

    with open_source() as reader:
        summary = _run_on_frames(reader, name, [predict, emit], options)
    note(f"{summary.to_text()}; collision in {collisions} of {summary.frames} frames")
    _stages_note(summary)


def bag_cgm_name(path: Path) -> str:
    """The CGM file a bag becomes: ``<stem>.cgm.npz`` of the bag (a ROS 2 bag: its folder's name)."""
    from freespace.grid.storage import SUFFIX

    return f"{bag_path(path).name.split('.')[0]}{SUFFIX}"


def build_streams(args: argparse.Namespace, bags: list[Path], out_dir: Path, spec: Any) -> int:
    """``cgm build`` on bags or a live camera: one ``<stem>.cgm.npz`` per source holding every frame's CGM
    (B, 2, H, W), with each frame's number, time and point counts in its metadata; ``--plot`` draws the first.
    Returns the number of sources that failed."""
    options = frame_options(args)
    if args.realsense is not None and options["max_frames"] is None:
        raise FreespaceInputError("cgm build --realsense writes its frames into one file: give --max-frames N")

    def build(name: str, open_source: Callable[[], Any]) -> None:
        _build_source(args, name, open_source, out_dir, spec, options)

    return _count_failed(_Sources(args, bags).each(), build)


def _build_source(
    args: argparse.Namespace, name: str, open_source: Callable[[], Any], out_dir: Path, spec: Any, options: dict
) -> None:
    from freespace.grid import collision_grid_map, save_cgm
    from freespace.grid.storage import SUFFIX

    cgms: list[np.ndarray] = []
    frames: list[dict[str, Any]] = []

    def build(frame: Any, times: Any) -> None:
        with times.stage("cgm"):
            cgm = collision_grid_map(frame.cloud.points, spec)
        cgms.append(cgm)
        frames.append(
            {
                "frame": frame.index,
                "time_s": round(frame.time_s, 6),
                "stamp_s": frame.stamp_s,
                "points": len(frame.cloud),
                "points_in_grid": int(cgm[0].sum()),
            }
        )

    with open_source() as reader:
        summary = _run_on_frames(reader, name, [build], options)
        file_name = bag_cgm_name(Path(name)) if args.realsense is None else f"realsense-{reader.serial}{SUFFIX}"
    if not cgms:
        raise FreespaceInputError("no frame to build a CGM of (check --start)", name)
    points = sum(f["points"] for f in frames)
    meta = {
        "source": name,
        "frames": frames,
        "points": points,
        "points_in_grid": sum(f["points_in_grid"] for f in frames),
        "raw_cloud_bytes": round(12 * points / len(frames)),  # float32 x, y, z per point, per frame
    }
    from freespace.core.outputs import refuse_existing, remove_stale

    target = out_dir / file_name
    picture = target.with_name(target.name.replace(SUFFIX, ".png"))
    refuse_existing([target, picture], args.overwrite)  # a camera's name is known once it is open
    if not args.plot:
        remove_stale([picture])  # never an old picture beside a new map
    written = [save_cgm(target, np.stack(cgms), spec, float16=args.float16, meta=meta)]
    if args.plot:
        from freespace.eval.figures import plot_cgm

        try:
            title = f"{Path(name).name} frame {frames[0]['frame']}"
            written.append(plot_cgm(cgms[0], spec, picture, title=title))
        except BaseException:
            written[0].unlink(missing_ok=True)  # all or nothing for this source
            raise
    print(
        f"{name} -> {', '.join(str(w) for w in written)} ({summary.frames} frames; {meta['points_in_grid']} of "
        f"{points} points in the grid); {summary.fps:.1f} frames/s",
        flush=True,
    )
    _stages_note(summary)


__all__ = [
    "add_bag_options",
    "add_engine_option",
    "add_frame_options",
    "build_streams",
    "check_engine_options",
    "collision_result",
    "measure_videos",
    "nearest_text",
    "predict_streams",
    "refuse_existing_video_outputs",
    "refuse_frame_options",
    "resolve_engine",
    "segment_engine",
    "segment_videos",
    "split_bags",
    "split_videos",
    "videos_or_images",
]
