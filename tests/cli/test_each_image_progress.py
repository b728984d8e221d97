"""Commands that take images one by one show a progress bar on stderr for several images, on a terminal only."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from freespace.cli.options import EachImage


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _images(folder: Path, n: int) -> list[str]:
    folder.mkdir()
    paths = []
    for i in range(n):
        path = folder / f"frame{i}.png"
        Image.fromarray(np.full((4, 6, 3), i, np.uint8)).save(path)
        paths.append(str(path))
    return paths


def _run(inputs: list[str], out: Path) -> list[str]:
    each = EachImage(inputs, out, (".txt",))
    return [p.name for p, _, _ in each.each(lambda p: ((p.stem.encode(),), None))]


def test_a_bar_for_several_images_on_a_terminal(tmp_path: Path, monkeypatch) -> None:
    inputs = _images(tmp_path / "in", 3)
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert _run(inputs, tmp_path / "out") == ["frame0.png", "frame1.png", "frame2.png"]
    assert "/3 [" in terminal.getvalue() and "image/s" in terminal.getvalue()  # drawn (tqdm throttles redraws)
    assert (tmp_path / "out" / "frame2.txt").read_text() == "frame2"


def test_no_bar_off_a_terminal_nor_for_one_image(tmp_path: Path, monkeypatch) -> None:
    inputs = _images(tmp_path / "in", 3)
    plain = io.StringIO()
    monkeypatch.setattr(sys, "stderr", plain)
    _run(inputs, tmp_path / "out")
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    _run(inputs[:1], tmp_path / "one")
    assert plain.getvalue() == "" and terminal.getvalue() == ""
