"""The defaults of `freespace collision train` per model (freespace.train.collision.resolve_recipe)."""

import json

import pytest

from freespace.core.errors import FreespaceInputError
from freespace.train.collision import AUTO, RECIPES, resolve_recipe


def test_fresh_runs_take_each_models_recipe():
    assert resolve_recipe("cgmnet") == {
        "epochs": 16,
        "weight_decay": 1e-4,
        "depth_reference": "fence_plane",
        "depth_clip": (-0.3, 0.1),
        "floor_slope": 1.3,
    }
    assert resolve_recipe("voxnet") == {"epochs": 12, "weight_decay": 5e-4}
    assert set(resolve_recipe("rule")) == {"epochs", "weight_decay"}  # the rule trains nothing; plain values
    assert RECIPES["cgmnet"]["depth_reference"] == "fence_plane"


def test_what_is_given_wins_and_the_clamp_follows_the_reference():
    r = resolve_recipe("cgmnet", epochs=3, weight_decay=0.0, depth_reference="sensor")
    assert r == {"epochs": 3, "weight_decay": 0.0, "depth_reference": "sensor", "depth_clip": None, "floor_slope": None}
    assert resolve_recipe("cgmnet", depth_reference="frame_mean")["depth_clip"] is None
    assert resolve_recipe("cgmnet", floor_slope=None)["floor_slope"] is None  # every cell from the plane
    assert resolve_recipe("cgmnet", floor_slope=2.0)["floor_slope"] == 2.0
    assert resolve_recipe("cgmnet", depth_clip=None)["depth_clip"] is None  # fence plane, no clamp
    assert resolve_recipe("cgmnet", depth_reference="sensor", depth_clip=(0.0, 2.0))["depth_clip"] == (0.0, 2.0)


@pytest.mark.parametrize(
    ("kind", "kwargs", "match"),
    [
        ("pointnet", {}, "must be one of"),
        ("voxnet", {"depth_reference": "sensor"}, "no depth channel"),
        ("voxnet", {"depth_clip": None}, "no depth channel"),
        ("cgmnet", {"depth_reference": "plane"}, "depth reference must be one of"),
        ("voxnet", {"floor_slope": 1.3}, "no depth channel"),
        ("cgmnet", {"depth_reference": "sensor", "floor_slope": 1.3}, "needs the fence_plane"),
    ],
)
def test_bad_settings_are_refused(kind, kwargs, match):
    with pytest.raises(FreespaceInputError, match=match):
        resolve_recipe(kind, **kwargs)


def _run(tmp_path, config, train_config):
    (tmp_path / "model.json").write_text(json.dumps({"config": config}))
    (tmp_path / "optimizer.json").write_text(json.dumps({"meta": {"train_config": train_config}}))
    return tmp_path


def test_a_resume_takes_the_runs_settings(tmp_path):
    run = _run(tmp_path, {"depth_reference": "sensor", "depth_clip": None}, {"epochs": 12, "weight_decay": 5e-4})
    assert resolve_recipe("cgmnet", run, resume=True) == {
        "epochs": 12,
        "weight_decay": 5e-4,
        "depth_reference": "sensor",
        "depth_clip": None,
        "floor_slope": None,  # a run from before the floor slope: none
    }
    assert resolve_recipe("cgmnet", run, resume=True, epochs=20)["epochs"] == 20
    with pytest.raises(FreespaceInputError, match="floor slope None"):
        resolve_recipe("cgmnet", run, resume=True, floor_slope=1.3)
    # the same input, spelt out, is fine; another one is not
    assert resolve_recipe("cgmnet", run, resume=True, depth_reference="sensor", depth_clip=None)["depth_clip"] is None
    with pytest.raises(FreespaceInputError, match="depth reference 'sensor'"):
        resolve_recipe("cgmnet", run, resume=True, depth_reference="fence_plane")
    with pytest.raises(FreespaceInputError, match="depth clip None"):
        resolve_recipe("cgmnet", run, resume=True, depth_clip=(-0.3, 0.1))
    clipped = _run(tmp_path, {"depth_reference": "fence_plane", "depth_clip": [-0.3, 0.1]}, {})
    r = resolve_recipe("cgmnet", clipped, resume=True, depth_clip=(-0.3, 0.1))
    assert r["depth_clip"] == (-0.3, 0.1) and r["epochs"] == 16  # a run that did not save them: the defaults


def test_a_resume_of_a_missing_or_broken_run_names_the_file(tmp_path):
    with pytest.raises(FreespaceInputError, match="nothing to resume") as info:
        resolve_recipe("cgmnet", tmp_path, resume=True)
    assert "model.json" in str(info.value)
    (tmp_path / "model.json").write_text("{not json")
    (tmp_path / "optimizer.json").write_text("{}")
    with pytest.raises(FreespaceInputError, match="not a readable run file"):
        resolve_recipe("cgmnet", tmp_path, resume=True)
    assert resolve_recipe("rule", tmp_path, resume=True)["epochs"] == 12  # the rule has nothing to resume
    assert AUTO == "auto"
