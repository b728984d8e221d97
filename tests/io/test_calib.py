"""io/calib.py: the checks of a calibration number, and KITTI's calibration text."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.io.calib import calib_number, read_kitti_calib, shown_value


def test_a_number_in_range_comes_back_as_a_float():
    assert calib_number(3, "fx") == 3.0 and isinstance(calib_number(3, "fx"), float)
    assert calib_number(-0.5, "cx", -0.5, 10.0) == -0.5  # closed ends are inside
    assert calib_number(10.0, "cx", -0.5, 10.0) == 10.0
    assert calib_number(1e300, "anything") == 1e300


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        (math.nan, "height_m must be a finite number, got nan"),
        (math.inf, "height_m must be a finite number, got inf"),
        (-math.inf, "got -inf"),
        (10**400, "got an integer of about 401 digits"),  # float() raises OverflowError on it
        (True, "got True"),
        ("1.5", "got '1.5'"),
        (None, "got None"),
        ([1.5], r"got \[1.5\]"),
    ],
    ids=["nan", "inf", "-inf", "10**400", "bool", "str", "null", "list"],
)
def test_what_is_not_a_finite_number_is_refused_naming_the_field(value, fragment):
    with pytest.raises(FreespaceInputError, match=fragment):
        calib_number(value, "height_m")


def test_ranges_open_and_closed_in_the_message():
    with pytest.raises(FreespaceInputError, match=r"^height_m must be in \(0, 100\] metres, got 0$"):
        calib_number(0, "height_m", 0.0, 100.0, low_open=True, unit="metres")
    with pytest.raises(FreespaceInputError, match=r"^pitch_deg must be in \(-45, 45\) degrees, got 95$"):
        calib_number(95, "pitch_deg", -45.0, 45.0, low_open=True, high_open=True, unit="degrees")
    with pytest.raises(FreespaceInputError, match=r"^fx must be > 0 pixels, got -1000.0$"):
        calib_number(-1000.0, "fx", 0.0, None, low_open=True, unit="pixels")
    with pytest.raises(FreespaceInputError, match=r"^w must be <= 8, got 9$"):
        calib_number(9, "w", None, 8)


def test_shown_values_stay_short():
    assert shown_value(1.5) == "1.5"
    assert shown_value(10**400) == "an integer of about 401 digits"
    assert len(shown_value("x" * 500)) == 40


def test_read_kitti_calib(tmp_path: Path):
    path = tmp_path / "000000.txt"
    path.write_text("P2: 721.5 0 609.5 44.9 0 721.5 172.9 0.2 0 0 1 0.003\nR0_rect: 1 0 0 0 1 0 0 0 1\n\nextra: 1 2\n")
    calib = read_kitti_calib(path)
    assert calib["P2"].shape == (3, 4) and calib["P2"][0, 0] == 721.5
    np.testing.assert_array_equal(calib["R0_rect"], np.eye(3))
    assert calib["extra"].tolist() == [1.0, 2.0]
    path.write_text("P2: 1 2 inf\n")  # float("inf") parses: refused as not finite
    with pytest.raises(FreespaceInputError, match=r"P2.*finite") as info:
        read_kitti_calib(path)
    assert info.value.path == str(path)
    path.write_text("P2: 1e400 0 0\n")
    with pytest.raises(FreespaceInputError, match="finite"):
        read_kitti_calib(path)
