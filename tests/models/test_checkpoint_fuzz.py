"""The checkpoint loaders fed damaged versions of valid checkpoints: a model (or rule, or tensors) or a FreespaceError
whose message is one line naming one of the files, and nothing else.

Damaged: the card (``model.json``, version 2 and version 1) node by node and byte by byte, the safetensors header
(its JSON, re-framed with the right length, or its bytes), a rule file, a tensor file's card. The damage and the
two profiles (fast in every run; long with ``-m fuzz`` or ``FREESPACE_FUZZ=long``): ``tests/_fuzzing.py``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
import torch
from hypothesis import strategies as st

from _fuzzing import damaged_bytes, damaged_text, fuzz, refused_or_read
from freespace.grid import GridSpec
from freespace.models import create_model, load_checkpoint, load_tensors, save_checkpoint, save_tensors
from freespace.models.checkpoint import load_task_checkpoint
from freespace.models.rule import FenceRule

SMALL_GRID = GridSpec(x_min=-0.1, x_max=0.1, y_min=-0.08, y_max=0.08, cell_depth="nearest")


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of valid files: ``v2/`` a small CGMNet checkpoint, ``v1/`` the same as version 1 (no card digest),
    ``voxnet/`` a small VoxNet, ``rule.json``, ``opt.safetensors`` + ``opt.json``."""
    root = tmp_path_factory.mktemp("checkpoint-seeds")
    torch.manual_seed(0)
    cgmnet = create_model("cgmnet", grid=SMALL_GRID, hidden=8, mean=(0.5, 0.1), depth_reference="frame_mean")
    save_checkpoint(root / "v2", cgmnet, metadata={"metrics": {"accuracy": 0.9, "loss": float("nan")}})
    shutil.copytree(root / "v2", root / "v1")
    card = json.loads((root / "v1" / "model.json").read_text())
    (root / "v1" / "model.json").write_text(json.dumps({**card, "version": 1}))
    save_checkpoint(root / "voxnet", create_model("voxnet", grid_size=12, hidden=4, conv_channels=2))
    FenceRule(spec=SMALL_GRID, margin=0.03, min_cells=4, max_front=0.5).save(root / "rule.json")
    save_tensors(root / "opt.safetensors", {"a": torch.arange(6.0), "b": torch.ones(2, 2)}, {"epoch": 3, "lr": 1e-3})
    return root


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("checkpoint-fuzz")


def _copy(seeds: Path, work: Path, name: str) -> Path:
    target = work / name
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(seeds / name, target)
    return target


def _header(weights: Path) -> tuple[dict, bytes]:
    data = weights.read_bytes()
    n = int.from_bytes(data[:8], "little")
    return json.loads(data[8 : 8 + n]), data[8 + n :]


@fuzz("seeds", "work", data=st.data(), which=st.sampled_from(["v2", "v1", "voxnet"]), raw=st.booleans())
def _model_card(seeds: Path, work: Path, data: st.DataObject, which: str, raw: bool) -> None:
    run = _copy(seeds, work, which)
    card = run / "model.json"
    text = card.read_text()
    card.write_bytes(damaged_bytes(data, text.encode()) if raw else damaged_text(data, json.loads(text)).encode())
    refused_or_read(lambda: load_checkpoint(run), card, run / "model.safetensors")
    refused_or_read(lambda: load_task_checkpoint(run, "collision"), card, run / "model.safetensors")


test_model_card, test_model_card_long = _model_card


@fuzz("seeds", "work", data=st.data(), which=st.sampled_from(["v2", "v1"]), raw=st.booleans())
def _weights_header(seeds: Path, work: Path, data: st.DataObject, which: str, raw: bool) -> None:
    run = _copy(seeds, work, which)
    weights = run / "model.safetensors"
    if raw:
        blob = weights.read_bytes()
        weights.write_bytes(damaged_bytes(data, blob[:400]) + blob[400:])
    else:
        header, body = _header(weights)
        text = damaged_text(data, header).encode()
        weights.write_bytes(len(text).to_bytes(8, "little") + text + body)
    # re-signed, so that the header is what is refused (or, for an intact header, loaded)
    card = json.loads((run / "model.json").read_text())
    card["sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    (run / "model.json").write_text(json.dumps(card))
    refused_or_read(lambda: load_checkpoint(run), run / "model.json", weights)


test_weights_header, test_weights_header_long = _weights_header


@fuzz("seeds", "work", data=st.data(), raw=st.booleans())
def _rule_file(seeds: Path, work: Path, data: st.DataObject, raw: bool) -> None:
    path = work / "rule.json"
    text = (seeds / "rule.json").read_text()
    path.write_bytes(damaged_bytes(data, text.encode()) if raw else damaged_text(data, json.loads(text)).encode())
    refused_or_read(lambda: FenceRule.load(path), path)


test_rule_file, test_rule_file_long = _rule_file


@fuzz("seeds", "work", data=st.data())
def _tensor_card(seeds: Path, work: Path, data: st.DataObject) -> None:
    for name in ("opt.safetensors", "opt.json"):
        shutil.copy(seeds / name, work / name)
    card = work / "opt.json"
    card.write_text(damaged_text(data, json.loads(card.read_text())))
    refused_or_read(lambda: load_tensors(work / "opt.safetensors"), card, work / "opt.safetensors")


test_tensor_card, test_tensor_card_long = _tensor_card


def test_the_seeds_load(seeds: Path) -> None:
    """The undamaged files load: the properties above start from checkpoints that work."""
    for which in ("v2", "v1", "voxnet"):
        load_checkpoint(seeds / which)
    assert FenceRule.load(seeds / "rule.json").margin == 0.03
    assert load_tensors(seeds / "opt.safetensors")[1] == {"epoch": 3, "lr": 1e-3}
