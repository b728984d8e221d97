import math

import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec


def test_default_is_the_paper_grid():
    spec = GridSpec()
    assert (spec.width, spec.height) == (150, 100)
    assert spec.shape == (2, 100, 150)
    assert (spec.x_min, spec.x_max, spec.y_min, spec.y_max) == (-0.75, 0.75, -0.5, 0.5)
    assert (spec.z_min, spec.z_max, spec.resolution) == (0.0, 2.0, 0.01)


def test_frozen():
    with pytest.raises(AttributeError):
        GridSpec().resolution = 0.02  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"resolution": 0.0},
        {"resolution": -0.01},
        {"x_min": 1.0},
        {"y_max": -0.6},
        {"z_min": 2.0},
        {"resolution": 0.007},  # 1.5 m is not a whole number of 7 mm cells
        {"x_min": math.nan},
        {"z_max": math.inf},
        {"resolution": "0.01"},
        {"x_min": -1000.0, "x_max": 1000.0, "resolution": 0.01},  # 200000 cells
        {"cell_depth": "median"},
        {"cell_depth": 1},
    ],
)
def test_invalid_specs_are_refused(kwargs):
    with pytest.raises(FreespaceInputError):
        GridSpec(**kwargs)


def test_round_trip_dict_and_unknown_keys():
    spec = GridSpec(x_min=-1, x_max=1, y_min=-0.5, y_max=0.5, z_max=3, resolution=0.02)
    assert GridSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(FreespaceInputError, match="unknown"):
        GridSpec.from_dict({"res": 0.01})


def test_cell_depth_default_is_the_papers_mean_and_is_left_out_of_the_dict():
    assert GridSpec().cell_depth == "mean" and not GridSpec().nearest
    assert "cell_depth" not in GridSpec().to_dict()  # earlier files and checkpoints keep their bytes
    nearest = GridSpec(cell_depth="nearest")
    assert nearest.nearest and nearest.to_dict()["cell_depth"] == "nearest"
    assert GridSpec.from_dict(nearest.to_dict()) == nearest and nearest != GridSpec()
    assert nearest.shape == GridSpec().shape


def test_cell_centres():
    xs, ys = GridSpec().cell_centers()
    assert xs.shape == (150,) and ys.shape == (100,)
    assert xs[0] == pytest.approx(-0.745) and ys[-1] == pytest.approx(0.495)
