"""How exact is the free distance ahead? Flat-ground geometry against the simulator's scene, binned by range.

The issue's target: on synthetic held-out frames, the free distance ahead is within 5 % of the ground truth up to
40 m (flat-ground geometry on the ground-truth class map, correct calibration). For every frame (seeds
``seed, seed + 1, ...``; the default :data:`DEFAULT_SEED` 70000 is far from the training sets, whose frame seeds
are 53-bit values drawn from ``SeedSequence(0, ...)``, see :func:`freespace.synth.road_dataset.frame_seed`):

**Ground truth** (:func:`ground_truth_free_ahead`), from the scene itself, never from the image: the quantity
:func:`~freespace.geometry.freespace.free_ahead` measures with ``free_ids={1}`` (the ego lane), in the continuum.
The corridor is the ground strip ``|X - offset| <= corridor_m / 2``, ``Y >= 0`` (road frame of
:mod:`freespace.geometry`, metres: X right, Y forward along the camera's heading on the ground; the simulator's
world x and z, since its camera has no yaw relative to the car); the truth is the smallest Y at which a point of
the strip is not free:

* the ego lane's label ends: the simulator's own labelling function
  (:func:`freespace.synth.road_render.ground_labels`, with the lane ending at the rear of the vehicle ahead) is
  evaluated on the strip, every 2 cm along Y on lines 2 cm apart across it (its two edges included: the lane's
  edges and end are monotone across the strip, so its extremes are on the edges), then between the last free
  and the first blocked line every 0.1 mm: exact to 0.1 mm. Causes: ``"lane"`` (the strip leaves the lane
  sideways: a curve, the camera's yaw or offset), ``"lead"`` (the vehicle ahead ends the lane), ``"road_end"``;
* an obstacle stands on the strip (``"obstacle"``): the ground footprint of every part of every car, truck, bus,
  person and traffic cone (boxes and hulls with their chamfered corners, wheels, cylinders, cones and ellipsoids
  as polygons; a 96-gon for round ones, within 0.05 % of the radius), clipped to the strip, exactly. Footprints
  at any height count: a bumper 0.3 m above the road blocks a car as much as a wheel.

It never uses a pixel, the depth map or the flat-ground model, so it checks the whole chain: the renderer's labels,
the class map, the calibration, the pixel sampling and :func:`free_ahead`. The simulator's road is a plane (the
world's y = 0 everywhere: no hills, crests or slopes), so every frame is a flat road: there is no non-flat subset
to report apart; a slope would bend flat-ground distances far more than anything measured here.

**Estimates** (:func:`evaluate_frame`), each on the ground-truth class map (:meth:`RoadFrame.class_map`, its
default ``"standing"`` policy: every object standing on the drivable area is class 3, as the data sets' loader
labels it, with :data:`~freespace.synth.road_dataset.DATASET_CONFIG`) with the car's hood ignored (the mask a
deployed system knows from its fixed mount):

* ``"geometry"``: ``free_ahead(camera, class_map, {1}, corridor_m, ignore_mask=hood)``, the camera read from the
  frame's calibration with :meth:`freespace.geometry.camera.RoadCamera.from_dict`; what
  :func:`freespace.predict.measure.measure_free_space` reports as ``free_ahead_m``;
* ``"pitch+0.5"``, ``"pitch-0.5"``, ``"pitch+1.0"``, ``"pitch-1.0"``: the same with the pitch believed off by that
  many degrees (+: the camera believed to look further down, so distances shrink), the sensitivity that
  :func:`~freespace.geometry.ground.pitch_error_sensitivity` predicts;
* ``"depth"``: :func:`depth_free_ahead` with the true depth map: every non-free pixel is back-projected with its
  true depth, which needs no road plane: an upper bound for what a depth network could do;
* with a depth checkpoint (``depth_checkpoint``): ``"depthnet"``, :func:`depth_free_ahead` with the network's
  depth map of the rendered image (the hood masked out, as the true depth map has no depth there), and
  ``"fused"``, the geometry and the depth network combined by :class:`~freespace.predict.measure.FusionRule`
  (geometry up to 20 m where the two agree within 25 %, the depth network otherwise), the rule
  ``freespace drive measure`` applies per column; and for every pitch error, ``"depthnet pitch+1.0"`` and
  ``"fused pitch+1.0"``: the same with the whole system believing the wrong pitch (the geometry, the depth
  map's back-projection and, for a ground-prior network, the prior it is fed), which is what the fusion is for.

An estimate of None (nothing free before the first block) is a free distance of 0 (error -100 %).

**Tables** (:func:`distance_error_rows`, :func:`markdown_distance_table`): relative error ``(estimate - truth) /
truth`` binned by the truth's range (:data:`DISTANCE_BINS_M`: 0-10, 10-20, 20-30, 30-40, 40-60, 60+ m, a bin
holding ``low <= truth < high``), per bin: frames, median and 90th percentile of |error| (percent, linear
interpolation), the share within 5 %, the median signed error (the bias), and the median ground length of one
image row at that range relative to it (``1 row``: the resolution floor: ``free_ahead`` returns the near edge of
the first non-free pixel's ground footprint; the simulator labels pixels at their centres, so an edge across the
corridor lies within about half a row's footprint of it, on either side); then the same over ``0 <= truth < 40 m``
(the target). Counted apart and left out of the rows: frames whose truth is None (nothing blocks the strip within
the simulated road), and frames whose truth is *hidden*: nearer than the nearest road point the image sees in the
corridor (:func:`blind_distance_m`: past the hood, above the bottom row), which no image method can measure (the
simulator sometimes puts a vehicle's rear within 1..5 m of the camera, under the hood). :func:`summarize` also
splits the geometry's rows by cause: ``"lane"`` (a lane edge grazing the corridor, where the first pixel footprint
(``Y / fx`` metres across) that overlaps the corridor with its centre outside the lane finds the edge early, by up
to about half that width over the edge's angle to the corridor; pixel centres inside the corridor found it late by
up to the whole width) and ``"lead/obstacle"`` (an edge across the corridor: within half a row).
"""

from __future__ import annotations

import functools
import math
import multiprocessing
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypedDict, Unpack

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.core.pool import process_pool
from freespace.geometry.camera import RoadCamera
from freespace.geometry.freespace import DEFAULT_CORRIDOR_M, free_ahead
from freespace.geometry.ground import ground_distance, ground_to_pixel, pixel_to_ground
from freespace.predict.measure import DEPTH_MAX_HEIGHT_M, depth_free_ahead, fuse_distance
from freespace.synth.road import OBSTACLE_CATEGORIES, render_frame
from freespace.synth.road_dataset import DATASET_CONFIG
from freespace.synth.road_post import hood_mask
from freespace.synth.road_render import ground_labels
from freespace.synth.road_scene import DIRECT, Part, RoadConfig, RoadScene, road_scene

#: First seed of the held-out frames (frame i has seed ``DEFAULT_SEED + i``).
DEFAULT_SEED = 70000
#: The simulator configuration of the evaluation: the data sets' (objects standing on the road are class 3).
EVAL_CONFIG: RoadConfig = DATASET_CONFIG
#: The ego-lane class of the 4-class map: the free class of the free distance ahead.
EGO_LANE = 1
#: Range bins of the truth, metres: ``low <= truth < high``.
DISTANCE_BINS_M: tuple[tuple[float, float], ...] = (
    (0.0, 10.0), (10.0, 20.0), (20.0, 30.0), (30.0, 40.0), (40.0, 60.0), (60.0, math.inf),
)  # fmt: skip
#: The target: within :data:`TARGET_TOLERANCE` of the truth for truths below this, metres.
TARGET_RANGE_M = 40.0
TARGET_TOLERANCE = 0.05
#: Pitch errors of the sensitivity estimates, degrees (believed pitch = true pitch + error).
PITCH_ERRORS_DEG: tuple[float, ...] = (0.5, -0.5, 1.0, -1.0)
#: Ground-truth search: coarse step along the strip, lateral spacing of its lines, fine step (metres).
_COARSE_M, _LATERAL_M, _FINE_M = 0.02, 0.02, 1e-4
_ROWS_PER_CHUNK = 500
_ROUND_VERTICES = 96


def pitch_method(error_deg: float) -> str:
    """The estimate's name for a pitch error: ``"pitch+0.5"``, ``"pitch-1.0"``."""
    return f"pitch{error_deg:+.1f}"


# ----------------------------------------------------------------------------------------------- ground truth


@dataclass(frozen=True)
class GroundTruthAhead:
    """The scene's free distance ahead (module docstring).

    Attributes:
        distance_m: metres (road Y), None when nothing blocks the strip up to the search range.
        cause: ``"lane"``, ``"lead"``, ``"road_end"`` or ``"obstacle"``; None with the distance.
        category: the obstacle's category (``"car"``, ``"person"``, ...) when the cause is ``"obstacle"``.
    """

    distance_m: float | None
    cause: str | None
    category: str | None = None


def _clip(poly: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    """Convex polygon (N, 2) clipped to the half-plane ``a x + b y <= c`` (Sutherland-Hodgman); (M, 2)."""
    if len(poly) == 0:
        return poly
    side = poly @ np.array([a, b]) - c
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if side[i] <= 0:
            out.append(poly[i])
        if (side[i] < 0 < side[j]) or (side[j] < 0 < side[i]):
            t = side[i] / (side[i] - side[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out).reshape(-1, 2)


def part_footprint(part: Part) -> np.ndarray:
    """The ground footprint of a solid (its vertical projection), world x and z, metres: (N, 2) convex polygon.

    Boxes: the rectangle of their x and z extents; hulls: the same less their chamfered vertical edges; wheels:
    the rectangle of width by diameter; cylinders and cones: the base's circle (a cone's bottom radius is its
    largest); ellipsoids: the ellipse of their x and z radii (round ones as :data:`_ROUND_VERTICES`-gons).
    """
    sx, sy, sz = part.size
    if part.shape in ("box", "hull"):
        hx, hz = sx / 2.0, sz / 2.0
        local = np.array([[-hx, -hz], [hx, -hz], [hx, hz], [-hx, hz]])
        if part.shape == "hull" and part.cuts[2] > 0:
            for ax in (-1.0, 1.0):  # the chamfers: ax x + az z <= hx + hz - corner (road_render.hull_planes)
                for az in (-1.0, 1.0):
                    local = _clip(local, ax, az, hx + hz - part.cuts[2])
    elif part.shape == "wheel":
        local = np.array([[-sx / 2.0, -sy], [sx / 2.0, -sy], [sx / 2.0, sy], [-sx / 2.0, sy]])
    else:
        rx, rz = (sx, sx) if part.shape in ("cyl", "cone") else (sx, sz)
        a = np.linspace(0.0, 2.0 * math.pi, _ROUND_VERTICES, endpoint=False)
        local = np.stack([rx * np.cos(a), rz * np.sin(a)], axis=1)
    c, s = math.cos(part.yaw), math.sin(part.yaw)
    # Part frame -> world (road_render._part_axes): x axis (c, -s), z axis (s, c) in world (x, z).
    x = part.center[0] + c * local[:, 0] + s * local[:, 1]
    z = part.center[2] - s * local[:, 0] + c * local[:, 1]
    return np.stack([x, z], axis=1)


def _obstacle_block(scene: RoadScene, half: float, offset: float) -> tuple[float, str | None]:
    """Nearest Y of an obstacle footprint inside the strip, metres (inf: none), and its category."""
    best, category = math.inf, None
    for part in scene.parts:
        if part.obj < 0 or scene.objects[part.obj].category not in OBSTACLE_CATEGORIES:
            continue
        poly = part_footprint(part)
        for a, b, c in ((1.0, 0.0, offset + half), (-1.0, 0.0, half - offset), (0.0, -1.0, 0.0)):
            poly = _clip(poly, a, b, c)
        if len(poly) and float(poly[:, 1].min()) < best:
            best, category = float(poly[:, 1].min()), scene.objects[part.obj].category
    return best, category


def _blocked(scene: RoadScene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(len(y), len(x)) bool: strip points whose ground label is not the ego lane."""
    xx, yy = np.meshgrid(x, y)
    s, d = scene.road.to_road(xx.ravel(), yy.ravel())
    return (ground_labels(scene, s, d) != DIRECT).reshape(yy.shape)


def _label_cause(scene: RoadScene, x: np.ndarray, y: float) -> str:
    s, d = scene.road.to_road(x, np.full_like(x, y))
    road = scene.road
    e0, e1 = road.ego_lane
    if np.any((s > road.s_end) | (s < -50.0)):
        return "road_end"
    if np.any((d < e0) | (d >= e1)):
        return "lane"
    return "lead"


def _label_block(scene: RoadScene, half: float, offset: float, max_range_m: float) -> tuple[float, str | None]:
    """Nearest Y where the strip's ground label is not the ego lane, metres, to 0.1 mm (inf: none), its cause."""
    x = np.linspace(offset - half, offset + half, max(2, math.ceil(2.0 * half / _LATERAL_M) + 1))
    n_rows = math.ceil(max_range_m / _COARSE_M) + 1
    for start in range(0, n_rows, _ROWS_PER_CHUNK):
        y = np.arange(start, min(start + _ROWS_PER_CHUNK, n_rows)) * _COARSE_M
        rows = _blocked(scene, x, y).any(axis=1)
        if not rows.any():
            continue
        i = start + int(np.argmax(rows))
        if i == 0:
            return 0.0, _label_cause(scene, x, 0.0)
        lo = (i - 1) * _COARSE_M
        fine = lo + np.arange(1, round(_COARSE_M / _FINE_M) + 1) * _FINE_M
        hit = _blocked(scene, x, fine).any(axis=1)
        y_block = float(fine[int(np.argmax(hit))]) if hit.any() else i * _COARSE_M
        return y_block, _label_cause(scene, x, y_block)
    return math.inf, None


def ground_truth_free_ahead(
    scene: RoadScene,
    corridor_m: float | None = None,
    *,
    corridor_offset_m: float = 0.0,
    max_range_m: float | None = None,
) -> GroundTruthAhead:
    """The free distance ahead from the scene's geometry and labels (module docstring), metres.

    Args:
        scene: a drawn scene (:func:`freespace.synth.road_scene.road_scene`).
        corridor_m: strip width, metres (> 0); None: :data:`~freespace.geometry.freespace.DEFAULT_CORRIDOR_M`.
        corridor_offset_m: lateral position of the strip's centre line, metres (> 0: right).
        max_range_m: search the strip up to this Y, metres; None: the road's end plus 1 m (beyond it nothing is
            the ego lane, so the search always ends with a block).

    Returns:
        :class:`GroundTruthAhead`; its distance is None when nothing blocks up to ``max_range_m``.

    Raises:
        FreespaceInputError: a bad scene, width, offset or range.
    """
    if not isinstance(scene, RoadScene):
        raise FreespaceInputError(f"scene must be a RoadScene (freespace.synth.road_scene), got {type(scene).__name__}")
    width = DEFAULT_CORRIDOR_M if corridor_m is None else corridor_m
    if isinstance(width, bool) or not isinstance(width, int | float) or not 0 < width < math.inf:
        raise FreespaceInputError(f"corridor_m must be a positive number of metres or None, got {corridor_m!r}")
    if isinstance(corridor_offset_m, bool) or not isinstance(corridor_offset_m, int | float):
        raise FreespaceInputError(f"corridor_offset_m must be a finite number of metres, got {corridor_offset_m!r}")
    if not math.isfinite(corridor_offset_m):
        raise FreespaceInputError(f"corridor_offset_m must be a finite number of metres, got {corridor_offset_m!r}")
    limit = scene.road.s_end + 1.0 if max_range_m is None else max_range_m
    if isinstance(limit, bool) or not isinstance(limit, int | float) or not 0 < limit < math.inf:
        raise FreespaceInputError(f"max_range_m must be a positive number of metres or None, got {max_range_m!r}")
    half, offset = float(width) / 2.0, float(corridor_offset_m)
    y_label, cause = _label_block(scene, half, offset, float(limit))
    y_obstacle, category = _obstacle_block(scene, half, offset)
    if y_obstacle < y_label:
        y, cause = y_obstacle, "obstacle"
    else:
        y, category = y_label, None
    if not y <= limit:
        return GroundTruthAhead(None, None)
    return GroundTruthAhead(float(y), cause, category)


# ---------------------------------------------------------------------------------------------- estimates


def blind_distance_m(
    camera: RoadCamera, ignore_mask: np.ndarray | None = None, corridor_m: float | None = None
) -> float | None:
    """The nearest road distance the image sees in the corridor, metres: nearer than this, nothing is visible.

    The smallest flat-ground Y of a pixel centre below the horizon, not ignored (the hood), whose ground point
    is in the corridor ``|X| <= corridor_m / 2``; None when there is none.
    """
    longitudinal, lateral = ground_distance(camera)
    width = DEFAULT_CORRIDOR_M if corridor_m is None else float(corridor_m)
    with np.errstate(invalid="ignore"):
        seen = np.isfinite(longitudinal) & (np.abs(lateral) <= width / 2.0)
    if ignore_mask is not None:
        seen &= ~ignore_mask
    return float(longitudinal[seen].min()) if seen.any() else None


def row_footprint_m(camera: RoadCamera, distance_m: float) -> float | None:
    """Ground length (metres, along Y) of one image row straight ahead at ``distance_m``: the resolution there.

    The difference of the flat-ground distances half a row above and below the row that sees (0, distance_m);
    None when half a row above is at or above the horizon.
    """
    u, v = ground_to_pixel(camera, 0.0, distance_m)
    _, far = pixel_to_ground(camera, u, v - 0.5)
    _, near = pixel_to_ground(camera, u, v + 0.5)
    return float(far - near) if np.isfinite(far) and np.isfinite(near) else None


@dataclass(frozen=True)
class FrameDistances:
    """One frame's ground truth and estimates (metres, road Y).

    Attributes:
        seed: the simulator seed.
        truth: the scene's free distance ahead.
        estimates: method name (module docstring) -> metres, None where nothing is free.
        row_footprint_m: one image row's ground length at the truth's range straight ahead, metres (None without
            a truth or at the horizon).
        blind_m: the nearest road distance the image sees in the corridor past the hood
            (:func:`blind_distance_m`), metres; a truth nearer than it is hidden from any image method.
        curvature_per_m, hood, scene: the frame's road curvature (1/m), whether the hood shows, its scene.
    """

    seed: int
    truth: GroundTruthAhead
    estimates: Mapping[str, float | None]
    row_footprint_m: float | None
    blind_m: float | None
    curvature_per_m: float
    hood: bool
    scene: str

    @property
    def hidden(self) -> bool:
        """Whether the truth is nearer than anything the image sees (under the hood, below the bottom row)."""
        t = self.truth.distance_m
        return t is not None and (self.blind_m is None or t < self.blind_m)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (metres to the millimetre)."""
        return {
            "seed": self.seed,
            "truth_m": _mm(self.truth.distance_m),
            "cause": self.truth.cause,
            "category": self.truth.category,
            "estimates_m": {k: _mm(v) for k, v in self.estimates.items()},
            "row_footprint_m": _mm(self.row_footprint_m),
            "blind_m": _mm(self.blind_m),
            "hidden": self.hidden,
            "curvature_per_m": self.curvature_per_m,
            "hood": self.hood,
            "scene": self.scene,
        }


def _mm(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 3)


def estimate_free_ahead(
    scene: RoadScene,
    config: RoadConfig = EVAL_CONFIG,
    corridor_m: float | None = None,
    *,
    pitch_errors_deg: Sequence[float] = PITCH_ERRORS_DEG,
    depth: bool = True,
    depth_checkpoint: str | None = None,
) -> tuple[dict[str, float | None], RoadCamera, np.ndarray]:
    """Render a scene and estimate its free distance ahead every way (module docstring).

    ``depth_checkpoint``: a local depth-network checkpoint for the ``"depthnet"`` and ``"fused"`` estimates
    (loaded once per process), or None.

    Returns:
        ``(method -> metres or None, the camera read from the frame's calibration, the (H, W) bool hood mask)``.
    """
    frame = render_frame(scene, config)
    camera = RoadCamera.from_dict(frame.calibration)
    class_map = frame.class_map()
    hood, _ = hood_mask(scene)
    estimates: dict[str, float | None] = {"geometry": free_ahead(camera, class_map, {EGO_LANE}, corridor_m,
                                                                 ignore_mask=hood)}  # fmt: skip
    for error in pitch_errors_deg:
        believed = camera.with_pitch(camera.pitch_rad + math.radians(error))
        estimates[pitch_method(error)] = free_ahead(believed, class_map, {EGO_LANE}, corridor_m, ignore_mask=hood)
    if depth:
        estimates["depth"] = depth_free_ahead(camera, class_map, frame.depth, {EGO_LANE}, corridor_m)
    if depth_checkpoint is not None:
        predictor = _depth_predictor(str(depth_checkpoint))
        # A network that reads no calibration gives one depth map whatever the pitch is believed to be.
        plain = None if predictor.needs_camera else predictor.predict(frame.image)
        for error in (0.0, *pitch_errors_deg):
            # The whole system believes the pitch: the geometry, the depth back-projection and, for a
            # ground-prior network, the prior it is fed.
            believed = camera if error == 0.0 else camera.with_pitch(camera.pitch_rad + math.radians(error))
            predicted = predictor.predict(frame.image, believed) if plain is None else plain.copy()
            predicted[hood] = 0.0  # no depth on the car's own hood (the mask the geometry ignores too)
            net = depth_free_ahead(believed, class_map, predicted, {EGO_LANE}, corridor_m)
            suffix = "" if error == 0.0 else f" {pitch_method(error)}"
            estimates[f"depthnet{suffix}"] = net
            estimates[f"fused{suffix}"] = fuse_distance(
                estimates["geometry" if error == 0.0 else pitch_method(error)], net
            )
    return estimates, camera, hood


@functools.lru_cache(maxsize=2)
def _depth_predictor(path: str) -> Any:
    """The depth checkpoint at ``path``, loaded once per process (one CPU thread per evaluating process)."""
    from freespace.predict.depth import load_depth_model

    return load_depth_model(path)


class EstimateOptions(TypedDict, total=False):
    """The keywords of :func:`evaluate_frame` (those of :func:`estimate_free_ahead`, with its defaults)."""

    pitch_errors_deg: Sequence[float]
    """Pitch errors of the sensitivity estimates, degrees; default :data:`PITCH_ERRORS_DEG`."""
    depth: bool
    """Whether to add the true-depth estimate; default True."""
    depth_checkpoint: str | None
    """A local depth-network checkpoint for the ``"depthnet"`` and ``"fused"`` estimates; default None."""


def evaluate_frame(
    seed: int,
    config: RoadConfig = EVAL_CONFIG,
    corridor_m: float | None = None,
    **options: Unpack[EstimateOptions],
) -> FrameDistances:
    """Simulate frame ``seed`` and compare its estimates with its ground truth (module docstring).

    Args:
        seed: simulator seed (>= 0).
        config: the simulator configuration (default :data:`EVAL_CONFIG`).
        corridor_m: corridor width, metres; None: 1.8 m.
        pitch_errors_deg: pitch errors of the sensitivity estimates, degrees.
        depth: also the true-depth estimate.
        depth_checkpoint: a local depth-network checkpoint: also the ``"depthnet"`` and ``"fused"`` estimates.

    Returns:
        :class:`FrameDistances`.
    """
    scene = road_scene(seed, config)
    truth = ground_truth_free_ahead(scene, corridor_m)
    estimates, camera, hood = estimate_free_ahead(scene, config, corridor_m, **options)
    footprint = None if truth.distance_m is None else row_footprint_m(camera, truth.distance_m)
    return FrameDistances(
        seed=int(seed),
        truth=truth,
        estimates=estimates,
        row_footprint_m=footprint,
        blind_m=blind_distance_m(camera, hood, corridor_m),
        curvature_per_m=float(scene.road.curvature),
        hood=scene.look.hood is not None,
        scene=scene.scene,
    )


def _evaluate_job(job: tuple[int, RoadConfig, float | None, tuple[float, ...], bool, str | None]) -> FrameDistances:
    seed, config, corridor_m, pitch_errors, depth, depth_checkpoint = job
    if depth_checkpoint is not None and _depth_predictor.cache_info().currsize == 0:
        import torch

        torch.set_num_threads(1)  # one process per core
    return evaluate_frame(
        seed, config, corridor_m, pitch_errors_deg=pitch_errors, depth=depth, depth_checkpoint=depth_checkpoint
    )


def evaluate_distances(
    n: int,
    seed: int = DEFAULT_SEED,
    config: RoadConfig = EVAL_CONFIG,
    corridor_m: float | None = None,
    *,
    pitch_errors_deg: Sequence[float] = PITCH_ERRORS_DEG,
    depth: bool = True,
    depth_checkpoint: str | os.PathLike[str] | None = None,
    workers: int = 1,
) -> list[FrameDistances]:
    """:func:`evaluate_frame` on seeds ``seed .. seed + n - 1``, in that order, on ``workers`` processes.

    Raises:
        FreespaceInputError: n < 1, a negative seed, workers < 1.
    """
    for name, value, low in (("n", n, 1), ("seed", seed, 0), ("workers", workers, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise FreespaceInputError(f"{name} must be an integer >= {low}, got {value!r}")
    ckpt = None if depth_checkpoint is None else str(depth_checkpoint)
    if ckpt is not None:
        _depth_predictor(ckpt)  # a bad checkpoint fails here, once, with its own message
    jobs = [(seed + i, config, corridor_m, tuple(pitch_errors_deg), depth, ckpt) for i in range(n)]
    if workers == 1:
        return [_evaluate_job(job) for job in jobs]
    # With a depth network, fresh ("spawn") workers: a forked child would inherit the parent's torch, thread pool
    # and loaded model, and torch's OpenMP pool does not survive fork (the workers hang on their first forward).
    context = multiprocessing.get_context("spawn" if ckpt is not None else None)
    with process_pool(min(workers, n, os.cpu_count() or 1), context) as pool:
        return list(pool.map(_evaluate_job, jobs, chunksize=max(1, n // (4 * workers))))


# ----------------------------------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class DistanceErrorRow:
    """Relative errors of one estimate over the frames whose truth is in ``[low_m, high_m)`` (module docstring).

    Attributes:
        method: the estimate's name.
        label: the range, e.g. ``"10-20 m"``, ``"60+ m"``, ``"0-40 m (target)"``.
        low_m, high_m: the range, metres (high may be inf).
        frames: how many frames.
        median_abs_pct, p90_abs_pct: median and 90th percentile of |estimate - truth| / truth, percent; None
            without frames.
        within_pct: share of frames within the tolerance, percent; None without frames.
        median_signed_pct: median of (estimate - truth) / truth, percent (> 0: too long); None without frames.
        row_footprint_pct: median ground length of one image row at the truth's range over the truth, percent;
            None where unknown.
        no_estimate: frames whose estimate was None (counted as 0 m, -100 %).
        tolerance: the tolerance, a fraction (0.05).
    """

    method: str
    label: str
    low_m: float
    high_m: float
    frames: int
    median_abs_pct: float | None
    p90_abs_pct: float | None
    within_pct: float | None
    median_signed_pct: float | None
    row_footprint_pct: float | None = None
    no_estimate: int = 0
    tolerance: float = TARGET_TOLERANCE

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["high_m"] = None if math.isinf(self.high_m) else self.high_m
        return out


def _range_label(low: float, high: float) -> str:
    return f"{low:g}+ m" if math.isinf(high) else f"{low:g}-{high:g} m"


def _check_pair(pair: object) -> tuple[float | None, float | None, float | None]:
    if not isinstance(pair, tuple | list) or len(pair) not in (2, 3):
        raise FreespaceInputError(f"each pair must be (truth_m, estimate_m[, row_footprint_m]), got {pair!r}")
    out = []
    for v in pair:
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)):
            raise FreespaceInputError(f"distances must be finite numbers of metres or None, got {pair!r}")
        out.append(None if v is None else float(v))
    if out[0] is not None and out[0] <= 0:
        raise FreespaceInputError(f"a truth must be a positive distance, got {pair!r}")
    return out[0], out[1], out[2] if len(out) == 3 else None


def _row(method: str, label: str, low: float, high: float, items: list, tolerance: float) -> DistanceErrorRow:
    if not items:
        return DistanceErrorRow(method, label, low, high, 0, None, None, None, None, tolerance=tolerance)
    truth = np.array([t for t, _, _ in items])
    estimate = np.array([0.0 if e is None else e for _, e, _ in items])
    signed = (estimate - truth) / truth
    abs_err = np.abs(signed)
    footprints = [f / t for t, _, f in items if f is not None]
    return DistanceErrorRow(
        method=method,
        label=label,
        low_m=low,
        high_m=high,
        frames=len(items),
        median_abs_pct=float(np.median(abs_err) * 100.0),
        p90_abs_pct=float(np.percentile(abs_err, 90) * 100.0),
        # A hair of slack so that an error of exactly the tolerance, computed in floating point, counts.
        within_pct=float(np.mean(abs_err <= tolerance + 1e-12) * 100.0),
        median_signed_pct=float(np.median(signed) * 100.0),
        row_footprint_pct=float(np.median(footprints) * 100.0) if footprints else None,
        no_estimate=sum(e is None for _, e, _ in items),
        tolerance=tolerance,
    )


def distance_error_rows(
    pairs: Iterable[tuple[float | None, float | None] | tuple[float | None, float | None, float | None]],
    method: str = "geometry",
    bins: Sequence[tuple[float, float]] = DISTANCE_BINS_M,
    *,
    target_m: float | None = TARGET_RANGE_M,
    tolerance: float = TARGET_TOLERANCE,
) -> list[DistanceErrorRow]:
    """Bin (truth, estimate) pairs by the truth's range (module docstring).

    Args:
        pairs: ``(truth_m, estimate_m)`` or ``(truth_m, estimate_m, row_footprint_m)``, metres; a truth of None
            is skipped (count those apart), an estimate of None is 0 m.
        method: the estimate's name, copied into the rows.
        bins: ``(low, high)`` metres, ``low <= truth < high`` (high may be inf).
        target_m: also a row over ``0 <= truth < target_m`` labelled ``"0-40 m (target)"``; None: none.
        tolerance: the "within" tolerance, a fraction (0.05).

    Returns:
        One :class:`DistanceErrorRow` per bin, in order (empty bins too), then the target row.

    Raises:
        FreespaceInputError: malformed pairs or bins, a tolerance not in (0, 1).
    """
    if isinstance(tolerance, bool) or not isinstance(tolerance, int | float) or not 0 < tolerance < 1:
        raise FreespaceInputError(f"tolerance must be a fraction in (0, 1), got {tolerance!r}")
    checked = [_check_pair(p) for p in pairs]
    known = [p for p in checked if p[0] is not None]
    ranges = []
    for b in bins:
        if not isinstance(b, tuple | list) or len(b) != 2 or not 0 <= float(b[0]) < float(b[1]):
            raise FreespaceInputError(f"bins must be (low, high) metres with 0 <= low < high, got {b!r}")
        ranges.append((float(b[0]), float(b[1]), _range_label(float(b[0]), float(b[1]))))
    if target_m is not None:
        ranges.append((0.0, float(target_m), f"0-{target_m:g} m (target)"))
    return [
        _row(method, label, low, high, [p for p in known if low <= p[0] < high], float(tolerance))  # type: ignore[operator]
        for low, high, label in ranges
    ]


def _pct(x: float | None, signed: bool = False) -> str:
    if x is None:
        return "-"
    return f"{x:+.1f}" if signed else f"{x:.1f}"


def markdown_distance_table(rows: Sequence[DistanceErrorRow]) -> str:
    """A Markdown table of :func:`distance_error_rows` rows (percent, one decimal; ``-`` where empty).

    Columns: estimate, range, frames, median |error|, p90 |error|, within tolerance, median signed error (bias),
    one image row's footprint at that range; target rows in bold.
    """
    tol = f"{rows[0].tolerance * 100:g} %" if rows else "5 %"
    lines = [
        f"| estimate | range | frames | median \\|error\\| % | p90 \\|error\\| % | within {tol} | bias % | 1 row % |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        within = "-" if r.within_pct is None else f"{r.within_pct:.0f} %"
        label = f"**{r.label}**" if r.label.endswith("(target)") else r.label
        if r.label.endswith("(target)"):
            within = f"**{within}**"
        lines.append(
            f"| {r.method} | {label} | {r.frames} | {_pct(r.median_abs_pct)} | {_pct(r.p90_abs_pct)} | {within} | "
            f"{_pct(r.median_signed_pct, signed=True)} | {_pct(r.row_footprint_pct)} |"
        )
    return "\n".join(lines)


def method_rows(
    frames: Sequence[FrameDistances],
    method: str,
    bins: Sequence[tuple[float, float]] = DISTANCE_BINS_M,
    *,
    causes: Iterable[str] | None = None,
    name: str | None = None,
) -> list[DistanceErrorRow]:
    """:func:`distance_error_rows` of one estimate over evaluated frames, hidden truths left out.

    Args:
        frames: evaluated frames.
        method: the estimate.
        bins: range bins, metres.
        causes: only frames whose truth has one of these causes (``"lane"``, ``"lead"``, ``"obstacle"``,
            ``"road_end"``); None: all.
        name: the rows' method label; None: ``method``.
    """
    keep = None if causes is None else set(causes)
    pairs = [
        (f.truth.distance_m, f.estimates.get(method), f.row_footprint_m)
        for f in frames
        if method in f.estimates and not f.hidden and (keep is None or f.truth.cause in keep)
    ]
    return distance_error_rows(pairs, method if name is None else name, bins)


@dataclass(frozen=True)
class DistanceSummary:
    """What a run of :func:`evaluate_distances` found.

    Attributes:
        frames: how many frames.
        no_truth: frames whose truth is None (nothing blocks), left out of every row.
        hidden: frames whose truth is nearer than the image sees (:attr:`FrameDistances.hidden`), left out too.
        causes: truth cause (``"lane"``, ``"lead"``, ``"obstacle: car"``, ...) -> frames.
        rows: method -> its rows (bins, then the target row).
        target_share_pct: method -> share of frames with a truth below 40 m within 5 %, percent (None: no frames).
        by_cause: ``"geometry"`` rows split by the truth's cause: ``"lane"`` (the corridor leaves the ego lane
            sideways, a grazing edge) and ``"lead/obstacle"`` (the lane's end at the vehicle ahead, an obstacle,
            the road's end: an edge across the corridor).
    """

    frames: int
    no_truth: int
    causes: Mapping[str, int]
    rows: Mapping[str, list[DistanceErrorRow]]
    hidden: int = 0
    target_share_pct: Mapping[str, float | None] = field(default_factory=dict)
    by_cause: Mapping[str, list[DistanceErrorRow]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "no_truth": self.no_truth,
            "hidden": self.hidden,
            "causes": dict(self.causes),
            "target": {"range_m": TARGET_RANGE_M, "tolerance": TARGET_TOLERANCE},
            "target_share_pct": dict(self.target_share_pct),
            "rows": {m: [r.to_dict() for r in rows] for m, rows in self.rows.items()},
            "by_cause": {m: [r.to_dict() for r in rows] for m, rows in self.by_cause.items()},
        }


def summarize(frames: Sequence[FrameDistances]) -> DistanceSummary:
    """Rows of every estimate the frames hold (geometry first), truth causes and the target shares."""
    methods: list[str] = []
    for f in frames:
        methods.extend(m for m in f.estimates if m not in methods)
    causes = Counter(
        "none" if f.truth.cause is None else f.truth.cause + (f": {f.truth.category}" if f.truth.category else "")
        for f in frames
    )
    rows = {m: method_rows(frames, m) for m in methods}
    share = {m: r[-1].within_pct for m, r in rows.items()}
    by_cause = {}
    if "geometry" in methods:
        for label, kinds in (("lane", ("lane",)), ("lead/obstacle", ("lead", "obstacle", "road_end"))):
            by_cause[label] = method_rows(frames, "geometry", causes=kinds, name=f"geometry, {label}")
    return DistanceSummary(
        frames=len(frames),
        no_truth=sum(f.truth.distance_m is None for f in frames),
        causes=dict(sorted(causes.items(), key=lambda kv: -kv[1])),
        rows=rows,
        hidden=sum(f.hidden for f in frames),
        target_share_pct=share,
        by_cause=by_cause,
    )


__all__ = [
    "DEFAULT_SEED",
    "DEPTH_MAX_HEIGHT_M",
    "DISTANCE_BINS_M",
    "EVAL_CONFIG",
    "PITCH_ERRORS_DEG",
    "TARGET_RANGE_M",
    "TARGET_TOLERANCE",
    "DistanceErrorRow",
    "DistanceSummary",
    "FrameDistances",
    "GroundTruthAhead",
    "blind_distance_m",
    "depth_free_ahead",
    "distance_error_rows",
    "estimate_free_ahead",
    "evaluate_distances",
    "evaluate_frame",
    "ground_truth_free_ahead",
    "markdown_distance_table",
    "method_rows",
    "part_footprint",
    "pitch_method",
    "row_footprint_m",
    "summarize",
]
