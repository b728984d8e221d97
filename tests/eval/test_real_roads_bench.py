"""benchmarks/real_roads.py's bands: another camera's aspect ratio, cut from the real frames at hand."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from freespace.drive import SCHEMES, load_road_dataset

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "real_roads.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("real_roads", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_band_is_the_frame_rows_of_its_aspect_ending_85_percent_down(bench, road_sim):
    data = load_road_dataset(road_sim, "bdd100k", "train", SCHEMES["default"])
    whole = data[0]
    h, w = whole.labels.shape  # 48 x 64
    band = bench.Banded(data, 3.3)
    assert len(band) == len(data) and band.scheme is data.scheme
    top, end = band.rows(h, w)
    assert (end - top, end) == (round(w / 3.3), round(0.85 * h))
    cut = band[0]
    np.testing.assert_array_equal(cut.image, whole.image[top:end])
    np.testing.assert_array_equal(cut.labels, whole.labels[top:end])
    assert cut.name == whole.name and cut.source == whole.source
    # A band taller than the frame's top 85 % starts at the top; one narrower than the frame is the whole frame.
    assert bench.Banded(data, 1.5).rows(h, w) == (0, round(w / 1.5))
    assert bench.Banded(data, 1.0).rows(h, w) == (0, h)


def test_the_band_option_refuses_a_silly_aspect(bench, capsys):
    with pytest.raises(SystemExit) as info:
        bench.main(["--checkpoint", "x", "--band", "0.1"])
    assert info.value.code == 2 and "--band must be" in capsys.readouterr().err
