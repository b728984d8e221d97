"""Segmentation at inference: class maps at the input size, scores worked by hand, the report, checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from torch import nn

from freespace.core.errors import FreespaceInputError
from freespace.drive import SCHEMES, load_road_dataset
from freespace.eval.segmentation import evaluate_segmentation
from freespace.io.images import resize_image, resize_labels
from freespace.models import create_model
from freespace.models.checkpoint import save_checkpoint
from freespace.predict.segmentation import Segmenter, check_scales, drivable_ids, load_segmenter, segment_image

H, W = 8, 12


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class RedIsEgoLane(nn.Module):
    """Logits (B, 4, h, w): ego lane (1) where red > 0.5, else background (0); records the sizes it was fed."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(1))
        self.seen: list[tuple[int, int]] = []

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.seen.append(tuple(x.shape[-2:]))
        ego = (x[:, 0] > 0.5).float()
        return torch.stack([1 - ego, ego, 0 * ego, 0 * ego], dim=1) + self.dummy


def _left_half_red(h: int, w: int) -> np.ndarray:
    image = np.zeros((h, w, 3), np.uint8)
    image[:, : w // 2, 0] = 255
    return image


def test_resizing_keeps_dtypes_and_class_ids():
    image = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    assert resize_image(image, (4, 6)).shape == (4, 6, 3) and resize_image(image, (H, W)) is image
    labels = np.random.default_rng(0).integers(0, 3, (H, W), dtype=np.uint8)
    up = resize_labels(labels, (16, 24))
    assert up.dtype == np.uint8 and set(np.unique(up)) <= {0, 1, 2}
    np.testing.assert_array_equal(up[::2, ::2], labels)  # x2 nearest: each label becomes a 2 x 2 block
    with pytest.raises(FreespaceInputError, match="height, width"):
        resize_image(image, (0, 4))


@pytest.mark.parametrize("input_size", [None, (4, 6), (16, 24)])
def test_segment_image_answers_at_the_image_size(input_size):
    model = RedIsEgoLane()
    out = segment_image(model, _left_half_red(H, W), input_size)
    assert out.shape == (H, W) and out.dtype == np.uint8
    assert model.seen == [input_size or (H, W)]
    expected = np.zeros((H, W), np.uint8)
    expected[:, : W // 2] = 1
    np.testing.assert_array_equal(out, expected)


def test_segment_image_checks_its_input():
    with pytest.raises(FreespaceInputError, match=r"\(H, W, 3\) uint8 RGB array, got \(8, 12\) uint8"):
        segment_image(RedIsEgoLane(), np.zeros((H, W), np.uint8))
    with pytest.raises(FreespaceInputError, match="float32"):
        segment_image(RedIsEgoLane(), np.zeros((H, W, 3), np.float32))


class FixedLogits(nn.Module):
    """Logits (B, 2, h, w) that ignore the image: channel 0 = 3 (u / w)^2 across the columns, channel 1 = 1;
    so class 0 right of u = 0.58 w, class 1 left of it (not mirror-symmetric)."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(1))
        self.calls = 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        h, w = x.shape[-2:]
        u = torch.arange(w, dtype=torch.float32) / w
        c0 = (3 * u**2).expand(x.shape[0], h, w)
        return torch.stack([c0, torch.ones_like(c0)], dim=1) + self.dummy


def test_flip_average_averages_the_image_and_its_mirror():
    image = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    model = FixedLogits()
    plain = segment_image(model, image)
    assert plain[0, 0] == 1 and plain[0, -1] == 0  # not symmetric
    model.calls = 0
    both = segment_image(model, image, flip_average=True)
    assert model.calls == 2
    np.testing.assert_array_equal(both, both[:, ::-1])  # mean of a map and its mirror: symmetric
    # by hand: p0(u) = (sigmoid(3 (u/w)^2 - 1) + sigmoid(3 ((w - 1 - u)/w)^2 - 1)) / 2
    u = np.arange(W) / W
    sig = 1 / (1 + np.exp(-(3 * u**2 - 1)))
    p0 = (sig + sig[::-1]) / 2
    np.testing.assert_array_equal(both[0], np.where(p0 > 0.5, 0, 1).astype(np.uint8))
    assert both[0, 0] == 0 and both[0, W // 2] == 1


@pytest.mark.parametrize("input_size", [None, (4, 6)])
def test_flip_average_of_a_mirror_symmetric_model_changes_nothing(input_size):
    image = _left_half_red(H, W)
    out = segment_image(RedIsEgoLane(), image, input_size, flip_average=True)
    np.testing.assert_array_equal(out, segment_image(RedIsEgoLane(), image, input_size))


def test_flip_average_is_recorded(tiny):
    data = load_road_dataset(tiny, "bdd100k", "val")
    model = RedIsEgoLane()
    result = evaluate_segmentation(Segmenter(model, data.scheme, flip_average=True), data)
    assert result.to_dict()["flip_average"] is True and len(model.seen) == 4  # two frames, two passes each
    assert evaluate_segmentation(Segmenter(RedIsEgoLane(), data.scheme), data).to_dict()["flip_average"] is False
    with pytest.raises(FreespaceInputError, match="flip_average"):
        Segmenter(RedIsEgoLane(), data.scheme, flip_average="yes")


class LikesHeight8(RedIsEgoLane):
    """Logits (B, 2, h, w), the same everywhere: P(class 1) = 0.99 when fed 8 rows, 0.25 otherwise; records sizes."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.seen.append(tuple(x.shape[-2:]))
        p = 0.99 if x.shape[-2] == 8 else 0.25
        logit = float(np.log(p / (1 - p)))
        ones = torch.ones(x.shape[0], *x.shape[-2:])
        return torch.stack([0 * ones, logit * ones], dim=1) + self.dummy


def test_scales_average_the_probabilities_of_each_scale():
    image = np.zeros((H, W, 3), np.uint8)
    model = LikesHeight8()
    # at input size (4, 6): scales 0.5, 1, 2 feed 2, 4 and 8 rows; P(1) = (0.25 + 0.25 + 0.99) / 3 = 0.497 -> 0
    # (the mean of the logits, (-1.10 - 1.10 + 4.60) / 3 > 0, would say 1: probabilities are averaged)
    out = segment_image(model, image, (4, 6), scales=(0.5, 1, 2))
    assert model.seen == [(2, 3), (4, 6), (8, 12)] and out.shape == (H, W)
    np.testing.assert_array_equal(out, 0)
    model.seen.clear()
    np.testing.assert_array_equal(segment_image(model, image, (4, 6), scales=(1, 2)), 1)  # (0.25 + 0.99) / 2
    np.testing.assert_array_equal(segment_image(model, image, (4, 6), scales=(2,)), 1)
    model.seen.clear()
    segment_image(model, image, (4, 6), flip_average=True, scales=(1, 2))
    assert model.seen == [(4, 6), (4, 6), (8, 12), (8, 12)]  # each scale and its mirror


def test_scale_one_is_the_plain_pass():
    image = np.random.default_rng(2).integers(0, 256, (H, W, 3), dtype=np.uint8)
    model = FixedLogits()
    plain = segment_image(model, image, (4, 6))
    model.calls = 0
    np.testing.assert_array_equal(segment_image(model, image, (4, 6), scales=(1.0,)), plain)
    assert model.calls == 1


@pytest.mark.parametrize(
    ("scales", "needle"),
    [
        ((), "1 to 8 numbers"),
        (tuple([1.0] * 9), "1 to 8 numbers"),
        ((1.0, 0.0), r"in \[0.25, 4\], got 0.0"),
        ((float("nan"),), "got nan"),
        ((5,), "got 5.0"),
        ("1", "1 to 8 numbers"),
        ((1, "x"), "list of numbers"),
        (None, "list of numbers"),
    ],
)
def test_bad_scales_are_refused(scales, needle):
    with pytest.raises(FreespaceInputError, match=needle):
        check_scales(scales)
    with pytest.raises(FreespaceInputError, match=needle):
        segment_image(RedIsEgoLane(), np.zeros((H, W, 3), np.uint8), scales=scales)


def test_scales_are_recorded(tiny):
    data = load_road_dataset(tiny, "bdd100k", "val")
    model = RedIsEgoLane()
    result = evaluate_segmentation(Segmenter(model, data.scheme, scales=(1, 1.5)), data)
    assert result.to_dict()["scales"] == [1.0, 1.5] and len(model.seen) == 4  # two frames, two scales each
    assert "scales 1/1.5" in result.to_text() and "scales 1/1.5" in result.to_markdown()
    assert evaluate_segmentation(Segmenter(RedIsEgoLane(), data.scheme), data).to_dict()["scales"] == [1.0]


def test_drivable_ids_of_the_built_in_schemes():
    assert drivable_ids(SCHEMES["default"]) == (1, 2)
    assert drivable_ids(SCHEMES["binary"]) == (1,)
    assert drivable_ids(SCHEMES["drivable_obstacles"]) == (1,)


@pytest.fixture
def tiny(tmp_path) -> Path:
    """Two BDD100K frames, H x W: left half red; labels: left half ego lane (1), right half other lanes (2) on
    frame a, with its bottom row ignored; frame b (night) all background."""
    for d in ("images/100k/val", "drivable_maps/labels/val", "labels"):
        (tmp_path / d).mkdir(parents=True)
    a = np.zeros((H, W), np.uint8)
    a[:, : W // 2], a[:, W // 2 :] = 1, 2
    for name, ids in (("a", a), ("b", np.zeros((H, W), np.uint8))):
        Image.fromarray(_left_half_red(H, W)).save(tmp_path / "images/100k/val" / f"{name}.png")
        Image.fromarray(ids).save(tmp_path / "drivable_maps/labels/val" / f"{name}_drivable_id.png")
    frames = [{"name": "a.png", "attributes": {}}, {"name": "b.png", "attributes": {"timeofday": "night"}}]
    (tmp_path / "labels/bdd100k_labels_images_val.json").write_text(json.dumps(frames))
    return tmp_path


def test_evaluate_by_hand(tiny, tmp_path):
    data = load_road_dataset(tiny, "bdd100k", "val")
    result = evaluate_segmentation(Segmenter(RedIsEgoLane(), data.scheme), data, report_dir=tmp_path / "r")
    # a: left ego lane predicted ego lane (48 px), right other lanes predicted background (48 px)
    # b: left background predicted ego lane (48 px), right background predicted background (48 px)
    expected = np.zeros((4, 4), np.int64)
    expected[1, 1], expected[2, 0], expected[0, 1], expected[0, 0] = 48, 48, 48, 48
    np.testing.assert_array_equal(result.confusion.matrix, expected)
    d = result.to_dict()
    assert d["iou"] == {"background": 48 / 144, "ego_lane": 48 / 96, "other_lanes": 0.0, "obstacle": None}
    assert d["miou"] == pytest.approx((1 / 3 + 1 / 2 + 0) / 3)
    assert d["pixel_accuracy"] == 0.5
    assert d["binary_drivable_iou"] == pytest.approx(48 / 144)  # drivable: a's 96 px; predicted: 96 px, 48 shared
    night = d["conditions"]["night"]
    assert night["frames"] == 1 and night["pixel_accuracy"] == 0.5 and night["binary_drivable_iou"] == 0.0
    assert result.frames == 2 and result.timed_frames == 1 and result.frames_per_second > 0
    saved = json.loads((tmp_path / "r" / "report.json").read_text())
    assert saved["iou"] == d["iou"] and saved["frames"] == 2
    assert [p.name for p in result.overlays] == ["a.png", "b.png"]
    width, height = Image.open(result.overlays[0]).size
    assert width == 2 * W and height > H  # labels | prediction under a strip of titles


def test_evaluate_refuses_another_scheme(tiny):
    data = load_road_dataset(tiny, "bdd100k", "val", "binary")
    with pytest.raises(FreespaceInputError, match="differs from the model's"):
        evaluate_segmentation(Segmenter(RedIsEgoLane(), SCHEMES["default"]), data)


def test_load_segmenter(tmp_path):
    torch.manual_seed(0)
    model = create_model("deeplabv3plus", width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8)
    save_checkpoint(tmp_path / "plain", model)  # no training metadata: the built-in scheme of its classes
    s = load_segmenter(tmp_path / "plain")
    assert s.scheme is SCHEMES["default"] and s.input_size is None
    assert s.segment(np.zeros((20, 30, 3), np.uint8)).shape == (20, 30)
    meta = {"scheme": SCHEMES["default"].to_dict(), "input_size": [16, 24]}
    save_checkpoint(tmp_path / "card", model, metadata=meta)
    assert load_segmenter(tmp_path / "card" / "model.safetensors").input_size == (16, 24)

    from freespace.grid import GridSpec

    grid = GridSpec(x_min=-0.1, x_max=0.1, y_min=-0.08, y_max=0.08)
    save_checkpoint(tmp_path / "cgm", create_model("cgmnet", grid=grid, hidden=8))
    with pytest.raises(FreespaceInputError, match="expected a segmentation checkpoint"):
        load_segmenter(tmp_path / "cgm")
    odd = create_model("deeplabv3plus", width=0.25, aspp_channels=8, classes=("road", "sky", "car"))
    save_checkpoint(tmp_path / "odd", odd)
    with pytest.raises(FreespaceInputError, match="no built-in scheme has its classes"):
        load_segmenter(tmp_path / "odd")


def test_overlays_picture_every_condition_once(tiny, tmp_path):
    data = load_road_dataset(tiny, "bdd100k", "val")
    seg = Segmenter(RedIsEgoLane(), data.scheme)
    result = evaluate_segmentation(seg, data, report_dir=tmp_path / "r", overlays=1)
    # frame a is the first frame; frame b is pictured because it is the first (and only) night frame
    assert [p.name for p in result.overlays] == ["a.png", "b.png"]
    assert "night" in result.overlay_conditions[1] and "night" not in result.overlay_conditions[0]
    report = (tmp_path / "r" / "report.md").read_text()
    assert "![b](overlays/b.png)" in report and "night" in report
    none = evaluate_segmentation(seg, data, report_dir=tmp_path / "r0", overlays=0)
    assert none.overlays == [] and not (tmp_path / "r0" / "overlays").exists()
