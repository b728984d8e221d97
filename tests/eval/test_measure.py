"""measure_free_space and draw_measurement on hand-made class maps and a hand-made level camera."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from freespace.core.annotate import font_size
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.drive.labels import SCHEMES
from freespace.geometry import RoadCamera, pixel_to_ground
from freespace.predict.measure import (
    BOUNDARY_COLOUR,
    RING_COLOUR,
    FusionRule,
    depth_free_ahead,
    depth_ground_distance,
    draw_measurement,
    format_free_ahead,
    fuse_distances,
    measure_free_space,
    ring_labels,
    ring_points,
    standard_class_map,
)

# A level camera 1.5 m over the road, 40 x 48 pixels, horizon at row 9.5: row v sees the road at h fy / (v - cy);
# its pixels' footprints start at their near edge, row v + 0.5 (free_ahead stops there at a non-free pixel).
H, W, F, CX, CY, CAM_H = 40, 48, 100.0, 23.5, 9.5, 1.5
CAMERA = RoadCamera(PinholeIntrinsics(F, F, CX, CY, W, H), height_m=CAM_H)


def distance(v: float) -> float:
    """Flat-ground distance of row v straight ahead for the level camera, metres."""
    return CAM_H * F / (v - CY)


def near_edge(v: int) -> float:
    """Near edge of row v's ground footprint (its bottom corners, row v + 0.5) for the level camera, metres."""
    return CAM_H * F / (v + 0.5 - CY)


def ego_map(top: int = 25) -> np.ndarray:
    """Ego lane (1) from row ``top`` down over the whole width, background above."""
    m = np.zeros((H, W), np.uint8)
    m[top:] = 1
    return m


def test_free_ahead_in_the_ego_lane_is_the_closed_form():
    m = measure_free_space(ego_map(25), CAMERA, ego_available=True)
    # the nearest non-free corridor pixel is row 24, just above the lane's end: its footprint starts at 10 m
    assert m.free_ahead_m == pytest.approx(near_edge(24), rel=1e-9) and near_edge(24) == pytest.approx(10.0)
    assert m.boundary_rows.dtype == np.int64 and m.boundary_rows.shape == (W,)
    assert (m.boundary_rows == 25).all()
    np.testing.assert_allclose(m.geometry_m, distance(25), rtol=1e-9)  # level camera: one row, one distance
    assert m.ego_available and m.free_ids == (1, 2) and m.depth_distance_m is None


def test_other_lanes_bound_the_boundary_not_free_ahead():
    cmap = ego_map(25)
    cmap[20:25] = 2  # other lanes beyond the ego lane's end: drivable, not the ego lane
    m = measure_free_space(cmap, CAMERA, ego_available=True)
    assert m.free_ahead_m == pytest.approx(near_edge(24))
    assert (m.boundary_rows == 20).all()
    # read as a binary map, class 2 is not drivable at all
    b = measure_free_space(cmap, CAMERA, ego_available=False)
    assert (b.boundary_rows == 25).all() and b.free_ids == (1,)


def test_binary_corridor_width_decides_what_blocks():
    cmap = ego_map(25)  # binary: 1 drivable
    cmap[32, 40] = 0  # a small obstacle 6.7 m ahead, 1.1 m to the right of the camera
    lateral = (40 - CX) / F * distance(32)
    inner = (40 - 0.5 - CX) / F * near_edge(32)  # its footprint's inner edge: corner (39.5, 32.5), 1.04 m
    assert 0.9 < inner < lateral < 1.5
    narrow = measure_free_space(cmap, CAMERA, ego_available=False, corridor_m=1.8)
    assert narrow.free_ahead_m == pytest.approx(near_edge(24))  # outside the 1.8 m corridor
    # 2.15 m (|X| <= 1.075): its centre is outside, its footprint reaches in
    assert 2 * inner < 2.15 < 2 * lateral
    grazing = measure_free_space(cmap, CAMERA, ego_available=False, corridor_m=2.15)
    assert grazing.free_ahead_m == pytest.approx(near_edge(32))
    wide = measure_free_space(cmap, CAMERA, ego_available=False, corridor_m=3.0)
    assert wide.free_ahead_m == pytest.approx(near_edge(32))
    assert wide.boundary_rows[40] == 33 and wide.geometry_m[40] == pytest.approx(distance(33))


def test_nothing_free_gives_null():
    m = measure_free_space(np.zeros((H, W), np.uint8), CAMERA, ego_available=True)
    assert m.free_ahead_m is None and m.nearest_boundary_m() is None
    assert (m.boundary_rows == H).all() and np.isnan(m.geometry_m).all()
    d = m.to_dict()
    assert d["free_ahead_m"] is None and all(c["row"] is None and c["distance_m"] is None for c in d["boundary"])


def test_free_up_to_the_horizon_has_a_row_but_no_distance():
    cmap = ego_map(25)
    cmap[5:, 0] = 1  # column 0 free up to row 5, above the horizon (9.5)
    m = measure_free_space(cmap, CAMERA, ego_available=True)
    assert m.boundary_rows[0] == 5 and math.isnan(m.geometry_m[0])
    entry = m.to_dict()["boundary"][0]
    assert entry == {"column": 0, "row": 5, "distance_m": None, "beyond_range": True}  # free to the horizon


def test_hood_rows_are_skipped():
    cmap = ego_map(25)
    cmap[36:] = 0  # the hood, not road
    assert measure_free_space(cmap, CAMERA, ego_available=True).free_ahead_m is None
    m = measure_free_space(cmap, CAMERA, ego_available=True, bottom_ignore_rows=4)
    assert m.free_ahead_m == pytest.approx(near_edge(24)) and (m.boundary_rows == 25).all()


def test_json_shape():
    m = measure_free_space(ego_map(25), CAMERA, ego_available=True)
    d = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    assert set(d) >= {"free_ahead_m", "ego_available", "corridor_m", "image_size", "boundary", "nearest_boundary_m"}
    assert d["image_size"] == [H, W] and d["corridor_m"] == 1.8 and d["free_ahead_basis"] == "ego_lane"
    assert d["free_ahead_m"] == round(near_edge(24), 3) and d["fusion"] is None
    assert len(d["boundary"]) == W
    assert d["boundary"][7] == {"column": 7, "row": 25, "distance_m": round(distance(25), 3), "beyond_range": False}


def unbounded_dict(cmap, kwargs):
    return measure_free_space(cmap, CAMERA, **kwargs, max_distance_m=None).to_dict()


def test_free_to_the_horizon_is_bounded_by_the_range_limit():
    cmap = ego_map(10)  # ego lane from row 10 (300 m on flat ground) down: nothing ends it
    wide = {"ego_available": True, "corridor_m": 3.2}  # |X| <= 1.6 m holds row 10's centres (X = +-1.5 m)
    m = measure_free_space(cmap, CAMERA, **wide)  # the default limit, 100 m: row 11 sees 100 m, row 12 60 m
    assert m.free_ahead_m <= 100.0 and m.free_ahead_m >= distance(12) - 1e-9
    assert m.free_ahead_ended is False and m.max_distance_m == 100.0
    d = m.to_dict()
    assert d["free_ahead_ended"] is False and d["max_distance_m"] == 100.0
    # every column's boundary is row 10's 300 m: reported, and flagged as past the 100 m range
    assert all(c["beyond_range"] and c["distance_m"] == round(distance(10), 3) for c in d["boundary"])
    assert not any(c["beyond_range"] for c in unbounded_dict(cmap, wide)["boundary"])
    unbounded = measure_free_space(cmap, CAMERA, **wide, max_distance_m=None)
    assert unbounded.free_ahead_m == pytest.approx(distance(10)) and unbounded.free_ahead_ended is False
    assert unbounded.to_dict()["max_distance_m"] is None
    near = measure_free_space(cmap, CAMERA, **wide, max_distance_m=120.0)
    assert near.free_ahead_m == pytest.approx(distance(11)) and distance(11) <= 120.0 < distance(10)
    ended = measure_free_space(ego_map(25), CAMERA, ego_available=True)
    assert ended.free_ahead_ended is True and ended.to_dict()["free_ahead_ended"] is True
    assert format_free_ahead(near.free_ahead_m, near.free_ahead_ended) == "at least 100.0 m"
    assert format_free_ahead(ended.free_ahead_m, ended.free_ahead_ended) == "10.0 m"
    assert format_free_ahead(None, False) == "none"
    with pytest.raises(FreespaceInputError, match="max_distance_m"):
        measure_free_space(cmap, CAMERA, ego_available=True, max_distance_m=0.0)


def test_depth_free_ahead_range_limit():
    # a level camera over a flat road: a road pixel's depth is its distance ahead
    rows = np.arange(H, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore"):
        z = np.where(rows > CY, CAM_H * F / (rows - CY), 0.0) * np.ones((1, W))
    cmap = ego_map(10)
    assert depth_free_ahead(CAMERA, cmap, z, {1}, 3.2) == pytest.approx(distance(10))
    assert depth_free_ahead(CAMERA, cmap, z, {1}, 3.2, max_distance_m=120.0) == pytest.approx(distance(11))
    m = measure_free_space(cmap, CAMERA, ego_available=True, corridor_m=3.2, depth_m=z, max_distance_m=120.0)
    assert m.free_ahead_depth_m == pytest.approx(distance(11))


# --------------------------------------------------------------------------------------------------- depth


def test_depth_distance_and_fusion_rule():
    # Flat road: for a level camera a road pixel's depth z equals its longitudinal distance.
    rows = np.arange(H, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore"):
        flat = np.where(rows > CY, CAM_H * F / (rows - CY), np.nan) * np.ones((1, W))
    cmap = ego_map(25)
    cmap[10:, 30:] = 1  # columns 30.. free up to row 10: 150 m away, beyond the geometry's trusted range
    m = measure_free_space(cmap, CAMERA, ego_available=True, depth_m=flat)
    np.testing.assert_allclose(m.depth_distance_m, m.geometry_m, rtol=1e-9)
    assert list(m.fused_source[:30]) == ["geometry"] * 30  # 9.7 m: geometry
    assert list(m.fused_source[30:]) == ["depth"] * (W - 30)  # 150 m: depth
    # a depth map 50 % farther than flat ground (an uphill road seen as flat): depth wins where they disagree
    m2 = measure_free_space(cmap, CAMERA, ego_available=True, depth_m=1.5 * flat)
    assert set(m2.fused_source.tolist()) == {"depth"}
    np.testing.assert_allclose(m2.fused_m, 1.5 * m.geometry_m, rtol=1e-9)
    d = m2.to_dict()
    assert d["fusion"] == {"geometry_trust_m": 20.0, "max_disagreement": 0.25}
    fields = {"column", "row", "distance_m", "beyond_range", "depth_distance_m", "fused_distance_m", "fused_source"}
    assert set(d["boundary"][0]) == fields


def test_fuse_distances_by_hand():
    nan = float("nan")
    g = np.array([5.0, 30.0, nan, 5.0, nan, 12.0])
    d = np.array([5.5, 33.0, 40.0, 10.0, nan, nan])
    fused, source = fuse_distances(g, d, FusionRule(geometry_trust_m=20.0, max_disagreement=0.25))
    np.testing.assert_array_equal(fused, [5.0, 33.0, 40.0, 10.0, nan, 12.0])
    assert source.tolist() == ["geometry", "depth", "depth", "depth", None, "geometry"]
    with pytest.raises(FreespaceInputError, match="positive number"):
        FusionRule(max_disagreement=0)


def test_depth_ground_distance_of_a_pitched_camera_matches_flat_ground():
    camera = RoadCamera(PinholeIntrinsics(F, F, CX, CY, W, H), height_m=CAM_H, pitch_rad=math.radians(4.0))
    v, u = np.meshgrid(np.arange(H, dtype=np.float64), np.arange(W, dtype=np.float64), indexing="ij")
    x, y = pixel_to_ground(camera, u, v)
    p_cam = camera.rotation.T @ np.stack([x, y, np.full_like(x, -CAM_H)]).reshape(3, -1)  # road point - centre
    z = p_cam[2].reshape(H, W)  # depth along the optical axis; NaN above the horizon
    got = depth_ground_distance(camera, z)
    ok = np.isfinite(y)
    np.testing.assert_allclose(got[ok], y[ok], rtol=1e-9)
    assert np.isnan(got[~ok]).all()
    with pytest.raises(FreespaceInputError, match="depth_m must be a float"):
        depth_ground_distance(camera, np.zeros((H, W + 1)))


# --------------------------------------------------------------------------------------------------- drawing


def test_rings_are_drawn_at_their_rows_for_a_level_camera():
    # 160 x 120, horizon at row 40, camera 2 m up: the ring of radius r crosses the centre column at 40 + 200 / r.
    camera = RoadCamera(PinholeIntrinsics(100.0, 100.0, 80.0, 40.0, 160, 120), height_m=2.0)
    image = np.zeros((120, 160, 3), np.uint8)
    cmap = np.zeros((120, 160), np.uint8)
    cmap[100:] = 1
    m = measure_free_space(cmap, camera, ego_available=True)
    picture = draw_measurement(image, cmap, m, camera, SCHEMES["default"])
    assert picture.shape == (120, 160, 3) and picture.dtype == np.uint8
    white = (picture == RING_COLOUR).all(axis=2)
    assert white[60, 80] and not white[55, 80] and not white[70, 80]  # 10 m
    # 20 m (row 50) is left out: its label finds no room between it and the 10 m ring (10 px)
    assert [r for r, _ in ring_labels(camera, 10.0, 100.0, font_size(120))] == [10.0]
    assert not white[50, 80]
    # off the centre line: the 10 m ring at X = 5 m, Y = 8.66 m
    u, v = ring_points(camera, 10.0)
    uu, vv = 80 + 100 * 5 / math.sqrt(75), 40 + 200 / math.sqrt(75)
    assert np.nanmin(np.hypot(u - uu, v - vv)) < 1.0
    assert white[round(vv) - 1 : round(vv) + 2, round(uu) - 1 : round(uu) + 2].any()
    # the boundary (row 100) in red, the caption in the top-left corner on black
    red = (picture == BOUNDARY_COLOUR).all(axis=2)
    assert red[100, 10:150].all()
    caption = picture[2:16, 2:150]
    assert caption.max() > 200 and (caption == 0).all(axis=2).any()  # antialiased white text on black


def test_draw_checks_sizes():
    m = measure_free_space(ego_map(25), CAMERA, ego_available=True)
    with pytest.raises(FreespaceInputError, match="sizes differ"):
        draw_measurement(np.zeros((H + 1, W, 3), np.uint8), ego_map(25), m, CAMERA, SCHEMES["default"])


# --------------------------------------------------------------------------------------------------- others


def test_standard_class_map_of_each_scheme():
    ids = np.array([[0, 1, 2, 3, 255]], np.uint8)
    got, ego = standard_class_map(ids, SCHEMES["default"])
    assert ego and got.tolist() == [[0, 1, 2, 3, 0]]
    got, ego = standard_class_map(np.array([[0, 1, 255]], np.uint8), SCHEMES["binary"])
    assert not ego and got.tolist() == [[0, 1, 0]]
    got, ego = standard_class_map(np.array([[0, 1, 2]], np.uint8), SCHEMES["drivable_obstacles"])
    assert not ego and got.tolist() == [[0, 1, 0]]


def test_measure_errors():
    with pytest.raises(FreespaceInputError, match="camera's image is 40 x 48"):
        measure_free_space(np.zeros((H, W + 2), np.uint8), CAMERA, ego_available=True)
    with pytest.raises(FreespaceInputError, match="integer array"):
        measure_free_space(np.zeros((H, W)), CAMERA, ego_available=True)
    with pytest.raises(FreespaceInputError, match="corridor_m"):
        measure_free_space(ego_map(), CAMERA, ego_available=True, corridor_m=0)
    with pytest.raises(FreespaceInputError, match="bottom_ignore_rows"):
        measure_free_space(ego_map(), CAMERA, ego_available=True, bottom_ignore_rows=H + 1)
