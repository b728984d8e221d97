"""No command writes over one of its inputs: the exact case a user met, and a sweep over the commands."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from _helpers import every_command_runs
from freespace.cli import main


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _depth_png(path: Path) -> Path:
    """A 16-bit depth image in TUM's encoding (5000 units a metre): a wall 1.5 m away, 640 x 480 pixels (the
    primesense preset)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((480, 640), 7500, dtype=np.uint16)).save(path)
    return path


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip()]


def test_plot_never_replaces_the_depth_image(tmp_path, monkeypatch, capsys):
    """`cgm build same/TUM_depth.png ... --out same/ --plot`: the picture <stem>.png would be the input itself."""
    monkeypatch.chdir(tmp_path)
    image = _depth_png(Path("same") / "TUM_depth.png")
    before = _digest(image)
    argv = ["cgm", "build", "same/TUM_depth.png", "--intrinsics", "primesense", "--depth-encoding", "tum"]
    assert main([*argv, "--out", "same/", "--plot"]) == 2
    (line,) = _error_lines(capsys.readouterr().err)
    assert line.startswith("freespace: error: same/TUM_depth.png: ") and "--out" in line and "--plot" in line
    assert _digest(image) == before and sorted(p.name for p in image.parent.iterdir()) == ["TUM_depth.png"]
    # through a folder's symlink, and a hard link of the image where the picture would go: refused alike
    Path("alias").symlink_to("same", target_is_directory=True)
    Path("hard").mkdir()
    (Path("hard") / "TUM_depth.png").hardlink_to(image)
    for out in ("alias", "hard"):
        assert main([*argv, "--out", out, "--plot"]) == 2
        assert "TUM_depth.png" in capsys.readouterr().err and _digest(image) == before
    # without --plot, or into another folder, the CGM lands beside it
    assert main([*argv, "--out", "same/"]) == 0
    assert main([*argv, "--out", "pictures", "--plot"]) == 0
    assert sorted(p.name for p in Path("same").iterdir()) == ["TUM_depth.cgm.npz", "TUM_depth.png"]
    assert sorted(p.name for p in Path("pictures").iterdir()) == ["TUM_depth.cgm.npz", "TUM_depth.png"]
    assert _digest(image) == before


def test_building_beside_the_inputs_runs_again(tmp_path, capsys):
    """Outputs beside the inputs are fine, also the second time with --overwrite (the first run's CGMs are not
    inputs; the depth image x.png is no stale picture of x)."""
    image = _depth_png(tmp_path / "d" / "a.png")
    argv = ["cgm", "build", str(tmp_path / "d" / "a.png"), "--intrinsics", "primesense", "--out", str(tmp_path / "d")]
    assert main(argv) == 0 and main(argv) == 2 and main([*argv, "--overwrite"]) == 0
    assert sorted(p.name for p in image.parent.iterdir()) == ["a.cgm.npz", "a.png"]


def _run_folder(path: Path) -> Path:
    """A folder that looks like a training run (the guard looks at names, not contents)."""
    path.mkdir(parents=True, exist_ok=True)
    for name in ("model.json", "model.safetensors"):
        (path / name).write_text(f"{name} of an earlier run")
    return path


def _dataset(path: Path) -> Path:
    (path / "sub").mkdir(parents=True, exist_ok=True)
    (path / "card.json").write_text("{}")
    (path / "sub" / "frame.jpg").write_bytes(b"jpg")
    return path


#: (name, argv of a tmp_path, the input it would overwrite or write into, a word of the error line)
CASES = [
    ("export onto the checkpoint", lambda t: ["export", "onnx", "--checkpoint", str(_run_folder(t / "run")),
        "--out", str(t / "run" / "model.json")], "run/model.json", "--out"),
    ("a run in its data set", lambda t: ["collision", "train", "--model", "rule", "--data", str(_dataset(t / "barn")),
        "--out", str(t / "barn")], "barn/card.json", "--out is the data set folder"),
    ("a run over its config", lambda t: ["collision", "train", "--model", "rule", "--data", str(_dataset(t / "barn")),
        "--config", str(_run_folder(t / "run") / "model.json"), "--out", str(t / "run")], "run/model.json", "--config"),
    ("a report over the data set", lambda t: ["collision", "eval", "--data", str(_dataset(t / "barn")), "--report",
        str(t / "barn")], "barn/card.json", "--report"),
    ("fine-tuning over its start", lambda t: ["drive", "train", "--data", str(_dataset(t / "road")), "--init",
        str(_run_folder(t / "run")), "--out", str(t / "run")], "run/model.json", "--init"),
    ("a drive report over the data", lambda t: ["drive", "eval", "--checkpoint", str(_run_folder(t / "run")),
        "--data", str(_dataset(t / "road")), "--report", str(t / "road")], "road/sub/frame.jpg", "--report"),
    ("a depth run over its data set", lambda t: ["depth", "train", "--data", str(_dataset(t / "road")), "--out",
        str(t / "road")], "road/card.json", "--out"),
    ("a depth report over the data", lambda t: ["depth", "eval", "--checkpoint", str(_run_folder(t / "run")),
        "--data", str(_dataset(t / "road")), "--report", str(t / "road")], "road/sub/frame.jpg", "--report"),
    ("the demo over the sample data", lambda t: ["demo", "--data", str(_dataset(t / "shared")), "--out",
        str(t / "shared")], "shared/card.json", "--out"),
]  # fmt: skip


@pytest.fixture
def commands_never_start(monkeypatch):
    """``main`` with every command's run replaced by a failure: a refusal must come before the command starts."""

    def started(args):
        raise AssertionError("the command started: its outputs were not refused")

    every_command_runs(monkeypatch, started)


@pytest.mark.usefixtures("commands_never_start")
@pytest.mark.parametrize(("make", "kept", "word"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_commands_refuse_outputs_over_inputs_before_they_start(tmp_path, capsys, make, kept, word):
    argv = make(tmp_path)
    kept_path = tmp_path / kept
    before = {p: _digest(p) for p in tmp_path.rglob("*") if p.is_file()}
    assert main(argv) == 2
    (line,) = _error_lines(capsys.readouterr().err)
    assert line.startswith("freespace: error: ") and word in line
    assert "data set" in line or "would overwrite this input" in line
    assert {p: _digest(p) for p in tmp_path.rglob("*") if p.is_file()} == before  # nothing written, nothing lost
    assert kept_path.is_file()


def test_measure_json_never_replaces_the_calibration(tmp_path, capsys):
    """`drive measure a.png --calib d/a.json --out d`: a's record a.json would be the calibration itself."""
    import torch

    from freespace.core.camera import PinholeIntrinsics
    from freespace.geometry import RoadCamera
    from freespace.models import create_model, save_checkpoint

    torch.manual_seed(0)
    net = create_model(
        "deeplabv3plus", width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=[1, 2]
    )
    save_checkpoint(tmp_path / "run", net, metadata={"input_size": [32, 48]})
    d = tmp_path / "d"
    d.mkdir()
    RoadCamera(PinholeIntrinsics(40.0, 40.0, 23.5, 7.5, 48, 32), height_m=1.5).to_json(d / "a.json")
    Image.fromarray(np.zeros((32, 48, 3), np.uint8)).save(d / "a.png")
    before = {p.name: _digest(p) for p in d.iterdir()}
    argv = ["drive", "measure", str(d / "a.png"), "--calib", str(d / "a.json"), "--checkpoint", str(tmp_path / "run")]
    assert main([*argv, "--out", str(d), "--threads", "1", "--device", "cpu"]) == 2
    (line,) = _error_lines(capsys.readouterr().err)
    assert "a.json" in line and "--out" in line
    assert {p.name: _digest(p) for p in d.iterdir()} == before


@pytest.mark.usefixtures("commands_never_start")
def test_a_run_folder_inside_its_data_set_is_fine(tmp_path):
    """`--data barn --out barn/runs/x`: the run's own files may be rewritten, the data set's never."""
    barn = _dataset(tmp_path / "barn")
    with pytest.raises(AssertionError, match="the command started"):
        main(["collision", "train", "--model", "rule", "--data", str(barn), "--out", str(barn / "runs" / "x")])


def test_a_run_never_lands_in_a_source_of_its_config(tmp_path, capsys):
    """`drive train --config mixed.toml --out <a [[sources]] folder>`: refused before any frame is read."""
    road = _dataset(tmp_path / "road")
    config = tmp_path / "mixed.toml"
    config.write_text(f'[[sources]]\nname = "sim"\npath = "{road}"\nformat = "bdd100k"\n')
    before = {p: _digest(p) for p in road.rglob("*") if p.is_file()}
    assert main(["drive", "train", "--config", str(config), "--out", str(road)]) == 2
    (line,) = _error_lines(capsys.readouterr().err)
    assert "--out is the folder of one of the config's [[sources]]" in line and str(road) in line
    assert {p: _digest(p) for p in road.rglob("*") if p.is_file()} == before
