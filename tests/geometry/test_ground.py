"""Flat-ground projection against hand-computed pixels, roll, the horizon, and the pitch-error table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import RoadCamera
from freespace.geometry.ground import (
    format_pitch_sensitivity,
    ground_distance,
    ground_to_pixel,
    horizon_row,
    pitch_error_sensitivity,
    pixel_to_ground,
)

K720 = PinholeIntrinsics(1000.0, 1000.0, 640.0, 360.0, 1280, 720)


def cam(pitch_deg: float = 0.0, roll_deg: float = 0.0, yaw_deg: float = 0.0, h: float = 1.5) -> RoadCamera:
    return RoadCamera(K720, h, math.radians(pitch_deg), math.radians(roll_deg), math.radians(yaw_deg))


def project_by_hand(c: RoadCamera, x: float, y: float) -> tuple[float, float]:
    """Road point (x, y, 0) -> pixel, by plain trigonometry (independent of the module's matrices)."""
    # Relative to a level camera: right x, down h, forward y; then yaw (turn right), pitch (tilt down), roll.
    right, down, fwd = x, c.height_m, y
    cy_, sy = math.cos(c.yaw_rad), math.sin(c.yaw_rad)
    right, fwd = right * cy_ - fwd * sy, right * sy + fwd * cy_
    cp, sp = math.cos(c.pitch_rad), math.sin(c.pitch_rad)
    down, fwd = down * cp - fwd * sp, down * sp + fwd * cp
    cr, sr = math.cos(c.roll_rad), math.sin(c.roll_rad)
    right, down = right * cr + down * sr, -right * sr + down * cr
    k = c.intrinsics
    return k.cx + k.fx * right / fwd, k.cy + k.fy * down / fwd


def test_level_camera_hand_values() -> None:
    c = cam()
    # Row cy + 100 with fy = 1000 is 0.1 below the axis: 1.5 m / 0.1 = 15 m; column cx + 200 is 0.2 right: 3 m.
    x, y = pixel_to_ground(c, 840.0, 460.0)
    assert (float(x), float(y)) == pytest.approx((3.0, 15.0))
    u, v = ground_to_pixel(c, 3.0, 15.0)
    assert (float(u), float(v)) == pytest.approx((840.0, 460.0))
    grid = ground_distance(c)
    assert grid.longitudinal.shape == grid.lateral.shape == (720, 1280)
    assert grid.longitudinal.dtype == np.float64
    assert grid.longitudinal[460, 840] == pytest.approx(15.0) and grid.lateral[460, 840] == pytest.approx(3.0)
    assert grid.longitudinal[719, 640] == pytest.approx(1.5 * 1000 / 359)
    # Rows at and above the horizon (row 360 exactly, pitch 0) have no ground point.
    assert np.isnan(grid.longitudinal[:361]).all() and np.isnan(grid.lateral[:361]).all()
    assert np.isfinite(grid.longitudinal[361:]).all() and (grid.longitudinal[361:] > 0).all()
    assert grid.longitudinal[361, 0] == pytest.approx(1500.0)


def test_pitched_camera_against_trig() -> None:
    c = cam(pitch_deg=5.0)
    # Independently: 20 m ahead is atan(1.5 / 20) = 4.29 deg below the horizontal, 0.71 deg above the 5 deg axis.
    v_expected = 360.0 + 1000.0 * math.tan(math.atan(1.5 / 20.0) - math.radians(5.0))
    u, v = ground_to_pixel(c, 0.0, 20.0)
    assert float(u) == pytest.approx(640.0) and float(v) == pytest.approx(v_expected)
    # The closed form Z = h / tan(theta + atan((v - cy) / fy)) for the same row.
    _, y = pixel_to_ground(c, 640.0, v_expected)
    assert float(y) == pytest.approx(20.0)
    assert float(pixel_to_ground(c, 640.0, 500.0)[1]) == pytest.approx(
        1.5 / math.tan(math.radians(5) + math.atan(0.14))
    )
    for x, y in [(2.0, 10.0), (-3.5, 42.0), (0.4, 6.0)]:
        assert np.allclose(ground_to_pixel(c, x, y), project_by_hand(c, x, y))


@pytest.mark.parametrize(("pitch", "roll", "yaw"), [(0.0, 3.0, 0.0), (2.0, -4.0, 0.0), (1.5, 2.0, 7.0)])
def test_roll_and_yaw_against_trig(pitch: float, roll: float, yaw: float) -> None:
    c = cam(pitch, roll, yaw)
    for x, y in [(2.0, 10.0), (-1.0, 25.0), (0.0, 8.0)]:
        u, v = project_by_hand(c, x, y)
        assert np.allclose(ground_to_pixel(c, x, y), (u, v), atol=1e-9)
        gx, gy = pixel_to_ground(c, u, v)
        assert (float(gx), float(gy)) == pytest.approx((x, y), abs=1e-9)


def test_roll_hand_value() -> None:
    # Pitch 0, roll 3 deg: the point 2 m right, 10 m ahead sits at right = 2 cos r + 1.5 sin r, down =
    # -2 sin r + 1.5 cos r in the rolled camera, z = 10.
    c = cam(roll_deg=3.0)
    r = math.radians(3.0)
    u, v = ground_to_pixel(c, 2.0, 10.0)
    assert float(u) == pytest.approx(640 + 100 * (2 * math.cos(r) + 1.5 * math.sin(r)))
    assert float(v) == pytest.approx(360 + 100 * (-2 * math.sin(r) + 1.5 * math.cos(r)))


def test_yaw_hand_value() -> None:
    # Yaw 10 deg right, pitch 0: a road point on the optical axis' vertical plane projects to column cx, at row
    # cy + fy h / range, range along the axis = Y / cos(yaw).
    c = cam(yaw_deg=10.0)
    y = 12.0
    u, v = ground_to_pixel(c, y * math.tan(math.radians(10.0)), y)
    assert float(u) == pytest.approx(640.0) and float(v) == pytest.approx(
        360 + 1000 * 1.5 / (y / math.cos(math.radians(10)))
    )


def test_horizon_row_and_nan() -> None:
    c = cam(pitch_deg=2.0)
    expected = 360 - 1000 * math.tan(math.radians(2.0))  # 325.08
    assert float(horizon_row(c, 100.0)) == pytest.approx(expected)
    grid = ground_distance(c)
    assert np.isnan(grid.longitudinal[:326]).all() and np.isfinite(grid.longitudinal[326:]).all()
    # Roll: the horizon is a line rising toward the right (roll > 0).
    c = cam(pitch_deg=1.0, roll_deg=5.0)
    u = np.array([0.0, 640.0, 1279.0])
    h = horizon_row(c, u)
    p, r = math.radians(1.0), math.radians(5.0)
    np.testing.assert_allclose(h, 360 - 1000 * (math.tan(p) / math.cos(r) + math.tan(r) * (u - 640) / 1000))
    assert h[0] > h[2]
    grid = ground_distance(c)
    for col in (0, 640, 1279):
        first = math.floor(h[u.tolist().index(col)]) + 1  # first row strictly below the horizon
        assert np.isnan(grid.longitudinal[:first, col]).all()
        assert np.isfinite(grid.longitudinal[first:, col]).all()
    # On the horizon exactly: no ground (NaN), never a huge or negative distance.
    assert np.isnan(pixel_to_ground(c, 640.0, float(horizon_row(c, 640.0)))[1])
    # Just below it: far, finite, positive.
    assert float(pixel_to_ground(c, 640.0, float(horizon_row(c, 640.0)) + 1e-3)[1]) > 1e4


def test_max_distance_and_behind_camera() -> None:
    c = cam()
    grid = ground_distance(c, max_distance_m=50.0)
    assert np.nanmax(grid.longitudinal) <= 50.0
    # Row 390 is 1.5 * 1000 / 30 = 50 m away (kept: <= 50), row 389 51.7 m (dropped).
    assert np.isfinite(grid.longitudinal[390]).all() and np.isnan(grid.longitudinal[389]).all()
    u, v = ground_to_pixel(c, 0.0, -5.0)  # behind the camera
    assert np.isnan(u) and np.isnan(v)
    with pytest.raises(FreespaceInputError, match="max_distance_m"):
        ground_distance(c, max_distance_m=-1.0)
    with pytest.raises(FreespaceInputError, match="RoadCamera"):
        ground_distance(K720)  # type: ignore[arg-type]


def test_round_trip_random_pixels() -> None:
    c = cam(3.0, -2.0, 4.0)
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 1279, 200)
    v = rng.uniform(horizon_row(c, u) + 1.0, 719)
    x, y = pixel_to_ground(c, u, v)
    assert np.isfinite(x).all() and (y > 0).all()
    uu, vv = ground_to_pixel(c, x, y)
    np.testing.assert_allclose(uu, u, atol=1e-7)
    np.testing.assert_allclose(vv, v, atol=1e-7)


def test_pitch_error_sensitivity_closed_form() -> None:
    c = cam(pitch_deg=0.0)
    rows = pitch_error_sensitivity(c)
    assert [r.distance_m for r in rows] == [10.0, 30.0, 50.0]
    e = math.radians(1.0)
    for r in rows:
        d = r.distance_m
        assert r.row_px == pytest.approx(360 + 1000 * 1.5 / d)
        assert r.estimate_plus_m == pytest.approx(1.5 / math.tan(math.atan(1.5 / d) + e))
        assert r.estimate_minus_m == pytest.approx(1.5 / math.tan(math.atan(1.5 / d) - e))
        assert r.delta_plus_m == pytest.approx(r.estimate_plus_m - d)
    # The table in the report: h = 1.5 m, 1 deg.
    got = [(round(r.delta_plus_m, 2), round(r.delta_minus_m, 2)) for r in rows]
    assert got == [(-1.07, 1.35), (-7.78, 16.13), (-18.41, 69.63)]
    # The closed form does not depend on the true pitch (nor on fy).
    tilted = pitch_error_sensitivity(cam(pitch_deg=3.0))
    for a, b in zip(rows, tilted, strict=True):
        assert (a.delta_plus_m, a.delta_minus_m) == pytest.approx((b.delta_plus_m, b.delta_minus_m))
    assert "delta(+e)_m" in format_pitch_sensitivity(rows)


def test_pitch_error_beyond_horizon_is_inf() -> None:
    # 100 m at h = 1.5 m is 0.86 deg below the horizon: a pitch believed 1 deg too small puts it above.
    (row,) = pitch_error_sensitivity(cam(), distances=(100.0,))
    assert row.estimate_minus_m == math.inf and row.delta_minus_m == math.inf
    assert row.estimate_plus_m == pytest.approx(1.5 / math.tan(math.atan(0.015) + math.radians(1)))


def test_pitch_error_sensitivity_errors() -> None:
    with pytest.raises(FreespaceInputError, match="distances"):
        pitch_error_sensitivity(cam(), distances=(10.0, -1.0))
    with pytest.raises(FreespaceInputError, match="error_deg"):
        pitch_error_sensitivity(cam(), error_deg=0.0)
    with pytest.raises(FreespaceInputError, match="limit"):
        pitch_error_sensitivity(cam(pitch_deg=44.5), error_deg=1.0)
