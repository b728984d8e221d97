import json
from pathlib import Path

import numpy as np
import pytest

from freespace.cli import main
from freespace.grid import encode_cgm, load_cgm
from freespace.grid.spec import GridSpec

#: A drive slice of seconds: 4 frames (3 training, 1 validation) at 64 x 36, 2 steps of batch 2.
TINY_DRIVE = ["--drive-frames", "4", "--drive-iterations", "2", "--drive-size", "64x36", "--drive-batch", "2"]


@pytest.mark.shared
def test_demo_writes_maps_and_pictures_deterministically(tmp_path, shared_data, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    tiny = ["--per-class", "3", "--epochs", "1", "--workers", "1", *TINY_DRIVE]
    assert main(["demo", "--out", str(a), "--data", str(shared_data), *tiny]) == 0
    out = capsys.readouterr().out
    assert "Table 1" in out and "real_tum" in out
    assert "3 training and 1 validation frames at 64x36" in out and "2 iterations of batch 2" in out
    assert "simulated val" in out and "BDD100K sample" in out and "free ahead in ego lane" in out
    assert "drive slice" in out and "demo done in" in out
    assert "cgmnet, C++ kernel with int8 FC 1" in out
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
    drive = a / "drive"
    pictures = sorted(p.relative_to(drive) for p in drive.rglob("*.png") if "data" not in p.parts)
    assert {Path("measure_sim-000003.png"), Path("measure_sim-000003_labels.png")} <= set(pictures)
    assert Path("report/overlays/sim-000003.png") in pictures
    assert len([p for p in pictures if p.parts[0] == "bdd" and p.name.endswith("_measure.png")]) == 7
    assert len([p for p in pictures if p.parts[:2] == ("bdd", "overlays")]) == 4
    # Same seed, same bytes: the simulated data, the trained weights, the scores and every picture.
    for rel in [Path("data/card.json"), Path("model/model.safetensors"), Path("summary.json"), *pictures]:
        assert (drive / rel).read_bytes() == (b / "drive" / rel).read_bytes(), rel
    summary = json.loads((drive / "summary.json").read_text())
    assert summary["simulated_val"]["frames"] == 1 and summary["bdd100k_sample"]["frames"] == 7
    assert set(summary["simulated_val"]["iou"]) == {"background", "ego_lane", "other_lanes", "obstacle"}
    assert summary["measurement"]["frame"] == "sim-000003" and "free_ahead_m" in summary["measurement"]["labels"]
    assert [m["bottom_ignore_rows"] for m in summary["bdd100k_measurements"]] == [180] * 7  # 25 % of 720 rows


def test_demo_without_sample_data_still_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("freespace.cli.demo.find_sample_data", lambda explicit=None: None)
    tiny = ["--per-class", "2", "--epochs", "1", "--workers", "1", "--skip-drive"]
    assert main(["demo", "--out", str(tmp_path), "--seed", "3", *tiny]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out and "drive slice skipped" in out
    assert (tmp_path / "fence_no_head.cgm.npz").exists()
    assert not (tmp_path / "drive").exists()


def test_drive_slice_without_bdd_sample(tmp_path):
    from freespace.cli.demo import DriveSize, drive_slice

    lines = drive_slice(tmp_path, 5, DriveSize(frames=3, width=48, height=32, iterations=1, batch=2), 1, None)
    text = "\n".join(lines)
    assert "simulated val" in text and "BDD100K sample: not found" in text
    assert (tmp_path / "report" / "report.md").is_file() and not (tmp_path / "bdd").exists()
    assert json.loads((tmp_path / "summary.json").read_text())["simulated_val"]["frames"] == 1


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--drive-frames", "1"], "--drive-frames must be at least 2"),
        (["--drive-iterations", "0"], "--drive-iterations must be at least 1"),
        (["--drive-batch", "0"], "--drive-batch must be at least 1"),
    ],
)
def test_demo_refuses_a_bad_drive_size_before_running(tmp_path, capsys, args, needle):
    assert main(["demo", "--out", str(tmp_path / "out"), *args]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before anything ran


def test_demo_drive_size_must_be_w_x_h(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--out", str(tmp_path), "--drive-size", "320"])
    assert "WIDTHxHEIGHT" in capsys.readouterr().err


def test_bench_prints_figures(capsys):
    assert main(["bench", "cgm", "--min-time", "0.01", "--all-cores", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frame"] == "848x480" and [r["input"] for r in result["rows"]] == ["scene-like", "uniform noise"]
    for r in result["rows"]:
        assert r["points"] == 848 * 480 and r["native_points_per_s"] > 0 and r["points_ratio"] > 0
    assert result["cell_depth"] == "mean"
    assert main(["bench", "cgm", "--min-time", "0.01", "--all-cores", "--json", "--cell-depth", "nearest"]) == 0
    assert json.loads(capsys.readouterr().out)["cell_depth"] == "nearest"


def test_encoding_is_deterministic():
    cgm = np.random.default_rng(0).random((2, 100, 150)).astype(np.float32)
    assert encode_cgm(cgm, GridSpec()) == encode_cgm(cgm.copy(), GridSpec())
