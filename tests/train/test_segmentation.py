"""DeepLabV3+ training on tiny BDD100K-layout data written here: schedule, augmentation, resume, --init, DDP."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from _helpers import TINY_DEEPLAB_TOML, write_bdd
from freespace.core.errors import FreespaceInputError
from freespace.drive import load_road_dataset
from freespace.models.deeplabv3plus import DeepLabV3PlusConfig
from freespace.train.segmentation import (
    DEFAULT_ITERATIONS,
    DistEnv,
    SegTrainConfig,
    SlotData,
    augment_sample,
    build_model,
    distributed_env,
    poly_lr,
    resolve_amp,
    resolve_device,
    train_segmentation,
)

REPO = Path(__file__).resolve().parents[2]
H, W = 32, 48
TINY_MODEL = DeepLabV3PlusConfig(
    width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=(1, 2, 3)
)
TINY = SegTrainConfig(
    model=TINY_MODEL,
    base_size=(H, W),
    crop_size=(24, 40),
    scale_range=(0.75, 1.25),
    batch_size=4,
    iterations=4,
    workers=0,
    checkpoint_every=2,
    log_every=1,
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def data_root(tmp_path_factory) -> Path:
    return write_bdd(tmp_path_factory.mktemp("bdd"))


@pytest.fixture(scope="module")
def train_split(data_root):
    return load_road_dataset(data_root, "bdd100k", "train")


def _state(path: Path) -> dict[str, torch.Tensor]:
    return load_file(path / "model.safetensors")


# --------------------------------------------------------------------------------------------------- schedule


def test_poly_lr_by_hand():
    assert poly_lr(0.01, 0, 100) == 0.01
    assert poly_lr(0.01, 50, 100) == pytest.approx(0.01 * 0.5**0.9)
    assert poly_lr(0.01, 99, 100) == pytest.approx(0.01 * 0.01**0.9)
    assert poly_lr(0.01, 100, 100) == 0.0
    assert poly_lr(1.0, 3, 4, power=1.0) == pytest.approx(0.25)
    with pytest.raises(FreespaceInputError):
        poly_lr(0.01, 1, 0)


# --------------------------------------------------------------------------------------------------- config


def test_config_defaults_and_round_trip():
    c = SegTrainConfig()
    assert (c.model.backbone, c.lr, c.momentum, c.poly_power, c.hflip) == ("mobilenetv2", 0.01, 0.9, 0.9, True)
    assert c.scale_range == (0.5, 2.0) and c.max_iterations(100) == DEFAULT_ITERATIONS
    assert c.resolved_weight_decay == 4e-5
    assert replace(c, model=DeepLabV3PlusConfig(backbone="resnet")).resolved_weight_decay == 1e-4
    assert SegTrainConfig.from_dict(c.to_dict()) == c
    assert SegTrainConfig.from_dict(TINY.to_dict()) == TINY
    assert replace(c, iterations=None, epochs=2, batch_size=4).max_iterations(10) == 5  # ceil(2 * 10 / 4)
    assert SegTrainConfig.from_dict({"base_size": []}).base_size is None


def test_repo_config_file_is_the_built_in_default():
    path = REPO / "configs" / "drive" / "default.toml"
    assert SegTrainConfig.from_dict(tomllib.loads(path.read_text()), path) == SegTrainConfig()
    for other in sorted((REPO / "configs" / "drive").glob("*.toml")):
        SegTrainConfig.from_dict(tomllib.loads(other.read_text()), other)  # every example parses


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"learning_rate": 0.1}, "unknown training config key(s) ['learning_rate']"),
        ({"model": {"widht": 0.5}}, "unknown model key(s) ['widht']"),
        ({"model": {"classes": ["a", "b"]}}, "the classes come from 'scheme'"),
        ({"iterations": 10, "epochs": 2}, "not both"),
        ({"crop_size": [0, 10]}, "crop_size[0]"),
        ({"scale_range": [2.0, 1.0]}, "min <= max"),
        ({"stretch_range": [2.0, 1.0]}, "stretch_range must have min <= max"),
        ({"stretch_range": [0.0, 1.0]}, "stretch_range[0]"),
        ({"amp": "fp8"}, "amp must be one of"),
        ({"lr": -1}, "lr must be"),
        ({"hflip": "yes"}, "hflip must be true or false"),
        ({"model": {"output_stride": 4}}, "output_stride"),
        ({"lovasz_weight": -0.5}, "lovasz_weight must be"),
    ],
)
def test_config_errors_name_the_field(data, needle):
    with pytest.raises(FreespaceInputError) as info:
        SegTrainConfig.from_dict(data, "cfg.toml")
    assert needle in str(info.value) and str(info.value).startswith("cfg.toml: ")


def test_devices_and_amp():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_amp("fp16", torch.device("cpu")) is None  # CPU: plain float32
    assert resolve_amp("auto", torch.device("cpu")) is None
    with pytest.raises(FreespaceInputError, match="unknown device"):
        resolve_device("gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(FreespaceInputError, match="no CUDA device"):
            resolve_device("cuda")
    else:
        assert resolve_amp("off", torch.device("cuda")) is None
        assert resolve_amp("fp16", torch.device("cuda")) == torch.float16


def test_distributed_env():
    assert distributed_env({}) == DistEnv(0, 1, 0)
    env = distributed_env({"RANK": "1", "WORLD_SIZE": "2", "LOCAL_RANK": "1"})
    assert env.distributed and not env.is_main and env.local_rank == 1
    with pytest.raises(FreespaceInputError, match="bad distributed launch"):
        distributed_env({"RANK": "2", "WORLD_SIZE": "2"})
    with pytest.raises(FreespaceInputError, match="WORLD_SIZE must be an integer"):
        distributed_env({"WORLD_SIZE": "two"})


# --------------------------------------------------------------------------------------------------- augmentation


def _coordinates(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """An image whose R and G channels are each pixel's column and row, and labels holding the column."""
    yy, xx = np.mgrid[0:h, 0:w]
    image = np.stack([xx, yy, np.zeros_like(xx)], -1).astype(np.uint8)
    return image, xx.astype(np.uint8)


@pytest.mark.parametrize("seed", range(12))
def test_augment_moves_image_and_labels_together(seed):
    image, labels = _coordinates(H, W)
    rng = np.random.default_rng(seed)
    x, y = augment_sample(image, labels, rng, crop_size=(20, 30), scale_range=(1.0, 1.0), hflip=True)
    assert x.shape == (3, 20, 30) and x.dtype == np.float32 and y.shape == (20, 30) and y.dtype == np.int64
    cols = np.rint(x[0] * 255).astype(np.int64)
    rows = np.rint(x[1] * 255).astype(np.int64)
    np.testing.assert_array_equal(cols, y)  # the label moved with its pixel
    # a crop is a rectangle of the frame, mirrored or not: rows constant along a row, columns step by +-1
    assert (rows == rows[:, :1]).all() and np.unique(np.diff(cols, axis=1)).size == 1
    assert 0 <= cols.min() and cols.max() < W and 0 <= rows.min() and rows.max() < H


def test_augment_flips_about_half_the_crops():
    image, labels = _coordinates(H, W)
    flips = 0
    for seed in range(40):
        x, _ = augment_sample(
            image, labels, np.random.default_rng(seed), crop_size=(H, W), scale_range=(1.0, 1.0), hflip=True
        )
        flips += int(x[0, 0, 0] > x[0, 0, -1])
    assert 10 <= flips <= 30
    x, _ = augment_sample(image, labels, np.random.default_rng(0), crop_size=(H, W), scale_range=(1, 1), hflip=False)
    assert x[0, 0, 0] < x[0, 0, -1]


def test_augment_scales_labels_with_the_image():
    # columns in 8-pixel bands, band b red 40 b and labelled b: resizing blends the red of neighbouring bands at
    # their edges only, so a label that moved with its pixel is at most one band off the pixel's red, and equal
    # to it inside the bands; a label left behind by a scale, a crop or a flip would be bands away
    band = (np.mgrid[0:H, 0:W][1] // 8).astype(np.uint8)  # 0..5
    image = np.stack([band * 40, np.full_like(band, 90), np.full_like(band, 7)], -1).astype(np.uint8)
    for seed in range(8):
        x, y = augment_sample(image, band, np.random.default_rng(seed), crop_size=(40, 60), scale_range=(0.5, 2.0))
        valid = y != 255
        red = np.rint(x[0] * 255)[valid]
        assert (np.abs(red - 40 * y[valid]) <= 41).all()
        assert (np.abs(red - 40 * y[valid]) <= 1).mean() > 0.6


def test_augment_pads_labels_with_ignore_and_images_with_the_mean():
    image, labels = _coordinates(H, W)
    fill = (0.25, 0.5, 0.75)
    x, y = augment_sample(
        image, labels, np.random.default_rng(0), crop_size=(40, 60), scale_range=(1, 1), hflip=False, fill=fill
    )
    assert (y[:H, :W] == labels).all()
    assert (y[H:, :] == 255).all() and (y[:, W:] == 255).all()
    np.testing.assert_allclose(x[:, H:, :].reshape(3, -1).T, np.broadcast_to(fill, (8 * 60, 3)))


def test_colour_jitter_changes_the_image_only():
    image, labels = _coordinates(H, W)
    x, y = augment_sample(
        image, labels, np.random.default_rng(3), crop_size=(H, W), scale_range=(1, 1), hflip=False, color_jitter=0.5
    )
    np.testing.assert_array_equal(y, labels)
    assert not np.allclose(x, image.transpose(2, 0, 1) / 255.0) and 0 <= x.min() and x.max() <= 1


def test_slot_stream_is_seeded_and_covers_each_epoch(train_split):
    slots = SlotData(train_split, TINY, (0.5, 0.5, 0.5))
    n = len(train_split)
    for epoch in range(3):
        assert sorted(slots.frame_of(epoch * n + i) for i in range(n)) == list(range(n))
    a, b = SlotData(train_split, TINY, (0.5,) * 3)[7], SlotData(train_split, TINY, (0.5,) * 3)[7]
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    c = SlotData(train_split, replace(TINY, seed=1), (0.5,) * 3)[7]
    assert not torch.equal(a[0], c[0])


# --------------------------------------------------------------------------------------------------- training


def test_train_writes_a_self_describing_checkpoint(train_split, data_root, tmp_path):
    val = load_road_dataset(data_root, "bdd100k", "val")
    result = train_segmentation(train_split, replace(TINY, iterations=2), tmp_path / "run", val=val, log=None)
    info = json.loads((tmp_path / "run" / "model.json").read_text())
    meta = info["metadata"]
    assert info["architecture"] == "deeplabv3plus" and info["task"] == "segmentation"
    assert info["classes"] == ["background", "ego_lane", "other_lanes", "obstacle"]
    assert meta["input_size"] == [H, W] and meta["normalisation"]["mean"] == list(TINY_MODEL.mean)
    assert meta["backbone"] == {"name": "mobilenetv2", "width": 0.25, "output_stride": 16}
    assert meta["scheme"]["name"] == "default" and meta["iteration"] == 2 and meta["max_iterations"] == 2
    assert meta["metrics"]["val"]["frames"] == 2 and 0 <= meta["metrics"]["val"]["miou"] <= 1
    assert "night" in meta["metrics"]["val"]["conditions"]
    assert meta["history"]["iteration"] == [1, 2]
    assert meta["history"]["lr"] == [poly_lr(0.01, 0, 2), poly_lr(0.01, 1, 2)]  # lr of each step: poly schedule
    assert math.isfinite(result.metrics["train_loss"]) and not result.model.training


def test_resume_continues_exactly(train_split, tmp_path):
    full = train_segmentation(train_split, TINY, tmp_path / "full", log=None)
    again = train_segmentation(train_split, TINY, tmp_path / "again", log=None)
    half = train_segmentation(train_split, TINY, tmp_path / "split", stop_after=2, log=None)
    assert half.iteration == 2
    assert json.loads((tmp_path / "split" / "model.json").read_text())["metadata"]["iteration"] == 2
    rest = train_segmentation(train_split, TINY, tmp_path / "split", resume=True, log=None)
    assert rest.iteration == 4
    a, b, c = _state(tmp_path / "full"), _state(tmp_path / "again"), _state(tmp_path / "split")
    for key in a:
        assert torch.equal(a[key], b[key]), f"same seed, different {key}"
        assert torch.equal(a[key], c[key]), f"2 + resumed 2 iterations differ from 4 in {key}"
    assert full.history == rest.history == again.history
    other = train_segmentation(train_split, replace(TINY, seed=1), tmp_path / "seed1", log=None)
    assert not torch.equal(other.model.state_dict()["decoder.classifier.weight"], a["decoder.classifier.weight"])


def test_lovasz_term_changes_the_step_and_the_history_stays_cross_entropy(train_split, tmp_path):
    """lovasz_weight > 0 adds the Lovász-softmax term: other weights after the same steps; the logged loss of the
    first step (the same initial weights and batch) is the same cross-entropy."""
    plain = train_segmentation(train_split, replace(TINY, iterations=2), tmp_path / "ce", log=None)
    both = train_segmentation(train_split, replace(TINY, iterations=2, lovasz_weight=1.0), tmp_path / "lv", log=None)
    assert both.history["loss"][0] == pytest.approx(plain.history["loss"][0], rel=1e-6)
    a, b = _state(tmp_path / "ce"), _state(tmp_path / "lv")
    assert not torch.equal(a["decoder.classifier.weight"], b["decoder.classifier.weight"])
    saved = json.loads((tmp_path / "lv" / "optimizer.json").read_text())
    assert saved["meta"]["train_config"]["lovasz_weight"] == 1.0


def test_resume_of_a_run_saved_before_a_config_field_existed(train_split, tmp_path):
    """A run saved by an older freespace (its config without fields added since) resumes: they take defaults."""
    from freespace.models.checkpoint import load_tensors, save_tensors

    train_segmentation(train_split, TINY, tmp_path / "old", stop_after=2, log=None)
    state = tmp_path / "old" / "optimizer.safetensors"
    tensors, meta = load_tensors(state)
    for key in ("xception_depth", "xception_middle_blocks"):  # added with the Xception backbone
        del meta["train_config"]["model"][key]
    save_tensors(state, tensors, meta)
    rest = train_segmentation(train_split, TINY, tmp_path / "old", resume=True, log=None)
    assert rest.iteration == 4
    full = train_segmentation(train_split, TINY, tmp_path / "full", log=None)
    a, c = _state(tmp_path / "full"), _state(tmp_path / "old")
    assert all(torch.equal(a[k], c[k]) for k in a) and full.history == rest.history


def test_resume_refuses_another_config_and_fresh_runs_refuse_a_used_folder(train_split, tmp_path, monkeypatch):
    train_segmentation(train_split, replace(TINY, iterations=1), tmp_path / "run", log=None)
    with pytest.raises(FreespaceInputError, match="already holds a run"):
        train_segmentation(train_split, replace(TINY, iterations=1), tmp_path / "run", log=None)
    with pytest.raises(FreespaceInputError, match=r"these differ: \['lr'\]"):
        train_segmentation(train_split, replace(TINY, iterations=2, lr=0.1), tmp_path / "run", resume=True, log=None)
    with pytest.raises(FreespaceInputError, match="nothing to resume"):
        train_segmentation(train_split, TINY, tmp_path / "empty", resume=True, log=None)
    for key, value in (("RANK", "0"), ("WORLD_SIZE", "2"), ("LOCAL_RANK", "0")):  # as torchrun sets them
        monkeypatch.setenv(key, value)
    with pytest.raises(FreespaceInputError, match="batch_size 3 does not split over 2 processes"):
        train_segmentation(train_split, replace(TINY, batch_size=3), tmp_path / "ddp", log=None)


def test_init_starts_from_a_checkpoint_of_the_same_classes(train_split, data_root, tmp_path):
    train_segmentation(train_split, replace(TINY, iterations=1), tmp_path / "base", log=None)
    model = build_model(replace(TINY, seed=5), train_split.scheme, init=tmp_path / "base")
    base = _state(tmp_path / "base")
    for key, value in model.state_dict().items():
        assert torch.equal(value, base[key]), key
    binary = load_road_dataset(data_root, "bdd100k", "train", "binary")
    with pytest.raises(FreespaceInputError, match=r"classes \['background', 'ego_lane'.*differ.*'drivable'"):
        train_segmentation(binary, replace(TINY, scheme="binary"), tmp_path / "fine", init=tmp_path / "base", log=None)
    with pytest.raises(FreespaceInputError, match=r"architecture differs.*aspp_channels 8"):
        build_model(
            replace(TINY, model=replace(TINY_MODEL, aspp_channels=16)), train_split.scheme, init=tmp_path / "base"
        )
    with pytest.raises(FreespaceInputError, match="not a URL"):
        build_model(TINY, train_split.scheme, init="https://example.com/model.json")


def test_scheme_must_be_the_configs(train_split, tmp_path):
    with pytest.raises(FreespaceInputError, match="scheme 'default', the config names 'binary'"):
        train_segmentation(train_split, replace(TINY, scheme="binary"), tmp_path / "run", log=None)


# --------------------------------------------------------------------------------------------------- DDP


DDP_CONFIG = (
    """\
base_size = [32, 48]
crop_size = [32, 48]
scale_range = [0.75, 1.25]   # crops of the smaller scales are padded with ignore: ranks count different pixels
color_jitter = 0.3
batch_size = 4
iterations = 3
lr = 0.02
workers = 0
checkpoint_every = 10
log_every = 1
freeze_bn = true              # per-rank BatchNorm statistics would differ from one process's (no SyncBN on CPU)
"""
    + TINY_DEEPLAB_TOML
    + """\
dropout = 0.0                 # dropout masks are drawn per rank
"""
)


def test_ddp_on_two_cpu_processes_equals_one_process(data_root, tmp_path):
    from freespace.cli import main

    config = tmp_path / "ddp.toml"
    config.write_text(DDP_CONFIG)
    common = ["drive", "train", "--config", str(config), "--data", str(data_root), "--no-val", "--threads", "1"]
    assert main([*common, "--out", str(tmp_path / "one")]) == 0

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for key in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            *(sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone"),
            *("-m", "freespace", *common, "--out", str(tmp_path / "two")),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert time.perf_counter() - t0 < 60
    assert "2 processes, cpu" in proc.stderr

    one, two = _state(tmp_path / "one"), _state(tmp_path / "two")
    start = build_model(SegTrainConfig.from_dict(tomllib.loads(DDP_CONFIG)), load_road_dataset(data_root).scheme)
    moved = 0
    for key, a in one.items():
        b = two[key]
        if a.is_floating_point():
            torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6, msg=f"DDP differs from one process in {key}")
            moved += int(not torch.equal(a, start.state_dict()[key]))
        else:
            assert torch.equal(a, b), key
    assert moved > 10  # the weights did train
    card = json.loads((tmp_path / "two" / "model.json").read_text())["metadata"]
    assert card["world_size"] == 2 and card["iteration"] == 3


def test_augment_stretches_the_height_only_and_draws_nothing_without_a_range():
    """A vertical stretch v (another camera's aspect ratio, as the model's fixed input size shows it): rows are
    resized by v, columns not; (1, 1), the default, draws nothing, so the same generator gives the same crop."""
    image, labels = _coordinates(H, W)
    kwargs = dict(crop_size=(H, W), scale_range=(1.0, 1.0), hflip=False)
    plain = augment_sample(image, labels, np.random.default_rng(3), **kwargs)
    same = augment_sample(image, labels, np.random.default_rng(3), stretch_range=(1.0, 1.0), **kwargs)
    np.testing.assert_array_equal(plain[0], same[0])
    tall, tall_labels = augment_sample(image, labels, np.random.default_rng(3), stretch_range=(2.0, 2.0), **kwargs)
    rows = np.rint(tall[1] * 255)[:, 0]
    cols = np.rint(tall[0] * 255)[0]
    np.testing.assert_array_equal(cols, np.arange(W))  # the width is untouched
    np.testing.assert_array_equal(tall_labels[0], np.arange(W))
    # a crop of the frame at twice its height: its H rows show about H / 2 of the frame's, each about twice
    assert np.diff(rows).min() >= 0 and np.diff(rows).max() <= 1 and H // 2 - 2 <= rows[-1] - rows[0] <= H // 2
    heights = set()
    for seed in range(6):  # a range: a draw per crop, every one inside it
        x, _ = augment_sample(image, labels, np.random.default_rng(seed), stretch_range=(0.7, 2.0), **kwargs)
        shown = np.rint(x[1] * 255)[:, 0]
        heights.add(int(shown[-1] - shown[0]))
    assert len(heights) > 1
