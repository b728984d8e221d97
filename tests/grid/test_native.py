"""The extension checks what it is given: it raises, never reads or writes out of bounds."""

import numpy as np
import pytest

from freespace import _native
from freespace.grid import GridSpec
from freespace.grid.cgm import _grid_tuple

GRID = _grid_tuple(GridSpec())


def _acc():
    return np.zeros((100, 150), np.uint32), np.zeros((100, 150), np.float64), np.full((100, 150), np.inf)


@pytest.mark.parametrize(
    "points",
    [
        np.zeros((4, 2), np.float32),
        np.zeros((4, 3, 1), np.float32),
        np.zeros((4, 3), np.int64),
        np.zeros((8, 3), np.float32)[::2],
        np.asfortranarray(np.zeros((4, 3))),
    ],
)
def test_points_validation(points):
    with pytest.raises((ValueError, TypeError)):
        _native.accumulate_points(points, GRID, *_acc())
    with pytest.raises((ValueError, TypeError)):
        _native.cgm_points(points, GRID, np.zeros((2, 100, 150), np.float32))


@pytest.mark.parametrize(
    "out",
    [
        np.zeros((2, 100, 151), np.float32),
        np.zeros((2, 100, 150), np.float64),
        np.zeros((3, 100, 150), np.float32),
        np.zeros((2, 150, 100), np.float32).transpose(0, 2, 1),
    ],
)
def test_out_validation(out):
    with pytest.raises((ValueError, TypeError)):
        _native.cgm_points(np.zeros((1, 3), np.float32), GRID, out)


def test_read_only_out_refused():
    out = np.zeros((2, 100, 150), np.float32)
    out.flags.writeable = False
    with pytest.raises((ValueError, TypeError)):
        _native.cgm_points(np.zeros((1, 3), np.float32), GRID, out)


@pytest.mark.parametrize(
    "grid",
    [
        (-0.75, 0.75, -0.5, 0.5, 0.0, 2.0, 0.01, 151, 100, 0),  # W disagrees with the accumulators
        (-0.75, 0.75, -0.5, 0.5, 0.0, 2.0, 0.0, 150, 100, 0),
        (-0.75, 0.75, -0.5, 0.5, 0.0, 2.0, float("nan"), 150, 100, 0),
        (0.75, -0.75, -0.5, 0.5, 0.0, 2.0, 0.01, 150, 100, 0),
        (-0.75, 0.75, -0.5, 0.5, 0.0, 2.0, 0.01, 0, 100, 0),
        (-0.75, 0.75, -0.5, 0.5, 0.0, 2.0, 0.01, 10**9, 100, 0),
        (-0.75, 0.75, -0.5, 0.5, 0.0, 2.0, 0.01, 150, 100, 2),  # nearest is 0 or 1
        (-0.75, 0.75, -0.5, 0.5, 0.0, 2.0, 0.01, 150, 100),  # the nearest flag missing
    ],
)
def test_grid_validation(grid):
    with pytest.raises((ValueError, TypeError)):
        _native.accumulate_points(np.zeros((1, 3), np.float32), grid, *_acc())


def test_depth_validation():
    out = np.zeros((2, 100, 150), np.float32)
    ok = np.zeros((48, 64), np.uint16)
    good = (ok, 0.001, 50.0, 50.0, 32.0, 24.0, 1, GRID, out)
    _native.cgm_depth(*good)
    bad_cases = [
        (np.zeros((48, 64), np.int16), *good[1:]),
        (np.zeros((48, 64, 1), np.uint16), *good[1:]),
        (np.zeros((48, 128), np.uint16)[:, ::2], *good[1:]),
        (*good[:1], 0.0, *good[2:]),
        (*good[:2], 0.0, *good[3:]),
        (*good[:2], 1e-300, *good[3:]),  # ray slopes overflow
        (*good[:4], float("inf"), *good[5:]),
        (*good[:6], 0, *good[7:]),
    ]
    for args in bad_cases:
        with pytest.raises((ValueError, TypeError)):
            _native.cgm_depth(*args)


def test_lzf():
    # literal run of 3 bytes "abc", then a back-reference of length 3 at offset 3 -> "abcabc"
    assert _native.lzf_decompress(bytes([2, 97, 98, 99, 0b00100000, 2]), 6) == b"abcabc"
    for stream, size in [
        (bytes([2, 97, 98]), 3),  # truncated literal
        (bytes([0b00100000, 5]), 3),  # reference before the start
        (bytes([2, 97, 98, 99]), 2),  # output overrun
        (bytes([2, 97, 98, 99]), 4),  # shorter than promised
        (bytes([2, 97, 98, 99, 0b11100000]), 10),  # truncated length byte
    ]:
        with pytest.raises(ValueError):
            _native.lzf_decompress(stream, size)
    with pytest.raises(ValueError):
        _native.lzf_decompress(b"", -1)


def test_accumulator_validation():
    count, sum_z, _ = _acc()
    for bad in (np.zeros((100, 150), np.float32), np.zeros((100, 151)), np.zeros((150, 100)).T):
        with pytest.raises((ValueError, TypeError)):
            _native.accumulate_points(np.zeros((1, 3)), GRID, count, sum_z, bad)
        with pytest.raises((ValueError, TypeError)):
            _native.finalize(count, sum_z, bad, np.zeros((2, 100, 150), np.float32), True)
