"""OnnxSegmenter: hand-built tiny ONNX models (binary, NHWC, multi-channel), freespace-exported ones, errors."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from torch import nn

from freespace.cli import main
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry import RoadCamera
from freespace.predict.onnx_segmenter import ClassMapping, OnnxSegmenter, OnnxSegmenterConfig, load_onnx_segmenter
from freespace.predict.segmentation import segment_image

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

H, W = 16, 24


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class BottomHalf(nn.Module):
    """One logit channel: -(H/2 - v) - 0.5 above the middle row, positive below; NCHW or NHWC in and out."""

    def __init__(self, h: int, w: int, nhwc: bool = False) -> None:
        super().__init__()
        ramp = torch.arange(h, dtype=torch.float32) - (h / 2 - 0.5)  # < 0 for v < h/2, > 0 below
        self.register_buffer("ramp", ramp.view(1, 1, h, 1).expand(1, 1, h, w).contiguous())
        self.nhwc = nhwc

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.nhwc:
            x = x.permute(0, 3, 1, 2)
        y = self.ramp + 0.0 * x[:, :1]  # (B, 1, H, W); depends on x so the input stays in the graph
        return y.permute(0, 2, 3, 1) if self.nhwc else y


class Lanes(nn.Module):
    """Three channels (background, ego, other) by position: top background, bottom centre ego, bottom sides other."""

    def __init__(self, h: int, w: int) -> None:
        super().__init__()
        s = torch.zeros(1, 3, h, w)
        s[:, 0, : h // 2] = 5.0
        s[:, 1, h // 2 :, w // 3 : 2 * w // 3] = 5.0
        s[:, 2, h // 2 :, : w // 3] = 5.0
        s[:, 2, h // 2 :, 2 * w // 3 :] = 5.0
        self.register_buffer("scores", s)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.scores + 0.0 * x[:, :1]


class RedChannel(nn.Module):
    """One channel: red - 128, so positive where red > 128 when fed raw 0..255."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, :1] - 128.0


def export(module: nn.Module, path: Path, shape: tuple[int, ...], dynamic: bool = False) -> Path:
    axes = {"x": {0: "b", 2: "h", 3: "w"}, "y": {0: "b", 2: "h", 3: "w"}} if dynamic else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module.eval(),
            (torch.zeros(shape),),
            str(path),
            dynamo=False,
            opset_version=17,
            input_names=["x"],
            output_names=["y"],
            dynamic_axes=axes,
        )
    return path


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("onnx")
    return {
        "binary": export(BottomHalf(H, W), d / "binary.onnx", (1, 3, H, W)),
        "nhwc": export(BottomHalf(H, W, nhwc=True), d / "nhwc.onnx", (1, H, W, 3)),
        "lanes": export(Lanes(H, W), d / "lanes.onnx", (1, 3, H, W)),
        "red": export(RedChannel(), d / "red.onnx", (1, 3, H, W), dynamic=True),
    }


def _image(h: int = H, w: int = W) -> np.ndarray:
    return np.full((h, w, 3), 90, np.uint8)


def _bottom_half(h: int = H, w: int = W) -> np.ndarray:
    want = np.zeros((h, w), np.uint8)
    want[h // 2 :] = 1
    return want


def test_binary_model_by_default(models):
    seg = OnnxSegmenter(models["binary"], OnnxSegmenterConfig(threads=1))
    assert seg.input_size == (H, W) and seg.layout == "nchw" and seg.scale == 255.0
    out = seg.segment(_image())
    assert out.dtype == np.uint8 and out.shape == (H, W)
    np.testing.assert_array_equal(out, _bottom_half())
    assert seg.output_kind == "binary" and seg.mapping == ClassMapping(drivable=(0,))
    assert not seg.ego_available and seg.scheme.name == "binary"
    # another image size: resized in, class map back at the image's size
    np.testing.assert_array_equal(seg.segment(_image(2 * H, 2 * W)), _bottom_half(2 * H, 2 * W))


def test_nhwc_model_is_recognised_by_its_shape(models):
    seg = load_onnx_segmenter(models["nhwc"], output_kind="binary", threads=1)
    assert seg.layout == "nhwc" and seg.output_layout == "nhwc"
    np.testing.assert_array_equal(seg.segment(_image()), _bottom_half())
    x = seg.preprocess(_image())
    assert x.shape == (1, H, W, 3) and x.dtype == np.float32
    with pytest.raises(FreespaceInputError, match="has 16 channels in NCHW"):
        load_onnx_segmenter(models["nhwc"], layout="nchw")


def test_binary_activation_and_threshold(models):
    # probabilities read as such: the ramp is > 0.5 from row 9 on (ramp 1.5), not from row 8 (ramp 0.5)
    seg = load_onnx_segmenter(models["binary"], output_kind="binary", binary_activation="none", threads=1)
    out = seg.segment(_image())
    assert out[: H // 2 + 1].max() == 0 and out[H // 2 + 1 :].min() == 1


def test_multichannel_mapping_with_an_ego_lane(models):
    seg = load_onnx_segmenter(models["lanes"], ego_channel=1, other_channel=2, threads=1)
    assert seg.ego_available and seg.scheme.name == "default"
    out = seg.segment(_image())
    assert out[: H // 2].max() == 0
    assert (out[H // 2 :, W // 3 : 2 * W // 3] == 1).all()
    assert (out[H // 2 :, : W // 3] == 2).all() and (out[H // 2 :, 2 * W // 3 :] == 2).all()
    # the same model read as binary drivable: ego and other lanes are drivable
    flat = load_onnx_segmenter(models["lanes"], drivable_channels=(1, 2), threads=1).segment(_image())
    np.testing.assert_array_equal(flat, _bottom_half())
    # obstacles in a binary map are not drivable
    obst = load_onnx_segmenter(models["lanes"], drivable_channels=1, obstacle_channels=2, threads=1).segment(_image())
    assert (obst[H // 2 :, : W // 3] == 0).all() and (obst[H // 2 :, W // 3 : 2 * W // 3] == 1).all()


def test_scaling_and_normalisation(models):
    image = _image()
    image[:, : W // 2, 0] = 200  # red > 128 on the left
    raw = load_onnx_segmenter(models["red"], scale=1, output_kind="binary", binary_activation="sigmoid", threads=1)
    assert raw.input_size is None  # dynamic: each image at its own size
    out = raw.segment(image)
    assert (out[:, : W // 2] == 1).all() and (out[:, W // 2 :] == 0).all()
    unit = load_onnx_segmenter(models["red"], output_kind="binary", binary_activation="sigmoid", threads=1)
    assert unit.segment(image).max() == 0  # pixel / 255 - 128 < 0 everywhere
    norm = load_onnx_segmenter(models["red"], mean=(0.5,), std=(0.25, 0.5, 1.0), threads=1)
    x = norm.preprocess(np.full((2, 2, 3), 255, np.uint8))
    assert x.shape == (1, 3, 2, 2)
    np.testing.assert_allclose(x[0, :, 0, 0], [2.0, 1.0, 0.5])


def test_freespace_exported_model_defaults_from_metadata(tmp_path):
    from freespace.models import create_model
    from freespace.models.onnx_export import export_onnx

    torch.manual_seed(0)
    model = create_model(
        "deeplabv3plus", width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=[1, 2]
    ).eval()
    export_onnx(model, tmp_path / "d.onnx", (1, 3, H, W))
    seg = OnnxSegmenter(tmp_path / "d.onnx", OnnxSegmenterConfig(threads=1))
    assert seg.ego_available and seg.output_kind == "logits" and seg.scale == 255.0 and seg.mean is None
    assert seg.mapping == ClassMapping(ego=1, other=2, obstacle=(3,))
    image = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    got = seg.segment(image)
    want = segment_image(model, image, (H, W))  # default ids already
    assert (got == want).mean() > 0.99


def test_the_bottom_half_model_through_the_cli(models, tmp_path, capsys):
    camera = RoadCamera(PinholeIntrinsics(20.0, 20.0, (W - 1) / 2, 3.5, W, H), height_m=1.5)
    calib = camera.to_json(tmp_path / "calib.json")
    image = tmp_path / "frame.png"
    Image.fromarray(_image()).save(image)
    args = ["drive", "measure", str(image), "--calib", str(calib), "--onnx", str(models["nhwc"])]
    assert main([*args, "--onnx-kind", "binary", "--onnx-layout", "nhwc", "--threads", "1", "--json"]) == 0
    (record,) = json.loads(capsys.readouterr().out)
    assert record["ego_available"] is False
    assert {c["row"] for c in record["boundary"]} == {H // 2}
    # row 7 blocks from the near edge of its footprint, row 7.5
    assert record["free_ahead_m"] == pytest.approx(1.5 * 20.0 / (H // 2 - 1 + 0.5 - 3.5), abs=1e-3)


# --------------------------------------------------------------------------------------------------- errors


def test_bad_files_are_named(tmp_path, models):
    with pytest.raises(FreespaceInputError, match="ONNX model not found") as info:
        OnnxSegmenter(tmp_path / "none.onnx")
    assert "none.onnx" in str(info.value)
    (tmp_path / "text.onnx").write_text("this is not a protobuf\n" * 20)
    with pytest.raises(FreespaceInputError, match="not a readable ONNX model") as info:
        OnnxSegmenter(tmp_path / "text.onnx")
    assert str(tmp_path / "text.onnx") in str(info.value)
    with pytest.raises(FreespaceInputError, match="not a file"):
        OnnxSegmenter(tmp_path)
    flat = export(nn.Linear(6, 2), tmp_path / "linear.onnx", (1, 6))
    with pytest.raises(FreespaceInputError, match="has rank 2") as info:
        OnnxSegmenter(flat)
    assert "linear.onnx" in str(info.value)
    four = export(nn.Conv2d(4, 1, 1), tmp_path / "four.onnx", (1, 4, H, W))
    with pytest.raises(FreespaceInputError, match="4 channels in NCHW"):
        OnnxSegmenter(four)


def test_options_that_contradict_the_model(models):
    with pytest.raises(FreespaceInputError, match="no output 'logits'"):
        load_onnx_segmenter(models["binary"], output_name="logits")
    with pytest.raises(FreespaceInputError, match="no input 'image'"):
        load_onnx_segmenter(models["binary"], input_name="image")
    with pytest.raises(FreespaceInputError, match="fixed at 16 x 24"):
        load_onnx_segmenter(models["binary"], input_size=(32, 48))
    with pytest.raises(FreespaceInputError, match="'binary' needs one channel, got 3"):
        load_onnx_segmenter(models["lanes"], output_kind="binary", threads=1).segment(_image())
    with pytest.raises(FreespaceInputError, match="say which are drivable"):
        load_onnx_segmenter(models["lanes"], threads=1).segment(_image())
    with pytest.raises(FreespaceInputError, match="names channel 5, the output has 3"):
        load_onnx_segmenter(models["lanes"], drivable_channels=5, threads=1).segment(_image())
    with pytest.raises(FreespaceInputError, match="both drivable and ego lane"):
        ClassMapping(drivable=(1,), ego=1)
    with pytest.raises(FreespaceInputError, match="layout must be one of"):
        OnnxSegmenterConfig(layout="chw")
    with pytest.raises(FreespaceInputError, match="1 or 3 numbers"):
        OnnxSegmenterConfig(mean=(0.1, 0.2))
