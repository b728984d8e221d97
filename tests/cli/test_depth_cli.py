"""`freespace depth train | eval | predict` on a tiny simulated road data set with depth maps."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from _helpers import checkpoint_info, error_lines, train_run
from freespace.cli import main
from freespace.drive.depth_maps import read_depth_png
from freespace.synth.road_dataset import DATASET_CONFIG, generate_road_dataset

TINY_TOML = """\
input_size = [48, 64]
batch_size = 2
iterations = 2
log_every = 1
[model]
width = 0.25
decoder_channels = [8, 8, 8]
"""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run(road_sim, config, tmp_path_factory) -> Path:
    return train_run(tmp_path_factory, "depth", config, road_sim)


def test_train_writes_the_checkpoint(run):
    meta = checkpoint_info(run)["metadata"]
    assert meta["input_size"] == [48, 64] and meta["iteration"] == 2
    assert meta["data"]["frames"] == 3 and meta["data"]["val_frames"] == 1
    assert meta["metrics"]["val"]["metric"]["abs_rel"] > 0


def test_train_resume_and_flags(road_sim, config, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["depth", "train", "--data", str(road_sim), "--out", str(out), "--no-val", "--threads", "1"]
    assert (
        main([*args, "--config", str(config), "--iterations", "1", "--seed", "3", "--height", "40", "--width", "56"])
        == 0
    )
    assert main([*args, "--config", str(config), "--iterations", "1"]) == 2
    assert "already holds a run" in error_lines(capsys)[0]
    assert main([*args, "--resume", "--iterations", "2"]) == 0  # the run's own config, extended
    meta = json.loads((out / "model.json").read_text())["metadata"]
    assert meta["iteration"] == 2 and meta["input_size"] == [40, 56] and meta["train_config"]["seed"] == 3
    assert "2/2 iterations" in capsys.readouterr().out


def test_train_on_two_folders_reads_every_frame(road_sim, config, tmp_path, capsys):
    other = generate_road_dataset(
        tmp_path / "sim2", n=3, seed=2, config=dataclasses.replace(DATASET_CONFIG, width=64, height=48), progress=False
    )
    out = tmp_path / "run"
    args = ["depth", "train", "--config", str(config), "--data", str(road_sim), str(other), "--out", str(out)]
    assert main(args) == 0
    data = json.loads((out / "model.json").read_text())["metadata"]["data"]
    assert data["root"] == [str(road_sim), str(other)]
    assert data["frames"] == 3 + 2 and data["val_frames"] == 1 + 1
    assert main([*args[:6], str(road_sim), "--out", str(tmp_path / "twice")]) == 2
    assert "names this folder twice" in error_lines(capsys)[0]
    assert not (tmp_path / "twice").exists()


def test_eval_json_prints_both_protocols(run, road_sim, capsys):
    assert main(["depth", "eval", "--checkpoint", str(run), "--data", str(road_sim), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"] == 1
    for key in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
        assert key in doc["metric"] and key in doc["median_scaled"]
    assert doc["metric"]["scale"] == 1.0


def test_eval_text_and_report(run, road_sim, tmp_path, capsys):
    report = tmp_path / "report"
    args = [
        "depth",
        "eval",
        "--checkpoint",
        str(run),
        "--data",
        str(road_sim),
        "--split",
        "train",
        "--report",
        str(report),
    ]
    assert main([*args, "--pictures", "2"]) == 0
    out = capsys.readouterr().out
    assert "abs_rel" in out and "median scaling" in out
    assert json.loads((report / "report.json").read_text())["frames"] == 3
    assert "AbsRel error" in (report / "report.md").read_text()
    pictures = sorted((report / "pictures").glob("*.png"))
    assert len(pictures) == 2
    height, width, channels = np.asarray(Image.open(pictures[0])).shape
    # four 64 x 48 panels side by side, with a strip of panel titles above and the colour bars below
    assert (width, channels) == (4 * 64, 3) and height > 48


def test_predict_writes_depth_png_and_colour(run, road_sim, tmp_path, capsys):
    images = sorted((road_sim / "images" / "100k" / "train").glob("*.jpg"))[:2]
    out = tmp_path / "pred"
    assert main(["depth", "predict", "--checkpoint", str(run), *map(str, images), "--out", str(out)]) == 0
    for image in images:
        raw = Image.open(out / f"{image.stem}_depth.png")
        assert raw.mode.startswith("I;16") and raw.size == (64, 48)
        depth = read_depth_png(out / f"{image.stem}_depth.png")
        assert depth.min() >= 0.5 - 1 / 256 and depth.max() <= 80.0 + 1 / 256
        colour = np.asarray(Image.open(out / f"{image.stem}_depth_color.png"))
        assert colour.shape[0] > 48 and colour.shape[1:] == (64, 3)  # the depth colours over their colour bar
    assert capsys.readouterr().out.count("_depth.png") == 2


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["depth", "train", "--data", "{tmp}/nope", "--out", "{tmp}/r"], "depth data set folder not found"),
        (["depth", "train", "--data", "{sim}", "--out", "{tmp}/r", "--height", "40"], "--height and --width"),
        (["depth", "train", "--data", "{sim}", "--out", "{tmp}/r", "--iterations", "0"], "--iterations must be"),
        (["depth", "train", "--data", "{sim}", "--out", "{tmp}/r", "--resume"], "nothing to resume"),
        (["depth", "train", "--data", "{sim}", "--out", "{tmp}/r", "--init", "{tmp}/no"], "--init checkpoint not"),
        (["depth", "eval", "--checkpoint", "{tmp}/none", "--data", "{sim}"], "checkpoint not found"),
        (["depth", "eval", "--checkpoint", "{run}", "--data", "{sim}", "--split", "test"], "no folder of depth maps"),
        (["depth", "predict", "--checkpoint", "{run}", "{tmp}/missing.jpg", "--out", "{tmp}/p"], "missing.jpg"),
    ],
)
def test_user_mistakes_exit_2_with_one_line(argv, needle, run, road_sim, tmp_path, capsys):
    args = [a.format(tmp=tmp_path, sim=road_sim, run=run) for a in argv]
    assert main(args) == 2
    lines = error_lines(capsys)
    assert len(lines) == 1 and needle in lines[0]


def test_eval_refuses_a_depth_png_that_is_not_16_bit(run, road_sim, tmp_path, capsys):
    bad = tmp_path / "bad"
    for folder in ("images/100k/val", "depth/val"):
        (bad / folder).mkdir(parents=True)
    image = next((road_sim / "images" / "100k" / "val").glob("*.jpg"))
    (bad / "images/100k/val" / image.name).write_bytes(image.read_bytes())
    Image.fromarray(np.zeros((48, 64), np.uint8)).save(bad / "depth/val" / f"{image.stem}_depth.png")
    assert main(["depth", "eval", "--checkpoint", str(run), "--data", str(bad)]) == 2
    (line,) = error_lines(capsys)
    assert "16-bit" in line and f"{image.stem}_depth.png" in line


def test_train_stops_after_n_steps_and_resumes(road_sim, config, tmp_path):
    out = tmp_path / "run"
    args = ["depth", "train", "--config", str(config), "--data", str(road_sim), "--out", str(out), "--no-val"]
    assert main([*args, "--iterations", "3", "--stop-after", "1"]) == 0
    assert json.loads((out / "model.json").read_text())["metadata"]["iteration"] == 1
    assert main([*args, "--iterations", "3", "--resume"]) == 0
    assert json.loads((out / "model.json").read_text())["metadata"]["iteration"] == 3
