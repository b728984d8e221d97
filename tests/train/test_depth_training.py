"""DepthNet training on a tiny simulated road data set: the loss by hand, metric-preserving augmentation, an
overfit run, exact resume, determinism, starting points and the checkpoint's metadata."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.drive.depth_maps import DepthDataset, concat_depth_datasets, load_depth_dataset
from freespace.models import save_checkpoint
from freespace.models.deeplabv3plus import DeepLabV3Plus, DeepLabV3PlusConfig
from freespace.models.depthnet import DepthNetConfig
from freespace.train.depth import (
    DepthSlots,
    DepthTrainConfig,
    augment_depth_sample,
    build_model,
    cosine_lr,
    learning_rate,
    resize_depth,
    silog_loss,
    train_depth,
)

TINY_MODEL = DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8))
TINY = DepthTrainConfig(
    model=TINY_MODEL,
    input_size=(48, 64),
    batch_size=2,
    iterations=4,
    checkpoint_every=2,
    log_every=1,
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _weights(model) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


# --------------------------------------------------------------------------------------------------- the loss


def test_silog_by_hand_with_masking():
    e = math.e
    pred = torch.tensor([[[[e, 1.0, 99.0]]], [[[3.0, 4.0, 5.0]]]])  # (2, 1, 1, 3)
    gt = torch.tensor([[[[1.0, 1.0, 0.0]]], [[[0.0, float("nan"), -1.0]]]])
    # image 0: valid pixels 0 and 1, g = (1, 0): mean g^2 = 1/2, mean g = 1/2 -> 1/2 - 0.85 / 4 = 0.2875;
    # image 1: nothing valid, left out of the mean; pixel 2 of image 0 (gt 0) does not count.
    assert float(silog_loss(pred, gt)) == pytest.approx(0.2875)
    assert float(silog_loss(pred, gt, si_lambda=0.0)) == pytest.approx(0.5)
    assert float(silog_loss(pred, gt, l1_log_weight=0.1)) == pytest.approx(0.2875 + 0.1 * 0.5)


def test_silog_scale_invariance_and_clip():
    gt = torch.tensor([[[2.0, 5.0], [10.0, 40.0]]])  # (1, 2, 2)
    assert float(silog_loss(3.0 * gt, gt, si_lambda=1.0)) == pytest.approx(0.0, abs=1e-6)
    # lambda 0.85: a global factor k costs 0.15 ln(k)^2
    assert float(silog_loss(3.0 * gt, gt)) == pytest.approx(0.15 * math.log(3.0) ** 2, rel=1e-5)
    far = torch.tensor([[[200.0]]])
    assert float(silog_loss(torch.tensor([[[80.0]]]), far, clip=(0.5, 80.0))) == pytest.approx(0.0, abs=1e-7)


def test_silog_without_valid_pixels_is_zero_and_differentiable():
    pred = torch.full((1, 1, 2, 2), 3.0, requires_grad=True)
    loss = silog_loss(pred, torch.zeros(1, 1, 2, 2))
    loss.backward()
    assert float(loss.detach()) == 0.0 and pred.grad is not None


def test_silog_refuses_mismatched_shapes():
    with pytest.raises(FreespaceInputError, match="both"):
        silog_loss(torch.ones(1, 1, 2, 2), torch.ones(1, 2, 2))


def test_schedules():
    assert cosine_lr(1.0, 0, 10) == 1.0
    assert cosine_lr(1.0, 5, 10) == pytest.approx(0.5)
    assert cosine_lr(1.0, 10, 10) == pytest.approx(0.0)
    poly = dataclasses.replace(TINY, schedule="poly", lr=1.0, iterations=4)
    assert learning_rate(poly, 2) == pytest.approx(0.5**0.9)


# --------------------------------------------------------------------------------------------------- augmentation


def test_resize_depth_is_nearest():
    depth = np.array([[0.0, 10.0], [20.0, 30.0]], dtype=np.float32)
    out = resize_depth(depth, (4, 4))
    assert out.dtype == np.float32
    assert set(np.unique(out)) <= {0.0, 10.0, 20.0, 30.0}
    assert out[0, 0] == 0.0 and out[3, 3] == 30.0


def test_crop_and_flip_keep_depth_values():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    depth = rng.uniform(1, 50, (12, 16)).astype(np.float32)
    x, d = augment_depth_sample(image, depth, np.random.default_rng(3), crop_size=(8, 10), hflip=False)
    assert x.shape == (3, 8, 10) and d.shape == (1, 8, 10)
    # a crop without rescaling: the depths are an exact window of the input's
    hits = [(y0, x0) for y0 in range(5) for x0 in range(7) if np.array_equal(depth[y0 : y0 + 8, x0 : x0 + 10], d[0])]
    assert len(hits) == 1
    y0, x0 = hits[0]
    assert np.allclose(x.transpose(1, 2, 0), image[y0 : y0 + 8, x0 : x0 + 10] / 255.0)
    # flips move image and depth together
    flipped = [augment_depth_sample(image, depth, np.random.default_rng(s), hflip=True) for s in range(8)]
    mirrored = [np.array_equal(fd[0], depth[:, ::-1]) for _, fd in flipped]
    assert any(mirrored) and not all(mirrored)
    for fx, fd in flipped:
        same = np.array_equal(fd[0], depth)
        assert np.allclose(fx.transpose(1, 2, 0), (image if same else image[:, ::-1]) / 255.0)


def test_crop_larger_than_frame_pads_with_no_depth():
    image = np.full((4, 5, 3), 200, np.uint8)
    depth = np.full((4, 5), 7.0, np.float32)
    x, d = augment_depth_sample(image, depth, np.random.default_rng(0), crop_size=(6, 8), hflip=False)
    assert d.shape == (1, 6, 8)
    assert (d[0, :4, :5] == 7.0).all() and (d[0, 4:] == 0).all() and (d[0, :, 5:] == 0).all()
    assert np.allclose(x[:, 5, 7], (0.485, 0.456, 0.406))


def test_colour_jitter_leaves_depth_alone():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (6, 6, 3), dtype=np.uint8)
    depth = rng.uniform(1, 5, (6, 6)).astype(np.float32)
    x, d = augment_depth_sample(image, depth, np.random.default_rng(1), hflip=False, color_jitter=0.5)
    assert np.array_equal(d[0], depth)
    assert not np.allclose(x.transpose(1, 2, 0), image / 255.0)
    assert 0.0 <= x.min() and x.max() <= 1.0


def test_slots_are_deterministic_and_cover_each_epoch(road_sim):
    frames = load_depth_dataset(road_sim, "train")
    a, b = DepthSlots(frames, TINY, (0.5, 0.5, 0.5)), DepthSlots(frames, TINY, (0.5, 0.5, 0.5))
    assert sorted(a.frame_of(k) for k in range(3)) == [0, 1, 2]
    for slot in (0, 5, 7):
        xa, da = a.sample(slot)
        xb, db = b.sample(slot)
        assert np.array_equal(xa, xb) and np.array_equal(da, db)
    images, depths = a.batch(1)
    assert images.shape == (2, 3, 48, 64) and depths.shape == (2, 1, 48, 64)


# --------------------------------------------------------------------------------------------------- training


def test_train_on_simulated_frames(road_sim, tmp_path):
    result = train_depth(
        road_sim, TINY, tmp_path / "run", val=road_sim, log=None, metadata={"data": {"root": str(road_sim)}}
    )
    assert result.iteration == 4 and len(result.history["loss"]) == 4
    assert all(math.isfinite(v) for v in result.history["loss"])
    card = json.loads((tmp_path / "run" / "model.json").read_text())
    meta = card["metadata"]
    assert card["architecture"] == "depthnet" and card["task"] == "depth"
    assert meta["input_size"] == [48, 64]
    assert meta["depth"]["min_depth_m"] == 0.5 and meta["depth"]["max_depth_m"] == 80.0
    assert meta["normalisation"]["mean"] == [0.485, 0.456, 0.406]
    assert meta["data"]["root"] == str(road_sim)
    val = meta["metrics"]["val"]
    assert val["frames"] == 1
    for key in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
        assert math.isfinite(val["metric"][key]) and math.isfinite(val["median_scaled"][key])
    assert (tmp_path / "run" / "optimizer.safetensors").is_file()


def test_overfits_a_single_frame(road_sim, tmp_path):
    frame = load_depth_dataset(road_sim, "train")[0]
    config = dataclasses.replace(TINY, iterations=20, lr=5e-3, hflip=False, color_jitter=0.0, checkpoint_every=20)
    result = train_depth([frame], config, tmp_path / "run", log=None)
    loss = result.history["loss"]
    assert loss[-1] < 0.5 * loss[0]
    assert np.mean(loss[-3:]) < np.mean(loss[:3])


def test_resume_continues_exactly(road_sim, tmp_path):
    straight = train_depth(road_sim, TINY, tmp_path / "straight", log=None)
    first = train_depth(road_sim, TINY, tmp_path / "paused", stop_after=2, log=None)
    assert first.iteration == 2
    resumed = train_depth(road_sim, TINY, tmp_path / "paused", resume=True, log=None)
    assert resumed.iteration == 4
    assert _same(_weights(straight.model), _weights(resumed.model))
    assert resumed.history == straight.history


def test_same_seed_same_weights_other_seed_other_weights(road_sim, tmp_path):
    a = train_depth(road_sim, dataclasses.replace(TINY, iterations=2), tmp_path / "a", log=None)
    b = train_depth(road_sim, dataclasses.replace(TINY, iterations=2), tmp_path / "b", log=None)
    c = train_depth(road_sim, dataclasses.replace(TINY, iterations=2, seed=1), tmp_path / "c", log=None)
    assert _same(_weights(a.model), _weights(b.model))
    assert not _same(_weights(a.model), _weights(c.model))


def test_run_folder_errors(road_sim, tmp_path):
    with pytest.raises(FreespaceInputError, match="nothing to resume"):
        train_depth(road_sim, TINY, tmp_path / "none", resume=True, log=None)
    train_depth(road_sim, dataclasses.replace(TINY, iterations=1), tmp_path / "run", log=None)
    with pytest.raises(FreespaceInputError, match="already holds a run"):
        train_depth(road_sim, TINY, tmp_path / "run", log=None)
    with pytest.raises(FreespaceInputError, match="lr"):
        train_depth(road_sim, dataclasses.replace(TINY, lr=0.5), tmp_path / "run", resume=True, log=None)
    with pytest.raises(FreespaceInputError, match="no folder of depth maps"):
        train_depth(tmp_path, TINY, tmp_path / "other", log=None)


def test_init_from_depthnet_and_from_a_segmentation_backbone(road_sim, tmp_path):
    trained = train_depth(road_sim, dataclasses.replace(TINY, iterations=1), tmp_path / "run", log=None)
    fine = build_model(dataclasses.replace(TINY, seed=5), init=tmp_path / "run")
    assert _same(_weights(fine), _weights(trained.model))

    torch.manual_seed(3)
    seg = DeepLabV3Plus(DeepLabV3PlusConfig(width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8))
    save_checkpoint(tmp_path / "seg", seg)
    shared = build_model(TINY, init=tmp_path / "seg")
    assert _same(_weights(shared.backbone), _weights(seg.backbone))

    with pytest.raises(FreespaceInputError, match="width"):
        build_model(dataclasses.replace(TINY, model=DepthNetConfig(width=0.5)), init=tmp_path / "seg")
    with pytest.raises(FreespaceInputError, match="decoder_channels"):
        build_model(dataclasses.replace(TINY, model=DepthNetConfig(width=0.25)), init=tmp_path / "run")


def test_config_round_trip_and_errors():
    assert DepthTrainConfig.from_dict(TINY.to_dict()) == TINY
    assert DepthTrainConfig.from_dict({"input_size": [], "model": {"width": 0.25}}).input_size is None
    with pytest.raises(FreespaceInputError, match="unknown training config key"):
        DepthTrainConfig.from_dict({"epochs": 3})
    with pytest.raises(FreespaceInputError, match="unknown config field"):
        DepthTrainConfig.from_dict({"model": {"classes": ["a", "b"]}})
    with pytest.raises(FreespaceInputError, match="si_lambda"):
        DepthTrainConfig(si_lambda=1.5)
    with pytest.raises(FreespaceInputError, match="schedule"):
        DepthTrainConfig(schedule="step")
    with pytest.raises(FreespaceInputError, match="crop_size"):
        DepthTrainConfig(crop_size=(0, 4))


# ------------------------------------------------------------------------------------------- files and inference
# (depth PNGs and predict_depth are exercised here, beside the training that reads and scores them)


def test_depth_png_round_trip_and_errors(tmp_path):
    from PIL import Image

    from freespace.drive.depth_maps import encode_depth_png, read_depth_png, write_depth_png

    depth = np.array([[0.0, 1.0, 12.34], [80.0, float("nan"), 300.0]], dtype=np.float32)
    assert encode_depth_png(depth).tolist() == [[0, 256, 3159], [20480, 0, 0]]  # NaN and > 256 m: no depth
    path = write_depth_png(tmp_path / "d.png", depth)
    back = read_depth_png(path)
    assert back.dtype == np.float32 and back.shape == (2, 3)
    assert back[0, 2] == pytest.approx(3159 / 256) and back[1, 1] == 0.0
    with pytest.raises(FreespaceInputError, match="not found"):
        read_depth_png(tmp_path / "missing.png")
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(tmp_path / "eight.png")
    with pytest.raises(FreespaceInputError, match="16-bit") as info:
        read_depth_png(tmp_path / "eight.png")
    assert "eight.png" in str(info.value)
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "photo.jpg")
    with pytest.raises(FreespaceInputError, match="not a PNG"):
        read_depth_png(tmp_path / "photo.jpg")


def test_depth_dataset_pairs_and_errors(road_sim, tmp_path):
    data = load_depth_dataset(road_sim, "train")
    assert data.names == ("sim-000000", "sim-000001", "sim-000002")
    frame = data[1]
    assert frame.image.shape == (48, 64, 3) and frame.depth.shape == (48, 64) and frame.depth.dtype == np.float32
    assert (frame.depth == 0).any() and frame.depth.max() > 10  # sky has no depth; the road goes far
    (tmp_path / "depth" / "val").mkdir(parents=True)
    (tmp_path / "images" / "100k" / "val").mkdir(parents=True)
    with pytest.raises(FreespaceInputError, match="no depth maps"):
        load_depth_dataset(tmp_path, "val")
    (tmp_path / "depth" / "val" / "x_depth.png").write_bytes(
        (road_sim / "depth/train/sim-000000_depth.png").read_bytes()
    )
    with pytest.raises(FreespaceInputError, match="without an image"):
        load_depth_dataset(tmp_path, "val")


def test_concat_depth_datasets_keeps_order_files_and_calibrations(road_sim):
    train, val = load_depth_dataset(road_sim, "train"), load_depth_dataset(road_sim, "val")
    both = concat_depth_datasets([train, val])
    assert len(both) == len(train) + len(val) and both.names == train.names + val.names
    assert both.root == road_sim and both.split is None
    assert both.calibs == train.calibs + val.calibs and all(c is not None for c in both.calibs)
    assert np.array_equal(both[len(train)].depth, val[0].depth)
    assert concat_depth_datasets([train]) is train
    with pytest.raises(ValueError, match="at least one"):
        concat_depth_datasets([])
    other = DepthDataset(list(train.pairs), scale=100.0, root=Path("elsewhere"))
    with pytest.raises(FreespaceInputError, match=r"scale 100\.0 differs"):
        concat_depth_datasets([train, other])


def test_predict_depth_resizes_in_and_out(road_sim):
    from freespace.predict.depth import depth_picture, predict_depth

    seen = []

    class Probe(torch.nn.Module):
        def forward(self, x):
            seen.append(tuple(x.shape))
            return torch.full((x.shape[0], 1, *x.shape[-2:]), 7.5)

    image = load_depth_dataset(road_sim, "train")[0].image
    depth = predict_depth(Probe(), image, (24, 40))
    assert seen == [(1, 3, 24, 40)]
    assert depth.shape == (48, 64) and depth.dtype == np.float32 and np.allclose(depth, 7.5)
    model = build_model(TINY)
    assert predict_depth(model, image).shape == (48, 64)
    picture = depth_picture(image, depth, load_depth_dataset(road_sim, "train")[0].depth)
    assert picture.shape[0] > 48 and picture.shape[1:] == (256, 3) and picture.dtype == np.uint8  # titles, bars
    with pytest.raises(FreespaceInputError, match="uint8"):
        predict_depth(model, image.astype(np.float32))
