"""Free-space boundary, its distances, the free distance ahead and the bird's-eye polygon on hand-made maps.

The small camera used throughout: 5 x 6 pixels, fx = fy = 10, cx = 2, cy = 2, h = 1.5 m, level. Row v is
``15 / (v - 2)`` metres ahead (row 3: 15 m, row 4: 7.5 m, row 5: 5 m; rows 0..2 at or above the horizon) and
column u is ``Y (u - 2) / 10`` metres to the right.
"""

from __future__ import annotations

import numpy as np
import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import RoadCamera
from freespace.geometry.freespace import birdseye_polygon, boundary_distances, free_ahead, free_boundary

SMALL = RoadCamera(PinholeIntrinsics(10.0, 10.0, 2.0, 2.0, 5, 6), 1.5)


def grid(rows: list[str]) -> np.ndarray:
    """A class map from strings of digits, one string per image row (top first)."""
    return np.array([[int(c) for c in r] for r in rows], dtype=np.uint8)


# ------------------------------------------------------------------------------------------------ free_boundary


def test_boundary_hand_made() -> None:
    cmap = grid(
        [
            "1013",  # col 0 all free (ids 1 and 2 mixed), col 1 bottom blocked,
            "2011",  # col 2 blocked at row 2 (free above it too: not reachable),
            "1301",  # col 3 a hole at row 3 (free above it: not reachable)
            "1110",
            "1111",
            "2011",
        ]
    )
    b = free_boundary(cmap, {1, 2})
    assert b.dtype == np.int64 and b.shape == (4,)
    np.testing.assert_array_equal(b, [0, 6, 3, 4])
    # Only ego lane (1): col 0 is blocked at its bottom (2), col 3 unchanged.
    np.testing.assert_array_equal(free_boundary(cmap, [1]), [6, 6, 3, 4])


def test_boundary_all_free_all_blocked() -> None:
    np.testing.assert_array_equal(free_boundary(np.ones((3, 2), np.uint8), {1}), [0, 0])
    np.testing.assert_array_equal(free_boundary(np.zeros((3, 2), np.uint8), {1}), [3, 3])


def test_boundary_hood_and_mask() -> None:
    cmap = grid(["011", "111", "111", "000"])  # bottom row: the hood (class 0)
    np.testing.assert_array_equal(free_boundary(cmap, {1}), [4, 4, 4])
    np.testing.assert_array_equal(free_boundary(cmap, {1}, bottom_ignore_rows=1), [1, 0, 0])
    # An ignored pixel is skipped, neither free nor blocking; a column all ignored has no free pixel.
    mask = np.zeros(cmap.shape, bool)
    mask[3] = True
    mask[1, 1] = True  # ignored in the middle of the free run
    mask[:, 2] = True
    np.testing.assert_array_equal(free_boundary(cmap, {1}, ignore_mask=mask), [1, 0, 4])
    # The label's ignore index as a mask: 255 in the middle of a free run does not stop it.
    labels = grid(["11", "11", "11"])
    labels[1, 0] = 255
    np.testing.assert_array_equal(free_boundary(labels, {1}), [2, 0])
    np.testing.assert_array_equal(free_boundary(labels, {1}, ignore_mask=labels == 255), [0, 0])
    np.testing.assert_array_equal(free_boundary(cmap, {1}, bottom_ignore_rows=4), [4, 4, 4])


def test_boundary_errors() -> None:
    with pytest.raises(FreespaceInputError, match="integer class ids"):
        free_boundary(np.ones((2, 2), np.float32), {1})
    with pytest.raises(FreespaceInputError, match=r"\(H, W\)"):
        free_boundary(np.ones((2, 2, 3), np.uint8), {1})
    with pytest.raises(FreespaceInputError, match="at least one"):
        free_boundary(np.ones((2, 2), np.uint8), set())
    with pytest.raises(FreespaceInputError, match="bottom_ignore_rows"):
        free_boundary(np.ones((2, 2), np.uint8), {1}, bottom_ignore_rows=3)
    with pytest.raises(FreespaceInputError, match="ignore_mask"):
        free_boundary(np.ones((2, 2), np.uint8), {1}, ignore_mask=np.ones((2, 3), bool))


# ------------------------------------------------------------------------------------------- boundary_distances


def test_boundary_distances() -> None:
    b = np.array([0, 6, 3, 4, 5])  # above the horizon, no free pixel, 15 m, 7.5 m, 5 m
    d = boundary_distances(SMALL, b)
    assert d.dtype == np.float64
    np.testing.assert_allclose(d, [np.nan, np.nan, 15.0, 7.5, 5.0])
    np.testing.assert_allclose(boundary_distances(SMALL, np.array([2, 2, 2, 2, 2])), [np.nan] * 5)  # the horizon
    with pytest.raises(FreespaceInputError, match=r"\(5,\)"):
        boundary_distances(SMALL, np.array([3, 3]))
    with pytest.raises(FreespaceInputError, match=r"\[0, 6\]"):
        boundary_distances(SMALL, np.array([3, 3, 7, 3, 3]))


def test_boundary_distances_pitched_row() -> None:
    c = RoadCamera(PinholeIntrinsics(1000.0, 1000.0, 640.0, 360.0, 1280, 720), 1.5)
    b = np.full(1280, 460)
    np.testing.assert_allclose(boundary_distances(c, b), 15.0)  # every column of row cy + 100 is 15 m ahead


# ------------------------------------------------------------------------------------------------- free_ahead
# Corridor 1.8 m (|X| <= 0.9): row 5 (5 m) columns 1..3, row 4 (7.5 m) columns 1..3, row 3 (15 m) column 2.


def test_free_ahead_binary() -> None:
    free = np.ones((6, 5), np.uint8)
    assert free_ahead(SMALL, free, {1}) == pytest.approx(15.0)  # nothing blocks: farthest free corridor point
    blocked = free.copy()
    blocked[4, 3] = 0
    assert free_ahead(SMALL, blocked, {1}) == pytest.approx(7.5)
    outside = free.copy()
    outside[4, 0] = 0  # X = -1.5 m at 7.5 m: outside
    outside[3, 1] = 0  # X = -1.5 m at 15 m: outside
    assert free_ahead(SMALL, outside, {1}) == pytest.approx(15.0)
    near = free.copy()
    near[5, 2] = 0  # the nearest corridor row is blocked: nothing free before it
    assert free_ahead(SMALL, near, {1}) is None
    assert free_ahead(SMALL, np.zeros((6, 5), np.uint8), {1}) is None
    assert free_ahead(SMALL, free, {1}, max_distance_m=10.0) == pytest.approx(7.5)


def test_free_ahead_corridor_width_and_offset() -> None:
    cmap = np.ones((6, 5), np.uint8)
    cmap[4, 0] = 0  # X = -1.5 m at 7.5 m
    assert free_ahead(SMALL, cmap, {1}) == pytest.approx(15.0)
    assert free_ahead(SMALL, cmap, {1}, corridor_m=3.2) == pytest.approx(7.5)  # |X| <= 1.6 reaches it
    cmap = np.ones((6, 5), np.uint8)
    cmap[3, 3] = 0  # X = +1.5 m at 15 m
    assert free_ahead(SMALL, cmap, {1}, corridor_offset_m=1.5, max_distance_m=20.0) == pytest.approx(15.0)
    with pytest.raises(FreespaceInputError, match="corridor_m"):
        free_ahead(SMALL, cmap, {1}, corridor_m=0.0)
    with pytest.raises(FreespaceInputError, match="corridor_offset_m"):
        free_ahead(SMALL, cmap, {1}, corridor_offset_m=float("nan"))


def test_free_ahead_four_class_ego_lane() -> None:
    # default scheme: 0 background, 1 ego lane, 2 other lanes, 3 obstacle.
    cmap = grid(["00000", "00000", "00100", "01110", "01120", "01110"])
    assert free_ahead(SMALL, cmap, {1}) == pytest.approx(7.5)  # the other lane at (4, 3) leaves the ego lane
    assert free_ahead(SMALL, cmap, {1, 2}) == pytest.approx(15.0)  # drivable: free through the corridor
    cmap[3, 2] = 3  # an obstacle in the ego lane at 15 m
    assert free_ahead(SMALL, cmap, {1, 2}) == pytest.approx(15.0)
    cmap[4, 2] = 3
    assert free_ahead(SMALL, cmap, {1, 2}) == pytest.approx(7.5)


def test_free_ahead_hood() -> None:
    cmap = grid(["00000", "00000", "00100", "11311", "11111", "00000"])  # bottom row: hood
    assert free_ahead(SMALL, cmap, {1}) is None
    assert free_ahead(SMALL, cmap, {1}, bottom_ignore_rows=1) == pytest.approx(15.0)
    with pytest.raises(FreespaceInputError, match="camera's image"):
        free_ahead(SMALL, np.ones((4, 5), np.uint8), {1})


# ----------------------------------------------------------------------------------------------- birdseye_polygon


def shoelace(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_birdseye_polygon_hand_values() -> None:
    poly = birdseye_polygon(SMALL, np.array([3, 3, 3, 3, 3]))
    assert poly.shape == (7, 2) and poly.dtype == np.float64
    # Top: row 3 (15 m), X = 1.5 (u - 2); then the bottom row's corners (5 m, X = +-1.0).
    np.testing.assert_allclose(poly[:5], [[-3.0, 15.0], [-1.5, 15.0], [0.0, 15.0], [1.5, 15.0], [3.0, 15.0]])
    np.testing.assert_allclose(poly[5:], [[1.0, 5.0], [-1.0, 5.0]])
    # A trapezoid: (6 + 2) / 2 * 10 = 40 m^2, clockwise seen with X right, Y up (left to right along the top).
    assert abs(shoelace(poly)) == pytest.approx(40.0)


def test_birdseye_polygon_blocked_and_clipped_columns() -> None:
    poly = birdseye_polygon(SMALL, np.array([6, 4, 0, 4, 6]), max_distance_m=10.0)
    # Blocked columns dip to the bottom row (5 m); column 2 is free to the horizon, clipped at 10 m (X = 0).
    np.testing.assert_allclose(poly[0], [-1.0, 5.0])
    np.testing.assert_allclose(poly[1], [-0.75, 7.5])
    np.testing.assert_allclose(poly[2], [0.0, 10.0])
    np.testing.assert_allclose(poly[4], [1.0, 5.0])
    # With a hood row: the near edge is row 4 (7.5 m); a boundary inside the hood is that near point.
    poly = birdseye_polygon(SMALL, np.array([5, 3, 3, 3, 3]), bottom_row=4)
    np.testing.assert_allclose(poly[0], [-1.5, 7.5])
    np.testing.assert_allclose(poly[-2:], [[1.5, 7.5], [-1.5, 7.5]])


def test_birdseye_polygon_clip_with_roll() -> None:
    c = RoadCamera(PinholeIntrinsics(500.0, 500.0, 320.0, 240.0, 640, 480), 1.4, 0.03, 0.05, 0.02)
    poly = birdseye_polygon(c, np.zeros(640, np.int64), max_distance_m=40.0)
    assert np.isfinite(poly).all()
    np.testing.assert_allclose(poly[:640, 1], 40.0)  # every column free to the horizon: clipped exactly at 40 m


def test_birdseye_polygon_empty_and_errors() -> None:
    assert birdseye_polygon(SMALL, np.full(5, 6)).shape == (0, 2)
    assert birdseye_polygon(SMALL, np.full(5, 3), bottom_row=2).shape == (0, 2)  # near edge on the horizon
    with pytest.raises(FreespaceInputError, match="bottom_row"):
        birdseye_polygon(SMALL, np.full(5, 3), bottom_row=6)
    with pytest.raises(FreespaceInputError, match="max_distance_m"):
        birdseye_polygon(SMALL, np.full(5, 3), max_distance_m=0.0)
