"""The sensor's pose: gravity in the sensor frame, the floor it fixes, the fence plane it keeps upright."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, depth_to_cgm
from freespace.grid.plane import FLOOR_BEHIND_M, FencePlane, fit_fence_plane, reference_depth
from freespace.grid.pose import (
    SensorPose,
    floor_cells_from_pose,
    lean_deg,
    pose_reference_depth,
    vertical_plane,
)
from freespace.synth.barn import BarnLayout, barn_frame, barn_scene
from freespace.synth.depth_camera import D435Config, render_depth
from freespace.synth.raycast import render_scene_ids

SPEC = GridSpec(cell_depth="nearest")
CAMERA = D435Config()
K = CAMERA.intrinsics


def test_gravity_in_the_sensor_frame() -> None:
    assert np.allclose(SensorPose(0.0, 1.0).gravity(), [0, 1, 0])
    assert np.allclose(SensorPose(30.0, 1.0).gravity(), [0, math.cos(math.radians(30)), 0.5])
    g = SensorPose(20.0, 1.0, roll_deg=10.0).gravity()
    assert np.linalg.norm(g) == pytest.approx(1.0) and g[0] > 0


def test_sensor_pose_checks_and_reads_metadata() -> None:
    with pytest.raises(FreespaceInputError, match="height_m"):
        SensorPose(10.0, 0.0)
    with pytest.raises(FreespaceInputError, match="pitch and roll"):
        SensorPose(100.0, 1.0)
    with pytest.raises(FreespaceInputError, match="finite"):
        SensorPose(float("nan"), 1.0)
    pose = SensorPose.from_metadata({"pitch_deg": 12.0, "sensor_height_m": 0.8})
    assert pose == SensorPose(12.0, 0.8, 0.0)
    assert SensorPose.from_metadata({"fence_kind": "cable"}) is None


@pytest.mark.parametrize("roll", [0.0, 8.0])
def test_the_pose_finds_the_floor_cells_of_a_scene(roll: float) -> None:
    layout = BarnLayout(distance_m=1.2, pitch_deg=25.0, sensor_height_m=0.7, roll_deg=roll)
    scene = barn_scene(layout, K)
    ideal, ids = render_scene_ids(scene, K)
    depth = render_depth(
        ideal, D435Config(subpixel=0.0, edge_dropout_prob=0.0, dropout_fraction=0.0), np.random.default_rng(0)
    )
    cgm = depth_to_cgm(depth, K, SPEC)
    floor_only = np.where(np.asarray(scene.names)[np.maximum(ids, 0)] == "floor", depth, 0).astype(np.uint16)
    true_floor = depth_to_cgm(floor_only, K, SPEC)[0] > 0
    rest = np.where(np.asarray(scene.names)[np.maximum(ids, 0)] != "floor", depth, 0).astype(np.uint16)
    not_floor = depth_to_cgm(rest, K, SPEC)[0] > 0
    found = floor_cells_from_pose(cgm, SPEC, SensorPose(25.0, 0.7, roll))
    only_floor = true_floor & ~not_floor
    assert only_floor.sum() > 500
    assert found[only_floor].mean() > 0.95  # the floor is found
    assert found[not_floor & ~true_floor].mean() < 0.04  # and little else (the feet of posts, within 3 cm)


def test_pose_reference_refers_the_floor_behind_and_keeps_the_rest() -> None:
    frame = barn_frame(3, True)
    cgm = depth_to_cgm(frame.depth, K, SPEC)
    pose = SensorPose.from_metadata(frame.metadata)
    plane = fit_fence_plane(cgm, SPEC)
    ref = pose_reference_depth(cgm, SPEC, pose, plane=plane)
    floor = floor_cells_from_pose(cgm, SPEC, pose)
    assert np.allclose(ref[floor], cgm[1][floor] - FLOOR_BEHIND_M)
    assert np.allclose(ref[~floor], reference_depth(cgm, SPEC, plane)[~floor])


def test_a_leaning_plane_is_made_vertical() -> None:
    pose = SensorPose(0.0, 1.0)
    upright = FencePlane(a=1.0, b=0.1, c=0.0, support=10, cells=10)
    assert lean_deg(upright, pose) == pytest.approx(0.0, abs=1e-9)
    leaning = FencePlane(a=1.0, b=0.1, c=1.2, support=10, cells=10)  # a floor-like plane: 50 degrees
    assert lean_deg(leaning, pose) > 45
    cgm = np.zeros(SPEC.shape, dtype=np.float32)
    cgm[0] = 1
    cgm[1] = leaning.grid_depth(SPEC)
    fixed = vertical_plane(leaning, cgm, SPEC, pose)
    assert lean_deg(fixed, pose) == pytest.approx(0.0, abs=1e-9) and fixed.c == pytest.approx(0.0)


def test_pose_slopes_span_the_vertical_plane_of_the_pitch() -> None:
    from freespace.grid.pose import pose_slopes_y

    slopes = pose_slopes_y(SensorPose(30.0, 1.0), lean_deg=20.0, n=5)
    assert slopes[2] == pytest.approx(math.tan(math.radians(30.0)))  # a vertical face: dz/dy = tan(pitch)
    assert slopes[0] == pytest.approx(math.tan(math.radians(10.0))) and slopes[-1] == pytest.approx(
        math.tan(math.radians(50.0))
    )
