"""The car's hood found in a class map, skipped by measure_free_space, and the reason an empty measurement gives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry import RoadCamera
from freespace.predict.diagnosis import REASON_CODES, detect_hood_rows, explain_empty
from freespace.predict.measure import measure_free_space

# A level camera 1.5 m over the road, 40 x 48 pixels, horizon at row 9.5 (as tests/eval/test_measure.py).
H, W, F, CX, CY, CAM_H = 40, 48, 100.0, 23.5, 9.5, 1.5
CAMERA = RoadCamera(PinholeIntrinsics(F, F, CX, CY, W, H), height_m=CAM_H)
RUN = 2  # detect_hood_rows' run of road rows at H = 40: max(2, H // 100)


def near_edge(v: int) -> float:
    """Near edge of row v's ground footprint straight ahead, metres."""
    return CAM_H * F / (v + 0.5 - CY)


def lane_with_hood(hood: int, top: int = 25) -> np.ndarray:
    """Ego lane (1) from row ``top`` down, background above, the bottom ``hood`` rows background (the hood)."""
    m = np.zeros((H, W), np.uint8)
    m[top:] = 1
    if hood:
        m[H - hood :] = 0
    return m


# --------------------------------------------------------------------------------------------------- detection


def test_a_flat_hood_is_found_with_a_margin_of_one_run():
    assert detect_hood_rows(lane_with_hood(6), (1, 2)) == 6 + RUN
    assert detect_hood_rows(lane_with_hood(0), (1, 2)) == 0  # the road starts at the bottom row


def test_a_hood_bulging_up_in_the_middle_is_found_at_its_highest():
    m = lane_with_hood(4)
    m[H - 9 :, 20:28] = 0  # 9 rows in the middle columns
    assert detect_hood_rows(m, (1, 2)) == 9 + RUN


def test_a_reflection_thinner_than_a_run_is_not_road():
    m = lane_with_hood(8)
    m[H - 4, :] = 1  # one row of road mirrored on the hood
    assert detect_hood_rows(m, (1, 2)) == 8 + RUN
    m[H - 4 : H - 2, :] = 1  # a run of two: taken for road; the hood is the two rows under it
    assert detect_hood_rows(m, (1, 2)) == 2 + RUN


def test_no_hood_without_road_above_the_band_in_the_middle():
    m = np.zeros((H, W), np.uint8)
    m[:, : W // 4] = 1  # road on the left only, an obstacle filling the middle
    m[:, W // 4 :] = 3
    assert detect_hood_rows(m, (1, 2)) == 0
    # a band deeper than max_fraction of the image is not a hood either
    assert detect_hood_rows(lane_with_hood(14, top=15), (1, 2)) == 0  # 14 > 0.3 * 40
    assert detect_hood_rows(lane_with_hood(14, top=15), (1, 2), max_fraction=0.5) == 14 + RUN


def test_detect_hood_rows_errors():
    with pytest.raises(FreespaceInputError, match="integer array"):
        detect_hood_rows(np.zeros((H, W), np.float32), (1,))
    with pytest.raises(FreespaceInputError, match="max_fraction"):
        detect_hood_rows(lane_with_hood(0), (1,), max_fraction=0.9)


# ------------------------------------------------------------------------------------------ measure with a hood


def test_the_hood_blocks_everything_until_it_is_skipped():
    m = lane_with_hood(6)
    plain = measure_free_space(m, CAMERA, ego_available=True)
    assert plain.free_ahead_m is None and (plain.boundary_rows == H).all()
    assert plain.hood_rows == 0 and plain.hood_source == "none"
    assert plain.reason.code == "hood" and "bottom 8 rows" in plain.reason.message
    assert 'set hood_rows to 8 or "auto"' in plain.reason.message
    record = plain.to_dict()
    assert record["reason"] == {"code": "hood", "message": plain.reason.message}
    assert record["hood_rows"] == 0 and record["hood_source"] == "none"
    auto = measure_free_space(m, CAMERA, ego_available=True, hood_rows="auto")
    assert auto.hood_rows == 8 and auto.hood_source == "detected" and auto.reason is None
    assert auto.free_ahead_m == pytest.approx(near_edge(24))  # the lane's end, as with no hood at all
    assert (auto.boundary_rows == 25).all()
    given = measure_free_space(m, CAMERA, ego_available=True, hood_rows=6)
    assert given.hood_source == "given" and given.free_ahead_m == pytest.approx(near_edge(24))
    calibrated = measure_free_space(m, CAMERA.with_hood_rows(7), ego_available=True)
    assert calibrated.hood_source == "calibration" and calibrated.hood_rows == 7
    assert measure_free_space(m, CAMERA.with_hood_rows("auto"), ego_available=True).hood_rows == 8
    too_few = measure_free_space(m, CAMERA, ego_available=True, hood_rows=3)
    assert too_few.reason.code == "hood" and "3 of them skipped" in too_few.reason.message
    with pytest.raises(FreespaceInputError, match="hood_rows"):
        measure_free_space(m, CAMERA, ego_available=True, hood_rows=H)


def test_depth_is_dropped_on_the_hood():
    m = lane_with_hood(6)
    v = np.arange(H, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore"):
        depth = np.where(v > CY, CAM_H * F / (v - CY), 0.0) * np.ones((1, W))  # a level camera over flat ground
    depth[H - 6 :] = 1.0  # the hood, a metre from the camera, not free
    blind = measure_free_space(m, CAMERA, ego_available=True, hood_rows=0, depth_m=depth)
    assert blind.free_ahead_depth_m is None  # blocked by the hood before anything free
    out = measure_free_space(m, CAMERA, ego_available=True, hood_rows="auto", depth_m=depth)
    assert out.hood_rows == 8 and out.free_ahead_depth_m == pytest.approx(CAM_H * F / (24 - CY), rel=1e-6)


# ----------------------------------------------------------------------------------------------------- reasons


def _reason(class_map, camera=CAMERA, ego=True, **kwargs):
    return measure_free_space(class_map, camera, ego_available=ego, **kwargs).reason


def test_each_reason():
    assert _reason(lane_with_hood(0)) is None
    assert _reason(np.zeros((H, W), np.uint8)).code == "no_drivable"
    looking_up = RoadCamera(PinholeIntrinsics(F, F, CX, CY, W, H), height_m=CAM_H, pitch_rad=-math.radians(40))
    r = _reason(lane_with_hood(0), looking_up)
    assert r.code == "horizon_below_image" and "pitch_deg (-40.00" in r.message
    low = np.zeros((H, W), np.uint8)
    low[H - 5 :] = 1
    r = _reason(low, hood_rows=6)
    assert r.code == "hood_covers_road" and "6 bottom rows" in r.message
    wall = np.zeros((H, W), np.uint8)
    wall[H - 5 :] = 3  # an obstacle across the bottom, road only on the far left above it
    wall[20 : H - 5, :4] = 1
    assert _reason(wall).code == "blocked_at_bottom"
    others = np.zeros((H, W), np.uint8)
    others[25:] = 2
    r = _reason(others)
    assert r.code == "no_ego_lane"
    blocked = lane_with_hood(0)
    blocked[H - 3 :, 18:30] = 3  # an obstacle right ahead, in the corridor's lowest rows
    r = _reason(blocked)
    assert r.code == "blocked_ahead" and "starts on an obstacle" in r.message and "1.8 m corridor" in r.message
    binary = lane_with_hood(0)
    binary[H - 3 :, 18:30] = 0
    assert "ground that is not drivable" in _reason(binary, ego=False).message
    assert {"hood", "no_drivable", "blocked_ahead"} <= set(REASON_CODES)


def test_explain_empty_is_none_when_both_were_measured():
    rows = np.full(W, 25)
    assert explain_empty(lane_with_hood(0), CAMERA, ego_available=True, free_ahead_m=10.0, boundary_rows=rows) is None
    r = explain_empty(lane_with_hood(0), CAMERA, ego_available=True, free_ahead_m=10.0, boundary_rows=np.full(W, H))
    assert r is not None
