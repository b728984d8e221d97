"""The training loops' progress bars: drawn on stderr on a terminal, never elsewhere or when turned off."""

from __future__ import annotations

import io
import sys
from types import SimpleNamespace

import pytest
import torch

from _helpers import write_bdd
from freespace.drive import load_road_dataset
from freespace.grid import GridSpec
from freespace.models import create_model
from freespace.models.deeplabv3plus import DeepLabV3PlusConfig
from freespace.train.classifier import TrainConfig, train_classifier
from freespace.train.engine import IterationRun, log_above_bars, progress_bar
from freespace.train.segmentation import SegTrainConfig, train_segmentation

SPEC = GridSpec(x_min=0, x_max=0.2, y_min=0, y_max=0.16, resolution=0.01)  # (2, 16, 20)
TINY_SEG = SegTrainConfig(
    model=DeepLabV3PlusConfig(
        width=0.25, aspp_channels=8, low_level_channels=8, decoder_channels=8, aspp_rates=(1, 2, 3)
    ),
    base_size=(32, 48),
    crop_size=(24, 40),
    batch_size=2,
    iterations=2,
    workers=0,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def _on_terminal(monkeypatch) -> _Terminal:
    """sys.stderr replaced by a terminal for the rest of the test (in the test's body: pytest's own capture
    sets sys.stderr again after the fixtures)."""
    err = _Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    return err


def _steps(run: IterationRun, n: int) -> None:
    try:
        for it in range(1, n + 1):
            run.step(it, 0.5, 0.01)
    finally:
        run.close()


def test_iteration_run_draws_its_bar_on_a_terminal_and_still_logs(tmp_path, monkeypatch):
    terminal = _on_terminal(monkeypatch)
    lines: list[str] = []
    config = SimpleNamespace(log_every=2, checkpoint_every=100, eval_every=0)
    run = IterationRun(tmp_path, config, (), 4, log=lines.append, progress=True)
    _steps(run, 4)
    assert "training:" in terminal.getvalue() and "/4 [" in terminal.getvalue() and "iter" in terminal.getvalue()
    assert [line.split(":")[0] for line in lines] == ["iteration 2/4", "iteration 4/4"]
    assert run._bar is None  # closed


@pytest.mark.parametrize("progress", [True, False])
def test_no_bar_off_a_terminal_or_when_turned_off(tmp_path, monkeypatch, progress):
    err = _on_terminal(monkeypatch) if not progress else io.StringIO()  # no progress; no terminal
    monkeypatch.setattr(sys, "stderr", err)
    run = IterationRun(tmp_path, SimpleNamespace(log_every=2, checkpoint_every=100, eval_every=0), (), 3,
                       progress=progress)  # fmt: skip
    _steps(run, 3)
    assert err.getvalue() == ""


def test_progress_bar_shows_where_a_resumed_run_starts(monkeypatch):
    terminal = _on_terminal(monkeypatch)
    with progress_bar(10, "training", unit="iter", initial=4):
        pass
    assert "4/10" in terminal.getvalue()


def test_log_above_bars_passes_the_line_on():
    lines: list[str] = []
    log_above_bars(lines.append, "epoch 1/2")
    assert lines == ["epoch 1/2"]


def _cgms(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` random maps of SPEC with alternating labels."""
    g = torch.Generator().manual_seed(n)
    return torch.rand((n, *SPEC.shape), generator=g), torch.arange(n) % 2


def test_classifier_bar_counts_the_batches_of_every_epoch(tmp_path, monkeypatch):
    terminal = _on_terminal(monkeypatch)
    torch.manual_seed(0)
    model = create_model("cgmnet", grid=SPEC, hidden=8)
    config = TrainConfig(epochs=2, batch_size=8, seed=1)
    train_classifier(model, _cgms(12), _cgms(4), config, tmp_path / "a", log=None)
    assert "training:" in terminal.getvalue() and "/4 [" in terminal.getvalue()  # 2 epochs of 2 batches
    terminal.seek(0)
    terminal.truncate()
    train_classifier(model, _cgms(12), _cgms(4), config, tmp_path / "b", log=None, progress=False)
    assert terminal.getvalue() == ""


def test_segmentation_training_draws_its_bar(tmp_path, monkeypatch):
    terminal = _on_terminal(monkeypatch)
    train = load_road_dataset(write_bdd(tmp_path / "bdd"), "bdd100k", "train")
    train_segmentation(train, TINY_SEG, tmp_path / "run", log=None)
    assert "training:" in terminal.getvalue() and "/2 [" in terminal.getvalue()
