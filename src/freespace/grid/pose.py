"""What the robot knows of its sensor: pitch, roll and height above the floor, from the arm's kinematics.

A fence-plane CGMNet reads its depth channel against a reference (:func:`freespace.grid.plane.reference_depth`):
the fitted fence plane, with the floor-like cells referred 1 m behind it so that the floor in front of the
fence never reads as a head a few centimetres out. Without a pose, "floor-like" is guessed from the map (cells
whose depth falls fast down the map); with the sensor's pose it is known: gravity in the sensor frame is

    g = (sin(roll) cos(pitch), cos(roll) cos(pitch), sin(pitch))      (x right, y down, z forward)

(pitch > 0 looks down; roll > 0 turns the sensor's x axis toward its y axis; the yaw to the fence does not
matter), and the floor is the plane ``g . p = height``. :func:`pose_reference_depth` refers every cell whose
nearest point lies within ``margin_m`` of that plane (or below it) behind the fence, beside the guessed ones, and
refuses a fitted fence plane that leans more than :data:`MAX_LEAN_DEG` from the vertical (a feed barrier leans
forward by up to about 20 degrees; a plane beyond that is the floor or a feed heap), putting in its place the
vertical plane through the same cells. The map, the network and its weights stay what they are: a model runs
with or without a pose, and a pose only sharpens its reference.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.grid.plane import FLOOR_BEHIND_M, FencePlane, fit_fence_plane, reference_depth
from freespace.grid.spec import GridSpec

#: Largest lean of a fence plane from the vertical that a pose lets stand, degrees.
MAX_LEAN_DEG = 25.0
#: Cells whose nearest point is within this of the floor plane count as floor, metres.
FLOOR_MARGIN_M = 0.03


@dataclass(frozen=True)
class SensorPose:
    """The sensor's attitude and height (metres, degrees).

    Attributes:
        pitch_deg: rotation about the sensor's x axis, > 0 looking down, in [-89, 89].
        roll_deg: rotation about the optical axis, > 0 turning x toward y (down), in [-89, 89].
        height_m: the sensor's height above the floor, metres, > 0.
    """

    pitch_deg: float
    height_m: float
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pitch_deg", "roll_deg", "height_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise FreespaceInputError(f"SensorPose.{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not (-89 <= self.pitch_deg <= 89 and -89 <= self.roll_deg <= 89):
            raise FreespaceInputError(
                f"SensorPose pitch and roll must lie in [-89, 89] degrees, got {self.pitch_deg}, {self.roll_deg}"
            )
        if self.height_m <= 0:
            raise FreespaceInputError(f"SensorPose.height_m must be > 0 m, got {self.height_m}")

    def gravity(self) -> np.ndarray:
        """(3,) unit vector of gravity (down) in the sensor frame."""
        p, r = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        return np.array([math.sin(r) * math.cos(p), math.cos(r) * math.cos(p), math.sin(p)])

    @classmethod
    def from_metadata(cls, frame: Mapping[str, Any]) -> SensorPose | None:
        """The pose a barn frame's metadata records (``pitch_deg``, ``roll_deg``, ``sensor_height_m``); None
        when it records none."""
        if not isinstance(frame, Mapping) or frame.get("pitch_deg") is None or frame.get("sensor_height_m") is None:
            return None
        return cls(
            pitch_deg=frame["pitch_deg"], height_m=frame["sensor_height_m"], roll_deg=frame.get("roll_deg") or 0.0
        )


def floor_cells_from_pose(
    cgm: np.ndarray, spec: GridSpec, pose: SensorPose, margin_m: float = FLOOR_MARGIN_M
) -> np.ndarray:
    """(H, W) bool: occupied cells whose point (cell centre x, y; the cell's depth z) lies within ``margin_m``
    of the floor plane or below it."""
    xs, ys = spec.cell_centers()
    z = np.asarray(cgm[1], dtype=np.float64)
    g = pose.gravity()
    below = g[0] * xs[None, :] + g[1] * ys[:, None] + g[2] * z  # metres below the sensor along gravity
    return (np.asarray(cgm[0]) > 0) & (z > 0) & (below >= pose.height_m - margin_m)


def lean_deg(plane: FencePlane, pose: SensorPose) -> float:
    """How far the plane ``z = a + b x + c y`` leans from the vertical, degrees."""
    n = np.array([-plane.b, -plane.c, 1.0])
    n /= np.linalg.norm(n)
    return math.degrees(math.asin(min(1.0, abs(float(n @ pose.gravity())))))


def vertical_plane(plane: FencePlane, cgm: np.ndarray, spec: GridSpec, pose: SensorPose) -> FencePlane:
    """The vertical plane with the plane's dz/dx through the median of the cells within 5 cm of it."""
    g = pose.gravity()
    if abs(g[1]) < 1e-6:
        return plane
    c = (g[2] - plane.b * g[0]) / g[1]  # normal (-b, -c, 1) perpendicular to gravity
    xs, ys = spec.cell_centers()
    z = np.asarray(cgm[1], dtype=np.float64)
    near = (np.asarray(cgm[0]) > 0) & (np.abs(z - plane.grid_depth(spec)) < 0.05)
    if not near.any():
        return plane
    x, y = np.broadcast_to(xs[None, :], z.shape)[near], np.broadcast_to(ys[:, None], z.shape)[near]
    a = float(np.median(z[near] - plane.b * x - c * y))
    return FencePlane(a=a, b=plane.b, c=float(c), support=int(near.sum()), cells=plane.cells)


def pose_reference_depth(
    cgm: np.ndarray,
    spec: GridSpec,
    pose: SensorPose,
    floor_slope: float | None = None,
    plane: FencePlane | None = None,
    margin_m: float = FLOOR_MARGIN_M,
) -> np.ndarray:
    """(H, W) float64 reference depth of a fence-plane CGMNet's channel 1 (metres) with the sensor's pose known.

    :func:`~freespace.grid.plane.reference_depth` of the fitted plane (``plane``, default
    :func:`~freespace.grid.plane.fit_fence_plane`), made vertical when it leans more than :data:`MAX_LEAN_DEG`,
    with the floor cells of the pose (:func:`floor_cells_from_pose`) referred :data:`FLOOR_BEHIND_M` behind
    their own depth, beside those ``floor_slope`` finds.
    """
    if not isinstance(pose, SensorPose):
        raise FreespaceInputError(f"pose must be a SensorPose, got {type(pose).__name__}")
    if plane is None:
        plane = fit_fence_plane(cgm, spec)
    if plane is not None and lean_deg(plane, pose) > MAX_LEAN_DEG:
        plane = vertical_plane(plane, cgm, spec, pose)
    out = reference_depth(cgm, spec, plane, floor_slope)
    if plane is not None:
        floor = floor_cells_from_pose(cgm, spec, pose, margin_m)
        out[floor] = np.asarray(cgm[1], dtype=np.float64)[floor] - FLOOR_BEHIND_M
    return out


def pose_slopes_y(pose: SensorPose, lean_deg: float = 20.0, n: int = 17) -> np.ndarray:
    """(n,) the fence plane's dz/dy the pose allows: a face within ``lean_deg`` of the vertical.

    A vertical plane's normal is horizontal; seen by a sensor pitched by theta (no roll, no yaw) its depth grows
    down the map as ``dz/dy = tan(theta)``; leaning by phi it is ``tan(theta + phi)``. Roll and yaw mix x into
    it a little; the grid of dz/dx stays the default's.
    """
    g = pose.gravity()
    tilt = math.degrees(math.atan2(g[2], math.hypot(g[0], g[1])))  # the optical axis below the horizontal
    return np.tan(np.radians(np.linspace(tilt - lean_deg, tilt + lean_deg, n)))
