"""``freespace barn generate --generator mesh``: a tiny test-only set, and the barn simulator's options refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from freespace.cli import main
from freespace.io.barn import load_barn_dataset


def test_generate_a_tiny_mesh_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mesh"
    assert main(["barn", "generate", "--generator", "mesh", "--per-class", "1", "--out", str(out), "--seed", "2"]) == 0
    printed = capsys.readouterr().out
    assert "2 frames" in printed
    lines = {line.split()[0]: line.split() for line in printed.splitlines() if line.startswith(("train", "test"))}
    assert lines["train"][1:3] == ["0", "0"] and lines["test"][1:3] == ["1", "1"]
    data = load_barn_dataset(out)
    assert data.card["generator"] == "mesh" and data.card["test_only"] is True and data.card["seed"] == 2


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--distance", "0.5", "1.0"], "--distance"),
        (["--families", "all"], "--families"),
        (["--test-fraction", "0.5"], "--test-fraction"),
        (["--per-class", "0"], "per_class"),
    ],
)
def test_barn_only_options_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list, named: str
) -> None:
    argv = ["barn", "generate", "--generator", "mesh", "--per-class", "1", "--seed", "1", "--out", str(tmp_path / "x")]
    assert main([*argv, *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("freespace: error: ") and err.count("\n") == 1 and named in err
