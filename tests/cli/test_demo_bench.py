import json

import numpy as np
import pytest

from freespace.cli import main
from freespace.grid import encode_cgm, load_cgm
from freespace.grid.spec import GridSpec


@pytest.mark.shared
def test_demo_writes_maps_and_pictures_deterministically(tmp_path, shared_data, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    tiny = ["--per-class", "3", "--epochs", "1", "--workers", "1"]
    assert main(["demo", "--out", str(a), "--data", str(shared_data), *tiny]) == 0
    out = capsys.readouterr().out
    assert "Table 1" in out and "real_tum" in out
    assert main(["demo", "--out", str(b), "--data", str(shared_data), *tiny]) == 0
    names = sorted(p.name for p in a.iterdir() if p.is_file())
    assert {"fence_with_head.cgm.npz", "fence_with_head.png", "real_tum.png", "real_sun.cgm.npz"} <= set(names)
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name  # same seed, same bytes
    head = load_cgm(a / "fence_with_head.cgm.npz")
    assert head.spec == GridSpec() and head.cgm[0].sum() > 1000
    fused = load_cgm(a / "fence_with_head_fused.cgm.npz").cgm
    assert fused[0].max() <= 3.48 and fused[0].max() > 0  # clamped log-odds
    report = (a / "collision" / "report" / "report.md").read_text()
    assert "Table 1" in report and "Table 2" in report and "Figure 13" in report
    assert (a / "collision" / "cgmnet" / "model.safetensors").is_file()
    for name in ("card.json", "train.cgm.npz", "test.cgm.npz"):  # generated data: same seed, same bytes
        assert (a / "collision" / "data" / name).read_bytes() == (b / "collision" / "data" / name).read_bytes()


def test_demo_without_sample_data_still_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("freespace.cli.demo.find_sample_data", lambda explicit=None: None)
    tiny = ["--per-class", "2", "--epochs", "1", "--workers", "1"]
    assert main(["demo", "--out", str(tmp_path), "--seed", "3", *tiny]) == 0
    assert "skipped" in capsys.readouterr().out
    assert (tmp_path / "fence_no_head.cgm.npz").exists()


def test_bench_prints_figures(capsys):
    assert main(["bench", "cgm", "--min-time", "0.01", "--all-cores", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frame"] == "848x480" and [r["input"] for r in result["rows"]] == ["scene-like", "uniform noise"]
    for r in result["rows"]:
        assert r["points"] == 848 * 480 and r["native_points_per_s"] > 0 and r["points_ratio"] > 0


def test_encoding_is_deterministic():
    cgm = np.random.default_rng(0).random((2, 100, 150)).astype(np.float32)
    assert encode_cgm(cgm, GridSpec()) == encode_cgm(cgm.copy(), GridSpec())
