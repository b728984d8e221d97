"""What a checkpoint is checked for before it is believed: the card's schema, the model's size (on the meta device),
the weights' header against the config, the card's digest in the weights (version 2), version 1 still read."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import time
from pathlib import Path

import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec
from freespace.models import MODELS, create_model, load_checkpoint, save_checkpoint
from freespace.models import checkpoint as ckpt
from freespace.models._checks import MAX_PARAMETERS
from freespace.models.registry import build_config, state_shapes
from freespace.models.rule import FenceRule

ROOT = Path(__file__).resolve().parents[2]
SMALL = GridSpec(x_min=-0.1, x_max=0.1, y_min=-0.08, y_max=0.08)


@pytest.fixture
def run(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "run", create_model("cgmnet", grid=SMALL, hidden=8), metadata={"metrics": {"a": 0.5}})
    return tmp_path / "run"


def _edit(card: Path, **changes: object) -> None:
    doc = json.loads(card.read_text())
    doc.update(changes)
    card.write_text(json.dumps(doc))


def _frame(weights: Path, header: dict) -> None:
    """Rewrite ``weights`` with ``header`` in place of its own (the tensor bytes kept)."""
    data = weights.read_bytes()
    n = int.from_bytes(data[:8], "little")
    text = json.dumps(header).encode()
    weights.write_bytes(len(text).to_bytes(8, "little") + text + data[8 + n :])


def test_every_registered_model_is_sized_without_memory():
    small = {
        "cgmnet": {"grid": SMALL, "hidden": 8},
        "voxnet": {"grid_size": 12, "hidden": 4},
        "deeplabv3plus": {"aspp_channels": 16, "decoder_channels": 16, "low_level_channels": 8, "width": 0.25},
        "depthnet": {"width": 0.25, "decoder_channels": (8, 8, 8)},
    }
    assert set(small) == set(MODELS)
    for name, overrides in small.items():
        real = create_model(name, **overrides).state_dict()
        shapes = state_shapes(name, build_config(name, **overrides))
        assert shapes == {k: (tuple(v.shape), v.dtype) for k, v in real.items()}, name


def test_a_model_over_the_parameter_limit_is_refused_before_it_is_built():
    t0 = time.perf_counter()
    with pytest.raises(FreespaceInputError, match=r"DeepLabV3PlusConfig: [\d,]+ parameters, more than MAX_PARAMETERS"):
        create_model("deeplabv3plus", aspp_channels=8192, decoder_channels=8192, separable=False)
    assert time.perf_counter() - t0 < 20  # sized on the meta device: no 4 GB of weights initialised
    with pytest.raises(
        FreespaceInputError, match=r"conv1_channels 20, conv2_channels 40, hidden 1024 on a 1000 x 1500"
    ):
        create_model("cgmnet", grid=GridSpec(resolution=0.001))
    with pytest.raises(FreespaceInputError, match=r"activations per frame .* MAX_ACTIVATIONS"):
        create_model("cgmnet", grid=GridSpec(x_min=-20, x_max=20, y_min=-10, y_max=10), conv1_channels=4096, hidden=1)
    assert MAX_PARAMETERS == 2**28


def test_the_card_schema(run: Path):
    card = run / "model.json"
    good = card.read_text()
    for changes, match in [
        ({"extra": 1}, r"unknown key\(s\) \['extra'\]"),
        ({"metadata": [1]}, "'metadata' must be a JSON object, got list"),
        ({"classes": "ab"}, "'classes' must be a JSON array"),
        ({"version": True}, "unsupported freespace-checkpoint version True"),
        ({"sha256": "ABC"}, "'sha256' must be 64 lower-case hex digits"),
        (
            {"config": {"hidden": 8, "grid": {**SMALL.to_dict(), "resolution": 1e-5}}},
            "config: GridSpec has 320,000,000",
        ),
        (
            {"metadata": {"input_size": [100_000, 100_000]}},
            r"metadata\.input_size\[0\] must be an integer in \[1, 8192\]",
        ),
    ]:
        card.write_text(good)
        _edit(card, **changes)
        with pytest.raises(FreespaceInputError, match=match) as info:
            load_checkpoint(run)
        assert str(info.value).startswith(f"{card}: "), info.value
    card.write_text(good.replace('"version": 2', '"version": 2, "architecture": "cgmnet"', 1))  # a repeated key
    load_checkpoint(run)  # JSON keeps the last of a repeated key, as Python reads it


def test_an_edited_card_or_header_is_found(run: Path):
    card, weights = run / "model.json", run / "model.safetensors"
    good = card.read_text()
    _edit(card, metadata={"metrics": {"a": 0.99}})  # the metrics, not the config
    with pytest.raises(FreespaceInputError, match=r"model\.json: the content differs from the one model\.safetensors"):
        load_checkpoint(run)
    card.write_text(good)
    header_bytes = weights.read_bytes()
    n = int.from_bytes(header_bytes[:8], "little")
    header = json.loads(header_bytes[8 : 8 + n])
    for damage, match in [
        (lambda h: h.pop("__metadata__"), "the weights carry no card_sha256"),
        (lambda h: h["fc2.bias"].update(dtype="F64"), r"'fc2\.bias' of shape \[2\] F64 needs 16 bytes"),
        (lambda h: h["fc2.bias"].update(data_offsets=[0, 8]), "data starts at byte"),
        (lambda h: h.update(extra={"dtype": "F32", "shape": [0], "data_offsets": [0, 0]}), "unexpected \\['extra'\\]"),
        (lambda h: h["fc2.bias"].update(dtype="Q4"), "has dtype 'Q4'"),
    ]:
        h = json.loads(json.dumps(header))
        damage(h)
        _frame(weights, h)
        _edit(card, sha256=hashlib.sha256(weights.read_bytes()).hexdigest())
        with pytest.raises(FreespaceInputError, match=match):
            load_checkpoint(run)
        card.write_text(good)
        weights.write_bytes(header_bytes)
    load_checkpoint(run)


def test_a_header_is_bounded_before_it_is_read(run: Path):
    weights = run / "model.safetensors"
    size = weights.stat().st_size
    for length in (ckpt.MAX_HEADER_BYTES + 1, size, 2**64 - 1):
        weights.write_bytes(length.to_bytes(8, "little") + b"{}")
        with pytest.raises(FreespaceInputError, match=r"model\.safetensors: not a readable safetensors file: header"):
            ckpt.read_weights_header(weights)
    weights.write_bytes(b"\1\0")
    with pytest.raises(FreespaceInputError, match="header length -1"):
        ckpt.read_weights_header(weights)


def test_version_1_checkpoints_are_read(run: Path, tmp_path: Path):
    """The shipped checkpoints are the current version; a version 1 card (as written before the card digest) is
    still read, with every check but the card digest."""
    for shipped in ("collision_default", "drive_default"):
        card = json.loads((ROOT / "src/freespace/pretrained" / shipped / "model.json").read_text())
        assert card["version"] == ckpt.VERSION
    old = tmp_path / "old"
    shutil.copytree(run, old)
    _edit(old / "model.json", version=1, metadata={"metrics": {"a": 0.99}})
    _, info = load_checkpoint(old)
    assert info["version"] == 1 and info["metadata"]["metrics"]["a"] == 0.99
    _edit(old / "model.json", config={"grid": SMALL.to_dict(), "hidden": 16})
    with pytest.raises(FreespaceInputError, match=r"'fc1\.weight' has shape \(8, 240\), the config needs \(16, 240\)"):
        load_checkpoint(old)


def test_the_rule_checks_its_parameters():
    for kwargs, match in [
        ({"margin": math.nan}, r"FenceRule\.margin must be a number in \[0\.0, 2\.0\), got nan"),
        ({"margin": 0.5, "max_front": 0.2}, r"FenceRule\.margin must be a number in \[0\.0, 0\.2\)"),
        ({"max_front": math.inf}, r"FenceRule\.max_front must be a number in \(0\.0, 100\.0\]"),
        ({"min_cells": 0}, r"FenceRule\.min_cells must be an integer in \[1, 15001\]"),
        ({"min_cells": 10**400}, "an integer of 400\\+ digits"),
        ({"spec": "grid"}, "FenceRule.spec must be a GridSpec"),
    ]:
        with pytest.raises(FreespaceInputError, match=match):
            FenceRule(**kwargs)
    assert FenceRule(spec=SMALL.to_dict()).spec == SMALL


def test_a_rule_file_is_checked(tmp_path: Path):
    path = FenceRule(spec=SMALL, margin=0.03, min_cells=4, max_front=0.5).save(tmp_path / "rule.json")
    good = path.read_text()
    assert FenceRule.load(path) == FenceRule(spec=SMALL, margin=0.03, min_cells=4, max_front=0.5)
    for old, new, match in [
        ('"margin": 0.03', '"margin": NaN', "config.margin must be a finite number, got NaN"),
        ('"min_cells": 4', '"min_cells": 4.5', "FenceRule.min_cells must be an integer"),
        ('"min_cells": 4', '"min_cells": 4, "x": 1', "a rule's are spec, margin, min_cells"),
        ('"version": 1', '"version": 7', "unsupported rule version 7"),
        ('"format": "freespace-rule"', '"format": "other"', "not a freespace rule file"),
        ('"resolution": 0.01', '"resolution": 1e-5', "GridSpec has"),
    ]:
        path.write_text(good.replace(old, new, 1))
        with pytest.raises(FreespaceInputError, match=match) as info:
            FenceRule.load(path)
        assert str(info.value).startswith(f"{path}: "), info.value
