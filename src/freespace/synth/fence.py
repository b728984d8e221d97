"""Procedural feed-fence scenes: what the D435 on a barn feeding robot's end effector looks at.

The fence is post-and-rail: square posts standing on the alley floor and three horizontal pipe rails (top,
neck and bottom rail). A cow's head (skull and muzzle ellipsoids on a neck cylinder, body behind) either
reaches through the gap between neck rail and bottom rail toward the sensor or stays behind the fence.

Geometry is built in a *fence frame* F and placed in the sensor frame (x right, y down, z forward, metres):
F's origin is where the optical axis meets the fence's front face, its z axis is the face normal pointing away
from the sensor (the sensor frame turned by the fence yaw about y), its y axis is the sensor's y (down), so
``p_sensor = (0, 0, d) + R_y(yaw) p_F``. The front face is the plane z_F = 0; every fence part lies in
``0 <= z_F <= fence_back_m``.

All numbers come from ``numpy.random.default_rng(seed)`` in a fixed order, independent of ``head``: the same
seed gives the same fence (and the same cow) with the head in front of or behind it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.synth import raycast
from freespace.synth.raycast import Primitive, Scene, axis_angle, frame_from_axis

Range = tuple[float, float]
#: An ellipsoid's semi-axes (x, y, z of its own frame), metres.
Radii = tuple[float, float, float]

#: Half length of the rails along the fence, metres (wider than the D435 sees at 1.5 m + yaw).
RAIL_HALF_LENGTH_M = 4.0


@dataclass(frozen=True)
class FenceConfig:
    """Ranges ``(low, high)`` the scene parameters are drawn from, uniformly; set low == high to fix one.

    Attributes:
        distance_m: depth of the fence's front face on the optical axis, metres.
        yaw_deg: fence yaw about the sensor's y axis, degrees.
        floor_below_m: height of the sensor above the alley floor, metres (the floor is the plane y = this).
        post_spacing_m: distance between posts, metres.
        protrusion_m: ``head=True``: how far the cow's nearest point is in front of the front face, metres.
        behind_m: ``head=False``: gap between the fence's back and the nearest point of the cow, metres.
        wall_behind_m: distance of the barn wall behind the fence's front face, metres.
    """

    distance_m: Range = (0.4, 1.5)
    yaw_deg: Range = (-10.0, 10.0)
    floor_below_m: Range = (0.6, 0.9)
    post_spacing_m: Range = (0.9, 1.3)
    protrusion_m: Range = (0.05, 0.30)
    behind_m: Range = (0.05, 0.30)
    wall_behind_m: Range = (3.0, 6.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise FreespaceInputError(f"FenceConfig.{f.name} must be a (low, high) pair, got {value!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise FreespaceInputError(f"FenceConfig.{f.name} must be finite with low <= high, got {value!r}")
            object.__setattr__(self, f.name, (lo, hi))
        checks = (
            ("distance_m", 0.0, "> 0"),
            ("floor_below_m", 0.0, "> 0"),
            ("post_spacing_m", 0.3, "> 0.3"),
            ("wall_behind_m", 0.5, "> 0.5"),
            ("protrusion_m", 0.0, "> 0"),
            ("behind_m", 0.0, "> 0"),
        )
        for name, bound, text in checks:
            if getattr(self, name)[0] <= bound:
                raise FreespaceInputError(f"FenceConfig.{name} must be {text} m, got {getattr(self, name)}")
        if not -45 <= self.yaw_deg[0] and self.yaw_deg[1] <= 45:
            raise FreespaceInputError(f"FenceConfig.yaw_deg must lie in [-45, 45], got {self.yaw_deg}")
        if self.protrusion_m[1] > self.distance_m[0] - 0.1:
            raise FreespaceInputError(
                f"FenceConfig.protrusion_m {self.protrusion_m} would bring the head within 0.1 m of the "
                f"sensor for a fence at {self.distance_m[0]} m"
            )


def fence_scene(seed: int, *, head: bool, config: FenceConfig = FenceConfig()) -> Scene:
    """A feed fence with a cow, drawn from ``seed``.

    Args:
        seed: integer >= 0; everything is derived from it.
        head: True: the cow's head reaches through the fence toward the sensor by ``config.protrusion_m``;
            False: it stays ``config.behind_m`` behind the fence.
        config: the ranges the parameters are drawn from.

    Returns:
        A :class:`~freespace.synth.raycast.Scene` in the sensor frame (metres) with names ``floor``,
        ``back_wall``, ``post``, ``rail_top``, ``rail_neck``, ``rail_bottom``, ``skull``, ``muzzle``,
        ``neck``, ``body`` and ``info``: ``fence_distance_m`` (depth of the front face on the optical axis),
        ``fence_yaw_rad``, ``fence_back_m`` (fence thickness), ``floor_y_m``, ``head`` (1.0 or 0.0),
        ``head_protrusion_m`` (signed: > 0 in front of the face, < 0 behind it), ``head_min_z_m`` (smallest
        depth of the cow), ``head_x_m`` and ``head_y_m`` (skull centre, sensor frame).
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise FreespaceInputError(f"seed must be an integer >= 0, got {seed!r}")
    if not isinstance(head, bool):
        raise FreespaceInputError(f"head must be True or False, got {head!r}")
    if not isinstance(config, FenceConfig):
        raise FreespaceInputError(f"config must be a FenceConfig, got {type(config).__name__}")
    p = _draw(np.random.default_rng(int(seed)), config)
    f = _FenceFrame(axis_angle((0.0, 1.0, 0.0), p.yaw_rad), np.array([0.0, 0.0, p.distance_m]))
    # Skull centre x: where the D435 sees it (87 x 58 deg: |x| < 0.95 z, |y| < 0.53 z) and inside the default
    # CGM (|x| < 0.75 m); posts stand half a spacing (+- jitter) to either side of it.
    head_x = p.head_x_t * min(0.40, 0.45 * p.distance_m)
    parts: list[tuple[str, Primitive]] = [
        ("floor", raycast.Plane(point=(0.0, p.floor_y_m, 0.0), normal=(0.0, -1.0, 0.0))),
        ("back_wall", raycast.Plane(point=f.place([0.0, 0.0, p.wall_m]), normal=tuple(f.normal))),  # type: ignore[arg-type]
        *_fence_parts(p, f, head_x),
    ]
    fence_back = max(p.post_d_m, 2 * p.rail_r_m)
    target = -p.protrusion_m if head else fence_back + p.behind_m
    cow = _cow_parts(p, f, head_x, target)
    parts += cow
    ez = np.array([0.0, 0.0, 1.0])
    skull_c = cow[0][1].center  # type: ignore[attr-defined]
    info = {
        "fence_distance_m": p.distance_m,
        "fence_yaw_rad": p.yaw_rad,
        "fence_back_m": fence_back,
        "floor_y_m": p.floor_y_m,
        "head": 1.0 if head else 0.0,
        "head_protrusion_m": -target,
        "head_min_z_m": min(-q.support(-ez) for _, q in cow[:3]),
        "head_x_m": skull_c[0],
        "head_y_m": skull_c[1],
    }
    return Scene(primitives=tuple(q for _, q in parts), names=tuple(n for n, _ in parts), info=info)


@dataclass(frozen=True)
class _Draws:
    """A scene's numbers (metres; heights above the floor; angles in radians), drawn in this order."""

    distance_m: float
    yaw_rad: float
    floor_y_m: float
    top_h_m: float
    neck_h_m: float
    bottom_h_m: float
    rail_r_m: float
    post_w_m: float
    post_d_m: float
    spacing_m: float
    post_jitter_m: float
    head_x_t: float  # in [-1, 1]: the skull centre across the view
    head_y_t: float  # in [0, 1]: the skull centre in the gap it may take
    pitch_rad: float
    head_yaw_rad: float
    skull_r_m: Radii
    muzzle_r_m: Radii
    neck_r_m: float
    neck_len_m: float
    body_r_m: Radii
    body_dx_m: float
    protrusion_m: float
    behind_m: float
    wall_m: float


def _draw(rng: np.random.Generator, config: FenceConfig) -> _Draws:
    """Every number of a scene, in a fixed order (the same-seed-same-scene guarantee rests on it), whether or
    not the head reaches through."""

    def draw(r: Range) -> float:
        return float(rng.uniform(r[0], r[1]))

    def draw3(a: Range, b: Range, c: Range) -> Radii:
        return draw(a), draw(b), draw(c)

    return _Draws(
        distance_m=draw(config.distance_m),
        yaw_rad=math.radians(draw(config.yaw_deg)),
        floor_y_m=draw(config.floor_below_m),
        top_h_m=draw((1.30, 1.45)),
        neck_h_m=draw((1.05, 1.20)),
        bottom_h_m=draw((0.35, 0.50)),
        rail_r_m=draw((0.024, 0.045)),  # 48-89 mm steel pipe
        post_w_m=draw((0.06, 0.10)),
        post_d_m=draw((0.06, 0.10)),
        spacing_m=draw(config.post_spacing_m),
        post_jitter_m=draw((-0.12, 0.12)),
        head_x_t=draw((-1.0, 1.0)),
        head_y_t=draw((0.0, 1.0)),
        pitch_rad=math.radians(draw((10.0, 40.0))),  # snout down toward the feed
        head_yaw_rad=math.radians(draw((-20.0, 20.0))),
        skull_r_m=draw3((0.10, 0.12), (0.12, 0.14), (0.19, 0.23)),
        muzzle_r_m=draw3((0.07, 0.085), (0.06, 0.075), (0.09, 0.11)),
        neck_r_m=draw((0.13, 0.17)),
        neck_len_m=draw((0.45, 0.60)),
        body_r_m=draw3((0.30, 0.38), (0.35, 0.45), (0.80, 1.00)),
        body_dx_m=draw((-0.10, 0.10)),
        protrusion_m=draw(config.protrusion_m),
        behind_m=draw(config.behind_m),
        wall_m=draw(config.wall_behind_m),
    )


@dataclass(frozen=True)
class _FenceFrame:
    """The fence frame F in the sensor frame: ``p_sensor = origin + rotation p_F`` (module notes)."""

    rotation: np.ndarray  # (3, 3), R_y(yaw)
    origin: np.ndarray  # (3,), metres: where the optical axis meets the front face

    @property
    def normal(self) -> np.ndarray:
        """The front face's normal (3,), away from the sensor, sensor frame."""
        return self.rotation[:, 2]

    def place(self, p_f: np.ndarray | list[float]) -> tuple[float, float, float]:
        """A point of F (3,), metres, in the sensor frame."""
        p = self.origin + self.rotation @ np.asarray(p_f, dtype=np.float64)
        return (float(p[0]), float(p[1]), float(p[2]))


def _fence_parts(p: _Draws, f: _FenceFrame, head_x: float) -> list[tuple[str, Primitive]]:
    """The posts (every ``spacing`` along the rails, half a spacing to either side of ``head_x``) and the top,
    neck and bottom rails, sensor frame."""
    parts: list[tuple[str, Primitive]] = []
    post_top = p.top_h_m + p.rail_r_m
    for k in range(-6, 6):
        x_k = head_x + p.spacing_m * (k + 0.5) + p.post_jitter_m
        if abs(x_k) > RAIL_HALF_LENGTH_M:
            continue
        box = raycast.Box(
            center=f.place([x_k, p.floor_y_m - post_top / 2, p.post_d_m / 2]),
            half_size=(p.post_w_m / 2, post_top / 2, p.post_d_m / 2),
            rotation=f.rotation,  # type: ignore[arg-type]
        )
        parts.append(("post", box))
    for name, height in (("rail_top", p.top_h_m), ("rail_neck", p.neck_h_m), ("rail_bottom", p.bottom_h_m)):
        y, r = p.floor_y_m - height, p.rail_r_m
        parts.append(
            (
                name,
                raycast.Cylinder.between(f.place([-RAIL_HALF_LENGTH_M, y, r]), f.place([RAIL_HALF_LENGTH_M, y, r]), r),
            )
        )
    return parts


def _cow_parts(p: _Draws, f: _FenceFrame, head_x: float, target: float) -> list[tuple[str, Primitive]]:
    """The cow's skull, muzzle, neck and body (sensor frame), placed so that the nearest of skull, muzzle and
    neck lies at z_F = ``target`` (negative: in front of the face).

    Skull centre height: in view (see ``head_x``) and inside the gap between neck and bottom rail (0.17 m: the
    skull's half height plus a margin); the rails win where both cannot hold."""
    y_lim = min(0.35, 0.30 * p.distance_m)
    y_lo, y_hi = p.floor_y_m - p.neck_h_m + 0.17, p.floor_y_m - p.bottom_h_m - 0.17
    if max(y_lo, -y_lim) < min(y_hi, y_lim):
        y_lo, y_hi = max(y_lo, -y_lim), min(y_hi, y_lim)
    head_y = y_lo + p.head_y_t * (y_hi - y_lo)
    snout = np.array(
        [  # unit, F frame: toward the sensor (-z_F), pitched down (+y), turned by head_yaw
            math.sin(p.head_yaw_rad) * math.cos(p.pitch_rad),
            math.sin(p.pitch_rad),
            -math.cos(p.head_yaw_rad) * math.cos(p.pitch_rad),
        ]
    )
    head_rot_f = frame_from_axis(snout)
    head_rot = f.rotation @ head_rot_f

    def cow(z_c: float) -> list[tuple[str, Primitive]]:
        """Skull, muzzle, neck and body with the skull centre at z_F = z_c."""
        c = np.array([head_x, head_y, z_c])
        muzzle_c = c + snout * (0.75 * p.skull_r_m[2] + 0.4 * p.muzzle_r_m[2]) + head_rot_f[:, 1] * 0.02
        neck_end = c + np.array([0.0, -0.12, p.neck_len_m])
        body_c = np.array([head_x + p.body_dx_m, p.floor_y_m - 1.05, neck_end[2] + 0.8 * p.body_r_m[2]])
        return [
            ("skull", raycast.Ellipsoid(center=f.place(c), radii=p.skull_r_m, rotation=head_rot)),  # type: ignore[arg-type]
            ("muzzle", raycast.Ellipsoid(center=f.place(muzzle_c), radii=p.muzzle_r_m, rotation=head_rot)),  # type: ignore[arg-type]
            ("neck", raycast.Cylinder.between(f.place(c - 0.05 * snout), f.place(neck_end), p.neck_r_m)),
            ("body", raycast.Ellipsoid(center=f.place(body_c), radii=p.body_r_m, rotation=f.rotation)),  # type: ignore[arg-type]
        ]

    def nearest_zf(parts: list[tuple[str, Primitive]]) -> float:
        """Smallest z_F over skull, muzzle and neck: min of n . (p - origin) = -support(-n) - n . origin."""
        return min(-q.support(-f.normal) for _, q in parts[:3]) - float(f.normal @ f.origin)

    return cow(target - nearest_zf(cow(0.0)))  # z_F is linear in z_c: one shift is exact


def fence_face_z(scene: Scene, x_m: np.ndarray | float) -> np.ndarray:
    """Depth z (metres) of the fence's front face plane at lateral position ``x_m`` (sensor frame, metres).

    The face is vertical, so this does not depend on y: ``z = d - x * tan(yaw)``.

    Args:
        scene: a scene from :func:`fence_scene`.
        x_m: any shape, metres.

    Returns:
        float64 array of the shape of ``x_m``.
    """
    if not isinstance(scene, Scene) or not {"fence_distance_m", "fence_yaw_rad"} <= scene.info.keys():
        raise FreespaceInputError(
            "fence_face_z needs a Scene made by fence_scene (with fence_distance_m and fence_yaw_rad in its info)"
        )
    d, yaw = scene.info["fence_distance_m"], scene.info["fence_yaw_rad"]
    return d - np.asarray(x_m, dtype=np.float64) * math.tan(yaw)
