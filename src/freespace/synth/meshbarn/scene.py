"""Random mesh-barn frames: a fence of one of five designs, cows, feed, floor and clutter as triangle meshes,
rasterised and seen through the D435-like stereo model of :mod:`freespace.synth.meshbarn.stereo`.

Frames (metres)
---------------
*World W*: x along the fence, y horizontal into the pen (the feed alley at y < 0), z up from the alley floor;
the fence's front face passes through the x axis, leaning toward the alley by ``lean`` degrees (0 for most
designs): face points satisfy ``n . p = 0`` with the normal ``n = (0, cos lean, sin lean)`` into the pen.

*Sensor S*: x right, y down, z forward (the D435's depth frame); ``p_S = R^T (p_W - c)`` with c the camera
centre and R's columns the sensor axes in W. The camera stands ``standoff`` in front of the face at a height,
turned by yaw, pitched down to look at a point of the face, and rolled about its optical axis.

Label rule (the same as :mod:`freespace.synth.barn`'s)
------------------------------------------------------
The *protrusion* of a sensor-frame point p is ``(offset - n_S . p) / n_S,z``: how far p lies in front of the
front-face plane along the sensor's z axis (``n_S`` the face normal in S, ``offset = n_S . q`` for q on the
face). **Collision (label 1)** iff at least ``MIN_PIXELS`` (10) pixels of the ideal (noise-free) render see a
cow part (any part named ``cow_*``) at a protrusion >= ``THRESHOLD_M`` (0.05 m), inside the label region (the
default GridSpec's: -0.75 <= x < 0.75, -0.5 <= y < 0.5, 0 < z <= 2 m) and measurable by the sensor
(:func:`~freespace.synth.meshbarn.stereo.measurable`: in range, seen by the right imager, right of the left
band). Noise plays no part.

Margins: the two classes are kept apart. In a collision frame every cow reaching through reaches
``COLLISION_BAND_M`` (0.15-0.50 m, the analytic maximum over its mesh along the sensor's z) and at least
``MIN_PIXELS`` measurable pixels see a cow ``SEEN_MARGIN_M`` (0.10 m) or more out; every other cow, and every
cow of a no-collision frame, has all its parts at least ``BEHIND_M`` (0.05 m) behind the face plane,
perpendicular to it (so along the sensor's z too). Feed, floor, fence, trough, tub, person and column never
count, wherever they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.grid.spec import GridSpec
from freespace.io.barn import CLASSES
from freespace.synth import dataset_files
from freespace.synth.meshbarn.cows import CowShape, cow_mesh, draw_shape, head_frame
from freespace.synth.meshbarn.fences import FENCE_DESIGNS, FenceBuild, Opening, build_fence, lean_rotation
from freespace.synth.meshbarn.mesh import Mesh, box, height_field, loft, merge, rotation_xyz, superquadric, tube
from freespace.synth.meshbarn.noise import fractal_noise, value_noise
from freespace.synth.meshbarn.raster import rasterize
from freespace.synth.meshbarn.stereo import MATERIAL_NAMES, StereoParams, measurable, stereo_depth

Range = tuple[float, float]

THRESHOLD_M = 0.05
MIN_PIXELS = 10
COLLISION_BAND_M: Range = (0.15, 0.50)
SEEN_MARGIN_M = 0.10
BEHIND_M = 0.05
COW_PREFIX = "cow_"

#: Every part a scene can hold, with its surface material (:data:`~freespace.synth.meshbarn.stereo.MATERIALS`).
PARTS: tuple[tuple[str, str], ...] = (
    ("floor", "concrete"),
    ("floor_wet", "wet"),
    ("feed", "feed"),
    ("curb", "concrete"),
    ("pen_floor", "concrete"),
    ("wall", "wall"),
    ("rail", "steel"),
    ("bar", "steel"),
    ("post", "steel"),
    ("cable", "steel"),
    ("mesh", "steel"),
    ("gate", "steel"),
    ("board", "wood"),
    ("wood_post", "wood"),
    ("trough", "plastic"),
    ("tub", "plastic"),
    ("person", "cloth"),
    ("column", "concrete"),
    ("cow_head", "coat"),
    ("cow_ear", "coat"),
    ("cow_horn", "coat"),
    ("cow_neck", "coat"),
    ("cow_body", "coat"),
    ("cow_leg", "coat"),
)
PART_NAMES: tuple[str, ...] = tuple(name for name, _ in PARTS)
_PART_INDEX = {name: i for i, name in enumerate(PART_NAMES)}
_PART_MATERIAL = np.array([MATERIAL_NAMES.index(m) for _, m in PARTS], dtype=np.int64)
COW_PARTS: tuple[int, ...] = tuple(i for i, n in enumerate(PART_NAMES) if n.startswith(COW_PREFIX))

FEED_KINDS: tuple[str, ...] = ("none", "spread", "windrow", "heaps", "heavy")
CLUTTER_KINDS: tuple[str, ...] = ("none", "trough", "tub", "person", "column")


def part_index(name: str) -> int:
    """The index of a part name in :data:`PART_NAMES`."""
    return _PART_INDEX[name]


@dataclass(frozen=True)
class MeshBarnConfig:
    """How :func:`mesh_barn_frame` draws scenes; ranges ``(low, high)`` are drawn uniformly.

    Attributes:
        designs: fence designs drawn from, uniformly (some of :data:`FENCE_DESIGNS`).
        standoff_m: camera in front of the face's foot, horizontally, metres.
        camera_height_m: camera above the alley floor, metres.
        camera_yaw_deg: camera turned about the vertical from the face normal, degrees.
        camera_roll_deg: camera turned about its optical axis, degrees.
        aim_height_m: height of the face point the camera is pitched to look at, metres.
        face_distance_m: accepted depth of the face on the optical axis, metres (draws outside are redrawn).
        max_cows: cows at the fence, at most (collision frames: at least 1).
        bare_fraction: share of no-collision frames without any cow (the bare-fence subset).
        feed_heavy_fraction: share of frames with heavy feed: windrows or heaps 0.18-0.35 m high reaching
            0.4-0.7 m out (the feed-heavy subset).
        feed_probability: chance of other feed (spread, windrow, heaps) in the remaining frames.
        clutter_probability: chance of one clutter object (trough, tub, person or column).
        min_head_depth_m: no cow part seen nearer than this depth, metres.
        max_tries: scenes drawn per frame at most.
        label_region: the region a collision must be seen in (sensor frame).
    """

    designs: tuple[str, ...] = FENCE_DESIGNS
    standoff_m: Range = (0.45, 1.55)
    camera_height_m: Range = (0.3, 1.35)
    camera_yaw_deg: Range = (-20.0, 20.0)
    camera_roll_deg: Range = (-10.0, 10.0)
    aim_height_m: Range = (0.25, 1.1)
    face_distance_m: Range = (0.45, 1.8)
    max_cows: int = 4
    bare_fraction: float = 0.3
    feed_heavy_fraction: float = 0.25
    feed_probability: float = 0.75
    clutter_probability: float = 0.4
    min_head_depth_m: float = 0.35
    max_tries: int = 60
    label_region: GridSpec = field(default_factory=GridSpec)

    def __post_init__(self) -> None:
        designs = tuple(self.designs) if isinstance(self.designs, tuple | list) else ()
        if not designs or any(d not in FENCE_DESIGNS for d in designs):
            raise FreespaceInputError(f"MeshBarnConfig.designs must be some of {FENCE_DESIGNS}, got {self.designs!r}")
        object.__setattr__(self, "designs", designs)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith(("_m", "_deg")) and f.name != "min_head_depth_m":
                object.__setattr__(self, f.name, dataset_files.check_range(value, f"MeshBarnConfig.{f.name}"))
        for name in ("bare_fraction", "feed_heavy_fraction", "feed_probability", "clutter_probability"):
            value = dataset_files.check_finite(getattr(self, name), f"MeshBarnConfig.{name}")
            if not 0 <= value <= 1:
                raise FreespaceInputError(f"MeshBarnConfig.{name} must lie in [0, 1], got {value}")
            object.__setattr__(self, name, value)
        for name in ("max_cows", "max_tries"):
            object.__setattr__(self, name, dataset_files.check_int(getattr(self, name), f"MeshBarnConfig.{name}", 1))
        depth = dataset_files.check_finite(self.min_head_depth_m, "MeshBarnConfig.min_head_depth_m")
        checks = [
            (0.3 <= depth < self.face_distance_m[0], "min_head_depth_m must be >= 0.3 and below face_distance_m"),
            (self.standoff_m[0] > 0.2 and self.camera_height_m[0] > 0.1, "standoff_m > 0.2 and camera_height_m > 0.1"),
            (-40 <= self.camera_yaw_deg[0] and self.camera_yaw_deg[1] <= 40, "camera_yaw_deg must lie in [-40, 40]"),
            (-30 <= self.camera_roll_deg[0] and self.camera_roll_deg[1] <= 30, "camera_roll_deg must lie in [-30, 30]"),
            (self.face_distance_m[1] <= 2.0, "face_distance_m must end by 2 m (the label region's depth)"),
        ]
        dataset_files.check_config("MeshBarnConfig", checks, self.label_region)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (ranges as lists, label_region as GridSpec fields)."""
        return dataset_files.config_record(self)


@dataclass(frozen=True)
class Pose:
    """The camera in W: centre (3,), rotation (3, 3) with the sensor axes as columns; the face plane in S."""

    centre: np.ndarray
    rotation: np.ndarray
    lean_deg: float

    @property
    def normal_w(self) -> np.ndarray:
        a = math.radians(self.lean_deg)
        return np.array([0.0, math.cos(a), math.sin(a)])

    @property
    def normal_s(self) -> np.ndarray:
        """The face normal (into the pen) in S."""
        return self.rotation.T @ self.normal_w

    @property
    def offset_s(self) -> float:
        """``n_S . q`` for q on the face, S (the face holds W's origin)."""
        return float(self.normal_s @ (self.rotation.T @ -self.centre))

    def to_sensor(self, points_w: np.ndarray) -> np.ndarray:
        """(N, 3) W -> (N, 3) S, metres."""
        return (np.asarray(points_w) - self.centre) @ self.rotation

    def to_world(self, points_s: np.ndarray) -> np.ndarray:
        return np.asarray(points_s) @ self.rotation.T + self.centre

    def protrusion(self, points_s: np.ndarray) -> np.ndarray:
        """(N, 3) S -> (N,) protrusion along the sensor's z, metres (> 0 in front of the face)."""
        n = self.normal_s
        return (self.offset_s - np.asarray(points_s) @ n) / n[2]

    def perpendicular(self, points_w: np.ndarray) -> np.ndarray:
        """(N, 3) W -> (N,) distance in front of the face plane, perpendicular to it, metres."""
        return -(np.asarray(points_w) @ self.normal_w)


def camera_rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """(3, 3) sensor axes (x right, y down, z forward) in W as columns: looking along +y at 0, yaw > 0 toward
    +x, pitch > 0 down, roll turning the image's x axis toward its y axis."""
    y, p, r = (math.radians(v) for v in (yaw_deg, pitch_deg, roll_deg))
    axis = np.array([math.sin(y) * math.cos(p), math.cos(y) * math.cos(p), -math.sin(p)])
    x0 = np.array([math.cos(y), -math.sin(y), 0.0])
    y0 = np.cross(axis, x0)
    x, yy = math.cos(r) * x0 + math.sin(r) * y0, -math.sin(r) * x0 + math.cos(r) * y0
    return np.stack([x, yy, axis], axis=1)


@dataclass(frozen=True)
class MeshScene:
    """A built scene: one mesh in the sensor frame, the face plane and what was drawn.

    Attributes:
        mesh: every face, sensor frame, metres; ``mesh.parts`` index :data:`PART_NAMES`.
        pose: the camera and face plane.
        cows: per cow: ``{"x_m", "state", "protrusion_m", "perpendicular_m", "shape"}`` (the analytic maxima
            over its mesh: along the sensor's z, and perpendicular to the face).
        facts: JSON-ready tags (design, feed, clutter, floor, camera).
    """

    mesh: Mesh
    pose: Pose
    cows: tuple[dict[str, Any], ...]
    facts: dict[str, Any]


def _visible_x(pose: Pose, intrinsics: PinholeIntrinsics, x_c: float) -> tuple[float, float]:
    """x range (W, metres) of the fence slab and alley floor the image can see, with a margin."""
    w, h = intrinsics.width, intrinsics.height
    us = np.concatenate([np.linspace(0, w - 1, 17), np.full(9, 0.0), np.full(9, w - 1.0)])
    vs = np.concatenate([np.full(17, h - 1.0), np.linspace(0, h - 1, 9), np.linspace(0, h - 1, 9)])
    us, vs = np.concatenate([us, np.linspace(0, w - 1, 17)]), np.concatenate([vs, np.zeros(17)])
    rays = np.stack([(us - intrinsics.cx) / intrinsics.fx, (vs - intrinsics.cy) / intrinsics.fy, np.ones_like(us)], 1)
    d = rays @ pose.rotation.T  # (N, 3) W directions
    c = pose.centre
    xs = []
    for di in d:
        t = []
        if di[1] > 1e-3:
            t.append((0.4 - c[1]) / di[1])  # just behind the fence
        if di[2] < -1e-3:
            t.append(-c[2] / di[2])  # the floor
        if not t:
            return x_c - 4.0, x_c + 4.0
        xs.append(c[0] + min(t) * di[0])
    return max(min(xs) - 0.4, x_c - 4.0), min(max(xs) + 0.4, x_c + 4.0)


def _floor_and_feed(
    rng: np.random.Generator, x_lo: float, x_hi: float, y_lo: float, feed_kind: str, x_c: float
) -> tuple[Mesh, dict[str, Any]]:
    """The alley floor with its feed as one height field (2 cm cells) over [x_lo, x_hi] x [y_lo, 0.12]."""
    cell = 0.02
    xs = np.arange(x_lo, x_hi + cell, cell)
    ys = np.arange(y_lo, 0.12 + cell, cell)
    gx, gy = np.meshgrid(xs, ys)
    slope_x, slope_y = rng.uniform(-0.02, 0.02), rng.uniform(-0.03, 0.03)
    floor = slope_x * gx + slope_y * gy
    edge = bool(rng.random() < 0.4)
    edge_y, edge_h = rng.uniform(-1.3, -0.45), rng.uniform(0.015, 0.05) * (1 if rng.random() < 0.5 else -1)
    if edge:  # a step of the floor surface (a feed table's edge, a worn strip), 1 cm wide
        floor += edge_h * (0.5 + 0.5 * np.tanh((gy - edge_y) / 0.005)) - edge_h * (
            0.5 + 0.5 * math.tanh(-edge_y / 0.005)
        )
    floor += 0.002 * fractal_noise(rng, floor.shape, 8.0)
    wet = bool(rng.random() < 0.35)
    wet_field = fractal_noise(rng, floor.shape, 20.0)
    wet_mask = wet & (wet_field > np.quantile(wet_field, 1 - rng.uniform(0.05, 0.3)))

    t = np.zeros_like(floor)
    n_x = value_noise(rng, (1, len(xs)), 12.0)[0]  # along the fence
    lumps = np.clip(0.85 + 0.15 * fractal_noise(rng, floor.shape, 10.0, octaves=2), 0.4, 1.3)  # 20 cm lumps
    grain = 0.008 * value_noise(rng, floor.shape, 2.0)  # chopped forage, metres
    heaps = int(rng.integers(2, 7))
    heap_draws = rng.uniform(size=(heaps, 4))
    shape_draws = rng.uniform(size=6)
    if feed_kind == "spread":
        reach = 0.3 + 0.4 * shape_draws[0]
        ragged = reach + 0.08 * value_noise(rng, (1, len(xs)), 8.0)[0][None, :]
        t = (0.01 + 0.03 * shape_draws[1]) * lumps / (1 + np.exp((-gy - ragged) / 0.02))
        cap = 0.05
    elif feed_kind in ("windrow", "heavy"):
        heavy = feed_kind == "heavy"
        height = (0.18 + 0.15 * shape_draws[0]) if heavy else (0.05 + 0.10 * shape_draws[0])
        width = (0.2 + 0.15 * shape_draws[1]) if heavy else (0.1 + 0.12 * shape_draws[1])
        centre = -((0.2 + 0.15 * shape_draws[2]) if heavy else (0.12 + 0.18 * shape_draws[2]))
        wide = np.clip(1 + 0.2 * n_x, 0.6, 1.4)[None, :]
        profile = np.clip(1 - ((gy - centre) / (width * wide)) ** 2, 0, None) ** 0.8
        if shape_draws[3] < 0.5:  # pushed up against the fence: no valley between the windrow and the face
            profile = np.where(gy > centre, np.maximum(profile, 0.85 * (gy < 0.05)), profile)
        t = height * profile * np.clip(1 + 0.15 * n_x, 0.7, 1.3)[None, :] * lumps
        if heavy and shape_draws[4] < 0.5:  # and a heap on top
            hx, hy = x_c + (shape_draws[5] - 0.5) * 1.2, centre - 0.05
            r = np.hypot(gx - hx, gy - hy) / (0.25 + 0.1 * shape_draws[1])
            t = np.maximum(t, (height + 0.05) * np.clip(1 - r**2, 0, None) ** 1.5 * lumps)
        cap = 0.38 if heavy else 0.18
    elif feed_kind == "heaps":
        for hx, hy, hr, hh in heap_draws:
            x0, y0, r0, h0 = x_c + (hx - 0.5) * 2.4, -(0.05 + 0.45 * hy), 0.1 + 0.2 * hr, 0.05 + 0.15 * hh
            r = np.hypot(gx - x0, gy - y0) / r0
            t = np.maximum(t, h0 * np.clip(1 - r**2, 0, None) ** 1.5 * lumps)
        cap = 0.22
    else:
        cap = 0.0
    t = np.where((gy < 0.1) & (t > 0.003), np.clip(t + grain, 0.0, cap), 0.0)
    heights = floor + t

    def cells(a: np.ndarray) -> np.ndarray:
        """Mean of each grid cell's four corners."""
        return (a[:-1, :-1] + a[1:, 1:] + a[:-1, 1:] + a[1:, :-1]) / 4

    parts = np.where(cells(wet_mask.astype(float)) > 0.5, part_index("floor_wet"), part_index("floor"))
    parts = np.where(cells(t) > 0.004, part_index("feed"), parts)
    in_feed = t > 0.02
    facts = {
        "feed_kind": feed_kind,
        "feed": bool(in_feed.any()),
        "feed_heavy": feed_kind == "heavy",
        "feed_height_m": float(t.max()),
        "feed_reach_m": float(-gy[in_feed].min()) if in_feed.any() else 0.0,
        "floor_slope_pct": [100 * slope_x, 100 * slope_y],
        "floor_edge": edge,
        "wet_floor": bool(wet_mask.any()),
    }
    return height_field(xs, ys, heights, parts.astype(np.int64)), facts


def _clutter(rng: np.random.Generator, kind: str, pose: Pose, back: float, pen_z: float, x_c: float) -> list[Mesh]:
    """One clutter object of ``kind`` (W): a trough in the pen, a tub in the alley, a person's legs in the
    alley, or a column at the fence line."""
    d = rng.uniform(size=6)
    side = 1.0 if d[0] < 0.5 else -1.0
    cam = pose.centre
    if kind == "trough":
        length, width, height = 1.0 + d[1], 0.4 + 0.2 * d[2], 0.6 + 0.25 * d[3]
        body = superquadric((length / 2, width / 2, height / 2), (0.15, 0.15), part_index("trough"))
        where = (x_c + side * (0.3 + 1.2 * d[4]), back + 0.35 + width / 2 + 0.5 * d[5], pen_z + height / 2)
        return [body.transformed(rotation_xyz(0, 0, (d[5] - 0.5) * 0.6), where)]
    if kind == "tub":
        radius, height = 0.22 + 0.13 * d[1], 0.25 + 0.15 * d[2]
        x, y = cam[0] + side * (0.35 + 0.8 * d[3]), -(0.15 + radius + 0.4 * d[4])
        ring = np.linspace([x, y, -0.02], [x, y, height], 4)
        r = np.linspace(radius * 0.85, radius, 4)
        return [loft(ring, r, r, part_index("tub"), sides=20)]
    if kind == "person":
        x = cam[0] + side * (0.45 + 0.8 * d[1])
        y = min(-(0.3 + 0.7 * d[2]), cam[1] + 0.5)
        turn = rotation_xyz(0, 0, 2 * math.pi * d[3])
        out = []
        for s in (-1.0, 1.0):
            foot = np.array([x, y, 0.0]) + turn @ np.array([s * 0.11, 0.0, 0.0])
            spine = np.linspace(foot + np.array([0.0, 0.0, 0.1]), foot + np.array([0.0, 0.0, 0.9]), 6)
            r = np.linspace(0.065, 0.095, 6)
            out.append(loft(spine, r, r, part_index("person"), sides=10))
            boot = box((0.06, 0.14, 0.06), part_index("person")).transformed(turn, foot + turn @ [0, -0.04, 0.06])
            out.append(boot)
        hips = superquadric((0.2, 0.13, 0.22), (0.6, 0.8), part_index("person"))
        out.append(hips.transformed(turn, np.array([x, y, 1.02])))
        return out
    width = 0.2 + 0.1 * d[1]
    x = cam[0] + side * (0.1 + 0.7 * d[2])
    front = -0.25 * d[3]
    if d[4] < 0.5:
        return [
            box((width / 2, width / 2, 1.6), part_index("column")).transformed(np.eye(3), (x, front + width / 2, 1.5))
        ]
    return [
        tube([(x, front + width / 2, -0.1), (x, front + width / 2, 3.0)], width / 2, part_index("column"), sides=14)
    ]


@dataclass(frozen=True)
class _Cow:
    x_m: float
    state: str
    front: Mesh
    back: Mesh
    shape: CowShape
    protrusion_m: float
    perpendicular_m: float

    def info(self) -> dict[str, Any]:
        """What :attr:`MeshScene.cows` holds of the cow (JSON-ready)."""
        return {
            "x_m": self.x_m,
            "state": self.state,
            "protrusion_m": self.protrusion_m,
            "perpendicular_m": self.perpendicular_m,
            "shape": self.shape.to_dict(),
        }


def _cow_extremes(pose: Pose, meshes: list[Mesh]) -> tuple[float, float, np.ndarray]:
    """(largest protrusion along the sensor's z, largest perpendicular protrusion, the vertex (S) of the first)."""
    v = np.concatenate([m.vertices for m in meshes])
    s = pose.to_sensor(v)
    prot = pose.protrusion(s)
    k = int(np.argmax(prot))
    return float(prot[k]), float(pose.perpendicular(v).max()), s[k]


def _place_cow(
    rng: np.random.Generator,
    pose: Pose,
    fence: FenceBuild,
    pen_z: float,
    others: list[_Cow],
    state: str,
    key: bool,
    config: MeshBarnConfig,
    intrinsics: PinholeIntrinsics,
    params: StereoParams,
) -> _Cow | None:
    """A cow whose head reaches ``state`` ("through": 0.15-0.50 m out; "inside": >= 5 cm behind); with
    ``key`` its most protruding point is aimed into the label region and checked to lie there. None when no
    place is found in a few draws."""
    shape = draw_shape(rng)
    lean = lean_rotation(fence.lean_deg)
    for _ in range(8):
        pitch, yaw, roll = rng.uniform(-10.0, 75.0), rng.uniform(-40.0, 40.0), rng.uniform(-15.0, 15.0)
        aim = rng.uniform(size=4)
        if not fence.openings:
            return None
        x_q, z_q = _poll_point(pose, fence, config.label_region, shape, pitch, aim, key)
        if any(abs(x_q - o.x_m) < 0.3 * (o.shape.scale + shape.scale) + 0.05 for o in others):
            continue
        poll0 = lean @ np.array([x_q, 0.0, z_q])
        frame = head_frame(pitch, yaw, roll)
        shoulder = np.array(
            [x_q + (aim[3] - 0.5) * 0.2, fence.back_m + 0.3 + 0.25 * aim[2], pen_z + shape.shoulder_height]
        )
        body_yaw = float(rng.uniform(-15.0, 15.0))
        if state == "through":
            target = float(rng.uniform(COLLISION_BAND_M[0] + 0.01, COLLISION_BAND_M[1] - 0.02))
        else:
            target = float(rng.uniform(-0.40, -(BEHIND_M + 0.01)))
        front, back, prot, perp, tip = _reach(
            pose, fence, shape, poll0, frame, shoulder, body_yaw, pen_z, state, target
        )
        if not (COLLISION_BAND_M[0] <= prot <= COLLISION_BAND_M[1] if state == "through" else perp <= -BEHIND_M):
            continue
        head_z = front.vertices[:, 2].min()
        if head_z < 0.03 or (head_z < pen_z + 0.03 and front.vertices[:, 1].min() > 0.05):
            continue  # the head would be under the floor
        if key and not _tip_in_view(tip, config, intrinsics, params):
            continue
        near = pose.to_sensor(front.vertices)[:, 2].min()
        if near < config.min_head_depth_m - 0.05:
            continue
        return _Cow(x_q, state, front, back, shape, prot, perp)
    return None


def _poll_point(
    pose: Pose, fence: FenceBuild, region: GridSpec, shape: CowShape, pitch: float, aim: np.ndarray, key: bool
) -> tuple[float, float]:
    """(x, z) in the fence's unleant frame, metres, of a cow's poll in one of the fence's openings. With ``key``:
    the opening nearest to the face point the grid sees at an (x, y) drawn by ``aim`` inside the label region,
    the poll somewhat above it; else an opening and a point in it drawn by ``aim``."""
    if key:
        n = pose.normal_s
        xs = region.x_min + (0.2 + 0.6 * aim[0]) * (region.x_max - region.x_min)
        ys = region.y_min + (0.2 + 0.6 * aim[1]) * (region.y_max - region.y_min)
        zs = (pose.offset_s - n[0] * xs - n[1] * ys) / n[2]
        local = lean_rotation(fence.lean_deg).T @ pose.to_world(np.array([xs, ys, zs]))
        x_t = float(local[0])
        z_t = float(local[2]) + 0.25 * shape.head_length * math.sin(math.radians(max(pitch, 0)))
        choice = min(fence.openings, key=lambda o: _opening_distance(o, x_t, z_t))
    else:
        choice = fence.openings[int(aim[0] * len(fence.openings)) % len(fence.openings)]
        x_t, z_t = None, choice.z0 + aim[1] * (choice.z1 - choice.z0)
    z_q = float(np.clip(z_t, choice.z0, choice.z1))
    left, right = choice.span(z_q)
    x_q = float(np.clip(x_t, left, right)) if x_t is not None else float(left + aim[2] * (right - left))
    return x_q, z_q


def _reach(
    pose: Pose,
    fence: FenceBuild,
    shape: CowShape,
    poll0: np.ndarray,
    frame: np.ndarray,
    shoulder: np.ndarray,
    body_yaw: float,
    pen_z: float,
    state: str,
    target: float,
) -> tuple[Mesh, Mesh, float, float, np.ndarray]:
    """The cow's meshes (front, back) with its head moved along y to bring its protrusion ("through": along the
    sensor's z; else perpendicular to the face) to ``target`` metres, and (protrusion, perpendicular, tip) of
    the last try (:func:`_cow_extremes`).

    Moving the head by -delta along y changes each protrusion by delta cos(lean) / n_z (along the sensor's z) or
    delta cos(lean) (perpendicular): the neck bends, so a few steps close in on the target."""
    n_z = float(pose.normal_s[2])
    gain = math.cos(math.radians(fence.lean_deg)) / (n_z if state == "through" else 1.0)
    delta = 0.0
    for _ in range(4):
        front, back = cow_mesh(shape, poll0 - [0.0, delta, 0.0], frame, shoulder, body_yaw, pen_z, _part)
        prot, perp, tip = _cow_extremes(pose, [front, back])
        got = prot if state == "through" else perp
        if abs(got - target) < 0.002:
            break
        delta += (target - got) / gain
    return front, back, prot, perp, tip


def _tip_in_view(tip: np.ndarray, config: MeshBarnConfig, intrinsics: PinholeIntrinsics, params: StereoParams) -> bool:
    """Whether a key cow's most protruding point (3,) sensor frame, metres, lies 3 cm inside the label region, at
    a depth it may be seen at, and where the right imager and the left band let the sensor measure it."""
    region, k = config.label_region, intrinsics
    u_tip = k.cx + k.fx * tip[0] / tip[2]
    margin = 0.03
    return bool(
        region.x_min + margin <= tip[0] < region.x_max - margin
        and region.y_min + margin <= tip[1] < region.y_max - margin
        and config.min_head_depth_m <= tip[2] <= region.z_max - 0.05
        and u_tip > k.fx * params.baseline_m / tip[2] + params.left_band_px + 8
        and u_tip < k.width - 8
    )


def _part(name: str) -> int:
    return _PART_INDEX[name]


def _opening_distance(o: Opening, x: float, z: float) -> float:
    zc = min(max(z, o.z0), o.z1)
    left, right = o.span(zc)
    return abs(z - zc) + max(left - x, 0.0, x - right)


def draw_scene(
    rng: np.random.Generator,
    collision: bool,
    config: MeshBarnConfig,
    intrinsics: PinholeIntrinsics,
    params: StereoParams,
) -> MeshScene | None:
    """One random scene for the class (its label still to be checked on the render); None when the draw does
    not fit (camera looking past the fence, a key cow that finds no place).

    The draws come in a fixed order (the same-seed-same-bytes guarantee rests on it): the fence design, the
    camera, the fence, the pen, the feed and floor, the clutter, the cows.
    """
    design = config.designs[int(rng.integers(len(config.designs)))]
    camera = _draw_camera(rng, config)
    x_c = camera.x_c
    x_lo, x_hi = _visible_x(Pose(camera.centre, camera.rotation, 0.0), intrinsics, x_c)
    fence = build_fence(rng, design, x_lo, x_hi, _part)
    pose = Pose(camera.centre, camera.rotation, fence.lean_deg)
    n = pose.normal_s
    if n[2] < 0.5:
        return None
    face_distance = pose.offset_s / n[2]
    if not config.face_distance_m[0] <= face_distance <= config.face_distance_m[1]:
        return None

    meshes: list[Mesh] = [fence.mesh.transformed(lean_rotation(fence.lean_deg), (0.0, 0.0, 0.0))]
    pen, pen_z = _pen(rng, x_lo, x_hi, x_c)
    meshes += pen
    feed_kind = _draw_feed_kind(rng, config)
    floor, floor_facts = _floor_and_feed(rng, x_lo, x_hi, -camera.standoff_m - 0.1, feed_kind, x_c)
    meshes.append(floor)
    clutter = CLUTTER_KINDS[1 + int(rng.integers(4))] if rng.random() < config.clutter_probability else "none"
    if clutter != "none":
        meshes += _clutter(rng, clutter, pose, fence.back_m, pen_z, x_c)
    cows = _draw_cows(rng, collision, pose, fence, pen_z, config, intrinsics, params)
    if cows is None:
        return None
    for cow in cows:
        meshes += [cow.front, cow.back]

    world = merge(meshes)
    mesh = Mesh(pose.to_sensor(world.vertices), world.faces, world.parts)
    facts = {
        "fence_design": design,
        "fence_lean_deg": fence.lean_deg,
        "fence_back_m": fence.back_m,
        "fence": fence.facts,
        "curb_height_m": pen_z,
        **floor_facts,
        "clutter": clutter,
        "n_cows": len(cows),
        "bare_fence": not cows,
        "camera_height_m": camera.height_m,
        "camera_pitch_deg": camera.pitch_deg,
        "camera_roll_deg": camera.roll_deg,
        "camera_yaw_deg": camera.yaw_deg,
        "standoff_m": camera.standoff_m,
        "fence_distance_m": float(face_distance),
    }
    return MeshScene(mesh, pose, tuple(cow.info() for cow in cows), facts)


@dataclass(frozen=True)
class _Camera:
    """A drawn camera (W, metres and degrees): ``standoff_m`` in front of the face's foot, ``height_m`` above
    the alley floor, at ``x_c`` along the fence; yaw, roll and pitch (down) as :func:`camera_rotation` takes
    them, and that rotation (3, 3)."""

    standoff_m: float
    height_m: float
    yaw_deg: float
    roll_deg: float
    pitch_deg: float
    x_c: float
    rotation: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        """(3,) W, metres."""
        return np.array([self.x_c, -self.standoff_m, self.height_m])


def _draw_camera(rng: np.random.Generator, config: MeshBarnConfig) -> _Camera:
    """A camera pose from ``config``'s ranges, pitched down to look at a drawn aim height (to +-4 degrees)."""

    def u(r: Range) -> float:
        return float(rng.uniform(r[0], r[1]))

    standoff, height, yaw = u(config.standoff_m), u(config.camera_height_m), u(config.camera_yaw_deg)
    roll = float(np.clip(rng.normal(0.0, 0.5 * max(abs(v) for v in config.camera_roll_deg)), *config.camera_roll_deg))
    aim = u(config.aim_height_m)
    pitch = float(np.clip(math.degrees(math.atan2(height - aim, standoff)) + rng.uniform(-4.0, 4.0), -15.0, 45.0))
    x_c = float(rng.uniform(-1.0, 1.0))
    return _Camera(standoff, height, yaw, roll, pitch, x_c, camera_rotation(yaw, pitch, roll))


def _pen(rng: np.random.Generator, x_lo: float, x_hi: float, x_c: float) -> tuple[list[Mesh], float]:
    """The pen behind the fence (W): a curb under the fence (half the time), the barn wall and the pen floor;
    with the pen floor's height above the alley floor, metres (0 without a curb)."""
    meshes = []
    curb = bool(rng.random() < 0.5)
    pen_z = float(rng.uniform(0.08, 0.3)) if curb else 0.0
    if curb:
        depth = float(rng.uniform(0.15, 0.3))
        meshes.append(
            box(((x_hi - x_lo) / 2, depth / 2, (pen_z + 0.1) / 2), _part("curb")).transformed(
                np.eye(3), ((x_lo + x_hi) / 2, depth / 2, (pen_z - 0.1) / 2)
            )
        )
    wall_y = float(rng.uniform(3.0, 8.0))
    meshes.append(box((8.0, 0.05, 2.0), _part("wall")).transformed(np.eye(3), (x_c, wall_y + 0.05, 1.9)))
    meshes.append(
        box((8.0, (wall_y - 0.1) / 2, 0.05), _part("pen_floor")).transformed(
            np.eye(3), (x_c, 0.1 + (wall_y - 0.1) / 2, pen_z - 0.05)
        )
    )
    return meshes, pen_z


def _draw_feed_kind(rng: np.random.Generator, config: MeshBarnConfig) -> str:
    """One of :data:`FEED_KINDS`: "heavy" with ``feed_heavy_fraction``, else spread, windrow or heaps with
    ``feed_probability``, else "none"."""
    if rng.random() < config.feed_heavy_fraction:
        return "heavy"
    return ("spread", "windrow", "heaps")[int(rng.integers(3))] if rng.random() < config.feed_probability else "none"


def _draw_cows(
    rng: np.random.Generator,
    collision: bool,
    pose: Pose,
    fence: FenceBuild,
    pen_z: float,
    config: MeshBarnConfig,
    intrinsics: PinholeIntrinsics,
    params: StereoParams,
) -> list[_Cow] | None:
    """The cows at the fence: in a collision frame 1 to ``max_cows``, the first (the key cow) reaching through
    and the others through or inside; in a no-collision frame none (``bare_fraction``) or 1 to ``max_cows``
    inside. None when the key cow finds no place, or a frame meant to have cows gets none (it must not fall
    into the bare subset)."""
    if collision:
        n_cows = int(rng.integers(1, config.max_cows + 1))
        states = ["through"] + ["through" if rng.random() < 0.3 else "inside" for _ in range(n_cows - 1)]
    else:
        n_cows = 0 if rng.random() < config.bare_fraction else int(rng.integers(1, config.max_cows + 1))
        states = ["inside"] * n_cows
    cows: list[_Cow] = []
    for i, state in enumerate(states):
        cow = _place_cow(rng, pose, fence, pen_z, cows, state, collision and i == 0, config, intrinsics, params)
        if cow is None and collision and i == 0:
            return None
        if cow is not None:
            cows.append(cow)
    if not collision and n_cows > 0 and not cows:
        return None
    return cows


@dataclass(frozen=True)
class Seen:
    """What the ideal render shows of the cows (label rule in the module notes).

    Attributes:
        label: 1 when ``pixels >= MIN_PIXELS``.
        pixels: measurable cow pixels in the region at a protrusion >= THRESHOLD_M.
        margin_pixels: those at >= SEEN_MARGIN_M.
        protrusion_m, point_m: the largest seen protrusion and its sensor-frame point; None without cow pixels.
    """

    label: int
    pixels: int
    margin_pixels: int
    protrusion_m: float | None
    point_m: tuple[float, float, float] | None


def seen_protrusion(
    scene: MeshScene,
    depth_m: np.ndarray,
    parts: np.ndarray,
    valid: np.ndarray,
    intrinsics: PinholeIntrinsics,
    region: GridSpec,
) -> Seen:
    """Apply the label rule to an ideal render: ``depth_m`` (H, W) metres, ``parts`` (H, W) part indices
    (-1 on a miss), ``valid`` (H, W) the measurable pixels."""
    mask = np.isin(parts, COW_PARTS) & valid
    v, u = np.nonzero(mask)
    z = depth_m[v, u]
    x, y = z * (u - intrinsics.cx) / intrinsics.fx, z * (v - intrinsics.cy) / intrinsics.fy
    inside = (x >= region.x_min) & (x < region.x_max) & (y >= region.y_min) & (y < region.y_max)
    inside &= (z > region.z_min) & (z <= region.z_max)
    if not inside.any():
        return Seen(0, 0, 0, None, None)
    pts = np.stack([x[inside], y[inside], z[inside]], axis=1)
    prot = scene.pose.protrusion(pts)
    k = int(np.argmax(prot))
    pixels = int(np.count_nonzero(prot >= THRESHOLD_M))
    margin = int(np.count_nonzero(prot >= SEEN_MARGIN_M))
    return Seen(int(pixels >= MIN_PIXELS), pixels, margin, float(prot[k]), tuple(float(c) for c in pts[k]))


def render_parts(scene: MeshScene, intrinsics: PinholeIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Ideal depth (H, W) metres (inf on a miss) and part index (H, W) (-1 on a miss) of a scene."""
    depth, face = rasterize(scene.mesh, intrinsics)
    return depth, np.where(face >= 0, scene.mesh.parts[np.maximum(face, 0)], -1)


@dataclass(frozen=True)
class MeshBarnFrame:
    """One generated frame.

    Attributes:
        depth: (480, 848) uint16 z16 (metres = value * ``params.depth_scale``, 0 = no depth).
        label: 0 no_collision, 1 collision.
        metadata: JSON-ready facts and family tags (see :func:`mesh_barn_frame`).
        scene: the scene (sensor frame).
        ideal_m: (480, 848) ideal depth, metres, inf on a miss.
        parts: (480, 848) part index into :data:`PART_NAMES`, -1 on a miss.
        params: the sensor model of this frame.
        intrinsics: the D435's 848x480 depth intrinsics.
    """

    depth: np.ndarray
    label: int
    metadata: dict[str, Any]
    scene: MeshScene
    ideal_m: np.ndarray
    parts: np.ndarray
    params: StereoParams
    intrinsics: PinholeIntrinsics


def family_tags(facts: dict[str, Any]) -> dict[str, str]:
    """A frame's family on each axis (``freespace collision eval`` breaks accuracy and false alarms down by
    them): ``fence`` (the design), ``feed`` (its kind; "heavy" is the feed-heavy subset), ``cows`` ("none" is the
    bare-fence subset, else "1", "2", "3+"), ``clutter``, ``floor`` ("wet", "step", "sloped" over 2 %, "flat"),
    ``camera_height`` ("low" < 0.6 m, "mid" < 0.95 m, "high"), ``camera_pitch`` (degrees below the horizontal:
    "up" < 0, "0-15", "15-30", "30+"), ``camera_roll`` ("<3", "3-6", "6+" degrees either way)."""
    n = facts["n_cows"]
    slope = max(abs(v) for v in facts["floor_slope_pct"])
    floor = "wet" if facts["wet_floor"] else "step" if facts["floor_edge"] else "sloped" if slope > 2 else "flat"
    h, pitch, roll = facts["camera_height_m"], facts["camera_pitch_deg"], abs(facts["camera_roll_deg"])
    return {
        "fence": facts["fence_design"],
        "feed": facts["feed_kind"],
        "cows": "none" if n == 0 else str(n) if n < 3 else "3+",
        "clutter": facts["clutter"],
        "floor": floor,
        "camera_height": "low" if h < 0.6 else "mid" if h < 0.95 else "high",
        "camera_pitch": "up" if pitch < 0 else "0-15" if pitch < 15 else "15-30" if pitch < 30 else "30+",
        "camera_roll": "<3" if roll < 3 else "3-6" if roll < 6 else "6+",
    }


def _sensor_draw(rng: np.random.Generator, left_band: int) -> StereoParams:
    d = rng.uniform(size=8)
    return StereoParams(
        left_band_px=left_band,
        sigma_px=0.05 + 0.08 * d[0],
        correlated_share=0.3 + 0.4 * d[1],
        correlation_px=5.0 + 6.0 * d[2],
        flying_prob=0.05 + 0.25 * d[3],
        edge_hole_prob=0.1 + 0.4 * d[4],
        speckle_fraction=0.03 * d[5],
        speckle_px=3.0 + 5.0 * d[6],
        dropout_fraction=0.005 * d[7],
    )


def _frame_metadata(
    seed: int, scene: MeshScene, seen: Seen, params: StereoParams, depth: np.ndarray, tries: int
) -> dict[str, Any]:
    """A frame's ``metadata`` (the keys :func:`mesh_barn_frame` lists) from its scene, what the label rule saw,
    the sensor, the z16 depth (H, W) and the scenes drawn."""
    n = scene.pose.normal_s
    point = seen.point_m if seen.point_m is not None else (None, None, None)
    cows = scene.cows
    return {
        "seed": seed,
        "label": seen.label,
        "class": CLASSES[seen.label],
        "generator": "mesh",
        "families": family_tags(scene.facts),
        **scene.facts,
        "fence_kind": scene.facts["fence_design"],
        "yaw_deg": math.degrees(math.atan2(-n[0], n[2])),
        "pitch_deg": math.degrees(math.atan2(-n[1], n[2])),
        "sensor_height_m": scene.facts["camera_height_m"],
        "protrusion_m": seen.protrusion_m,
        "head_x_m": point[0],
        "head_y_m": point[1],
        "head_z_m": point[2],
        "collision_pixels": seen.pixels,
        "margin_pixels": seen.margin_pixels,
        "protrusion_all_m": max((c["protrusion_m"] for c in cows), default=None),
        "cow_protrusions_m": [c["protrusion_m"] for c in cows],
        "cow_perpendicular_m": [c["perpendicular_m"] for c in cows],
        "hard_case": False,
        "sigma_px": params.sigma_px,
        "speckle_fraction": params.speckle_fraction,
        "flying_prob": params.flying_prob,
        "left_band_px": params.left_band_px,
        "valid_pixels": int(np.count_nonzero(depth)),
        "tries": tries,
    }


def mesh_barn_frame(seed: int, collision: bool, config: MeshBarnConfig = MeshBarnConfig()) -> MeshBarnFrame:
    """A random mesh-barn frame of the requested class at the D435's 848x480.

    Scenes are drawn (at most ``config.max_tries``) until the render satisfies the class with its margins
    (module notes). ``numpy.random.SeedSequence(seed)`` gives two streams: scenes and the sensor's noise; the
    same seed and class give the same bytes.

    Args:
        seed: integer >= 0.
        collision: True for a collision frame (label 1), False for none (label 0).
        config: what is drawn.

    Returns:
        A :class:`MeshBarnFrame`; ``metadata`` holds ``seed``, ``label``, ``class``, ``generator`` ("mesh"),
        ``families`` (:func:`family_tags`), the family tags ``fence_design`` (also as ``fence_kind``),
        ``feed_kind``, ``feed_heavy``, ``bare_fence``, ``n_cows``, ``clutter``, ``camera_height_m``,
        ``camera_pitch_deg`` (optical axis below the horizontal), ``camera_roll_deg``, ``camera_yaw_deg``; the
        scene's ``fence_lean_deg``,
        ``fence_back_m``, ``curb_height_m``, ``feed``, ``feed_height_m``, ``feed_reach_m`` (feed over 2 cm
        thick reaches this far in front of the face's foot), ``floor_slope_pct``, ``floor_edge``,
        ``wet_floor``, ``standoff_m``; barn-compatible ``fence_distance_m`` (face depth on the optical axis),
        ``yaw_deg`` and ``pitch_deg`` (the face plane's slopes in the sensor frame: its depth is
        ``fence_distance_m + tan(yaw) x + tan(pitch) y``), ``sensor_height_m``; the label's
        ``protrusion_m``, ``head_x_m``/``head_y_m``/``head_z_m``, ``collision_pixels``, ``margin_pixels``,
        ``protrusion_all_m`` (analytic, any cow part; None without cows), ``cow_protrusions_m`` and
        ``cow_perpendicular_m`` (per cow), ``hard_case`` (False); the sensor's ``sigma_px``,
        ``speckle_fraction``, ``flying_prob``, ``left_band_px``, ``valid_pixels``; and ``tries``.

    Raises:
        FreespaceInputError: bad arguments, or no scene of the class in ``config.max_tries`` draws.
    """
    collision = dataset_files.check_frame_args(seed, collision, config, MeshBarnConfig)
    intrinsics = PRESETS["d435-848x480"]
    scene_seq, noise_seq = np.random.SeedSequence(int(seed)).spawn(2)
    rng, noise = np.random.default_rng(scene_seq), np.random.default_rng(noise_seq)
    params = _sensor_draw(noise, int(noise.integers(0, 9)))
    tries = 0
    while True:
        tries += 1
        if tries > config.max_tries:
            raise FreespaceInputError(
                f"no {CLASSES[int(collision)]} mesh-barn scene in {config.max_tries} draws for seed {seed}"
            )
        scene = draw_scene(rng, collision, config, intrinsics, params)
        if scene is None:
            continue
        ideal, parts = render_parts(scene, intrinsics)
        valid = measurable(ideal, intrinsics, params)
        seen = seen_protrusion(scene, ideal, parts, valid, intrinsics, config.label_region)
        if collision and seen.label == 1 and seen.margin_pixels >= MIN_PIXELS:
            break
        if not collision and seen.label == 0:
            break
    depth = stereo_depth(ideal, _PART_MATERIAL[np.maximum(parts, 0)], intrinsics, params, noise)
    metadata = _frame_metadata(int(seed), scene, seen, params, depth, tries)
    return MeshBarnFrame(depth, seen.label, metadata, scene, ideal, parts, params, intrinsics)
