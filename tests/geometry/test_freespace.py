"""Free-space boundary, its distances, the free distance ahead and the bird's-eye polygon on hand-made maps.

The small camera used throughout: 5 x 6 pixels, fx = fy = 10, cx = 2, cy = 2, h = 1.5 m, level. Row v is
``15 / (v - 2)`` metres ahead (row 3: 15 m, row 4: 7.5 m, row 5: 5 m; rows 0..2 at or above the horizon) and
column u is ``Y (u - 2) / 10`` metres to the right. A pixel's ground footprint (its corners u +- 0.5, v +- 0.5 on
the road) spans ``15 / (v - 1.5)`` (its near edge) to ``15 / (v - 2.5)`` metres ahead (row 3: 10..30 m, row 4:
6..10 m, row 5: 4.29..6 m) and ``X = Y (u - 2 +- 0.5) / 10`` across.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import RoadCamera
from freespace.geometry.freespace import (
    birdseye_polygon,
    boundary_distances,
    free_ahead,
    free_ahead_extent,
    free_boundary,
)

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
# Corridor 1.8 m (|X| <= 0.9). A pixel counts when its footprint overlaps it: row 5 all columns (column 0 reaches
# X = -0.15 * 15 / 3.5 = -0.64 m), row 4 columns 1..3 (columns 0 and 4 end at X = -+0.15 * 6 = -+0.9 m, touching
# it: left out of the tests), row 3 columns 1..3 (column 0: X <= -1.5 m). A non-free one stops the free space at
# its near edge; with nothing blocking, the farthest free pixel centre in the strip is returned.


def test_free_ahead_binary() -> None:
    free = np.ones((6, 5), np.uint8)
    assert free_ahead(SMALL, free, {1}) == pytest.approx(15.0)  # nothing blocks: farthest free centre in the strip
    blocked = free.copy()
    blocked[4, 3] = 0  # centre X = +0.75 m at 7.5 m
    assert free_ahead(SMALL, blocked, {1}) == pytest.approx(15 / 2.5)  # its near edge (row 4.5): 6 m
    outside = free.copy()
    outside[3, 0] = 0  # footprint X <= -1.5 m (10..30 m): outside
    outside[3, 4] = 0  # footprint X >= +1.5 m: outside
    assert free_ahead(SMALL, outside, {1}) == pytest.approx(15.0)
    side = free.copy()
    side[5, 0] = 0  # centre X = -1.0 m, outside, but its footprint reaches X = -0.64 m at its near edge, 4.29 m
    assert free_ahead(SMALL, side, {1}) is None  # no free centre nearer than 15 / 3.5 m
    near = free.copy()
    near[5, 2] = 0  # the nearest corridor row is blocked: nothing free before it
    assert free_ahead(SMALL, near, {1}) is None
    assert free_ahead(SMALL, np.zeros((6, 5), np.uint8), {1}) is None
    assert free_ahead(SMALL, free, {1}, max_distance_m=10.0) == pytest.approx(7.5)
    # whether the end was seen: not where nothing blocks (a lower bound), yes at a block
    assert free_ahead_extent(SMALL, free, {1}) == (pytest.approx(15.0), False)
    assert free_ahead_extent(SMALL, free, {1}, max_distance_m=10.0) == (pytest.approx(7.5), False)
    assert free_ahead_extent(SMALL, blocked, {1}) == (pytest.approx(6.0), True)
    assert free_ahead_extent(SMALL, near, {1}) == (None, True)
    assert free_ahead_extent(SMALL, np.full((6, 5), 1, np.uint8), {2}) == (None, True)


def test_free_ahead_corridor_width_and_offset() -> None:
    cmap = np.ones((6, 5), np.uint8)
    cmap[4, 0] = 0  # centre X = -1.5 m at 7.5 m; footprint X -2.5..-0.9 m (corner u = 0.5, v = 4.5: X = -0.15 * 6)
    assert free_ahead(SMALL, cmap, {1}, corridor_m=1.78) == pytest.approx(15.0)  # |X| <= 0.89 misses it
    assert free_ahead(SMALL, cmap, {1}, corridor_m=1.82) == pytest.approx(6.0)  # |X| <= 0.91 reaches its near edge
    assert free_ahead(SMALL, cmap, {1}, corridor_m=3.2) == pytest.approx(6.0)  # |X| <= 1.6 reaches its centre too
    cmap = np.ones((6, 5), np.uint8)
    cmap[3, 4] = 0  # centre X = +3 m at 15 m; footprint X +1.5..+7.5 m over 10..30 m
    assert free_ahead(SMALL, cmap, {1}, max_distance_m=20.0) == pytest.approx(15.0)  # outside |X| <= 0.9
    # X in 0.6..2.4 m reaches it; the nearer rows' footprints overlap that corridor too (row 5 column 4: 0.64..1.5 m)
    assert free_ahead(SMALL, cmap, {1}, corridor_offset_m=1.5, max_distance_m=20.0) == pytest.approx(10.0)
    with pytest.raises(FreespaceInputError, match="corridor_m"):
        free_ahead(SMALL, cmap, {1}, corridor_m=0.0)
    with pytest.raises(FreespaceInputError, match="corridor_offset_m"):
        free_ahead(SMALL, cmap, {1}, corridor_offset_m=float("nan"))


def test_free_ahead_four_class_ego_lane() -> None:
    # default scheme: 0 background, 1 ego lane, 2 other lanes, 3 obstacle.
    cmap = grid(["00000", "00000", "00100", "01110", "01120", "01110"])
    # The lane is 3 pixels, 1.29 m, wide at its near edge (4.29 m): a 1.8 m corridor does not fit in it, the
    # background footprints at (5, 0) and (5, 4) reach X = -+0.64 m there.
    assert free_ahead(SMALL, cmap, {1}) is None
    assert free_ahead(SMALL, cmap, {1, 2}) is None
    # 1.2 m (|X| <= 0.6): columns 1..3 of rows 3..5 (row 5 columns 0 and 4 end at -+0.64 m, row 4's at -+0.9 m).
    assert free_ahead(SMALL, cmap, {1}, 1.2) == pytest.approx(15 / 2.5)  # the other lane at (4, 3): row 4's near edge
    assert free_ahead(SMALL, cmap, {1, 2}, 1.2) == pytest.approx(15.0)  # drivable: free through the corridor
    cmap[3, 2] = 3  # an obstacle in the ego lane at 15 m: its footprint from 10 m
    assert free_ahead(SMALL, cmap, {1, 2}, 1.2) == pytest.approx(15 / 1.5)
    cmap[4, 2] = 3
    assert free_ahead(SMALL, cmap, {1, 2}, 1.2) == pytest.approx(15 / 2.5)


def test_free_ahead_hood() -> None:
    cmap = grid(["00000", "00000", "00100", "11311", "11111", "00000"])  # bottom row: hood
    assert free_ahead(SMALL, cmap, {1}) is None
    # The obstacle at (3, 2), 15 m: its footprint from row 3.5, 10 m.
    assert free_ahead(SMALL, cmap, {1}, bottom_ignore_rows=1) == pytest.approx(15 / 1.5)
    with pytest.raises(FreespaceInputError, match="camera's image"):
        free_ahead(SMALL, np.ones((4, 5), np.uint8), {1})


# A level camera 1.5 m up, 320 x 200 pixels, f = 1000: rows 10.5 and below (the horizon is row 9.5) hold whole
# footprints, about 1 cm across and 10 cm long at 12 m. Pixel corner (u, v) is on the road at Y = 1500 / (v - 9.5),
# X = Y (u - 159.5) / 1000.
LANE_CAM = RoadCamera(PinholeIntrinsics(1000.0, 1000.0, 159.5, 9.5, 320, 200), 1.5)


@pytest.mark.parametrize(("edge_m", "angle_deg", "side"), [(12.0, 3.0, 1.0), (25.0, 1.0, -1.0), (8.3, 6.0, 1.0)])
def test_free_ahead_finds_a_shallow_lane_edge_at_the_first_pixel_it_touches(
    edge_m: float, angle_deg: float, side: float
) -> None:
    """A lane edge crossing the corridor's edge at a shallow angle: never found late.

    The ego lane is the road between X = -3.5 side and the straight edge ``side X = 0.9 + s (edge_m - Y)``
    (s = tan angle): it crosses the corridor's edge side X = 0.9 at Y = edge_m, the true free distance. A pixel is
    labelled ego lane only when its whole footprint is in the lane (all four corners: footprint and lane are
    convex), background when any of it is not.
    """
    s = math.tan(math.radians(angle_deg))
    h, w = LANE_CAM.shape
    f, cx, cy, cam_h = 1000.0, 159.5, 9.5, 1.5
    cv = np.arange(h + 1, dtype=np.float64)[:, None] - 0.5  # corner rows and columns
    cu = np.arange(w + 1, dtype=np.float64)[None, :] - 0.5
    with np.errstate(divide="ignore"):
        corner_y = np.where(cv > cy, cam_h * f / (cv - cy), np.nan) * np.ones_like(cu)
    corner_x = side * corner_y * (cu - cx) / f  # side X: the lane's edge on the positive side
    in_lane = (corner_x >= -3.5) & (corner_x <= 0.9 + s * (edge_m - corner_y))  # False for NaN (above the horizon)
    ego = in_lane[:-1, :-1] & in_lane[:-1, 1:] & in_lane[1:, :-1] & in_lane[1:, 1:]
    cmap = np.where(ego, 1, 0).astype(np.uint8)
    got = free_ahead(LANE_CAM, cmap, {1})
    assert got is not None and got <= edge_m  # never long
    # Exactly the first pixel touched: the nearest footprint that overlaps |X| <= 0.9 and is not all lane; its
    # near edge is its bottom corners' Y (level camera).
    corners = np.stack([corner_x[:-1, :-1], corner_x[:-1, 1:], corner_x[1:, :-1], corner_x[1:, 1:]])
    overlap = (corners.min(axis=0) <= 0.9) & (corners.max(axis=0) >= -0.9)
    touched = overlap & ~ego & (np.arange(h)[:, None] > cy)  # pixel centres below the horizon
    assert got == pytest.approx(float(corner_y[1:, :-1][touched].min()), rel=1e-12)
    # Short by less than one pixel footprint along the edge: the lateral extent of a footprint on the corridor's
    # edge near the truth (its width Y / f plus its sides' slant, 0.9 / Y over its length, one row) over the slope,
    # plus one row (10 % margin: the touched footprint is nearer, and smaller).
    row_m = edge_m**2 / (cam_h * f)
    extent_m = edge_m / f + 0.9 / edge_m * row_m
    assert edge_m - got < 1.1 * (extent_m / s + row_m)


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
