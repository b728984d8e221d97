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
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list) -> None:
    assert main(["barn", "generate", "--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("freespace: error: ") and err.count("\n") == 1
