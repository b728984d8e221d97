"""Approaches: the frames a D435 on the feeding robot's arm takes as it moves toward the fence, with their poses.

A feeding robot knows where its arm is: the kinematics give every frame's sensor pose. An approach of ``K``
frames renders one barn scene (:func:`~freespace.synth.barn.barn_frame`'s, whose label it keeps) from ``K``
sensor positions on a straight line along the optical axis, the last one the frame's own and each earlier one
``step_m`` further back, so the same fence and cows are seen from ``distance + (K - 1 - i) * step_m``. The world
frame is the fence frame F of :mod:`freespace.synth.barn` (x along the fence, y down, z into the pen, metres);
``poses[i]`` is frame i's ``world_from_sensor`` (4, 4). The robot's clamp-on gripper moves with the sensor.

:func:`fuse_approach` folds an approach into one map in the last frame's sensor frame with the paper's log-odds
scheme (Eq. 4, :class:`~freespace.grid.fusion.FusedCGM`): what a fused-CGM model is trained and run on. The
label is the last frame's (the rule of :mod:`freespace.synth.barn` on its ideal render): the map is drawn in
that frame, and that is where the robot is about to be.

Every earlier frame's sensor noise comes from ``SeedSequence(seed, spawn_key=(7, i))``, apart from the last
frame's own streams, so an approach of one frame is exactly :func:`~freespace.synth.barn.barn_frame`'s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.grid.fusion import FusedCGM, LogOddsConfig
from freespace.grid.spec import GridSpec
from freespace.synth.barn import BarnConfig, BarnFrame, _pose, apply_family_artefacts, barn_frame, barn_scene
from freespace.synth.depth_camera import render_depth
from freespace.synth.raycast import render_scene_ids

#: Largest number of frames in one approach.
MAX_FRAMES = 32


@dataclass(frozen=True)
class BarnApproach:
    """One approach.

    Attributes:
        depths: K (480, 848) uint16 z16 frames, oldest first; the last is ``last.depth``.
        poses: K (4, 4) float64 ``world_from_sensor`` (world: the fence frame, metres).
        last: the last frame (label, metadata, camera, layout).
        distances_m: the fence's distance on the optical axis in each frame, metres.
    """

    depths: tuple[np.ndarray, ...]
    poses: tuple[np.ndarray, ...]
    last: BarnFrame
    distances_m: tuple[float, ...]

    @property
    def label(self) -> int:
        return self.last.label


def world_from_sensor(layout: Any) -> np.ndarray:
    """(4, 4) pose of a layout's sensor in the fence frame: rotation columns the sensor axes, metres."""
    pose = _pose(layout)
    out = np.eye(4)
    out[:3, :3] = pose.rot
    out[:3, 3] = pose.centre
    return out


def barn_approach(
    seed: int, collision: bool, config: BarnConfig = BarnConfig(), frames: int = 4, step_m: float = 0.08
) -> BarnApproach:
    """An approach of ``frames`` frames ending on ``barn_frame(seed, collision, config)``.

    Args:
        seed, collision, config: as :func:`~freespace.synth.barn.barn_frame` (the last frame).
        frames: K in [1, :data:`MAX_FRAMES`].
        step_m: distance between consecutive sensor positions, metres, in (0, 0.5].

    Raises:
        FreespaceInputError: bad arguments (and :func:`barn_frame`'s).
    """
    if isinstance(frames, bool) or not isinstance(frames, int) or not 1 <= frames <= MAX_FRAMES:
        raise FreespaceInputError(f"frames must be an integer in [1, {MAX_FRAMES}], got {frames!r}")
    if isinstance(step_m, bool) or not isinstance(step_m, int | float) or not 0 < step_m <= 0.5:
        raise FreespaceInputError(f"step_m must be a number in (0, 0.5] metres, got {step_m!r}")
    last = barn_frame(seed, collision, config)
    families = last.metadata.get("families")
    k = last.camera.intrinsics
    depths, poses, distances = [], [], []
    for i in range(frames - 1):
        layout = dataclasses.replace(last.layout, distance_m=last.layout.distance_m + (frames - 1 - i) * step_m)
        scene = barn_scene(layout, k)
        ideal, ids = render_scene_ids(scene, k)
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(7, i)))
        depth = render_depth(ideal, last.camera, rng)
        if families is not None:
            depth = apply_family_artefacts(depth, ideal, ids, scene, layout, families["sensor"], last.camera, rng)
        depths.append(depth)
        poses.append(world_from_sensor(layout))
        distances.append(layout.distance_m)
    depths.append(last.depth)
    poses.append(world_from_sensor(last.layout))
    distances.append(last.layout.distance_m)
    return BarnApproach(tuple(depths), tuple(poses), last, tuple(distances))


def fuse_approach(
    approach: BarnApproach,
    spec: GridSpec = GridSpec(),
    log_odds: LogOddsConfig = LogOddsConfig(),
    pose_noise_m: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """The approach's fused CGM in the last frame's sensor frame: (2, H, W) float32 (log-odds, depth in metres).

    ``pose_noise_m``: standard deviation of an error added to each earlier frame's position (metres), as an arm's
    kinematics would report it; the orientation errs by ``pose_noise_m`` radians per metre of it (about 0.6
    degrees for 1 cm). Drawn from ``seed``.
    """
    if not (isinstance(pose_noise_m, int | float) and math.isfinite(pose_noise_m) and pose_noise_m >= 0):
        raise FreespaceInputError(f"pose_noise_m must be a number >= 0, got {pose_noise_m!r}")
    last = approach.poses[-1]
    fused = FusedCGM(spec, log_odds, map_from_world=np.linalg.inv(last))
    camera = approach.last.camera
    rng = np.random.default_rng(seed)
    for i, (depth, pose) in enumerate(zip(approach.depths, approach.poses, strict=True)):
        reported = pose
        if pose_noise_m > 0 and i < len(approach.depths) - 1:
            reported = pose.copy()
            reported[:3, 3] += rng.normal(0.0, pose_noise_m, 3)
            angle = rng.normal(0.0, pose_noise_m)
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            c, s = math.cos(angle), math.sin(angle)
            cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            turn = c * np.eye(3) + s * cross + (1 - c) * np.outer(axis, axis)
            reported[:3, :3] = pose[:3, :3] @ turn
        fused.integrate_depth(depth, camera.intrinsics, camera.depth_scale, world_from_sensor=reported)
    return fused.cgm()
