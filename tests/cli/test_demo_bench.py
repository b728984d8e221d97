import json
from pathlib import Path

import numpy as np
import pytest

from freespace.cli import main
from freespace.grid import encode_cgm, load_cgm
from freespace.grid.spec import GridSpec

#: Collision part only, at a size of seconds: 2 + 2 barn frames, 1 real frame of each sample folder.
TINY_COLLISION = ["--per-class", "2", "--workers", "1", "--real-frames", "1", "--skip-drive", "--skip-training"]


def test_demo_collision_part_is_the_same_bytes_for_the_same_seed(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert main(["demo", "--out", str(out), "--seed", "2", *TINY_COLLISION]) == 0
    capsys.readouterr()
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "index.html")
    assert {Path("collision/fence_with_head.png"), Path("collision/data/card.json"), Path("summary.json")} <= set(files)
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel  # same seed, same bytes
    head = load_cgm(a / "collision" / "fence_with_head.cgm.npz")
    assert head.spec == GridSpec(cell_depth="nearest") and head.cgm[0].sum() > 1000  # the shipped model's grid
    fused = load_cgm(a / "collision" / "fence_with_head_fused.cgm.npz").cgm
    assert fused[0].max() <= 3.48 and fused[0].max() > 0  # clamped log-odds
    summary = json.loads((a / "summary.json").read_text())
    assert summary["collision"]["barn_test"]["n"] == 2 and "road" not in summary and "training" not in summary


def test_demo_without_sample_data_says_so_on_its_page(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("freespace.cli.demo.find_sample_data", lambda explicit=None: None)
    assert main(["demo", "--out", str(tmp_path), "--seed", "3", *TINY_COLLISION]) == 0
    assert "real samples: not found" in capsys.readouterr().out
    page = (tmp_path / "index.html").read_text(encoding="utf-8")
    assert "were not found" in page and "real_cow" not in page
    assert (tmp_path / "collision" / "fence_no_head.cgm.npz").exists() and not (tmp_path / "road").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--per-class", "1"], "--per-class must be at least 2"),
        (["--road-frames", "0"], "--road-frames must be at least 1"),
        (["--real-frames", "0"], "--real-frames must be at least 1"),
        (["--epochs", "0"], "--epochs must be at least 1"),
        (["--drive-frames", "1"], "--drive-frames must be at least 2"),
        (["--drive-iterations", "0"], "--drive-iterations must be at least 1"),
        (["--drive-batch", "0"], "--drive-batch must be at least 1"),
    ],
)
def test_demo_refuses_a_bad_size_before_running(tmp_path, capsys, args, needle):
    assert main(["demo", "--out", str(tmp_path / "out"), *args]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before anything ran


def test_demo_drive_size_must_be_w_x_h(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--out", str(tmp_path), "--drive-size", "320"])
    assert "WIDTHxHEIGHT" in capsys.readouterr().err


def test_demo_help_states_every_default(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for needle in ("(default demo_out)", "(default 0)", "(default 2)", "(default 100;", "(default 6)",
                   "(default: all", "(default 28)", "(default 320x180)", "(default 24)", "(default 4)"):  # fmt: skip
        assert needle in text, needle


def test_bench_prints_figures(capsys):
    assert main(["bench", "cgm", "--min-time", "0.01", "--all-cores", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frame"] == "848x480" and [r["input"] for r in result["rows"]] == ["scene-like", "uniform noise"]
    for r in result["rows"]:
        assert r["points"] == 848 * 480 and r["native_points_per_s"] > 0 and r["points_ratio"] > 0
    assert result["cell_depth"] == "nearest"  # the commands' default
    assert main(["bench", "cgm", "--min-time", "0.01", "--all-cores", "--json", "--cell-depth", "mean"]) == 0
    assert json.loads(capsys.readouterr().out)["cell_depth"] == "mean"


def test_encoding_is_deterministic():
    cgm = np.random.default_rng(0).random((2, 100, 150)).astype(np.float32)
    assert encode_cgm(cgm, GridSpec()) == encode_cgm(cgm.copy(), GridSpec())


def test_demo_full_training_trains_all_three_and_writes_the_report(tmp_path, monkeypatch):
    """``--full``'s training on a tiny set, each recipe cut to one epoch (its own size takes half an hour)."""
    import freespace.train.collision as collision
    from freespace.cli.demo import _Clock, collision_full
    from freespace.eval.html_page import Figures
    from freespace.io.barn import load_barn_dataset
    from freespace.synth.barn_dataset import generate_barn_dataset

    recipe = collision.resolve_recipe
    monkeypatch.setattr(collision, "resolve_recipe", lambda kind, *a, **k: {**recipe(kind, *a, **k), "epochs": 1})
    barn = load_barn_dataset(generate_barn_dataset(tmp_path / "data", 2, 4, workers=1, progress=False))
    blocks, record = collision_full(tmp_path / "training", 4, barn, _Clock())
    assert set(record) == {"cgmnet", "voxnet", "rule"} and all(r["n"] == len(barn.test) for r in record.values())
    (figures,) = [b for b in blocks if isinstance(b, Figures)]
    assert [f.name.split()[0] for f in figures.rows] == ["cgmnet", "voxnet", "rule"]
    assert "96.0 %" in figures.rows[0].reference and "81.0 %" in figures.rows[1].reference
    assert (tmp_path / "training" / "collision" / "report" / "report.md").is_file()
