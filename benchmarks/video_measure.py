"""Can ``drive measure`` keep up with a road video? Frames/s on a 30 s 640 x 360 video, the shipped segmenter.

The video: ``--seconds`` (30) at ``--fps`` (30) of 640 x 360 frames, cross-fading between road-simulator frames
(``freespace drive generate``'s renderer, one fixed camera, so that one calibration fits every frame), H.264. Then
``freespace.predict.stream.measure_video`` measures it with the shipped default segmenter (``drive/default``) and
writes the overlay video and the JSON lines, as ``freespace drive measure VIDEO --calib C --out DIR`` does:

* ``onnxruntime, pipelined``: every frame, the checkpoint on ONNX Runtime (``--engine onnxruntime``, ``--threads``
  intra-op threads), decoder and stages in threads of their own: the headline frames/s;
* ``onnxruntime, one frame at a time``: the first ``--split-frames`` frames without threads, whose stage times
  add up to the wall time (decode, segment, measure, overlay, encode, json): where the time goes;
* ``torch, pipelined``: the first ``--torch-frames`` frames with the torch engine (the default ``--engine``);
  their class maps and JSON records are compared with the ONNX Runtime ones (pixels that differ, records that
  differ).

It prints the CPU, the cores this process may use, the load average before and after (other jobs on a shared
machine slow every figure down), and the frames/s against the 10 frames/s target. Never asserts.

Usage: ``python benchmarks/video_measure.py [--seconds 30] [--threads 1] [--split-frames 150]
[--torch-frames 60] [--video FILE --calib FILE] [--keep DIR] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from freespace.drive import SCHEMES
from freespace.geometry import RoadCamera
from freespace.io.video import VideoWriter, probe_video
from freespace.models.variants import DEFAULT_SEGMENTER, pretrained_path
from freespace.predict.measure import standard_class_map
from freespace.predict.onnx_engine import onnxruntime_segmenter
from freespace.predict.segmentation import load_segmenter
from freespace.predict.stream import VideoOutputs, measure_video
from freespace.synth.road import road_frame
from freespace.synth.road_scene import RoadConfig

TARGET_FPS = 10.0
SIZE = (360, 640)  # (H, W)
#: The simulator with one camera for every frame (65 degrees field of view, 1.4 m high, pitched 1.5 degrees down),
#: daylight, no hood.
CONFIG = RoadConfig(
    width=SIZE[1],
    height=SIZE[0],
    hfov_deg=(65.0, 65.0),
    camera_height_m=(1.4, 1.4),
    pitch_deg=(1.5, 1.5),
    roll_deg=(0.0, 0.0),
    p_night=0.0,
    p_rain=0.0,
    p_hood=0.0,
)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def write_video(path: Path, calib: Path, seconds: float, fps: int, seed: int = 0) -> None:
    """A road video of ``seconds`` at ``fps``: cross-fades between simulator frames, one every second; the
    camera's calibration JSON beside it."""
    keys = int(seconds) + 2
    renders = [road_frame(seed + k, CONFIG) for k in range(keys)]
    calib.write_text(json.dumps(renders[0].calibration, indent=1) + "\n")
    with VideoWriter(path, fps) as writer:
        for i in range(round(seconds * fps)):
            k, a = divmod(i / fps, 1.0)
            first, second = renders[int(k)].image, renders[int(k) + 1].image
            writer.write((first * (1.0 - a) + second * a + 0.5).astype(np.uint8))


def run(
    video: Path, segment: Any, camera: RoadCamera, out: Path, name: str, **options: Any
) -> tuple[Any, list[dict[str, Any]], list[np.ndarray]]:
    """(summary, records, class maps) of ``measure_video`` with ``segment``, its outputs in ``out``."""
    records: list[dict[str, Any]] = []
    maps: list[np.ndarray] = []

    def keep(image: np.ndarray) -> tuple[np.ndarray, bool, Any]:
        class_map, ego, scheme = segment(image)
        maps.append(class_map)
        return class_map, ego, scheme

    outputs = VideoOutputs(out / f"{name}_measure.mp4", out / f"{name}.jsonl")
    summary = measure_video(video, keep, lambda shape: camera, outputs, on_record=records.append, **options)
    return summary, records, maps


def measure_segmenter(segmenter: Any) -> Any:
    """``drive measure``'s segment function: class map in measure's ids, ego lane or not, the scheme."""

    def segment(image: np.ndarray) -> tuple[np.ndarray, bool, Any]:
        class_map, ego = standard_class_map(segmenter.segment(image), segmenter.scheme)
        return class_map, ego, SCHEMES["default"] if ego else SCHEMES["binary"]

    return segment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="video length, seconds (default 30)")
    parser.add_argument("--fps", type=int, default=30, help="video frame rate (default 30)")
    parser.add_argument("--threads", type=int, default=1, help="ONNX Runtime and torch threads (default 1)")
    parser.add_argument("--split-frames", type=int, default=150, help="frames timed one at a time (default 150)")
    parser.add_argument("--torch-frames", type=int, default=60, help="frames run in torch (default 60; 0: none)")
    parser.add_argument("--video", type=Path, help="measure this video instead (with --calib)")
    parser.add_argument("--calib", type=Path, help="the calibration of --video")
    parser.add_argument("--keep", type=Path, help="write the video and the outputs here (default: a temporary folder)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        video, calib = args.video, args.calib
        t0 = time.perf_counter()
        if video is None:
            video, calib = work / "road.mp4", work / "road_calib.json"
            write_video(video, calib, args.seconds, args.fps)
        made_s = time.perf_counter() - t0
        info = probe_video(video)
        camera = RoadCamera.from_json(calib)
        segmenter = load_segmenter(pretrained_path(DEFAULT_SEGMENTER))
        ort = onnxruntime_segmenter(segmenter, threads=args.threads)
        ort.segment(np.zeros((*SIZE, 3), np.uint8))  # exported (once per checkpoint) and warmed up
        piped, ort_records, ort_maps = run(video, measure_segmenter(ort), camera, work, "onnxruntime")
        split, _, _ = run(
            video, measure_segmenter(ort), camera, work, "split", pipeline=False, max_frames=args.split_frames
        )
        result: dict[str, Any] = {
            "cpu": cpu_name(),
            "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "threads": args.threads,
            "video": {**info.to_dict(), "made_in_s": round(made_s, 1)},
            "onnxruntime_pipelined": piped.to_dict(),
            "onnxruntime_one_at_a_time": split.to_dict(),
        }
        if args.torch_frames:
            with torch.inference_mode():
                segmenter.model(torch.zeros(1, 3, *segmenter.input_size))  # warm up
            torched, torch_records, torch_maps = run(
                video, measure_segmenter(segmenter), camera, work, "torch", max_frames=args.torch_frames
            )
            n = len(torch_maps)
            differ = sum(int((a != b).sum()) for a, b in zip(torch_maps, ort_maps[:n], strict=True))
            same = sum(a == b for a, b in zip(torch_records, ort_records[:n], strict=True))
            result["torch_pipelined"] = torched.to_dict()
            result["torch_vs_onnxruntime"] = {
                "frames": n,
                "pixels_differing": differ,
                "pixels": n * SIZE[0] * SIZE[1],
                "records_identical": int(same),
            }
    result["load_average_before"] = [round(x, 2) for x in load_before]
    result["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"{result['cpu']}, {result['cores']} cores, {args.threads} thread(s) for the network")
    print(
        f"video: {info.width} x {info.height}, {float(info.fps):g} frames/s, {info.frames} frames "
        f"({info.duration_s:.1f} s, {info.codec})"
    )
    for label, summary in (("onnxruntime, pipelined", piped), ("onnxruntime, one frame at a time", split)):
        ratio = summary.fps / TARGET_FPS
        print(f"{label}: {summary.frames} frames in {summary.wall_s:.1f} s, {summary.fps:.1f} frames/s "
              f"({ratio:.2f} x the {TARGET_FPS:g} frames/s target), CPU {summary.to_dict()['cpu_ms_per_frame']} ms "
              "a frame (all threads)")  # fmt: skip
        print(f"    {summary.stages_text()}")
    if "torch_pipelined" in result:
        t = result["torch_pipelined"]
        c = result["torch_vs_onnxruntime"]
        print(f"torch, pipelined: {t['frames']} frames, {t['frames_per_s']:.1f} frames/s")
        print(
            f"torch against onnxruntime on {c['frames']} frames: {c['pixels_differing']} of {c['pixels']} class-map "
            f"pixels differ, {c['records_identical']} of {c['frames']} JSON records identical"
        )
    print(f"load average (1, 5, 15 min): before {result['load_average_before']}, after {result['load_average_after']}")


if __name__ == "__main__":
    main()
