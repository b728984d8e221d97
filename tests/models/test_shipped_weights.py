"""The checkpoints shipped in weights/ load, are listed in weights/README.md, and still estimate depth or segment."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from freespace.cli import main
from freespace.models.checkpoint import load_checkpoint

pytestmark = pytest.mark.usefixtures("one_torch_thread")

WEIGHTS = Path(__file__).resolve().parents[2] / "weights"
FOLDERS = sorted(p.parent for p in WEIGHTS.rglob("model.json"))


def test_every_shipped_checkpoint_is_documented_and_loads():
    assert FOLDERS, "weights/ holds no checkpoint"
    readme = (WEIGHTS / "README.md").read_text(encoding="utf-8")
    for folder in FOLDERS:
        rel = folder.relative_to(WEIGHTS).as_posix()
        assert f"`{rel}`" in readme, f"weights/README.md does not list {rel}"
        model, info = load_checkpoint(folder)  # checks the weights' SHA-256 against model.json
        assert info["metadata"]["metrics"], f"{rel}: no metrics recorded"
        assert sum(p.numel() for p in model.parameters()) > 0
        assert not (folder / "optimizer.safetensors").exists()  # weights only: a fine-tune starts a new optimiser


@pytest.fixture(scope="module")
def roads(tmp_path_factory):
    from freespace.synth.road_dataset import generate_road_dataset
    from freespace.synth.road_scene import RoadConfig

    config = RoadConfig(width=320, height=180)
    return generate_road_dataset(
        tmp_path_factory.mktemp("roads"), 3, 99, val_fraction=0.0, config=config, progress=False
    )


def _scored(task: str, folder: Path, roads: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    """``freespace TASK eval`` of a shipped checkpoint on the fresh frames, as the JSON it prints."""
    capsys.readouterr()
    args = [task, "eval", "--checkpoint", str(folder), "--data", str(roads), "--split", "train", "--json"]
    assert main(args) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("folder", [f for f in FOLDERS if f.parent.name == "depth"], ids=lambda f: f.name)
def test_shipped_depth_networks_estimate_depth(folder, roads, capsys):
    """On fresh simulated frames: far better than a constant guess (an untrained or broken network scores ~1)."""
    result = _scored("depth", folder, roads, capsys)
    assert result["metric"]["abs_rel"] < 0.35
    assert result["metric"]["a1"] > 0.6


@pytest.mark.parametrize("folder", [f for f in FOLDERS if f.parent.name == "drive"], ids=lambda f: f.name)
def test_shipped_segmenters_segment(folder, roads, capsys):
    """On fresh simulated frames: far above chance (an untrained network scores under 0.3 mIoU)."""
    result = _scored("drive", folder, roads, capsys)
    assert result["frames"] == 3
    assert result["miou"] > 0.6
    assert result["binary_drivable_iou"] > 0.7
