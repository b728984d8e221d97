"""The checkpoints shipped in weights/ load, are listed in weights/README.md, and still estimate depth or segment."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from freespace.cli import main
from freespace.models.checkpoint import load_checkpoint

pytestmark = pytest.mark.usefixtures("one_torch_thread")

WEIGHTS = Path(__file__).resolve().parents[2] / "weights"
# <task>/<name>/model.json; a pattern of fixed depth follows links (weights/drive/default is one, into the package)
FOLDERS = sorted(p.parent for p in WEIGHTS.glob("*/*/model.json"))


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


def test_the_default_segmenter_is_the_packaged_one_and_is_linked_from_weights():
    from freespace.models.variants import DEFAULT_SEGMENTER, pretrained_path, pretrained_weights

    path = pretrained_path(DEFAULT_SEGMENTER)
    assert path.parent.name == "pretrained" and path.parent.parent.name == "freespace"  # inside the package
    linked = WEIGHTS / "drive" / "default"  # the source tree's link; the installed package holds the same files
    for name in ("model.json", "model.safetensors"):
        assert (linked / name).read_bytes() == (path / name).read_bytes()
    assert pretrained_weights() == {
        "deeplabv3plus_efficientnet_lite0_road.real_roads": pretrained_weights()["drive/default"],
        "drive/default": pretrained_weights()["drive/default"],
        "cgmnet_pool.barn_families": pretrained_weights()["collision/default"],
        "collision/default": pretrained_weights()["collision/default"],
    }
    assert pretrained_path("deeplabv3plus_efficientnet_lite0_road.real_roads") == path
    from freespace.core.errors import FreespaceInputError

    with pytest.raises(FreespaceInputError, match="no shipped model"):
        pretrained_path("drive/none")


def test_segment_and_measure_use_the_default_model_without_a_checkpoint(tmp_path, capsys):
    import numpy as np
    from PIL import Image

    rng = np.random.default_rng(0)
    image = tmp_path / "frame.png"
    Image.fromarray(rng.integers(0, 256, (90, 160, 3), dtype=np.uint8)).save(image)
    assert main(["drive", "segment", str(image), "--out", str(tmp_path / "seg")]) == 0
    captured = capsys.readouterr()
    assert "the shipped model drive/default" in captured.err
    assert (tmp_path / "seg" / "frame.png").is_file() and (tmp_path / "seg" / "frame_overlay.png").is_file()
    from freespace.geometry import RoadCamera

    calib = RoadCamera.bdd_default(160, 90).to_json(tmp_path / "calib.json")
    assert main(["drive", "measure", str(image), "--calib", str(calib), "--json"]) == 0
    captured = capsys.readouterr()
    assert "the shipped model drive/default" in captured.err
    (record,) = json.loads(captured.out)
    assert len(record["boundary"]) == 160


@pytest.mark.shared
@pytest.mark.parametrize(("folder", "fmt", "floor"), [("camvid", "camvid", 0.85), ("idd-lite", "idd", 0.80)])
def test_default_segmenter_on_real_held_out_frames(shared_data, folder, fmt, floor):
    """The shipped model on real frames it never trained on (the val splits): road surface against the rest.
    Its figures on the whole splits are 94.0 and 90.0 %; the floors guard against a broken model or loader."""
    from freespace.drive import load_road_dataset
    from freespace.eval.segmentation import evaluate_segmentation
    from freespace.models.variants import pretrained_path
    from freespace.predict.segmentation import load_segmenter

    segmenter = load_segmenter(pretrained_path())
    data = load_road_dataset(shared_data / folder, fmt, "val", segmenter.scheme)
    result = evaluate_segmentation(segmenter, data, limit=24)
    assert result.binary_drivable_iou > floor


def test_the_default_collision_model_is_packaged_small_and_used_without_a_checkpoint(tmp_path, capsys):
    import numpy as np

    from freespace.io import write_ply
    from freespace.models.variants import DEFAULT_COLLISION_MODEL, pretrained_path
    from freespace.predict.collision import load_collision_model
    from freespace.synth.barn import barn_frame

    path = pretrained_path(DEFAULT_COLLISION_MODEL)
    assert path.parent.name == "pretrained" and path == pretrained_path("cgmnet_pool.barn_families")
    linked = WEIGHTS / "collision" / "default"
    assert (linked / "model.safetensors").read_bytes() == (path / "model.safetensors").read_bytes()
    assert (path / "model.safetensors").stat().st_size < 8_000_000  # a few MB, not the paper's 135 MB
    model = load_collision_model(path)
    assert model.kind == "cgmnet" and model.net.config.hidden == 32 and model.uses_pose
    assert model.net.config.head == "pool"
    frame = barn_frame(5, collision=True)
    from freespace.grid.reference import reference_depth_points

    pts = reference_depth_points(frame.depth, frame.camera.intrinsics, frame.camera.depth_scale)
    write_ply(tmp_path / "frame.ply", pts.astype(np.float32))
    capsys.readouterr()
    assert main(["collision", "predict", str(tmp_path / "frame.ply"), "--json"]) == 0
    captured = capsys.readouterr()
    assert "the shipped model collision/default" in captured.err
    (row,) = json.loads(captured.out)
    assert row["label"] in ("collision", "no_collision") and 0 <= row["probability"] <= 1
