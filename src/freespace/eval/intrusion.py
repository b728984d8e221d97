"""Where a head comes through: the nearest point in front of the fence line (the paper names it future work)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freespace.grid.cgm import check_points
from freespace.grid.spec import GridSpec
from freespace.models.rule import FenceRule


@dataclass(frozen=True)
class Intrusion:
    """The intruding point nearest to the sensor.

    Attributes:
        x, y, z: its position in the sensor frame, metres (x right, y down, z forward).
        distance: its distance to the sensor's origin, metres.
        depth_in_front: how far in front of the fence line it lies, metres (along z).
        points: number of intruding points.
    """

    x: float
    y: float
    z: float
    distance: float
    depth_in_front: float
    points: int

    def to_dict(self) -> dict[str, float | int]:
        return {
            "x": self.x,
            "y": self.y,
            "z": self.z,
            "distance": self.distance,
            "depth_in_front": self.depth_in_front,
            "points": self.points,
        }


def nearest_intrusion(
    points: np.ndarray, cgm: np.ndarray, spec: GridSpec = GridSpec(), margin: float = 0.04
) -> Intrusion | None:
    """The nearest point of the grid region that lies more than ``margin`` in front of the fence line.

    Args:
        points: (N, 3) cloud in the sensor frame, metres.
        cgm: (2, H, W) its CGM on ``spec`` (the fence line is found on it, as by :class:`FenceRule`).
        spec: the grid.
        margin: metres in front of the fence line from which a point intrudes.

    Returns:
        The nearest intruding point, or None when there is none (or no fence line).
    """
    points = check_points(points)
    line = FenceRule(spec=spec, margin=margin).fence_line(cgm)
    if line is None:
        return None
    a, b = line
    p = points.astype(np.float64)
    x, z = p[:, 0], p[:, 2]
    with np.errstate(invalid="ignore"):
        in_front = (a + b * x) - z
        hit = spec.contains(p) & (in_front > margin)
    if not hit.any():
        return None
    q = p[hit]
    d = np.linalg.norm(q, axis=1)
    k = int(d.argmin())
    return Intrusion(
        float(q[k, 0]), float(q[k, 1]), float(q[k, 2]), float(d[k]), float(in_front[hit][k]), int(hit.sum())
    )
