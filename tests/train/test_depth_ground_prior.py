"""The ground prior of DepthNet: the flat road's inverse depth by hand, its behaviour under resizing, cropping and
mirroring, the gated model, training and evaluation with per-frame calibrations, and the CLI's ``--calib``."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from freespace.cli import main
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.drive.depth_maps import load_depth_dataset
from freespace.eval.depth import evaluate_depth_model
from freespace.geometry import RoadCamera, ground_distance, ground_inverse_depth
from freespace.models import create_model, save_checkpoint
from freespace.models.depthnet import DepthNet, DepthNetConfig
from freespace.predict.depth import load_depth_model, predict_depth
from freespace.predict.measure import measure_free_space
from freespace.train.depth import DepthSlots, DepthTrainConfig, augment_depth_sample, train_depth

PRIOR_MODEL = DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8), ground_prior=True)
PRIOR = DepthTrainConfig(model=PRIOR_MODEL, input_size=(24, 32), batch_size=2, iterations=3, log_every=1)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _camera(pitch_deg: float = 0.0, roll_deg: float = 0.0, height_m: float = 1.5) -> RoadCamera:
    k = PinholeIntrinsics(fx=100.0, fy=100.0, cx=31.5, cy=23.0, width=64, height=48)
    return RoadCamera(
        intrinsics=k, height_m=height_m, pitch_rad=math.radians(pitch_deg), roll_rad=math.radians(roll_deg)
    )


# --------------------------------------------------------------------------------------------------- geometry


def test_ground_inverse_depth_by_hand():
    g = ground_inverse_depth(_camera())
    assert g.shape == (48, 64) and g.dtype == np.float32
    # Level camera 1.5 m up, f = 100 px: row v = cy + 10 sees the road at z = 1.5 * 100 / 10 = 15 m.
    assert g[33, 0] == pytest.approx(1.0 / 15.0, rel=1e-6)
    assert g[33, 63] == pytest.approx(1.0 / 15.0, rel=1e-6)  # no roll: the same on the whole row
    assert g[47, 10] == pytest.approx(24.0 / 150.0, rel=1e-6)
    assert (g[:24] == 0).all()  # at and above the horizon (row 23): no ground, 0, never negative
    # Pitched down 2 degrees: the horizon moves up by f tan(2 deg) = 3.49 px, and z agrees with ground_distance.
    cam = _camera(pitch_deg=2.0)
    g = ground_inverse_depth(cam)
    assert g[20, 5] > 0 and g[19, 5] == 0
    longitudinal, lateral = ground_distance(cam)
    v, u = 40, 12
    x, y = (u - 31.5) / 100.0, (v - 23.0) / 100.0
    ray = cam.rotation @ np.array([x, y, 1.0])  # road frame, camera z component 1
    t = longitudinal[v, u] / ray[1]  # the ray's parameter at the road = depth along the optical axis
    assert 1.0 / g[v, u] == pytest.approx(t, rel=1e-5)
    assert lateral[v, u] == pytest.approx(t * ray[0], rel=1e-5)


def test_ground_inverse_depth_survives_resizing_and_mirroring():
    cam = _camera(pitch_deg=1.0, roll_deg=2.0)
    full = ground_inverse_depth(cam).astype(np.float64)
    half = ground_inverse_depth(cam, (24, 32)).astype(np.float64)
    # Affine below the horizon: the half-size map is the mean of each 2 x 2 block of the full one.
    blocks = full.reshape(24, 2, 32, 2).mean(axis=(1, 3))
    below = (full.reshape(24, 2, 32, 2) > 0).all(axis=(1, 3))
    np.testing.assert_allclose(half[below], blocks[below], rtol=1e-5, atol=1e-7)
    # A mirrored image is the image of the camera rolled the other way.
    mirrored = ground_inverse_depth(_camera(pitch_deg=1.0, roll_deg=-2.0)).astype(np.float64)
    np.testing.assert_allclose(full[:, ::-1], mirrored, atol=1e-6)
    with pytest.raises(FreespaceInputError, match="size"):
        ground_inverse_depth(cam, (0, 5))


# --------------------------------------------------------------------------------------------------- the model


def test_prior_model_shapes_gradients_and_refusals():
    torch.manual_seed(0)
    model = DepthNet(PRIOR_MODEL)
    assert model.needs_ground_prior
    x = torch.rand(2, 3, 33, 47)
    g = torch.rand(2, 1, 33, 47) * 0.2
    y = model(x, g)
    assert y.shape == (2, 1, 33, 47)
    assert float(y.detach().min()) >= 0.5 - 1e-5 and float(y.detach().max()) <= 80.0 + 1e-3
    y.log().mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not bool(torch.isfinite(p.grad).all())]
    assert missing == []
    with pytest.raises(FreespaceInputError, match="ground prior"):
        model(x)
    with pytest.raises(FreespaceInputError, match="ground prior"):
        model(x, g[:, :, :10])
    plain = DepthNet(dataclasses.replace(PRIOR_MODEL, ground_prior=False))
    assert not plain.needs_ground_prior
    with pytest.raises(FreespaceInputError, match="no ground prior"):
        plain(x, g)
    with pytest.raises(FreespaceInputError, match="ground_prior"):
        DepthNetConfig(ground_prior="yes")


def test_open_gate_copies_the_road_and_a_closed_gate_ignores_it():
    torch.manual_seed(0)
    model = DepthNet(PRIOR_MODEL).eval()
    cam = _camera(pitch_deg=1.0)
    g = torch.from_numpy(ground_inverse_depth(cam))[None, None]  # (1, 1, 48, 64)
    x = torch.rand(1, 3, 48, 64)
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias[1] = 40.0  # the gate fully open
        y = model(x, g)[0, 0]
        road = torch.clamp(1.0 / g[0, 0].clamp(min=1e-12), 0.5, 80.0)
        road = torch.where(g[0, 0] > 0, road, torch.full_like(road, 80.0))
        torch.testing.assert_close(y, road, rtol=1e-4, atol=1e-4)
        model.head.bias[1] = -40.0  # closed: the free branch's flat start, whatever the prior says
        y = model(x, g)[0, 0]
        torch.testing.assert_close(y, torch.full_like(y, model.initial_depth_m), rtol=1e-4, atol=1e-4)


# --------------------------------------------------------------------------------------------------- training


def test_augmentation_keeps_the_prior_aligned():
    rng = np.random.default_rng(3)
    image = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    depth = rng.uniform(1, 50, (24, 32)).astype(np.float32)
    ground = rng.uniform(0, 0.3, (24, 32)).astype(np.float32)
    for seed in range(6):
        a = augment_depth_sample(image, depth, np.random.default_rng(seed), crop_size=(16, 20), ground=ground)
        b = augment_depth_sample(image, depth, np.random.default_rng(seed), crop_size=(16, 20))
        assert len(a) == 3 and len(b) == 2
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        # wherever the depth sample came from, the prior sample came from the same pixel
        pairs = {(float(d), float(q)) for d, q in zip(depth.ravel(), ground.ravel(), strict=True)}
        assert all((float(d), float(q)) in pairs for d, q in zip(a[1].ravel(), a[2].ravel(), strict=True))
    padded = augment_depth_sample(image, depth, np.random.default_rng(0), crop_size=(30, 40), ground=ground)
    assert padded[2].shape == (1, 30, 40) and (padded[2][0, 24:] == 0).all()
    with pytest.raises(FreespaceInputError, match="ground"):
        augment_depth_sample(image, depth, rng, ground=ground[:5])


def test_slots_give_the_resized_prior_and_seeded_calibration_noise(road_sim):
    frames = load_depth_dataset(road_sim, "train")
    assert all(p is not None for p in frames.calibs)
    slots = DepthSlots(frames, dataclasses.replace(PRIOR, hflip=False), (0.5, 0.5, 0.5), ground_prior=True)
    images, _, grounds = slots.batch(0)
    assert images.shape == (2, 3, 24, 32) and grounds.shape == (2, 1, 24, 32)
    camera = frames[slots.frame_of(0)].camera()
    np.testing.assert_allclose(grounds[0, 0].numpy(), ground_inverse_depth(camera, (24, 32)), rtol=1e-6)
    noisy = DepthSlots(
        frames, dataclasses.replace(PRIOR, hflip=False, prior_pitch_jitter_deg=1.0), (0.5, 0.5, 0.5), ground_prior=True
    )
    first, again = noisy.batch(0)[2], noisy.batch(0)[2]
    assert torch.equal(first, again)  # seeded per slot
    assert not torch.allclose(first, grounds)
    assert torch.equal(noisy.batch(0)[0], images)  # the noise touches the prior only


def test_train_and_evaluate_with_calibrations(road_sim, tmp_path):
    result = train_depth(road_sim, PRIOR, tmp_path / "run", val=road_sim, log=None)
    assert result.iteration == 3 and result.model.needs_ground_prior
    card = json.loads((tmp_path / "run" / "model.json").read_text())
    assert card["config"]["ground_prior"] is True
    assert card["metadata"]["ground_prior"]["pitch_jitter_deg"] == 0.0
    predictor = load_depth_model(tmp_path / "run")
    assert predictor.needs_camera
    scores = evaluate_depth_model(predictor, road_sim, "val")
    assert math.isfinite(scores.metric.mean.abs_rel)
    frame = load_depth_dataset(road_sim, "val")[0]
    with pytest.raises(FreespaceInputError, match="calibration"):
        predict_depth(predictor.model, frame.image, (24, 32))
    depth = predictor.predict(frame.image, frame.camera())
    assert depth.shape == frame.image.shape[:2]
    # a camera for twice the resolution is rescaled to the image; another aspect ratio is refused
    bigger = frame.camera().scaled(2.0)
    np.testing.assert_allclose(predictor.predict(frame.image, bigger), depth, rtol=1e-5)
    other = dataclasses.replace(
        bigger, intrinsics=dataclasses.replace(bigger.intrinsics, width=bigger.intrinsics.width + 2)
    )
    with pytest.raises(FreespaceInputError, match="aspect ratio"):
        predictor.predict(frame.image, other)


def test_a_frame_without_calibration_is_named(road_sim, tmp_path):
    copy = tmp_path / "sim"
    shutil.copytree(road_sim, copy)
    victim = sorted((copy / "calib" / "train").glob("*.json"))[0]
    victim.unlink()
    with pytest.raises(FreespaceInputError, match="no camera calibration") as info:
        train_depth(copy, dataclasses.replace(PRIOR, batch_size=3, iterations=1), tmp_path / "run", log=None)
    assert victim.stem in str(info.value)


# --------------------------------------------------------------------------------------------------- CLI


def test_cli_train_predict_and_measure_with_the_prior(road_sim, tmp_path, capsys):
    run = tmp_path / "run"
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps({**PRIOR.to_dict(), "iterations": 2}))
    assert (
        main(["depth", "train", "--config", str(config), "--data", str(road_sim), "--out", str(run), "--no-val"]) == 0
    )
    image = sorted((road_sim / "images" / "100k" / "val").glob("*.jpg"))[0]
    calib = road_sim / "calib" / "val" / f"{image.stem}.json"
    capsys.readouterr()
    assert main(["depth", "predict", "--checkpoint", str(run), str(image), "--out", str(tmp_path / "o")]) == 2
    assert "--calib" in capsys.readouterr().err
    argv = ["depth", "predict", "--checkpoint", str(run), str(image), "--out", str(tmp_path / "o"), "--calib"]
    assert main([*argv, str(calib)]) == 0
    assert (tmp_path / "o" / f"{image.stem}_depth.png").is_file()
    # drive measure with a depth checkpoint: the depth and fused distances join the geometry's
    torch.manual_seed(0)
    seg = tmp_path / "seg"
    model = create_model(
        "deeplabv3plus", width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=[1, 2]
    )
    save_checkpoint(seg, model, metadata={"input_size": [48, 64]})
    capsys.readouterr()
    measure = ["drive", "measure", str(image), "--calib", str(calib), "--checkpoint", str(seg), "--json"]
    assert main([*measure, "--depth-checkpoint", str(run)]) == 0
    (record,) = json.loads(capsys.readouterr().out)
    assert "free_ahead_depth_m" in record and "free_ahead_fused_m" in record
    assert all("fused_distance_m" in column for column in record["boundary"])
    # flip averaging: in eval's JSON, in predict, in measure; refused without a depth network
    eval_args = ["depth", "eval", "--checkpoint", str(run), "--data", str(road_sim), "--json"]
    assert main(eval_args) == 0 and json.loads(capsys.readouterr().out)["flip_average"] is False
    assert main([*eval_args, "--flip-average"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["flip_average"] is True and math.isfinite(doc["metric"]["abs_rel"])
    assert main([*argv, str(calib), "--flip-average", "--overwrite"]) == 0  # the same outputs again
    capsys.readouterr()
    assert main([*measure, "--depth-checkpoint", str(run), "--depth-flip-average"]) == 0
    (flipped,) = json.loads(capsys.readouterr().out)
    assert flipped["free_ahead_m"] == record["free_ahead_m"]  # the geometry does not change
    assert main([*measure, "--depth-flip-average"]) == 2
    assert "--depth-checkpoint" in capsys.readouterr().err


def test_measure_with_the_true_depth_agrees_with_flat_ground():
    cam = _camera(pitch_deg=1.0)
    class_map = np.zeros((48, 64), np.uint8)
    class_map[30:] = 1  # the ego lane from the bottom up to row 30, across the image
    depth = np.where(ground_inverse_depth(cam) > 0, 1.0 / np.maximum(ground_inverse_depth(cam), 1e-9), 0.0)
    m = measure_free_space(class_map, cam, ego_available=True, depth_m=depth.astype(np.float32))
    assert m.free_ahead_m is not None and m.free_ahead_depth_m is not None
    assert m.free_ahead_depth_m == pytest.approx(m.free_ahead_m, rel=0.1)
    assert m.free_ahead_fused_m == pytest.approx(m.free_ahead_m, rel=1e-9)  # near and agreeing: the geometry
    plain = measure_free_space(class_map, cam, ego_available=True)
    assert plain.free_ahead_depth_m is None and "free_ahead_depth_m" not in plain.to_dict()


def test_gate_loss_by_hand_and_in_training(road_sim, tmp_path):
    from freespace.train.depth import gate_loss

    ground = torch.tensor([[[[0.1, 0.1, 0.0, 0.05]]]])  # the road at 10 m, 10 m, none, 20 m
    target = torch.tensor([[[[10.1, 5.0, 30.0, 0.0]]]])  # right within 2 %, wrong (a car), sky-like, no depth
    logits = torch.tensor([[[[0.0, 2.0, -1.0, 5.0]]]], requires_grad=True)
    loss = gate_loss(logits, ground, target)
    # targets 1, 0, 0 on the three valid pixels; the fourth has no depth and no loss
    want = (math.log(2.0) + math.log1p(math.exp(2.0)) + math.log1p(math.exp(-1.0))) / 3
    assert float(loss.detach()) == pytest.approx(want, rel=1e-5)
    loss.backward()
    assert float(logits.grad[0, 0, 0, 3]) == 0.0
    assert float(gate_loss(logits, ground, torch.zeros_like(target)).detach()) == 0.0
    with pytest.raises(FreespaceInputError, match="match"):
        gate_loss(logits, ground[..., :2], target)
    config = dataclasses.replace(PRIOR, gate_weight=0.5, iterations=2)
    result = train_depth(road_sim, config, tmp_path / "gated", log=None)
    card = json.loads((tmp_path / "gated" / "model.json").read_text())
    assert card["metadata"]["ground_prior"]["gate_weight"] == 0.5
    assert math.isfinite(result.metrics["train_loss"])
    with pytest.raises(FreespaceInputError, match="gate_weight"):
        DepthTrainConfig(gate_weight=-1.0)


def test_error_regions_benchmark_runs(road_sim, tmp_path, capsys):
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "depth_error_regions.py"
    spec = importlib.util.spec_from_file_location("depth_error_regions", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "prior", DepthNet(PRIOR_MODEL), metadata={"input_size": [24, 32]})
    assert module.main(["--checkpoint", str(tmp_path / "prior"), "--data", str(road_sim), "--split", "train"]) == 0
    out = capsys.readouterr().out
    assert "| flat road" in out and "| the rest |" in out
    regions = module.region_errors(str(tmp_path / "prior"), str(road_sim), "train", 1, 80.0)
    assert regions["flat"].any() and (~regions["flat"]).any()  # the simulator's road is the calibrated plane
    assert module.main(["--checkpoint", str(tmp_path / "missing"), "--data", str(road_sim)]) == 2
