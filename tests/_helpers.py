"""Data writers and small readers the test modules share (import as ``from _helpers import ...``: the test tree's
root is on ``sys.path`` through its conftest)."""

from __future__ import annotations

import argparse
import json
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from PIL import Image

if TYPE_CHECKING:
    import torch

#: Frame size (H, W) of :func:`write_bdd`'s data sets.
BDD_SIZE = (32, 48)
#: The tiny DeepLabV3+ of the segmentation tests, as a training config's ``[model]`` table.
TINY_DEEPLAB_TOML = """\
[model]
width = 0.25
aspp_channels = 8
low_level_channels = 8
decoder_channels = 8
aspp_rates = [1, 2, 3]
"""


def write_bdd(root: Path, n_train: int = 6, n_val: int = 2, seed: int = 0, *, horizon_jitter: int = 3) -> Path:
    """A BDD100K 2018 layout of 32 x 48 frames: a road below a horizon (the middle row, moved by up to
    ``horizon_jitter`` rows at random; 0: no draw), ego lane in the middle, other lane left; the first val frame
    is tagged night."""
    h, w = BDD_SIZE
    rng = np.random.default_rng(seed)
    for split, n in (("train", n_train), ("val", n_val)):
        (root / "images" / "100k" / split).mkdir(parents=True, exist_ok=True)
        (root / "drivable_maps" / "labels" / split).mkdir(parents=True, exist_ok=True)
        frames = []
        for i in range(n):
            name = f"{split}{i}"
            ids = np.zeros((h, w), np.uint8)
            horizon = h // 2 + (int(rng.integers(-horizon_jitter, horizon_jitter + 1)) if horizon_jitter else 0)
            ids[horizon:, w // 3 : 2 * w // 3] = 1
            ids[horizon:, : w // 3] = 2
            image = np.stack([ids * 80, 255 - ids * 60, np.full_like(ids, 100)], -1).astype(np.int16)
            image = np.clip(image + rng.integers(-20, 21, image.shape), 0, 255).astype(np.uint8)
            Image.fromarray(image).save(root / "images" / "100k" / split / f"{name}.jpg", quality=95)
            Image.fromarray(ids).save(root / "drivable_maps" / "labels" / split / f"{name}_drivable_id.png")
            night = split == "val" and i == 0
            frames.append({"name": f"{name}.jpg", "attributes": {"timeofday": "night" if night else "daytime"}})
        (root / "labels").mkdir(exist_ok=True)
        (root / "labels" / f"bdd100k_labels_images_{split}.json").write_text(json.dumps(frames))
    return root


def error_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    """The ``freespace: error:`` lines a command wrote to stderr since the last read."""
    return [line for line in capsys.readouterr().err.splitlines() if line.startswith("freespace: error:")]


def write_config(tmp_path_factory: pytest.TempPathFactory, text: str, name: str = "tiny.toml") -> Path:
    """A settings file of ``text`` in a fresh folder."""
    path = tmp_path_factory.mktemp("cfg") / name
    path.write_text(text)
    return path


def train_run(tmp_path_factory: pytest.TempPathFactory, command: str, config: Path, data: Path) -> Path:
    """The run folder of ``freespace <command> train --config config --data data``, which must succeed."""
    from freespace.cli import main

    out = tmp_path_factory.mktemp("runs") / command
    assert main([command, "train", "--config", str(config), "--data", str(data), "--out", str(out)]) == 0
    return out


def checkpoint_info(run: Path) -> dict:
    """The parsed ``model.json`` of run folder ``run``, once its four checkpoint files are there."""
    for name in ("model.safetensors", "model.json", "optimizer.safetensors", "optimizer.json"):
        assert (run / name).is_file(), name
    return json.loads((run / "model.json").read_text())


def every_command_runs(monkeypatch: pytest.MonkeyPatch, run: Callable[[argparse.Namespace], object]) -> None:
    """Make ``run`` the run of every ``freespace`` command (through ``freespace.cli.build_parser``), for tests of
    what ``main`` does before and around a command."""
    import freespace.cli
    from freespace.cli.reference import walk_parsers

    build = freespace.cli.build_parser

    def parser() -> argparse.ArgumentParser:
        p = build()
        for sub, _ in walk_parsers(p):
            if "run" in sub._defaults:
                sub.set_defaults(run=run)
        return p

    monkeypatch.setattr(freespace.cli, "build_parser", parser)


def export_onnx(module: torch.nn.Module, path: Path, size: tuple[int, int]) -> Path:
    """``module`` in eval mode exported to ONNX at ``path`` (opset 17, the TorchScript exporter, its warnings
    silenced) for a (1, 3, H, W) input of ``size`` (H, W)."""
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module.eval(), (torch.zeros(1, 3, *size),), str(path), dynamo=False, opset_version=17)
    return path


def fixed_logits_model(logits: torch.Tensor) -> torch.nn.Module:
    """A segmentation network that ignores its image: its output is ``logits`` (C, H, W) as (1, C, H, W) for a
    (1, 3, H, W) input (which stays in the graph, times 0, so that an ONNX export keeps its input)."""
    from torch import nn

    class FixedLogits(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("logits", logits.unsqueeze(0).contiguous())

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.logits + 0.0 * x[:, :1]

    return FixedLogits()
