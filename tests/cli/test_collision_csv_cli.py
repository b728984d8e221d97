"""`freespace collision predict` on RealSense Viewer depth CSVs: simulated frames written as CSV, and the real ones."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from freespace.cli import main
from freespace.io import write_realsense_csv
from freespace.models.rule import FenceRule
from freespace.synth.barn import barn_frame


@pytest.fixture(scope="module")
def rule(tmp_path_factory) -> Path:
    """The untuned geometric rule: no training, and no camera of its own (no data card)."""
    return FenceRule().save(tmp_path_factory.mktemp("rule") / "rule.json")


@pytest.fixture(scope="module")
def frame():
    return barn_frame(5, collision=True)


def _predict(capsys, *argv: str) -> tuple[int, list[dict], str]:
    capsys.readouterr()
    rc = main(["collision", "predict", *argv, "--json"])
    out = capsys.readouterr()
    return rc, json.loads(out.out) if out.out.strip() else [], out.err


def test_a_csv_frame_predicts_as_its_depth_png(rule: Path, frame, tmp_path: Path, capsys) -> None:
    write_realsense_csv(tmp_path / "frame.csv", frame.depth.astype(np.float64) * frame.camera.depth_scale)
    Image.fromarray(frame.depth).save(tmp_path / "frame.png")
    rc, (csv_row,), err = _predict(capsys, "--checkpoint", str(rule), str(tmp_path / "frame.csv"))
    assert rc == 0 and "error" not in err
    assert csv_row["label"] in ("collision", "no_collision") and 0.0 <= csv_row["probability"] <= 1.0
    rc, (png_row,), _ = _predict(
        capsys, "--checkpoint", str(rule), "--intrinsics", "d435-848x480", str(tmp_path / "frame.png")
    )
    assert rc == 0
    assert csv_row["label"] == png_row["label"]
    assert csv_row["probability"] == pytest.approx(png_row["probability"], abs=1e-6)
    # a folder of them is read too; a depth encoding is refused for a CSV, naming it
    rc, rows, _ = _predict(capsys, "--checkpoint", str(rule), str(tmp_path))
    assert rc == 2 and [Path(r["path"]).name for r in rows] == ["frame.csv"]  # the PNG needs --intrinsics
    rc, rows, err = _predict(capsys, "--checkpoint", str(rule), "--depth-scale", "0.001", str(tmp_path / "frame.csv"))
    assert rc == 2 and rows == [] and "frame.csv" in err and "does not apply" in err


def test_a_csv_keeps_the_d435_preset_of_its_size_whatever_the_model(
    rule: Path, tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A model trained on 848 x 480 barn frames reads a bare PNG as that camera; a CSV is a D435 frame at its own
    size (1280 x 720 here), with no note, and no refusal."""
    monkeypatch.setattr("freespace.predict.collision.trained_sensor", lambda info: "d435-848x480")
    depth = np.zeros((720, 1280))
    depth[200:520, 300:980] = 1.0
    write_realsense_csv(tmp_path / "hd.csv", depth)
    rc, (row,), err = _predict(capsys, "--checkpoint", str(rule), str(tmp_path / "hd.csv"))
    assert rc == 0 and "note" not in err and row["label"] in ("collision", "no_collision")


@pytest.mark.shared
def test_real_csv_frames_predict(shared_data: Path, rule: Path, capsys) -> None:
    paths = sorted((shared_data / "realsense-cow").glob("_Depth_*.csv"))
    if not paths:
        pytest.fail(f"no RealSense CSVs in {shared_data / 'realsense-cow'}")
    rc, rows, err = _predict(capsys, "--checkpoint", str(rule), *map(str, paths[:2]))
    assert rc == 0 and "error" not in err and len(rows) == 2
    for row in rows:
        assert row["label"] in ("collision", "no_collision")
        assert math.isfinite(row["probability"]) and 0.0 <= row["probability"] <= 1.0
        near = row["nearest"]
        if near is not None:  # a point of the frame: inside its depth range
            assert 0.5 <= near["z"] <= 3.15 and near["distance"] >= near["z"]
    assert rows[0]["label"] == rows[1]["label"]  # two frames 33 ms apart
