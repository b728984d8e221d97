"""Where a head comes through: the nearest point in front of the fence plane (the paper names it future work)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freespace.grid.cgm import check_points
from freespace.grid.plane import FLOOR_CELLS_SLOPE, fit_fence_plane, floor_cells
from freespace.grid.reference import cell_rows_cols
from freespace.grid.spec import GridSpec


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
    points: np.ndarray,
    cgm: np.ndarray,
    spec: GridSpec = GridSpec(),
    margin: float = 0.04,
    max_front: float = 2.0,
    floor_slope: float | None = FLOOR_CELLS_SLOPE,
) -> Intrusion | None:
    """The nearest point of the grid region between ``margin`` and ``max_front`` in front of the fence plane.

    Args:
        points: (N, 3) cloud in the sensor frame, metres.
        cgm: (2, H, W) its CGM on ``spec`` (the fence plane is found on it, as by ``FenceRule``).
        spec: the grid.
        margin: metres in front of the fence plane from which a point intrudes.
        max_front: metres in front of the plane beyond which a point does not count.
        floor_slope: points in the CGM's floor-like cells (:func:`freespace.grid.plane.floor_cells`: the alley
            floor and feed on it, seen from above) do not intrude; None counts them (the floor in front of the
            fence is then usually the nearest "intrusion").

    Returns:
        The nearest intruding point, or None when there is none (or no fence plane).
    """
    points = check_points(points)
    plane = fit_fence_plane(cgm, spec)
    if plane is None:
        return None
    p = points.astype(np.float64)
    with np.errstate(invalid="ignore"):
        in_front = plane.depth(p[:, 0], p[:, 1]) - p[:, 2]
        hit = spec.contains(p) & (in_front > margin) & (in_front < max_front)
    if floor_slope is not None and hit.any():
        row, col = cell_rows_cols(p[hit], spec)
        hit[np.flatnonzero(hit)[floor_cells(cgm, spec, floor_slope)[row, col]]] = False
    if not hit.any():
        return None
    q = p[hit]
    d = np.linalg.norm(q, axis=1)
    k = int(d.argmin())
    return Intrusion(
        float(q[k, 0]), float(q[k, 1]), float(q[k, 2]), float(d[k]), float(in_front[hit][k]), int(hit.sum())
    )
