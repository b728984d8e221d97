"""Approaches: K frames of one scene from a straight line of sensor poses, fused in the last frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, depth_to_cgm
from freespace.io.barn import load_barn_dataset
from freespace.synth.barn import BarnConfig, barn_frame
from freespace.synth.barn_dataset import generate_barn_dataset
from freespace.synth.barn_families import all_families
from freespace.synth.barn_sequence import barn_approach, fuse_approach, world_from_sensor

SPEC = GridSpec(cell_depth="nearest")


def test_an_approach_ends_on_the_frame_and_steps_back_along_the_axis() -> None:
    a = barn_approach(3, True, frames=3, step_m=0.1)
    last = barn_frame(3, True)
    assert np.array_equal(a.depths[-1], last.depth) and a.label == last.label == 1
    assert a.distances_m == pytest.approx(
        (last.layout.distance_m + 0.2, last.layout.distance_m + 0.1, last.layout.distance_m)
    )
    # The sensor moves back along its optical axis (column 2 of the rotation), 0.1 m a step, without turning.
    for pose in a.poses[:-1]:
        assert np.allclose(pose[:3, :3], a.poses[-1][:3, :3])
    step = a.poses[1][:3, 3] - a.poses[2][:3, 3]
    assert np.allclose(step, -0.1 * a.poses[2][:3, 2])
    assert np.allclose(world_from_sensor(last.layout), a.poses[-1])


def test_fused_map_agrees_with_the_last_frame_and_one_frame_is_the_frame() -> None:
    a = barn_approach(5, True, frames=4)
    fused = fuse_approach(a, SPEC)
    single = depth_to_cgm(a.last.depth, a.last.camera.intrinsics, SPEC, a.last.camera.depth_scale)
    both = (fused[0] > 0) & (single[0] > 0)
    assert both.sum() > 0.9 * (single[0] > 0).sum()  # the earlier frames land where the last one sees
    assert np.median(np.abs(fused[1][both] - single[1][both])) < 0.005  # metres: the poses line the frames up
    assert fused[0].max() > 2.5  # log-odds of four hits (one hit: 0.85)
    one = fuse_approach(barn_approach(5, True, frames=1), SPEC)
    assert np.array_equal(one[0] > 0, single[0] > 0)
    noisy = fuse_approach(a, SPEC, pose_noise_m=0.01, seed=1)
    assert not np.array_equal(noisy, fused) and np.array_equal(fuse_approach(a, SPEC, pose_noise_m=0.01, seed=1), noisy)


def test_family_approaches_keep_the_family_and_errors() -> None:
    a = barn_approach(2, False, BarnConfig(families=all_families()), frames=2)
    assert a.label == 0 and "families" in a.last.metadata
    with pytest.raises(FreespaceInputError, match="frames"):
        barn_approach(1, True, frames=0)
    with pytest.raises(FreespaceInputError, match="step_m"):
        barn_approach(1, True, frames=2, step_m=2.0)
    with pytest.raises(FreespaceInputError, match="pose_noise_m"):
        fuse_approach(a, SPEC, pose_noise_m=-1.0)


def test_a_sequence_data_set_holds_fused_maps_and_trains_a_log_odds_model(tmp_path) -> None:
    out = generate_barn_dataset(tmp_path / "seq", 2, 3, test_fraction=0.5, sequence=3, progress=False)
    card = json.loads((out / "card.json").read_text())
    assert card["input_kind"] == "log_odds" and card["approach"] == {"frames": 3, "step_m": 0.08}
    data = load_barn_dataset(out)
    frame = data.train.frames[0]
    assert len(frame["approach"]["world_from_sensor"]) == 3 and len(frame["approach"]["distances_m"]) == 3
    assert data.train.cgm[:, 0].max() > 1.5  # log-odds of several hits, not counts of one frame
    plain = json.loads((generate_barn_dataset(tmp_path / "one", 2, 3, progress=False) / "card.json").read_text())
    assert "input_kind" not in plain and "approach" not in plain
    with pytest.raises(FreespaceInputError, match="sequence"):
        generate_barn_dataset(tmp_path / "bad", 2, 3, sequence=0, progress=False)
    from freespace.predict.collision import load_collision_model
    from freespace.train.classifier import TrainConfig
    from freespace.train.collision import train_collision_model

    train_collision_model("cgmnet", data, tmp_path / "run", TrainConfig(epochs=1, batch_size=2), log=None)
    model = load_collision_model(tmp_path / "run")
    assert model.net.config.input_kind == "log_odds"
    # Given one cloud (no approach), the model is fed a map of one frame's log-odds, not hit counts.
    cgm = model.inputs_from_points(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]))
    assert cgm[0].max() == pytest.approx(0.8473, abs=1e-3)
