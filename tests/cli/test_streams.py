"""Streams end to end: ``drive measure | segment`` on a tiny video, ``collision predict`` and ``cgm build`` on bags
written by rosbags, a live RealSense without the package or the camera; each frame gives what its single image
gives, and broken inputs end with exit 2 and one line."""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from _bags import DEPTH_TOPIC, write_realsense_bag, write_ros2_bag
from freespace.cli import main
from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.geometry import RoadCamera
from freespace.grid import load_cgm
from freespace.io.video import VideoWriter, probe_video, read_video
from freespace.models import create_model, save_checkpoint
from freespace.models.rule import FenceRule
from freespace.synth.barn import barn_frame

pytest.importorskip("av")
pytest.importorskip("rosbags")
pytestmark = pytest.mark.usefixtures("one_torch_thread")

H, W, N, FPS = 32, 48, 6, 10


def _errors(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("freespace: error:")]


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def road(tmp_path_factory) -> dict[str, Path]:
    """A tiny untrained DeepLabV3+ at the video's size, a level camera, a 6-frame road video (10 frames/s)."""
    d = tmp_path_factory.mktemp("road")
    torch.manual_seed(0)
    model = create_model(
        "deeplabv3plus", width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=[1, 2]
    )
    save_checkpoint(d / "run", model, metadata={"input_size": [H, W]})
    RoadCamera(PinholeIntrinsics(40.0, 40.0, (W - 1) / 2, 7.5, W, H), height_m=1.5).to_json(d / "calib.json")
    rng = np.random.default_rng(0)
    sky = np.array([120, 160, 220]) + rng.integers(-10, 10, (N, 1, 1, 3))
    with VideoWriter(d / "clip.mp4", FPS) as writer:
        for i in range(N):
            frame = np.empty((H, W, 3), np.int64)
            frame[: H // 2], frame[H // 2 :] = sky[i], 90 + 10 * i  # sky over a road that brightens
            writer.write(np.clip(frame + rng.integers(-20, 20, frame.shape), 0, 255).astype(np.uint8))
    return {"dir": d, "run": d / "run", "calib": d / "calib.json", "video": d / "clip.mp4"}


def _measure(road: dict[str, Path], *extra: str) -> list[str]:
    return ["drive", "measure", *extra, "--calib", str(road["calib"]), "--checkpoint", str(road["run"])]


def test_measure_video_gives_each_frame_what_its_image_gives(road, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main([*_measure(road, str(road["video"])), "--out", str(out), "--json", "--threads", "1"]) == 0
    captured = capsys.readouterr()
    records = _lines(captured.out)
    assert [r["frame"] for r in records] == list(range(N))
    assert [r["time_s"] for r in records] == pytest.approx([i / FPS for i in range(N)])
    assert _lines((out / "clip.jsonl").read_text()) == records
    info = probe_video(out / "clip_measure.mp4")
    assert (info.width, info.height, info.frames, float(info.fps)) == (W, H, N, FPS)
    assert "6 frames in" in captured.err and "frames/s" in captured.err and "segment" in captured.err

    # frame 2 as a (lossless) image: the same record, and the overlay the video holds (to H.264's loss)
    frame = next(f for f in read_video(road["video"]) if f.index == 2)
    Image.fromarray(frame.image).save(tmp_path / "frame2.png")
    assert main([*_measure(road, str(tmp_path / "frame2.png")), "--out", str(tmp_path / "img"), "--json"]) == 0
    (image_record,) = json.loads(capsys.readouterr().out)
    video_record = dict(records[2])
    assert (video_record.pop("frame"), video_record.pop("time_s")) == (2, pytest.approx(0.2))
    video_record.pop("path"), image_record.pop("path")
    assert video_record == image_record
    picture = np.asarray(Image.open(tmp_path / "img" / "frame2_measure.png").convert("RGB"), dtype=np.float64)
    drawn = next(f.image for f in read_video(out / "clip_measure.mp4") if f.index == 2)
    # H.264 loses about 10 levels on this tiny noisy picture; the overlay changes it by about 90
    assert np.abs(drawn - picture).mean() < 0.25 * np.abs(frame.image - picture).mean()


def test_onnxruntime_engine_gives_the_torch_records(road, tmp_path: Path, capsys, monkeypatch) -> None:
    pytest.importorskip("onnxruntime")
    monkeypatch.setenv("FREESPACE_CACHE", str(tmp_path / "cache"))
    args = [*_measure(road, str(road["video"])), "--json", "--max-frames", "3", "--threads", "1"]
    assert main([*args, "--engine", "torch"]) == 0
    torch_records = _lines(capsys.readouterr().out)
    assert main([*args, "--engine", "onnxruntime"]) == 0
    assert _lines(capsys.readouterr().out) == torch_records
    assert len(list((tmp_path / "cache" / "onnx").glob("*.onnx"))) == 1  # exported once, then read
    assert main(args) == 0  # the default, auto: ONNX Runtime for a video on the CPU, from the same cache
    assert _lines(capsys.readouterr().out) == torch_records
    assert len(list((tmp_path / "cache" / "onnx").glob("*.onnx"))) == 1
    assert main([*args, "--engine", "onnxruntime", "--flip-average"]) == 2
    assert "leave out --flip-average" in _errors(capsys.readouterr().err)[0]


def test_segment_video_with_a_stride(road, tmp_path: Path, capsys) -> None:
    out = tmp_path / "seg"
    args = ["drive", "segment", str(road["video"]), "--checkpoint", str(road["run"]), "--out", str(out)]
    assert main([*args, "--stride", "2", "--start", "0.1"]) == 0
    assert f"{out / 'clip_overlay.mp4'}" in capsys.readouterr().out
    records = _lines((out / "clip.jsonl").read_text())
    assert [r["frame"] for r in records] == [1, 3, 5]
    for r in records:
        assert r["image_size"] == [H, W] and sum(r["classes"].values()) == pytest.approx(1.0, abs=1e-5)
    info = probe_video(out / "clip_overlay.mp4")
    assert (info.frames, float(info.fps)) == (3, FPS / 2)


def test_bad_videos_and_options_end_with_one_line(road, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 8)
    out = tmp_path / "out"
    assert main([*_measure(road, str(bad)), "--out", str(out)]) == 2
    (line,) = _errors(capsys.readouterr().err)
    assert "broken.mp4" in line
    assert not out.exists()  # nothing half-written, no empty folder left
    image = tmp_path / "a.png"
    Image.fromarray(np.zeros((H, W, 3), np.uint8)).save(image)
    for extra, fragment in (
        ((str(image), str(road["video"])), "not both"),
        ((str(image), "--stride", "2"), "only apply to videos"),
        ((str(road["video"]), "--stride", "0"), "stride"),
    ):
        assert main(_measure(road, *extra)) == 2
        (line,) = _errors(capsys.readouterr().err)
        assert fragment in line


# --------------------------------------------------------------------------------------------------- bags

D435 = PRESETS["d435-848x480"]


@pytest.fixture(scope="module")
def barn(tmp_path_factory) -> dict[str, Path]:
    """Two barn frames (a cow's head through the fence, and the scene moved away) as a RealSense recording and as
    depth PNGs, and the untuned geometric rule (fast, no training)."""
    d = tmp_path_factory.mktemp("barn")
    near = barn_frame(5, collision=True).depth
    depths = [near, np.where(near > 0, near + 300, 0).astype(np.uint16)]  # the same scene 30 cm farther away
    for i, depth in enumerate(depths):
        Image.fromarray(depth).save(d / f"frame{i}.png")
    return {
        "dir": d,
        "bag": write_realsense_bag(d / "walk.bag", depths, D435),
        "rule": FenceRule().save(d / "rule.json"),
    }


def test_predict_on_a_realsense_bag_matches_its_frames_as_images(barn, capsys) -> None:
    predict = ["collision", "predict", "--checkpoint", str(barn["rule"]), "--json"]
    assert main([*predict, str(barn["bag"])]) == 0
    captured = capsys.readouterr()
    rows = _lines(captured.out)
    assert [(r["frame"], r["path"]) for r in rows] == [(0, f"{barn['bag']}:{DEPTH_TOPIC}"), (1, rows[0]["path"])]
    assert "2 frames in" in captured.err and "frames/s" in captured.err and "camera_info" in captured.err
    pngs = [str(barn["dir"] / f"frame{i}.png") for i in range(2)]
    assert main([*predict, *pngs, "--intrinsics", "d435-848x480"]) == 0
    images = json.loads(capsys.readouterr().out)
    for row, image in zip(rows, images, strict=True):
        assert (row["label"], row["probability"], row["nearest"]) == (
            image["label"],
            image["probability"],
            image["nearest"],
        )
    assert main([*predict, str(barn["bag"]), "--max-frames", "1"]) == 0
    assert len(_lines(capsys.readouterr().out)) == 1


def test_cgm_build_on_a_bag_holds_every_frame(barn, tmp_path: Path, capsys) -> None:
    out = tmp_path / "cgms"
    assert main(["cgm", "build", str(barn["bag"]), "--out", str(out)]) == 0
    assert "2 frames" in capsys.readouterr().out
    pngs = [str(barn["dir"] / f"frame{i}.png") for i in range(2)]
    assert main(["cgm", "build", *pngs, "--intrinsics", "d435-848x480", "--out", str(tmp_path / "one")]) == 0
    stored = load_cgm(out / "walk.cgm.npz")
    assert stored.frames == 2 and [f["frame"] for f in stored.meta["frames"]] == [0, 1]
    for i in range(2):
        np.testing.assert_array_equal(stored.cgm[i], load_cgm(tmp_path / "one" / f"frame{i}.cgm.npz").cgm)


def test_a_ros2_cloud_bag_predicts_a_row_per_frame(barn, tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(3)
    clouds = [np.column_stack([rng.uniform(-0.5, 0.5, (400, 2)), rng.uniform(0.3, 1.5, 400)]) for _ in range(3)]
    bag = write_ros2_bag(tmp_path / "clouds", clouds=clouds)
    assert main(["collision", "predict", str(bag), "--checkpoint", str(barn["rule"]), "--json", "--stride", "2"]) == 0
    assert [r["frame"] for r in _lines(capsys.readouterr().out)] == [0, 2]


def test_bad_bags_topics_and_mixtures_end_with_one_line(barn, tmp_path: Path, capsys) -> None:
    broken = tmp_path / "broken.bag"
    broken.write_bytes(barn["bag"].read_bytes()[:5000])
    predict = ["collision", "predict", "--checkpoint", str(barn["rule"])]
    for argv, fragment in (
        ([*predict, str(broken)], "broken.bag"),
        ([*predict, str(barn["bag"]), "--topic", "/depth"], "'/depth' is not in this bag"),
        ([*predict, str(barn["bag"]), str(barn["dir"] / "frame0.png")], "not both"),
        ([*predict, str(barn["dir"] / "frame0.png"), "--topic", "/depth"], "--topic applies to bags"),
        (["cgm", "build", str(barn["bag"]), "--topic", "/depth", "--out", str(tmp_path / "o")], "/depth"),
    ):
        assert main(argv) == 2
        (line,) = _errors(capsys.readouterr().err)
        assert fragment in line
    assert not (tmp_path / "o").exists()


def test_live_realsense_needs_the_package_and_a_camera(barn, capsys, monkeypatch) -> None:
    predict = ["collision", "predict", "--checkpoint", str(barn["rule"]), "--realsense"]
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # not installed
    assert main(predict) == 2
    (line,) = _errors(capsys.readouterr().err)
    assert "pip install 'freespace[realsense]'" in line
    fake = types.ModuleType("pyrealsense2")
    fake.context = lambda: types.SimpleNamespace(query_devices=lambda: [])  # installed, no camera plugged in
    fake.camera_info = types.SimpleNamespace(serial_number=1)
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake)
    assert main(predict) == 2
    (line,) = _errors(capsys.readouterr().err)
    assert "no RealSense camera found" in line
    assert main(["cgm", "build", "--realsense", "--out", "x"]) == 2
    assert "--max-frames" in _errors(capsys.readouterr().err)[0]
    for files in ([str(barn["bag"]), "--realsense"], ["--realsense", str(barn["bag"])]):
        assert main([*predict[:-1], *files]) == 2
        assert "no input files" in _errors(capsys.readouterr().err)[0]


def test_auto_engine_is_onnxruntime_for_videos_only() -> None:
    import argparse

    from freespace.cli.streams import resolve_engine

    pytest.importorskip("onnxruntime")

    def args(images: list[str], **kw) -> argparse.Namespace:
        base = {"engine": "auto", "images": images, "flip_average": False, "scales": None, "device": None}
        return argparse.Namespace(**{**base, "onnx": None, **kw})

    assert resolve_engine(args(["drive.mp4"])) == "onnxruntime"
    assert resolve_engine(args(["frame.png"])) == "torch"  # single images: the torch module, as trained
    assert resolve_engine(args(["drive.mp4"], flip_average=True)) == "torch"  # two passes: torch only
    assert resolve_engine(args(["drive.mp4"], device="cuda")) == "torch"
    assert resolve_engine(args(["drive.mp4"], engine="torch")) == "torch"
    stored = args(["drive.mkv"])
    resolve_engine(stored)
    assert stored.engine == "onnxruntime"
