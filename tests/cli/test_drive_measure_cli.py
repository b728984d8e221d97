"""`freespace drive measure`: a tiny ONNX model and a tiny DeepLabV3+ checkpoint, JSON schema, bad inputs."""

from __future__ import annotations

import json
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

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

H, W = 32, 48
F, CY, CAM_H = 40.0, 7.5, 1.5  # level camera: row v sees the road at CAM_H * F / (v - CY)
# free_ahead stops at the near edge of the first non-free pixel's footprint: for row v, CAM_H * F / (v + 0.5 - CY)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def bottom_half() -> nn.Module:
    """One logit channel, positive in the bottom half of the image (rows >= H / 2), negative above."""
    ramp = torch.arange(H, dtype=torch.float32) - (H / 2 - 0.5)
    return fixed_logits_model(ramp.view(1, H, 1).expand(1, H, W))


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("measure")
    export_onnx(bottom_half(), d / "half.onnx", (H, W))
    torch.manual_seed(0)
    model = create_model(
        "deeplabv3plus", width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=[1, 2]
    )
    save_checkpoint(d / "run", model, metadata={"input_size": [H, W]})
    camera = RoadCamera(PinholeIntrinsics(F, F, (W - 1) / 2, CY, W, H), height_m=CAM_H)
    camera.to_json(d / "calib.json")
    rng = np.random.default_rng(0)
    for name, size in (("a", (H, W)), ("b", (H, W)), ("big", (2 * H, 2 * W)), ("square", (H, H))):
        Image.fromarray(rng.integers(0, 256, (*size, 3), dtype=np.uint8)).save(d / f"{name}.png")
    (d / "bad.png").write_bytes(b"not a png at all")
    return {"dir": d, "onnx": d / "half.onnx", "run": d / "run", "calib": d / "calib.json"}


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("freespace: error:")]


def _measure(files, *images: str, extra: tuple[str, ...] = ()) -> list[str]:
    paths = [str(files["dir"] / name) for name in images]
    return ["drive", "measure", *paths, "--calib", str(files["calib"]), "--threads", "1", *extra]


def test_onnx_binary_json_schema(files, capsys):
    args = _measure(files, "a.png", "b.png", extra=("--onnx", str(files["onnx"]), "--onnx-kind", "binary", "--json"))
    assert main(args) == 0
    records = json.loads(capsys.readouterr().out)
    assert [Path(r["path"]).name for r in records] == ["a.png", "b.png"]
    for r in records:
        assert r["ego_available"] is False and r["free_ahead_basis"] == "drivable_corridor"
        assert r["free_ahead_ended"] is True and r["max_distance_m"] == 100.0
        # row 15 blocks from its near edge, row 15.5: 7.5 m
        assert r["free_ahead_m"] == pytest.approx(CAM_H * F / (H / 2 - 1 + 0.5 - CY), abs=1e-3)
        assert len(r["boundary"]) == W
        assert all(set(c) == {"column", "row", "distance_m", "beyond_range"} for c in r["boundary"])
        assert [c["column"] for c in r["boundary"]] == list(range(W))
        assert {c["row"] for c in r["boundary"]} == {H // 2}
        assert r["boundary"][0]["distance_m"] == pytest.approx(CAM_H * F / (H / 2 - CY), abs=1e-3)


def test_out_writes_overlays_and_json(files, tmp_path, capsys):
    out = tmp_path / "out"
    args = _measure(files, "a.png", "big.png", extra=("--onnx", str(files["onnx"]), "--out", str(out)))
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "free ahead in a 1.8 m corridor: 7.5 m" in text
    for stem, size in (("a", (H, W)), ("big", (2 * H, 2 * W))):
        picture = np.asarray(Image.open(out / f"{stem}_measure.png"))
        assert picture.shape == (*size, 3)
        doc = json.loads((out / f"{stem}.json").read_text())
        assert doc["image_size"] == list(size) and len(doc["boundary"]) == size[1]
    # the 2x image is measured with the calibration scaled 2x: the same distances
    big = json.loads((out / "big.json").read_text())
    assert big["free_ahead_m"] == pytest.approx(json.loads((out / "a.json").read_text())["free_ahead_m"], rel=0.1)


@pytest.mark.parametrize("flip", [(), ("--flip-average",), ("--scales", "1", "1.5")])
def test_checkpoint_json_schema(files, capsys, flip):
    args = _measure(files, "a.png", extra=("--checkpoint", str(files["run"]), "--json", "--device", "cpu", *flip))
    assert main(args) == 0
    (record,) = json.loads(capsys.readouterr().out)
    assert record["ego_available"] is True and record["free_ahead_basis"] == "ego_lane"
    assert record["free_ahead_m"] is None or isinstance(record["free_ahead_m"], float)
    assert len(record["boundary"]) == W
    for c in record["boundary"]:
        assert c["row"] is None or 0 <= c["row"] < H
        assert c["distance_m"] is None or c["distance_m"] > 0


def test_bad_images_exit_2_and_the_others_are_measured(files, capsys):
    args = _measure(files, "a.png", "bad.png", "square.png", "b.png", extra=("--onnx", str(files["onnx"]), "--json"))
    assert main(args) == 2
    captured = capsys.readouterr()
    lines = _error_lines(captured.err)
    assert len(lines) == 2
    assert "bad.png" in lines[0]
    assert "square.png" in lines[1] and "aspect ratio" in lines[1]
    records = json.loads(captured.out)
    assert [Path(r["path"]).name for r in records] == ["a.png", "b.png"]


def test_kitti_calibration_text(files, tmp_path, capsys):
    # Velodyne level with the road, the camera at the velodyne origin: height 1.73 m, no pitch.
    calib = tmp_path / "000000.txt"
    calib.write_text(
        f"P2: {F} 0 {(W - 1) / 2} 0 0 {F} {CY} 0 0 0 1 0\n"
        "R0_rect: 1 0 0 0 1 0 0 0 1\n"
        "Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0\n"
    )
    args = ["drive", "measure", str(files["dir"] / "a.png"), "--calib", str(calib), "--onnx", str(files["onnx"])]
    assert main([*args, "--json"]) == 0
    (record,) = json.loads(capsys.readouterr().out)
    assert record["free_ahead_m"] == pytest.approx(1.73 * F / (H / 2 - 1 + 0.5 - CY), abs=1e-3)  # row 15.5


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (("--checkpoint", "RUN", "--onnx", "ONNX"), "give one of --checkpoint PATH or --onnx MODEL.onnx, not both"),
        (("--checkpoint", "RUN", "--onnx-kind", "binary"), "--onnx-kind only apply to --onnx models"),
        (("--onnx", "ONNX", "--flip-average"), "--flip-average and --scales apply to a --checkpoint model"),
        (("--onnx", "ONNX", "--scales", "1", "1.25"), "--flip-average and --scales apply to a --checkpoint model"),
        (("--onnx", "MISSING"), "ONNX model not found"),
        (("--onnx", "ONNX", "--corridor-m", "0"), "--corridor-m must be a positive number"),
        (("--onnx", "ONNX", "--drivable-channels", "3"), "names channel 3"),
    ],
)
def test_user_mistakes_exit_2_with_one_line(files, extra, needle, capsys):
    names = {"RUN": str(files["run"]), "ONNX": str(files["onnx"]), "MISSING": str(files["dir"] / "none.onnx")}
    args = _measure(files, "a.png", extra=tuple(names.get(e, e) for e in extra))
    assert main(args) == 2
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and needle in lines[0]


class AllFree(nn.Module):
    """One logit channel, positive everywhere: the road is free up to the horizon."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return 1.0 + 0.0 * x[:, :1]


def test_free_to_the_range_limit_reads_as_a_lower_bound(files, tmp_path, capsys):
    onnx_path = tmp_path / "free.onnx"
    export_onnx(AllFree(), onnx_path, (H, W))
    wide = ("--corridor-m", "3.2")  # |X| <= 1.6 m holds row 8's centres (X = +-1.5 m at 120 m)
    base = _measure(files, "a.png", extra=("--onnx", str(onnx_path), "--onnx-kind", "binary", *wide))
    # rows 8, 9, 10 see the road at 120, 40 and 24 m: the default 100 m limit leaves row 9's 40 m the farthest
    assert main([*base, "--json"]) == 0
    (record,) = json.loads(capsys.readouterr().out)
    assert record["free_ahead_m"] == pytest.approx(CAM_H * F / (9 - CY), abs=1e-3)
    assert record["free_ahead_ended"] is False and record["max_distance_m"] == 100.0
    assert main(base) == 0
    assert "free ahead in a 3.2 m corridor: at least 40.0 m" in capsys.readouterr().out
    # no limit: the row next to the horizon, 120 m; the JSON says so with null
    assert main([*base, "--json", "--max-distance-m", "inf"]) == 0
    (record,) = json.loads(capsys.readouterr().out)
    assert record["free_ahead_m"] == pytest.approx(CAM_H * F / (8 - CY), abs=1e-3)
    assert record["max_distance_m"] is None and record["free_ahead_ended"] is False
    assert main([*base, "--max-distance-m", "0"]) == 2
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "--max-distance-m must be a positive number" in lines[0]
