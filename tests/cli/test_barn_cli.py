"""``freespace barn generate`` on a tiny set, and its one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from freespace.cli import main
from freespace.io.barn import load_barn_dataset


def test_generate_a_tiny_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "barn"
    assert main(["barn", "generate", "--per-class", "4", "--out", str(out), "--seed", "3"]) == 0
    printed = capsys.readouterr().out
    assert "8 frames" in printed and "CGM bytes/frame" in printed and "0 no_collision, 1 collision" in printed
    lines = {line.split()[0]: line.split() for line in printed.splitlines() if line.startswith(("train", "test"))}
    assert lines["train"][1:3] == ["3", "3"] and lines["test"][1:3] == ["1", "1"]
    data = load_barn_dataset(out)
    assert len(data.train) == 6 and len(data.test) == 2 and data.card["seed"] == 3


@pytest.mark.parametrize(
    "argv",
    [
        ["--per-class", "0", "--seed", "1"],
        ["--per-class", "2", "--seed", "-1"],
        ["--per-class", "2", "--seed", "1", "--test-fraction", "1.5"],
        ["--per-class", "2", "--seed", "1", "--families", "all", "--pitch", "0", "40"],  # a camera family's
        ["--per-class", "2", "--seed", "1", "--hold-out", "camera=up", "--pitch", "0", "40"],
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list) -> None:
    assert main(["barn", "generate", "--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("freespace: error: ") and err.count("\n") == 1


def test_generate_families_hold_out_and_sequences(tmp_path, capsys):
    import json

    from freespace.cli import main
    from freespace.io.barn import load_barn_dataset

    out = tmp_path / "fam"
    args = ["barn", "generate", "--per-class", "2", "--out", str(out), "--seed", "3", "--test-fraction", "0"]
    assert main([*args, "--families", "all", "fence=cable", "--hold-out", "sensor=noisy"]) == 0
    frames = load_barn_dataset(out).train.frames
    assert {f["families"]["fence"] for f in frames} == {"cable"}
    assert all(f["families"]["sensor"] != "noisy" for f in frames)
    card = json.loads((out / "card.json").read_text())
    assert card["scene_config"]["families"]["fence"] == ["cable"]
    assert main([*args[:5], str(tmp_path / "seq"), *args[6:], "--sequence", "2"]) == 0
    assert json.loads((tmp_path / "seq" / "card.json").read_text())["input_kind"] == "log_odds"
    capsys.readouterr()
    assert main([*args[:5], str(tmp_path / "bad"), *args[6:], "--families", "fence=wooden"]) != 0
    assert "fence families" in capsys.readouterr().err
