"""`drive measure` and `depth predict` with calibration presets, hood rows and the reason an empty measurement
gives; the torch checkpoint and its ONNX export measure the same on simulated frames."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from torch import nn

from _helpers import export_onnx, fixed_logits_model
from freespace.cli import main
from freespace.core.camera import PinholeIntrinsics
from freespace.geometry import RoadCamera
from freespace.models import create_model, save_checkpoint
from freespace.predict.measure import measure_free_space
from freespace.predict.onnx_segmenter import load_onnx_segmenter, resize_scores
from freespace.predict.segmentation import load_segmenter, segment_image

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

pytestmark = pytest.mark.usefixtures("one_torch_thread")

H, W, HOOD = 36, 64, 8  # 16:9 frames whose bottom 8 rows are a hood
F, CAM_H = 50.0, 1.5


def road_with_hood() -> nn.Module:
    """One logit channel: positive (drivable) from the middle row down to the hood, negative elsewhere."""
    ramp = torch.full((H, W), -4.0)
    ramp[H // 2 : H - HOOD] = 4.0
    return fixed_logits_model(ramp.view(1, H, W))


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("calib_measure")
    export_onnx(road_with_hood(), d / "hood.onnx", (H, W))
    camera = RoadCamera(PinholeIntrinsics(F, F, (W - 1) / 2, (H - 1) / 2, W, H), height_m=CAM_H)
    camera.to_json(d / "calib.json")
    camera.with_hood_rows(HOOD).to_json(d / "hooded.json")
    Image.fromarray(np.full((H, W, 3), 90, np.uint8)).save(d / "frame.png")
    bad = camera.to_dict() | {"cx": 1e6}
    (d / "bad.json").write_text(json.dumps(bad))
    (d / "huge.json").write_text(json.dumps(camera.to_dict()).replace('"height_m": 1.5', f'"height_m": {10**400}'))
    return {"dir": d, "onnx": d / "hood.onnx", "calib": d / "calib.json", "hooded": d / "hooded.json"}


def _measure(files, calib, *extra: str) -> list[str]:
    frame = str(files["dir"] / "frame.png")
    return ["drive", "measure", frame, "--calib", str(calib), "--onnx", str(files["onnx"]), "--threads", "1", *extra]


def test_the_hood_is_named_as_the_reason_and_skipped_on_request(files, capsys):
    assert main(_measure(files, files["calib"])) == 0
    text = capsys.readouterr().out
    assert "free ahead in a 1.8 m corridor: none; boundary in 0/64 columns" in text
    assert f"why: the bottom {HOOD + 2} rows hold no road ahead (the car's hood?)" in text
    assert main(_measure(files, files["calib"], "--json")) == 0
    (record,) = json.loads(capsys.readouterr().out)
    assert record["reason"]["code"] == "hood" and record["hood_rows"] == 0 and record["hood_source"] == "none"
    for extra, rows, source in (
        (("--hood-rows", "auto"), HOOD + 2, "detected"),
        (("--hood-rows", str(HOOD)), HOOD, "given"),
        (("--bottom-ignore-rows", str(HOOD)), HOOD, "given"),  # the older name
        ((), HOOD, "calibration"),
    ):
        calib = files["hooded"] if not extra else files["calib"]
        assert main(_measure(files, calib, *extra, "--json")) == 0
        (record,) = json.loads(capsys.readouterr().out)
        assert record["hood_rows"] == rows and record["hood_source"] == source and record["reason"] is None
        assert record["free_ahead_m"] is not None and {c["row"] for c in record["boundary"]} == {H // 2}
    assert main(_measure(files, files["calib"], "--hood-rows", "auto")) == 0
    assert f"; hood {HOOD + 2} rows (detected)" in capsys.readouterr().out


def test_a_preset_says_what_it_assumes_and_how_it_was_fitted(files, capsys):
    assert main(_measure(files, "bdd100k", "--json")) == 0
    captured = capsys.readouterr()
    (record,) = json.loads(captured.out)
    assert "note: --calib bdd100k: assumed BDD100K dash camera" in captured.err
    assert "camera preset 'bdd100k' is for 1280 x 720 images: fitted to 64 x 36 (focal x 0.05)" in captured.err
    assert record["hood_source"] == "detected" and record["hood_rows"] == HOOD + 2  # the preset's hood is auto
    assert record["free_ahead_m"] is not None


@pytest.mark.parametrize(
    ("calib", "fragment"),
    [
        ("bad.json", "bad.json: cx must be in"),
        ("huge.json", "huge.json: height_m must be a finite number, got an integer of about 401 digits"),
        ("kitti", "camera preset 'kitti': the image is 64 x 36"),
        ("nope", "nope: no such file, nor a camera preset (presets: bdd100k, kitti, sim)"),
    ],
)
def test_bad_calibrations_exit_2_with_one_line(files, capsys, calib, fragment):
    path = files["dir"] / calib if calib.endswith(".json") else calib
    assert main(_measure(files, path)) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("freespace: error:")]
    assert len(lines) == 1 and fragment in lines[0], err
    assert "Traceback" not in err


def test_bad_hood_rows_option(files, capsys):
    with pytest.raises(SystemExit) as info:
        main(_measure(files, files["calib"], "--hood-rows", "many"))
    assert info.value.code == 2 and "expected a number of rows or auto" in capsys.readouterr().err


# ------------------------------------------------------------------------------- torch and ONNX agree


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory) -> dict[str, Path]:
    """A tiny DeepLabV3+ trained at 24 x 32 (the simulated frames are 48 x 64: resizing matters), as a
    checkpoint and as its ONNX export."""
    from freespace.models.onnx_export import export_onnx

    d = tmp_path_factory.mktemp("agree")
    torch.manual_seed(3)
    model = create_model(
        "deeplabv3plus", width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=[1, 2]
    ).eval()
    with torch.no_grad():  # logits of a few units: the classes draw regions over the frames, not one class
        model.decoder.classifier.weight.mul_(40.0)
    save_checkpoint(d / "run", model, metadata={"input_size": [24, 32]})
    export_onnx(model, d / "seg.onnx", (1, 3, 24, 32), metadata={"training_input_size": [24, 32]})
    return {"run": d / "run", "onnx": d / "seg.onnx"}


def test_torch_and_onnx_give_the_same_measurement_on_simulated_frames(road_sim, tiny_models, capsys):
    frames = sorted((road_sim / "images" / "100k").glob("*/*.jpg"))
    assert len(frames) >= 3
    records = {}
    for backend in (("--checkpoint", str(tiny_models["run"]), "--device", "cpu"), ("--onnx", str(tiny_models["onnx"]))):
        for frame in frames:
            calib = road_sim / "calib" / frame.parent.name / f"{frame.stem}.json"
            args = ["drive", "measure", str(frame), "--calib", str(calib), "--threads", "1", "--json", *backend]
            assert main([*args, "--hood-rows", "0"]) == 0
            records.setdefault(frame.name, []).append(json.loads(capsys.readouterr().out)[0])
    for name, (a, b) in records.items():
        rows_a = [c["row"] for c in a["boundary"]]
        rows_b = [c["row"] for c in b["boundary"]]
        assert np.mean([x == y for x, y in zip(rows_a, rows_b, strict=True)]) >= 0.99, name
        if a["free_ahead_m"] is None or b["free_ahead_m"] is None:
            assert a["free_ahead_m"] == b["free_ahead_m"], name
        else:
            assert b["free_ahead_m"] == pytest.approx(a["free_ahead_m"], rel=0.01), name


def test_the_class_maps_agree_and_nearest_upsampling_would_not(road_sim, tiny_models):
    from freespace.io.images import read_rgb, resize_labels

    torch_seg = load_segmenter(tiny_models["run"])
    onnx_seg = load_onnx_segmenter(tiny_models["onnx"], threads=1)
    assert onnx_seg.input_size == torch_seg.input_size == (24, 32)
    changed = 0
    for frame in sorted((road_sim / "images" / "100k").glob("*/*.jpg")):
        image = read_rgb(frame)
        ours = segment_image(torch_seg.model, image, torch_seg.input_size)
        theirs = onnx_seg.segment(image)
        assert (ours == theirs).mean() > 0.999
        # what the ONNX backend did before: argmax at the model's size, then nearest neighbour up
        nearest = resize_labels(np.ascontiguousarray(onnx_seg.classify(onnx_seg.run(image))), image.shape[:2])
        changed += int((nearest != ours).sum())
        assert len(np.unique(ours)) >= 2  # regions to draw boundaries between
    assert changed > 0  # the test tells the two ways apart


def test_resize_scores_is_torchs_bilinear():
    rng = np.random.default_rng(0)
    for (h, w), (out_h, out_w) in (((24, 32), (48, 64)), ((5, 7), (13, 4)), ((9, 9), (3, 3)), ((2, 2), (2, 2))):
        x = rng.normal(size=(4, h, w)).astype(np.float32)
        want = torch.nn.functional.interpolate(
            torch.from_numpy(x)[None], size=(out_h, out_w), mode="bilinear", align_corners=False
        )[0].numpy()
        got = resize_scores(x, (out_h, out_w))
        assert got.shape == (4, out_h, out_w) and got.dtype == np.float32
        np.testing.assert_allclose(got, want, atol=1e-5)
    # a hand-worked case: two pixels 0 and 1 to four: centres at -0.25, 0.25, 0.75, 1.25 of the input
    np.testing.assert_allclose(resize_scores(np.array([[[0.0, 1.0]]]), (1, 4))[0, 0], [0.0, 0.25, 0.75, 1.0])


class Lanes(nn.Module):
    """Logits (background, ego lane, other lanes, obstacle) at 24 x 32 drawn by position: an ego lane narrowing
    from the bottom centre up to row 10, other lanes beside it, background above; fractional, so that where the
    upsampled boundaries fall depends on how the scores are resized."""

    def __init__(self, h: int = 24, w: int = 32) -> None:
        super().__init__()
        v = torch.arange(h, dtype=torch.float32).view(h, 1).expand(h, w)
        u = torch.arange(w, dtype=torch.float32).view(1, w).expand(h, w)
        below = v - 10.3  # > 0 under the horizon row of the drawing
        half_width = 1.7 + 9.3 * (below / (h - 10.3)).clamp(min=0)
        ego = torch.minimum(half_width - (u - (w - 1) / 2).abs(), below)
        other = below.clamp(max=0.7)
        scores = torch.stack([-below, ego, other, torch.full_like(v, -9.0)])[None]  # (1, 4, h, w)
        self.register_buffer("scores", scores)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.scores + 0.0 * x[:, :1]


def test_measure_free_space_of_both_backends_with_each_frames_camera(road_sim, tmp_path):
    from freespace.io.images import read_rgb

    model = Lanes().eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(model, (torch.zeros(1, 3, 24, 32),), str(tmp_path / "lanes.onnx"), dynamo=False)
    onnx_seg = load_onnx_segmenter(
        tmp_path / "lanes.onnx", output_kind="logits", ego_channel=1, other_channel=2, obstacle_channels=(3,), threads=1
    )
    measured = 0
    for frame in sorted((road_sim / "images" / "100k").glob("*/*.jpg")):
        camera = RoadCamera.from_json(road_sim / "calib" / frame.parent.name / f"{frame.stem}.json")
        image = read_rgb(frame)
        a = segment_image(model, image, (24, 32))  # the torch backend's way
        b = onnx_seg.segment(image)
        assert (a == b).mean() > 0.999
        ma = measure_free_space(a, camera, ego_available=True, hood_rows=0)
        mb = measure_free_space(b, camera, ego_available=True, hood_rows=0)
        assert ma.free_ahead_m is not None and mb.free_ahead_m == pytest.approx(ma.free_ahead_m, rel=0.01)
        np.testing.assert_array_equal(ma.boundary_rows, mb.boundary_rows)
        measured += 1
    assert measured >= 3


# ------------------------------------------------------------------------------------------------ depth predict


def test_depth_predict_masks_the_hood(files, tmp_path, capsys):
    torch.manual_seed(0)
    model = create_model("depthnet", width=0.25, decoder_channels=[8, 8, 8])
    save_checkpoint(tmp_path / "depth", model, metadata={"input_size": [H, W]})
    frame = str(files["dir"] / "frame.png")
    base = ["depth", "predict", "--checkpoint", str(tmp_path / "depth"), frame, "--device", "cpu", "--threads", "1"]
    assert main([*base, "--out", str(tmp_path / "a"), "--calib", str(files["hooded"])]) == 0
    assert main([*base, "--out", str(tmp_path / "b"), "--calib", str(files["hooded"]), "--hood-rows", "0"]) == 0
    capsys.readouterr()
    hooded = np.asarray(Image.open(tmp_path / "a" / "frame_depth.png"))
    plain = np.asarray(Image.open(tmp_path / "b" / "frame_depth.png"))
    assert (hooded[H - HOOD :] == 0).all() and (plain[H - HOOD :] > 0).any()
    np.testing.assert_array_equal(hooded[: H - HOOD], plain[: H - HOOD])
