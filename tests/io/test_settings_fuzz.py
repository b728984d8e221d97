"""Every reader of settings (JSON and TOML configs, grid specs, intrinsics, data set cards) fed damaged versions of
valid files: it gives a value or raises a FreespaceError whose message is one line naming the file, and nothing
else (no RecursionError, OverflowError, TypeError, allocator error).

The damage and the two profiles (fast in every run; long with ``-m fuzz`` or ``FREESPACE_FUZZ=long``):
``tests/_fuzzing.py``.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import strategies as st

from _fuzzing import JSON_VALUES, damaged_bytes, damaged_text, fuzz, refused_or_read
from freespace.core.errors import FreespaceError
from freespace.grid import GridSpec
from freespace.io import read_intrinsics_json
from freespace.io.barn import load_barn_dataset
from freespace.io.configfile import read_config_file
from freespace.io.jsonfile import read_json, read_settings_as
from freespace.synth.barn_dataset import generate_barn_dataset
from freespace.train.collision import read_collision_config
from freespace.train.depth import DepthTrainConfig
from freespace.train.segmentation import SegTrainConfig

ROOT = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------------------------------- readers


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("settings-fuzz")


GRID_SEED = GridSpec(cell_depth="nearest").to_dict()
INTRINSICS_SEED = {"intrinsics": {"fx": 525.0, "fy": 525, "cx": 319.5, "cy": 239.5, "width": 640}, "depth_scale": 1e-3}
TOML_SEEDS = {
    name: (ROOT / "configs" / name).read_text() for name in ("drive/light_320.toml", "depth/ground_prior.toml")
}
DRIVE_SEED = SegTrainConfig.from_dict(
    read_config_file(ROOT / "configs/drive/light_320.toml", "training config")
).to_dict()
DEPTH_SEED = DepthTrainConfig.from_dict(
    read_config_file(ROOT / "configs/depth/ground_prior.toml", "training config")
).to_dict()
COLLISION_SEED = {"epochs": 2, "batch_size": 8, "lr": 1e-3, "depth_reference": "fence_plane", "depth_clip": [-0.3, 0.1]}
TRAINING_CONFIGS: dict[str, tuple[dict, Callable[[dict, Path], object]]] = {
    "drive": (DRIVE_SEED, SegTrainConfig.from_dict),
    "depth": (DEPTH_SEED, DepthTrainConfig.from_dict),
    "collision": (COLLISION_SEED, read_collision_config),
}


@fuzz("folder", data=st.data())
def _any_json_file(folder: Path, data: st.DataObject) -> None:
    path = folder / "any.json"
    path.write_text(damaged_text(data, data.draw(JSON_VALUES, label="seed")))
    refused_or_read(lambda: read_json(path), path)
    refused_or_read(lambda: read_settings_as(path, lambda d: d), path)


test_any_json_file, test_any_json_file_long = _any_json_file


@fuzz("folder", data=st.data())
def _grid_spec(folder: Path, data: st.DataObject) -> None:
    path = folder / "grid.json"
    path.write_text(damaged_text(data, GRID_SEED))
    refused_or_read(lambda: read_settings_as(path, GridSpec.from_dict, "grid spec"), path)


test_grid_spec, test_grid_spec_long = _grid_spec


@fuzz("folder", data=st.data(), raw=st.booleans())
def _intrinsics(folder: Path, data: st.DataObject, raw: bool) -> None:
    path = folder / "intrinsics.json"
    text = json.dumps(INTRINSICS_SEED).encode()
    path.write_bytes(damaged_bytes(data, text) if raw else damaged_text(data, INTRINSICS_SEED).encode())
    refused_or_read(lambda: read_intrinsics_json(path), path)


test_intrinsics, test_intrinsics_long = _intrinsics


@fuzz("folder", data=st.data(), which=st.sampled_from(sorted(TRAINING_CONFIGS)))
def _training_config_json(folder: Path, data: st.DataObject, which: str) -> None:
    seed, build = TRAINING_CONFIGS[which]
    path = folder / f"{which}.json"
    path.write_text(damaged_text(data, seed))
    refused_or_read(lambda: build(read_config_file(path, "training config"), path), path)


test_training_config_json, test_training_config_json_long = _training_config_json


@fuzz("folder", data=st.data(), which=st.sampled_from(sorted(TOML_SEEDS)), depth=st.sampled_from([0, 40, 5000]))
def _training_config_toml(folder: Path, data: st.DataObject, which: str, depth: int) -> None:
    text = damaged_bytes(data, TOML_SEEDS[which].encode())
    if depth:
        text += b"\ndeep = " + b"[" * depth + b"]" * depth + b"\n"
    path = folder / "config.toml"
    path.write_bytes(text)
    build = DepthTrainConfig.from_dict if which.startswith("depth") else SegTrainConfig.from_dict
    refused_or_read(lambda: build(read_config_file(path, "training config"), path), path)


test_training_config_toml, test_training_config_toml_long = _training_config_toml


@pytest.fixture(scope="module")
def barn(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_barn_dataset(tmp_path_factory.mktemp("barn") / "set", 1, 1, test_fraction=0.5, progress=False)


@fuzz("barn", "folder", data=st.data())
def _barn_card(barn: Path, folder: Path, data: st.DataObject) -> None:
    copy = folder / "barn"
    if not copy.exists():
        shutil.copytree(barn, copy)
    card = copy / "card.json"
    card.write_text(damaged_text(data, json.loads((barn / "card.json").read_text())))
    refused_or_read(lambda: load_barn_dataset(copy), card)


test_barn_card, test_barn_card_long = _barn_card


# --------------------------------------------------------------------------------------------------- by hand


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('{"x_min": NaN}', "x_min must be a finite number, got NaN"),
        ('{"x_max": Infinity}', "x_max must be a finite number, got Infinity"),
        ('{"x_min": -Infinity}', "got -Infinity"),
        ('{"x_min": 1e400}', "got Infinity"),
        ('{"resolution": ' + str(10**400) + "}", "resolution must be a number within 64 bits"),
        ('{"resolution": 1e-4}', "at most 67,108,864 are allowed (MAX_CELLS)"),
        ('{"x_min": -1e308, "x_max": 1e308}', "cells along x"),
        ('{"x_min": ' + "[" * 5000 + "]" * 5000 + "}", "nested deeper than 32 levels (MAX_NESTING)"),
        ('{"x_min": ' + "[" * 40 + "]" * 40 + "}", "nested more than 32 deep (MAX_NESTING)"),
        ('{"x_min": "1"}', "GridSpec.x_min must be a finite number, got '1'"),
    ],
)
def test_grid_spec_refusals_name_the_file_and_the_field(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "grid.json"
    path.write_text(text)
    with pytest.raises(FreespaceError) as info:
        read_settings_as(path, GridSpec.from_dict, "grid spec")
    assert str(info.value).startswith(f"{path}: ") and fragment in str(info.value), str(info.value)


@pytest.mark.parametrize(
    ("table", "fragment"),
    [
        (
            "crop_size = [100000, 100000]",
            "SegTrainConfig.crop_size[0] must be an integer in [1, 8192] (MAX_IMAGE_SIDE)",
        ),
        ("crop_size = [8192, 8192]", "more than MAX_BATCH_PIXELS"),
        ("batch_size = 100000", "SegTrainConfig.batch_size must be an integer in [1, 4096] (MAX_BATCH)"),
        ("iterations = 1000000000000", "SegTrainConfig.iterations must be an integer in [1, 100000000] (MAX_STEPS)"),
        ("workers = 100000", "SegTrainConfig.workers must be an integer in [0, 1024] (MAX_WORKERS)"),
        ("lr = nan", "lr must be a finite number, got NaN"),
        ("lr = inf", "lr must be a finite number, got Infinity"),
        ("seed = 1" + "0" * 30, "seed must be a number within 64 bits"),
        ("x = " + "[" * 5000 + "]" * 5000, "nested deeper than 32 levels (MAX_NESTING)"),
        ("[model]\naspp_channels = 1000000", "DeepLabV3PlusConfig.aspp_channels must be an integer in [1, 8192]"),
        ("[model]\naspp_channels = 1e6", "DeepLabV3PlusConfig.aspp_channels must be an integer"),
        ("[model]\nwidth = 1e6", "DeepLabV3PlusConfig.width must be at most 8.0 (MAX_WIDTH)"),
        ("[model]\naspp_rates = [6, 12, 100000]", "aspp_rates[2] must be an integer in [1, 1024] (MAX_ASPP_RATE)"),
    ],
)
def test_training_config_limits(tmp_path: Path, table: str, fragment: str) -> None:
    path = tmp_path / "train.toml"
    path.write_text(table + "\n")
    with pytest.raises(FreespaceError) as info:
        SegTrainConfig.from_dict(read_config_file(path, "training config"), path)
    assert str(info.value).startswith(f"{path}: ") and fragment in str(info.value), str(info.value)


def test_read_json_refuses_the_nan_literal_and_deep_nesting(tmp_path: Path) -> None:
    path = tmp_path / "labels.json"
    path.write_text('[{"name": "a", "x": NaN}]')
    with pytest.raises(FreespaceError, match=r"labels\.json: not valid JSON: NaN is not JSON"):
        read_json(path)
    path.write_text("[" * 5000 + "]" * 5000)
    with pytest.raises(FreespaceError, match=r"labels\.json: not valid JSON: nested deeper"):
        read_json(path)
    path.write_text('[{"name": "a", "x": 1.5}]')
    assert read_json(path) == [{"name": "a", "x": 1.5}]
