"""Multi-frame fusion of CGMs (paper Eq. 4): channel 0 as log-odds of occupancy, channel 1 as running mean depth.

Each frame's points are binned with the single-frame kernel; a cell hit in the frame gains ``hit`` log-odds (once
per frame, or once per point with ``per_point``), a cell not hit gains ``miss`` (0 by default: a depth camera's
projection onto x-y says nothing about cells it did not hit). Before a frame is added, every cell's log-odds and
depth weights shrink by the factor ``1 - decay``, so a cow that withdraws its head fades from the map within a
few frames. Log-odds are clamped to ``[clamp_min, clamp_max]`` (OctoMap's defaults: hit probability 0.7, miss 0.4,
clamping probabilities 0.12 and 0.97).

What the CNN is fed: ``FusedCGM.cgm()``, a (2, H, W) float32 array whose channel 0 is the clamped log-odds
(0 = never hit, > 0 = occupied evidence) and channel 1 the (decay-weighted) mean depth z in metres of the points
that fell in the cell (0 where none); for a spec whose ``cell_depth`` is ``"nearest"``, the (decay-weighted) mean
over the frames that hit the cell of each frame's nearest z there (a minimum over all frames would never forget a
head that withdrew, nor average out the sensor's noise). A single-frame CGM has hit counts in channel 0 instead; a
model's config records which of the two it was trained on, with its normalisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.grid.cgm import Accumulator, Backend, check_depth_z16, check_points
from freespace.grid.reference import reference_depth_points
from freespace.grid.spec import GridSpec


def logit(p: float) -> float:
    """log(p / (1 - p)) for 0 < p < 1."""
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class LogOddsConfig:
    """Log-odds update of the fused map (Eq. 4: L_t = clamp((1 - decay) L_{t-1} + l(z_t))).

    Attributes:
        hit: log-odds added to a cell hit in a frame (OctoMap: logit(0.7) = 0.847).
        miss: log-odds added to a cell not hit in a frame (<= 0; 0 = no evidence).
        clamp_min, clamp_max: clamping bounds (OctoMap: logit(0.12) = -1.992, logit(0.97) = 3.476).
        decay: fraction in [0, 1) of log-odds and depth weight that each cell loses per frame.
        per_point: add ``hit`` once per point in the cell instead of once per hit cell.
    """

    hit: float = logit(0.7)
    miss: float = 0.0
    clamp_min: float = logit(0.12)
    clamp_max: float = logit(0.97)
    decay: float = 0.0
    per_point: bool = False

    def __post_init__(self) -> None:
        for name in ("hit", "miss", "clamp_min", "clamp_max", "decay"):
            if not math.isfinite(getattr(self, name)):
                raise FreespaceInputError(f"LogOddsConfig.{name} must be finite, got {getattr(self, name)}")
        if self.hit <= 0:
            raise FreespaceInputError(f"LogOddsConfig.hit must be > 0, got {self.hit}")
        if self.miss > 0:
            raise FreespaceInputError(f"LogOddsConfig.miss must be <= 0, got {self.miss}")
        if not self.clamp_min <= 0 < self.clamp_max:
            raise FreespaceInputError(
                f"LogOddsConfig needs clamp_min <= 0 < clamp_max, got {self.clamp_min}, {self.clamp_max}"
            )
        if not 0 <= self.decay < 1:
            raise FreespaceInputError(f"LogOddsConfig.decay must be in [0, 1), got {self.decay}")


def _check_pose(pose: object, name: str) -> np.ndarray:
    if not isinstance(pose, np.ndarray) or pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise FreespaceInputError(f"{name} must be a finite (4, 4) array")
    if not np.allclose(pose[3], [0, 0, 0, 1]) or not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-5):
        raise FreespaceInputError(f"{name} must be a rigid transform (rotation, translation, last row 0 0 0 1)")
    return pose.astype(np.float64)


class FusedCGM:
    """Accumulates frames into one log-odds CGM.

    Args:
        spec: the grid, in the map frame.
        config: log-odds update.
        map_from_world: (4, 4) pose of the world in the map frame; default identity (the map frame is the world
            frame; with no sensor poses given, the sensor frame).
        backend: binning kernel, "native" or "reference".
    """

    def __init__(
        self,
        spec: GridSpec = GridSpec(),
        config: LogOddsConfig = LogOddsConfig(),
        map_from_world: np.ndarray | None = None,
        backend: Backend = "native",
    ) -> None:
        self.spec = spec
        self.config = config
        self.backend = backend
        self.map_from_world = np.eye(4) if map_from_world is None else _check_pose(map_from_world, "map_from_world")
        self.reset()

    def reset(self) -> None:
        """Forget every frame."""
        shape = (self.spec.height, self.spec.width)
        self.log_odds = np.zeros(shape, dtype=np.float64)
        self._weight = np.zeros(shape, dtype=np.float64)  # decayed point count per cell
        self._sum_z = np.zeros(shape, dtype=np.float64)  # decayed z sum per cell, metres
        self._near_weight = np.zeros(shape, dtype=np.float64)  # decayed number of frames that hit the cell
        self._near_sum = np.zeros(shape, dtype=np.float64)  # decayed sum of those frames' nearest z, metres
        self.frames = 0

    def _map_from_sensor(self, world_from_sensor: np.ndarray | None) -> np.ndarray | None:
        """(4, 4) map_from_sensor, or None when it is the identity (points go to the kernel untouched)."""
        pose = self.map_from_world
        if world_from_sensor is not None:
            pose = pose @ _check_pose(world_from_sensor, "world_from_sensor")
        return None if np.array_equal(pose, np.eye(4)) else pose

    def _update(self, acc: Accumulator) -> None:
        cfg = self.config
        hit = acc.count > 0
        keep = 1.0 - cfg.decay
        if cfg.decay:
            self.log_odds *= keep
            self._weight *= keep
            self._sum_z *= keep
            self._near_weight *= keep
            self._near_sum *= keep
        increment = cfg.hit * (acc.count if cfg.per_point else hit)
        self.log_odds += increment
        if cfg.miss:
            self.log_odds[~hit] += cfg.miss
        np.clip(self.log_odds, cfg.clamp_min, cfg.clamp_max, out=self.log_odds)
        self._weight += acc.count
        self._sum_z += acc.sum_z
        self._near_weight += hit
        self._near_sum += np.where(hit, acc.min_z, 0.0)
        self.frames += 1

    def integrate(self, points: np.ndarray, world_from_sensor: np.ndarray | None = None) -> None:
        """Add one frame: (N, 3) points in the sensor frame (metres), with the sensor's (4, 4) pose if it moves."""
        points = check_points(points)
        pose = self._map_from_sensor(world_from_sensor)
        if pose is not None:
            points = points.astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
        acc = Accumulator(self.spec, self.backend)
        acc.add_points(points)
        self._update(acc)

    def integrate_depth(
        self,
        depth: np.ndarray,
        intrinsics: PinholeIntrinsics,
        depth_scale: float = 0.001,
        world_from_sensor: np.ndarray | None = None,
        stride: int = 1,
    ) -> None:
        """Add one z16 depth frame (H, W) uint16; straight to the grid, or through the cloud when posed."""
        pose = self._map_from_sensor(world_from_sensor)
        if pose is None:
            acc = Accumulator(self.spec, self.backend)
            acc.add_depth(depth, intrinsics, depth_scale, stride)
            self._update(acc)
            return
        check_depth_z16(depth, intrinsics, depth_scale, stride)
        self.integrate(reference_depth_points(depth, intrinsics, depth_scale, stride), world_from_sensor)

    @property
    def probability(self) -> np.ndarray:
        """(H, W) float32 occupancy probability, 1 / (1 + exp(-L))."""
        return (1.0 / (1.0 + np.exp(-self.log_odds))).astype(np.float32)

    @property
    def mean_depth(self) -> np.ndarray:
        """(H, W) float32 decay-weighted mean z, metres (0 where no point fell)."""
        out = np.zeros(self.log_odds.shape, dtype=np.float32)
        w = self._weight > 0
        out[w] = (self._sum_z[w] / self._weight[w]).astype(np.float32)
        return out

    @property
    def nearest_depth(self) -> np.ndarray:
        """(H, W) float32 decay-weighted mean over the frames that hit each cell of the frame's nearest z there,
        metres (0 where no point fell)."""
        out = np.zeros(self.log_odds.shape, dtype=np.float32)
        w = self._near_weight > 0
        out[w] = (self._near_sum[w] / self._near_weight[w]).astype(np.float32)
        return out

    def cgm(self) -> np.ndarray:
        """(2, H, W) float32: clamped log-odds and the depth channel (metres; mean, or nearest by the spec's
        ``cell_depth``): what the CNN is fed."""
        depth = self.nearest_depth if self.spec.nearest else self.mean_depth
        return np.stack([self.log_odds.astype(np.float32), depth])
