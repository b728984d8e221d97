"""`freespace drive train` on a config's [[sources]] (a BDD100K-layout set and a CamVid-layout one, written here),
--drop-source, and `freespace bench segment`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_drive_cli import TINY_TOML, H, W

from _helpers import write_bdd
from freespace.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def write_camvid(root: Path, n: int = 3) -> Path:
    for split in ("train", "val"):
        (root / split).mkdir(parents=True, exist_ok=True)
        (root / f"{split}annot").mkdir(parents=True, exist_ok=True)
        for i in range(n):
            ids = np.zeros((H, W), np.uint8)
            ids[H // 2 :] = 3  # road
            Image.fromarray(np.stack([ids * 40, 180 - ids * 30, ids + 90], -1).astype(np.uint8)).save(
                root / split / f"0001TP_{i:06d}.png"
            )
            Image.fromarray(ids).save(root / f"{split}annot" / f"0001TP_{i:06d}.png")
    return root


@pytest.fixture(scope="module")
def sources_config(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("data")
    bdd, camvid = write_bdd(root / "bdd", n_train=4, horizon_jitter=0), write_camvid(root / "camvid")
    text = TINY_TOML.replace("[model]", "road_weight = 1.0\n[model]") + "road_head = true\nroad_factored = true\n"
    text += (
        f'\n[[sources]]\nname = "sim"\npath = "{bdd}"\nformat = "bdd100k"\nweight = 2.0\nval_split = "val"\n'
        f'\n[[sources]]\nname = "camvid"\npath = "{camvid}"\nformat = "camvid"\nweight = 1.0\n'
    )
    path = root / "mixed.toml"
    path.write_text(text)
    return path


def test_train_on_the_configs_sources(sources_config, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["drive", "train", "--config", str(sources_config), "--out", str(out)]) == 0
    card = json.loads((out / "model.json").read_text())
    meta = card["metadata"]
    assert [s["name"] for s in meta["data"]["sources"]] == ["sim", "camvid"]
    assert [s["frames"] for s in meta["sources"]] == [4, 3] and meta["data"]["val_frames"] == 2
    assert card["config"]["road_factored"] is True
    # the trained run scores a CamVid-layout folder through `drive eval` (road surface as drivable)
    camvid = Path(meta["data"]["sources"][1]["path"])
    capsys.readouterr()
    assert main(["drive", "eval", "--checkpoint", str(out), "--data", str(camvid), "--format", "camvid", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["binary_pixels"] == 3 * H * W and result["binary_drivable_iou"] is not None


def test_drop_source_and_its_mistakes(sources_config, tmp_path, capsys):
    out = tmp_path / "held_out"
    args = ["drive", "train", "--config", str(sources_config), "--out", str(out)]
    assert main([*args, "--drop-source", "camvid"]) == 0
    meta = json.loads((out / "model.json").read_text())["metadata"]
    assert [s["name"] for s in meta["data"]["sources"]] == ["sim"]
    capsys.readouterr()
    assert main([*args[:-1], str(tmp_path / "x"), "--drop-source", "kitti"]) == 2
    assert "the config's sources are ['sim', 'camvid']" in capsys.readouterr().err
    assert main([*args[:-1], str(tmp_path / "y"), "--drop-source", "sim", "camvid"]) == 2
    assert "no source" in capsys.readouterr().err
    assert main([*args[:-1], str(tmp_path / "z"), "--data", str(tmp_path)]) == 2
    assert "leave out --data" in capsys.readouterr().err


def test_bench_segment_prints_both_runtimes(sources_config, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["drive", "train", "--config", str(sources_config), "--out", str(out), "--iterations", "1"]) == 0
    capsys.readouterr()
    args = ["bench", "segment", "--checkpoint", str(out), "--size", "36", "64", "--frames", "2", "--threads", "1"]
    assert main([*args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frame_size"] == [36, 64] and result["input_size"] == [H, W]
    assert set(result["variants"]) == {"torch", "onnxruntime"}
    assert all(v["fps"] > 0 for v in result["variants"].values())
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "frames/s" in text and "x torch" in text and "64 x 36 frames" in text
