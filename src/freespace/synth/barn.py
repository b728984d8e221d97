"""Barn scenes for collision prediction (Jo & Moon 2020): a D435 on a feeding robot's end effector looks at the
feed fence from 0.4 to 1.5 m; behind the fence 0-3 cows, whose heads may reach through toward the robot.

Frames (metres)
---------------
*Fence frame F*: origin where the optical axis meets the fence's front face; x along the fence, y down (gravity),
z the face normal pointing away from the sensor, into the pen. The front face is the plane z_F = 0 and every
fence part (posts, rails, headlock bars, curb) lies in ``0 <= z_F <= fence_back``. The alley floor is the plane
``y_F = floor_y``; heights are metres above it.

*Sensor frame S*: x right, y down, z forward. The optical axis in F is
``a = (sin(yaw) cos(pitch), sin(pitch), cos(yaw) cos(pitch))`` (yaw > 0 turns the sensor toward +x_F, pitch > 0
looks down), the sensor's x axis is horizontal (:func:`~freespace.synth.raycast.frame_from_axis`), and the sensor
sits at ``-distance * a``, so the optical axis meets the face ``distance`` metres away:
``p_S = R^T (p_F + distance * a)`` with R's columns the sensor axes in F.

Protrusion and the label rule
-----------------------------
The *protrusion* of a point p (sensor frame) is ``z_face(p_x, p_y) - p_z``: how far p lies in front of the face
plane along the sensor's z axis (> 0 toward the sensor), where ``z_face(x, y)`` is the depth of the face plane
at sensor (x, y) (:func:`face_depth`). It is the perpendicular distance divided by ``n_z = cos(yaw) cos(pitch)``.

**Collision (label 1)** iff at least ``min_pixels`` (10) pixels of the ideal (noise-free) depth image see a cow
(any part named ``cow_*``: skull, muzzle, ears, neck, body, legs) at points p with protrusion(p) >=
``threshold_m`` (0.05 m), each p inside the label region, the default :class:`~freespace.grid.GridSpec`
(``-0.75 <= x < 0.75``, ``-0.5 <= y < 0.5``, ``0 < z <= 2``), and each pixel one the D435 can measure: its ideal
depth within the camera's range and seen by both imagers (not in the stereo shadow or the band without depth at
the left border, :func:`measurable`) (:func:`visible_protrusion`). A pixel sees p only when p is in the field of
view and nothing is in front of it, so "visible to the depth camera, in the grid and 5 cm out" is what the rule
asks; noise and random dropouts play no part in it.

**No collision (label 0)** frames from :func:`barn_frame` satisfy more: no cow part anywhere, seen or not,
protrudes ``threshold_m`` or more (the analytic maximum over the solids, ``protrusion_all_m``). A scene whose
only protrusion >= ``threshold_m`` is outside the view, hidden, in the stereo shadow, outside the region or seen
by fewer than ``min_pixels`` pixels is neither class and is drawn again, so the negative class never holds a
head through the fence where the grid does not see it. The label is always computed from the geometry after
the scene is built, never taken from the drawn protrusion.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.grid.spec import GridSpec
from freespace.io.barn import CLASSES
from freespace.synth import raycast
from freespace.synth.barn_families import (
    CAMERA_RANGES,
    COW_RANGES,
    FAMILY_AXES,
    check_families,
    flying_pixels,
    speckle,
)
from freespace.synth.dataset_files import (
    check_config,
    check_finite,
    check_frame_args,
    check_int,
    check_range,
    config_record,
)
from freespace.synth.depth_camera import TUNED_TO_REAL, D435Config, render_depth, stereo_occlusion
from freespace.synth.raycast import Primitive, Scene, axis_angle, frame_from_axis, render_scene_ids

Range = tuple[float, float]

#: Every fence design the simulator builds.
FENCE_KINDS: tuple[str, ...] = FAMILY_AXES["fence"]
#: The designs :class:`BarnConfig` draws by default (its first data sets were drawn from these alone).
CLASSIC_FENCE_KINDS: tuple[str, ...] = ("post_and_rail", "neck_rail", "headlock")
#: Rail heights each fence kind needs: (fewest, most).
RAIL_COUNTS: dict[str, tuple[int, int]] = {
    "post_and_rail": (3, 3),  # bottom, neck and top rail
    "neck_rail": (1, 1),  # the neck rail
    "headlock": (2, 2),  # bottom and top rail, bars between them
    "diagonal": (2, 2),  # bottom and top rail, bars between them
    "cable": (3, 6),  # the cables
    "mesh": (3, 3),  # the wire panel's bottom and top rail, the neck rail
    "gate": (3, 6),  # the gates' rails: bottom, the head gap's bottom and top, more up to the top
}
COLLISION_THRESHOLD_M = 0.05
#: Pixels that must see a protrusion >= the threshold for a collision (a few pixels are one random dropout away
#: from nothing; 10 pixels are about 2 x 2 cm at 1.5 m).
COLLISION_MIN_PIXELS = 10
#: Names of cow primitives start with this; only they can make a collision.
COW_PREFIX = "cow_"
#: Half length of rails, curbs and rows of posts along the fence, metres (more than a D435 sees at 1.5 m).
FENCE_HALF_LENGTH_M = 4.0
#: Most a kind of fence part may stand behind the front face, metres (a rail mounted on the far side of a
#: 12 cm post, with a spacer).
MAX_SETBACK_M = 0.15

_EY = np.array([0.0, 1.0, 0.0])


def _positive_tuple(value: object, n: int | None, name: str) -> tuple[float, ...]:
    try:
        items = tuple(check_finite(v, name) for v in value)  # type: ignore[union-attr]
    except TypeError:
        raise FreespaceInputError(f"{name} must be a tuple of numbers, got {value!r}") from None
    if (n is not None and len(items) != n) or not items or min(items) <= 0:
        raise FreespaceInputError(f"{name} must be {n or 'some'} numbers > 0 (metres), got {value!r}")
    return items


# --- Scene description ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fence:
    """A feed fence; every part lies between the front face z_F = 0 and ``fence_back_m``.

    Attributes:
        kind: ``"post_and_rail"`` (posts, bottom/neck/top rail; heads pass between bottom and neck rail),
            ``"neck_rail"`` (posts far apart and one high rail, often over a concrete curb), ``"headlock"``
            (bottom and top rail with a fixed vertical bar and a vertical or diagonal locking bar per stall),
            ``"diagonal"`` (bottom and top rail with parallel leaning bars, one per stall: a diagonal feed
            barrier), ``"cable"`` (posts far apart and 3-6 tensioned cables; heads pass between two), ``"mesh"``
            (a welded wire panel between a bottom and a top rail, a neck rail above it; heads pass between the
            panel and the neck rail) or ``"gate"`` (tubular gates hung at the axis of round hinge posts, so
            that the gate stands behind the posts' front: rails and vertical stays; heads pass between the
            second and the third rail, midway between two stays).
        rail_heights_m: rail centres above the floor, ascending (post_and_rail: 3; neck_rail: 1; headlock and
            diagonal: 2; cable: 3 to 6; mesh: 3, the panel's bottom and top and the neck rail; gate: 3 to 6).
        rail_radius_m: pipe radius of the rails.
        post_spacing_m, post_phase_m: posts stand at ``x_F = phase + k * spacing``.
        post_size_m: post width (along x) and depth (along z).
        curb_height_m, curb_depth_m: concrete curb under the fence, flush with the face; height 0 = none.
        stall_width_m, stall_phase_m: headlock: the fixed bar of stall k at ``x_F = phase + k * width``; gate:
            the vertical stays there.
        bar_radius_m: headlock bar radius (mesh: the wires', gate: the stays').
        lock_width_m: headlock: opening between the fixed and the locking bar at the bottom and the top rail
            (equal: a vertical locking bar; the top wider: a diagonal one).
        bar_lean_m: diagonal: how far along x_F a bar's top end lies from its bottom end, metres.
        setback_m: how far behind the front face the posts, the rails (and cables) and the bars start, metres
            (each >= 0; real fences mount rails on either side of their posts, and bars behind their rails). The
            frontmost part defines the face, so the posts' or the rails' (or a barred fence's bars') is 0
            (a gate's rails and stays hang at its posts' axis and further back by their setback; drawn scenes
            set nothing further back, :func:`set_back_fence`).
        wire_spacing_m: mesh: the panel's wires, (between vertical wires, between horizontal wires), metres.
        round_posts: posts as round tubes of diameter ``post_size_m[0]`` (gates always), else square boxes.
    """

    kind: str = "post_and_rail"
    rail_heights_m: tuple[float, ...] = (0.42, 1.12, 1.38)
    rail_radius_m: float = 0.035
    post_spacing_m: float = 1.1
    post_phase_m: float = 0.55
    post_size_m: tuple[float, float] = (0.08, 0.08)
    curb_height_m: float = 0.0
    curb_depth_m: float = 0.2
    stall_width_m: float = 0.68
    stall_phase_m: float = 0.0
    bar_radius_m: float = 0.024
    lock_width_m: tuple[float, float] = (0.19, 0.33)
    bar_lean_m: float = 0.3
    setback_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wire_spacing_m: tuple[float, float] = (0.1, 0.1)
    round_posts: bool = False

    def __post_init__(self) -> None:
        if self.kind not in FENCE_KINDS:
            raise FreespaceInputError(f"Fence.kind must be one of {FENCE_KINDS}, got {self.kind!r}")
        heights = _positive_tuple(self.rail_heights_m, None, "Fence.rail_heights_m")
        fewest, most = RAIL_COUNTS[self.kind]
        if not fewest <= len(heights) <= most or list(heights) != sorted(heights):
            need = str(fewest) if fewest == most else f"{fewest} to {most}"
            raise FreespaceInputError(
                f"Fence.rail_heights_m for {self.kind} must be {need} ascending heights, got {self.rail_heights_m}"
            )
        object.__setattr__(self, "rail_heights_m", heights)
        object.__setattr__(self, "post_size_m", _positive_tuple(self.post_size_m, 2, "Fence.post_size_m"))
        object.__setattr__(self, "lock_width_m", _positive_tuple(self.lock_width_m, 2, "Fence.lock_width_m"))
        spacing = _positive_tuple(self.wire_spacing_m, 2, "Fence.wire_spacing_m")
        if min(spacing) < 0.02:
            raise FreespaceInputError(f"Fence.wire_spacing_m must be >= 0.02 m, got {self.wire_spacing_m}")
        object.__setattr__(self, "wire_spacing_m", spacing)
        if self.kind == "gate":
            object.__setattr__(self, "round_posts", True)
        elif not isinstance(self.round_posts, bool):
            raise FreespaceInputError(f"Fence.round_posts must be true or false, got {self.round_posts!r}")
        for name in ("rail_radius_m", "post_spacing_m", "curb_depth_m", "stall_width_m", "bar_radius_m"):
            if check_finite(getattr(self, name), f"Fence.{name}") <= 0:
                raise FreespaceInputError(f"Fence.{name} must be > 0 m, got {getattr(self, name)}")
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in ("post_phase_m", "curb_height_m", "stall_phase_m", "bar_lean_m"):
            object.__setattr__(self, name, check_finite(getattr(self, name), f"Fence.{name}"))
        if self.curb_height_m < 0:
            raise FreespaceInputError(f"Fence.curb_height_m must be >= 0, got {self.curb_height_m}")
        if not isinstance(self.setback_m, tuple | list) or len(self.setback_m) != 3:
            raise FreespaceInputError(f"Fence.setback_m must be 3 numbers (posts, rails, bars), got {self.setback_m!r}")
        setbacks = tuple(check_finite(v, "Fence.setback_m") for v in self.setback_m)
        if not all(0 <= v <= MAX_SETBACK_M for v in setbacks):
            raise FreespaceInputError(f"Fence.setback_m must lie in [0, {MAX_SETBACK_M}] m, got {self.setback_m}")
        object.__setattr__(self, "setback_m", setbacks)
        if min(setbacks if self.has_bars else setbacks[:2]) != 0:
            raise FreespaceInputError(
                "Fence: one kind of part (posts, rails or bars) must stand at the front face: a setback of 0"
            )
        if self.kind == "gate" and setbacks[0] != 0:
            raise FreespaceInputError(f"Fence: a gate's posts stand at the front face (setback 0), got {setbacks}")
        if self.post_spacing_m < 0.5:
            raise FreespaceInputError(f"Fence.post_spacing_m must be >= 0.5 m, got {self.post_spacing_m}")
        if self.kind == "headlock" and max(self.lock_width_m) >= self.stall_width_m:
            raise FreespaceInputError(
                f"Fence.lock_width_m {self.lock_width_m} must be narrower than the stall {self.stall_width_m}"
            )

    @property
    def has_bars(self) -> bool:
        """Whether the fence has bars between its rails (headlock, diagonal; a mesh's wires, a gate's stays)."""
        return self.kind in ("headlock", "diagonal", "mesh", "gate")

    @property
    def hang_m(self) -> float:
        """A gate's rails and stays: how far behind their setback their axes lie, metres (half the posts' depth:
        the gate hangs at the posts' axis). 0 for every other kind, whose rails and bars touch their setback
        plane (their axes one radius behind it)."""
        return self.post_size_m[1] / 2 if self.kind == "gate" else 0.0

    @property
    def back_m(self) -> float:
        """Thickness of the fence: the largest z_F of any part, metres."""
        post, rail, bar = self.setback_m
        hang = self.hang_m
        parts = [post + self.post_size_m[1], rail + hang + (1 if hang else 2) * self.rail_radius_m]
        if self.has_bars:
            parts.append(bar + hang + (1 if hang else 2) * self.bar_radius_m)
        if self.curb_height_m > 0:
            parts.append(self.curb_depth_m)
        return max(parts)

    def head_heights(self) -> tuple[float, float]:
        """Heights (m above the floor) a skull centre can have in the fence's openings."""
        h = self.rail_heights_m
        if self.kind == "post_and_rail":
            return h[0] + 0.12, h[1] - 0.12
        if self.kind == "neck_rail":
            return max(self.curb_height_m, 0.15) + 0.12, h[0] - 0.15
        if self.kind == "cable":
            return h[0] + 0.1, h[-1] - 0.1
        if self.kind in ("mesh", "gate"):  # above the panel or the gate's second rail, below the next
            return h[1] + 0.12, h[2] - 0.12
        return h[0] + 0.15, h[1] - 0.25

    def head_x(self, x_m: float, height_m: float) -> float:
        """The x_F nearest ``x_m`` where a head at ``height_m`` fits through: a headlock's opening centre, or
        at least 0.2 m from a post."""
        if self.kind == "headlock":
            bottom, top = self.rail_heights_m
            t = min(max((height_m - bottom) / (top - bottom), 0.0), 1.0)
            half = (self.lock_width_m[0] + t * (self.lock_width_m[1] - self.lock_width_m[0])) / 2
            k = round((x_m - self.stall_phase_m - half) / self.stall_width_m)
            return self.stall_phase_m + k * self.stall_width_m + half
        if self.kind == "gate":  # midway between two stays
            centre = self.stall_phase_m + self.stall_width_m / 2
            return centre + round((x_m - centre) / self.stall_width_m) * self.stall_width_m
        if self.kind == "diagonal":  # midway between two bars at this height
            bottom, top = self.rail_heights_m
            t = min(max((height_m - bottom) / (top - bottom), 0.0), 1.0)
            centre = self.stall_phase_m + t * self.bar_lean_m + self.stall_width_m / 2
            return centre + round((x_m - centre) / self.stall_width_m) * self.stall_width_m
        post = self.post_phase_m + round((x_m - self.post_phase_m) / self.post_spacing_m) * self.post_spacing_m
        margin = 0.2
        if abs(x_m - post) < margin:
            return post + math.copysign(margin, x_m - post if x_m != post else 1.0)
        return x_m


@dataclass(frozen=True)
class Cow:
    """A cow behind the fence. The head is placed exactly; neck, body and legs follow it."""

    x_m: float = 0.0
    """Skull centre along the fence (x_F), metres."""
    height_m: float = 0.8
    """Skull centre above the floor, metres."""
    protrusion_m: float = 0.1
    """Protrusion of the head's (skull, muzzle, ears, neck) most protruding point, metres along the sensor's z
    axis (see the module notes); < 0 behind the face."""
    scale: float = 1.0
    """Size factor of every part (a heifer ~0.85, a big cow ~1.15)."""
    head_pitch_deg: float = 30.0
    """Snout below the horizontal, degrees (eating: 30-60)."""
    head_yaw_deg: float = 0.0
    """Snout turned toward +x_F, degrees."""
    head_roll_deg: float = 0.0
    """Head turned about the snout, degrees."""
    skull_m: tuple[float, float, float] = (0.11, 0.13, 0.21)
    """Skull ellipsoid semi-axes (across, up-down, along the snout) at scale 1, metres."""
    muzzle_m: tuple[float, float, float] = (0.078, 0.068, 0.10)
    """Muzzle ellipsoid semi-axes (across, up-down, along the snout) at scale 1, metres."""
    ear_m: tuple[float, float, float] = (0.045, 0.015, 0.085)
    """Ear semi-axes (width, thickness, length) at scale 1, metres."""
    neck_radius_m: float = 0.14
    """Neck cylinder radius at scale 1, metres."""
    neck_length_m: float = 0.55
    """Neck length at scale 1, metres: the neck runs back from the skull."""
    neck_rise_m: float = 0.15
    """How much the neck rises from the skull to its far end at scale 1, metres."""
    body_m: tuple[float, float, float] = (0.34, 0.40, 0.90)
    """Body semi-axes (half width, half height, half length) at scale 1, metres."""
    body_height_m: float = 1.08
    """Body centre above the floor at scale 1, metres."""
    body_dx_m: float = 0.0
    """Body centre offset along x_F from the skull, metres."""
    body_yaw_deg: float = 0.0
    """Body turned about the vertical, degrees."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                object.__setattr__(self, f.name, _positive_tuple(value, 3, f"Cow.{f.name}"))
            else:
                object.__setattr__(self, f.name, check_finite(value, f"Cow.{f.name}"))
        for name in ("scale", "neck_radius_m", "neck_length_m", "body_height_m"):
            if getattr(self, name) <= 0:
                raise FreespaceInputError(f"Cow.{name} must be > 0, got {getattr(self, name)}")
        if not -89 < self.head_pitch_deg < 89:
            raise FreespaceInputError(f"Cow.head_pitch_deg must lie in (-89, 89), got {self.head_pitch_deg}")


@dataclass(frozen=True)
class FeedPile:
    """A heap of feed on the alley floor: an ellipsoid partly sunk into the floor.

    Attributes:
        x_m, z_m: centre along the fence and across it (z_F < 0: in front of the face), metres.
        radii_m: semi-axes (along the fence, height, across), metres; the heap stands ``height * (1 - sink)``.
        sink: fraction of the height semi-axis below the floor, in [0, 1).
        yaw_deg: turn about the vertical, degrees.
    """

    x_m: float = 0.0
    z_m: float = -0.25
    radii_m: tuple[float, float, float] = (0.35, 0.15, 0.2)
    sink: float = 0.3
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x_m", "z_m", "sink", "yaw_deg"):
            object.__setattr__(self, name, check_finite(getattr(self, name), f"FeedPile.{name}"))
        object.__setattr__(self, "radii_m", _positive_tuple(self.radii_m, 3, "FeedPile.radii_m"))
        if not 0 <= self.sink < 1:
            raise FreespaceInputError(f"FeedPile.sink must lie in [0, 1), got {self.sink}")


@dataclass(frozen=True)
class Floor:
    """The alley floor in front of the fence: flat by default.

    Attributes:
        slope_deg: the floor rises toward the fence (> 0) or falls (< 0), degrees; heights are measured at the
            face line (z_F = 0).
        cross_slope_deg: the floor rises toward +x_F, degrees.
        step_height_m: a feed table raised this much above the alley, from ``step_from_m`` in front of the face
            to the face (0: none), metres.
        step_from_m: where the feed table's edge lies in front of the face, metres (> 0).
        dirt: lumps of dirt or manure on the floor (``FeedPile`` solids, named ``dirt``).
        wet: wet patches ``(x_F, z_F, radius)`` (metres) where the floor shines and the sensor reads no depth.
    """

    slope_deg: float = 0.0
    cross_slope_deg: float = 0.0
    step_height_m: float = 0.0
    step_from_m: float = 0.6
    dirt: tuple[FeedPile, ...] = ()
    wet: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("slope_deg", "cross_slope_deg", "step_height_m", "step_from_m"):
            object.__setattr__(self, name, check_finite(getattr(self, name), f"Floor.{name}"))
        if not (abs(self.slope_deg) <= 15 and abs(self.cross_slope_deg) <= 15):
            raise FreespaceInputError(
                f"Floor slopes must lie in [-15, 15] degrees, got {self.slope_deg}, {self.cross_slope_deg}"
            )
        if self.step_height_m < 0 or self.step_from_m <= 0:
            raise FreespaceInputError(
                f"Floor needs step_height_m >= 0 and step_from_m > 0, got {self.step_height_m}, {self.step_from_m}"
            )
        dirt = tuple(self.dirt)
        if not all(isinstance(d, FeedPile) for d in dirt):
            raise FreespaceInputError("Floor.dirt must hold FeedPile objects only")
        object.__setattr__(self, "dirt", dirt)
        wet = []
        for patch in self.wet:
            x, z, r = (check_finite(v, "Floor.wet") for v in patch)
            if r <= 0:
                raise FreespaceInputError(f"Floor.wet radius must be > 0 m, got {patch!r}")
            wet.append((x, z, r))
        object.__setattr__(self, "wet", tuple(wet))

    def ground_y(self, floor_y: float, x_m: float, z_m: float) -> float:
        """y_F (down) of the floor's surface at (x_F, z_F), metres, with the feed table on it."""
        y = floor_y - math.tan(math.radians(self.slope_deg)) * z_m - math.tan(math.radians(self.cross_slope_deg)) * x_m
        if self.step_height_m > 0 and -self.step_from_m <= z_m <= 0:
            y -= self.step_height_m
        return y


#: What :class:`Clutter` can be.
CLUTTER_KINDS: tuple[str, ...] = ("trough", "post", "legs", "gripper", "column")


@dataclass(frozen=True)
class Clutter:
    """Something in view that is neither fence, feed nor cow; it never makes a collision.

    Attributes:
        kind: ``"trough"`` (a water trough on the floor), ``"post"`` (a standing pipe), ``"legs"`` (a person
            standing in the alley), ``"gripper"`` (the robot's own tool at the bottom of the view) or ``"column"``
            (a building's square column, at or in front of the fence line).
        position_m: (x_F, unused, z_F) on the floor; for the gripper (x, y, z) in the sensor frame, metres.
        size_m: trough (length, height, width); post (radius, height, unused); legs (leg radius, hip height,
            stance width); gripper (width, height, depth); column (width along x_F, depth along z_F, height),
            metres.
    """

    kind: str
    position_m: tuple[float, float, float]
    size_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if self.kind not in CLUTTER_KINDS:
            raise FreespaceInputError(f"Clutter.kind must be one of {CLUTTER_KINDS}, got {self.kind!r}")
        position = tuple(check_finite(v, "Clutter.position_m") for v in self.position_m)
        if len(position) != 3:
            raise FreespaceInputError(f"Clutter.position_m must be 3 numbers, got {self.position_m!r}")
        object.__setattr__(self, "position_m", position)
        object.__setattr__(self, "size_m", _positive_tuple(self.size_m, 3, "Clutter.size_m"))


@dataclass(frozen=True)
class BarnLayout:
    """Everything :func:`barn_scene` builds a scene from (the sensor pose, fence, cows, feed).

    Attributes:
        distance_m: depth of the fence's front face on the optical axis, metres (> 0.1).
        yaw_deg, pitch_deg: sensor yaw (toward +x_F) and pitch (> 0 looks down), degrees, each in [-45, 45].
        sensor_height_m: sensor centre above the alley floor, metres (> 0).
        wall_behind_m: the barn's back wall, metres behind the face (> fence and cows).
        fence: the feed fence.
        cows: the cows behind it (any number).
        feed: heaps of feed on the floor.
        roll_deg: sensor roll about its optical axis (> 0 turns its x axis toward its y axis), degrees, in
            [-45, 45].
        floor: slope, feed table, dirt and wet patches of the floor.
        clutter: other things in view.
    """

    distance_m: float = 1.0
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    sensor_height_m: float = 0.8
    wall_behind_m: float = 4.0
    fence: Fence = Fence()
    cows: tuple[Cow, ...] = ()
    feed: tuple[FeedPile, ...] = ()
    roll_deg: float = 0.0
    floor: Floor = Floor()
    clutter: tuple[Clutter, ...] = ()

    def __post_init__(self) -> None:
        for name in ("distance_m", "yaw_deg", "pitch_deg", "sensor_height_m", "wall_behind_m", "roll_deg"):
            object.__setattr__(self, name, check_finite(getattr(self, name), f"BarnLayout.{name}"))
        if self.distance_m <= 0.1 or self.sensor_height_m <= 0 or self.wall_behind_m <= 0.5:
            raise FreespaceInputError(
                "BarnLayout needs distance_m > 0.1, sensor_height_m > 0 and wall_behind_m > 0.5, got "
                f"{self.distance_m}, {self.sensor_height_m}, {self.wall_behind_m}"
            )
        if not all(-45 <= a <= 45 for a in (self.yaw_deg, self.pitch_deg, self.roll_deg)):
            raise FreespaceInputError(
                "BarnLayout yaw_deg, pitch_deg and roll_deg must lie in [-45, 45], got "
                f"{self.yaw_deg}, {self.pitch_deg}, {self.roll_deg}"
            )
        if not isinstance(self.fence, Fence):
            raise FreespaceInputError(f"BarnLayout.fence must be a Fence, got {type(self.fence).__name__}")
        if not isinstance(self.floor, Floor):
            raise FreespaceInputError(f"BarnLayout.floor must be a Floor, got {type(self.floor).__name__}")
        for name, kind in (("cows", Cow), ("feed", FeedPile), ("clutter", Clutter)):
            items = tuple(getattr(self, name))
            if not all(isinstance(i, kind) for i in items):
                raise FreespaceInputError(f"BarnLayout.{name} must hold {kind.__name__} objects only")
            object.__setattr__(self, name, items)


# --- Geometry ------------------------------------------------------------------------------------------------


class _Pose:
    """Sensor pose in the fence frame and the F -> S transform of points, rotations and the face plane."""

    def __init__(
        self, distance_m: float, yaw_deg: float, pitch_deg: float, sensor_height_m: float, roll_deg: float = 0.0
    ) -> None:
        #: The pose as :class:`BarnLayout` fields (metres, degrees).
        self.fields = {
            "distance_m": distance_m,
            "yaw_deg": yaw_deg,
            "pitch_deg": pitch_deg,
            "sensor_height_m": sensor_height_m,
            "roll_deg": roll_deg,
        }
        yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
        axis = np.array([math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)])
        self.rot = frame_from_axis(axis)  # (3, 3) columns: sensor x, y, z in F
        if roll_deg != 0:  # turn x toward y about the optical axis
            c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
            x, y = self.rot[:, 0].copy(), self.rot[:, 1].copy()
            self.rot[:, 0], self.rot[:, 1] = c * x + s * y, -s * x + c * y
        self.centre = -distance_m * axis  # (3,) sensor centre in F
        self.floor_y = sensor_height_m + float(self.centre[1])
        self.normal = self.rot[2, :].copy()  # F's +z (face normal, away from the sensor) in S
        self.offset = float(distance_m * self.normal[2])  # n . q for q on the face: the face holds (0, 0, d)

    def point(self, p_f: Sequence[float] | np.ndarray) -> np.ndarray:
        """(3,) F point -> (3,) S point, metres."""
        return self.rot.T @ (np.asarray(p_f, dtype=np.float64) - self.centre)

    def point_f(self, p_s: Sequence[float] | np.ndarray) -> np.ndarray:
        """(3,) S point -> (3,) F point, metres."""
        return self.centre + self.rot @ np.asarray(p_s, dtype=np.float64)

    def rotation(self, r_f: np.ndarray) -> np.ndarray:
        return self.rot.T @ r_f

    def protrusion(self, points_s: np.ndarray) -> np.ndarray:
        """(..., 3) S points -> (...) protrusion along the sensor's z axis, metres."""
        return (self.offset - points_s @ self.normal) / self.normal[2]

    def face_point_f(self, x_s: float, y_s: float) -> np.ndarray:
        """(3,) F point of the face plane whose sensor coordinates are (x_s, y_s, z_face)."""
        n = self.normal
        z = (self.offset - n[0] * x_s - n[1] * y_s) / n[2]
        return self.centre + self.rot @ np.array([x_s, y_s, z])


class _Parts:
    """Primitives in the sensor frame, given in F coordinates."""

    def __init__(self, pose: _Pose) -> None:
        self.pose = pose
        self.names: list[str] = []
        self.prims: list[Primitive] = []

    def _add(self, name: str, prim: Primitive) -> None:
        self.names.append(name)
        self.prims.append(prim)

    def plane(self, name: str, point_f: Sequence[float], normal_f: Sequence[float]) -> None:
        n = self.pose.rotation(np.asarray(normal_f, dtype=np.float64))
        self._add(name, raycast.Plane(point=tuple(self.pose.point(point_f)), normal=tuple(n)))  # type: ignore[arg-type]

    def box(self, name: str, centre_f: Sequence[float], half: Sequence[float]) -> None:
        self._add(
            name,
            raycast.Box(
                center=tuple(self.pose.point(centre_f)),
                half_size=tuple(half),  # type: ignore[arg-type]
                rotation=self.pose.rotation(np.eye(3)),
            ),
        )  # type: ignore[arg-type]

    def cylinder(self, name: str, p0_f: Sequence[float], p1_f: Sequence[float], radius: float) -> None:
        self._add(name, raycast.Cylinder.between(self.pose.point(p0_f), self.pose.point(p1_f), radius))

    def ellipsoid(self, name: str, centre_f: Sequence[float], radii: Sequence[float], rot_f: np.ndarray) -> None:
        self._add(
            name,
            raycast.Ellipsoid(
                center=tuple(self.pose.point(centre_f)),
                radii=tuple(radii),  # type: ignore[arg-type]
                rotation=self.pose.rotation(rot_f),
            ),
        )  # type: ignore[arg-type]

    def max_protrusion(self, start: int = 0) -> float:
        """Analytic largest protrusion over the solids from index ``start`` on (-inf when none)."""
        n = self.pose.normal
        values = [(self.pose.offset + p.support(-n)) / n[2] for p in self.prims[start:]]
        return max(values, default=-math.inf)


def _visible_x(pose: _Pose, intrinsics: PinholeIntrinsics, depth_m: float) -> tuple[float, float]:
    """x_F range (metres) of the slab 0 <= z_F <= depth_m the image can see, with a margin; at most the fence."""
    xs = []
    for u in (-0.5, intrinsics.width - 0.5):
        for v in (-0.5, intrinsics.height - 0.5):
            ray = pose.rot @ np.array([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, 1.0])
            if ray[2] <= 0.05:  # grazing or away from the fence: it may see any x
                return -FENCE_HALF_LENGTH_M, FENCE_HALF_LENGTH_M
            xs += [float(pose.centre[0] + (z - pose.centre[2]) / ray[2] * ray[0]) for z in (0.0, depth_m)]
    # The x extremes of the view on a plane lie on its corner rays; the margin covers a post's width.
    return max(min(xs) - 0.3, -FENCE_HALF_LENGTH_M), min(max(xs) + 0.3, FENCE_HALF_LENGTH_M)


def _fence_parts(fence: Fence, parts: _Parts, intrinsics: PinholeIntrinsics) -> None:
    """Append the fence's solids, only as far along x as the camera can see them."""
    fy = parts.pose.floor_y
    x_lo, x_hi = _visible_x(parts.pose, intrinsics, fence.back_m)

    def at_x(phase: float, step: float) -> list[float]:
        first, last = math.ceil((x_lo - 0.5 - phase) / step), math.floor((x_hi + 0.5 - phase) / step)
        return [phase + k * step for k in range(first, last + 1)]

    r = fence.rail_radius_m
    w, depth = fence.post_size_m
    post_top = fence.rail_heights_m[-1] + r
    ps, rs, bs = fence.setback_m
    hang = fence.hang_m
    for x in at_x(fence.post_phase_m, fence.post_spacing_m):
        if fence.round_posts:
            parts.cylinder("post", (x, fy, ps + w / 2), (x, fy - post_top, ps + w / 2), w / 2)
        else:
            parts.box("post", (x, fy - post_top / 2, ps + depth / 2), (w / 2, post_top / 2, depth / 2))
    rail_z = rs + (hang or r)
    for h in fence.rail_heights_m:
        parts.cylinder("rail", (x_lo, fy - h, rail_z), (x_hi, fy - h, rail_z), r)
    if fence.curb_height_m > 0:
        ch, cd = fence.curb_height_m, fence.curb_depth_m
        parts.box("curb", ((x_lo + x_hi) / 2, fy - ch / 2, cd / 2), ((x_hi - x_lo) / 2, ch / 2, cd / 2))
    if fence.kind == "diagonal":
        bottom, top = fence.rail_heights_m
        br, lean = fence.bar_radius_m, fence.bar_lean_m
        for x in at_x(fence.stall_phase_m, fence.stall_width_m):
            parts.cylinder("bar", (x, fy - bottom, bs + br), (x + lean, fy - top, bs + br), br)
    if fence.kind == "headlock":
        bottom, top = fence.rail_heights_m
        br = fence.bar_radius_m
        wb, wt = fence.lock_width_m
        for x in at_x(fence.stall_phase_m, fence.stall_width_m):
            parts.cylinder("bar", (x, fy - bottom, bs + br), (x, fy - top, bs + br), br)  # fixed bar
            parts.cylinder("bar", (x + wb, fy - bottom, bs + br), (x + wt, fy - top, bs + br), br)  # locking bar
    if fence.kind == "mesh":  # the panel's wires, between its bottom and top rail
        bottom, top = fence.rail_heights_m[:2]
        br, z = fence.bar_radius_m, bs + fence.bar_radius_m
        across, up = fence.wire_spacing_m
        for x in at_x(fence.post_phase_m, across):
            parts.cylinder("bar", (x, fy - bottom, z), (x, fy - top, z), br)
        for h in np.arange(bottom + up, top - 0.01, up):
            parts.cylinder("bar", (x_lo, fy - float(h), z), (x_hi, fy - float(h), z), br)
    if fence.kind == "gate":  # vertical stays from the bottom to the top rail, at the posts' axis
        bottom, top = fence.rail_heights_m[0], fence.rail_heights_m[-1]
        br, z = fence.bar_radius_m, bs + hang
        for x in at_x(fence.stall_phase_m, fence.stall_width_m):
            parts.cylinder("bar", (x, fy - bottom, z), (x, fy - top, z), br)


def _cow_parts(cow: Cow, fence_back: float, parts: _Parts) -> None:
    """Append one cow's solids: the head placed at ``cow.protrusion_m`` exactly, then body and legs behind."""
    pose, s = parts.pose, cow.scale
    hp, hy = math.radians(cow.head_pitch_deg), math.radians(cow.head_yaw_deg)
    snout = np.array([math.sin(hy) * math.cos(hp), math.sin(hp), -math.cos(hy) * math.cos(hp)])  # F, unit
    head_rot = axis_angle(snout, math.radians(cow.head_roll_deg)) @ frame_from_axis(snout)  # columns: across, down
    skull, muzzle, ear = (s * np.asarray(v) for v in (cow.skull_m, cow.muzzle_m, cow.ear_m))
    neck_r = s * cow.neck_radius_m

    def head(z_c: float, out: _Parts) -> np.ndarray:
        """Skull, muzzle, ears and neck with the skull centre at z_F = z_c; returns the neck's end (F)."""
        c = np.array([cow.x_m, pose.floor_y - cow.height_m, z_c])
        out.ellipsoid("cow_skull", c, skull, head_rot)
        out.ellipsoid(
            "cow_muzzle", c + snout * (0.75 * skull[2] + 0.4 * muzzle[2]) + head_rot[:, 1] * 0.02 * s, muzzle, head_rot
        )
        for side in (-1.0, 1.0):
            direction = side * 0.85 * head_rot[:, 0] - 0.35 * head_rot[:, 1] - 0.4 * snout  # out, up and back
            direction /= np.linalg.norm(direction)
            root = (
                c + side * 0.8 * skull[0] * head_rot[:, 0] - 0.45 * skull[1] * head_rot[:, 1] - 0.3 * skull[2] * snout
            )
            out.ellipsoid("cow_ear", root + 0.85 * ear[2] * direction, ear, frame_from_axis(direction))
        neck_end = c + np.array([0.0, -s * cow.neck_rise_m, s * cow.neck_length_m])
        out.cylinder("cow_neck", c - 0.1 * s * snout, neck_end, neck_r)
        return neck_end

    trial = _Parts(pose)
    head(0.0, trial)
    # Moving the cow by dz along z_F changes every protrusion by -dz / n_z: one shift is exact.
    dz = (trial.max_protrusion() - cow.protrusion_m) * pose.normal[2]
    neck_end = head(dz, parts)

    body = s * np.asarray(cow.body_m)
    body_rot = axis_angle(_EY, math.radians(cow.body_yaw_deg))
    body_z = max(neck_end[2] + 0.8 * body[2], fence_back + 0.08 + body[2])  # always wholly behind the fence
    centre = np.array([cow.x_m + cow.body_dx_m, pose.floor_y - s * cow.body_height_m, body_z])
    shoulder = centre + body_rot @ np.array([0.0, -0.45 * body[1], -0.75 * body[2]])
    if np.linalg.norm(shoulder - neck_end) > 1e-3:
        parts.cylinder("cow_neck", neck_end, shoulder, 1.1 * neck_r)
    parts.ellipsoid("cow_body", centre, body, body_rot)
    for sx in (-1.0, 1.0):
        for sz in (-1.0, 1.0):
            top = centre + body_rot @ np.array([sx * 0.55 * body[0], 0.5 * body[1], sz * 0.6 * body[2]])
            if pose.floor_y - top[1] > 0.05:
                parts.cylinder("cow_leg", top, (top[0], pose.floor_y, top[2]), 0.06 * s)


def _pose(layout: BarnLayout) -> _Pose:
    return _Pose(layout.distance_m, layout.yaw_deg, layout.pitch_deg, layout.sensor_height_m, layout.roll_deg)


def _clutter_parts(item: Clutter, floor: Floor, parts: _Parts) -> None:
    """Append the solids of one thing in view (names ``clutter_<kind>``)."""
    pose, name = parts.pose, f"clutter_{item.kind}"
    a, b, c = item.size_m
    if item.kind == "gripper":  # a tool plate and a wrist running back out of the view's bottom
        p = pose.point_f(item.position_m)
        parts.box(name, p, (a / 2, b / 2, c / 2))
        parts.cylinder(name, p, pose.point_f((item.position_m[0], item.position_m[1] + 0.3, 0.05)), 0.35 * a)
        return
    x, _, z = item.position_m
    ground = floor.ground_y(pose.floor_y, x, z)
    if item.kind == "trough":
        parts.box(name, (x, ground - b / 2, z), (a / 2, b / 2, c / 2))
    elif item.kind == "post":
        parts.cylinder(name, (x, ground, z), (x, ground - b, z), a)
    elif item.kind == "column":
        parts.box(name, (x, ground - c / 2, z), (a / 2, c / 2, b / 2))
    else:  # legs: two legs, hips and a torso
        for side in (-1.0, 1.0):
            parts.cylinder(name, (x + side * c / 2, ground, z), (x + side * c / 2, ground - b, z), a)
        parts.box(name, (x, ground - b - 0.3, z), (c / 2 + a + 0.04, 0.32, 0.13))


def barn_scene(layout: BarnLayout, intrinsics: PinholeIntrinsics | None = None) -> Scene:
    """Build the scene of ``layout`` in the sensor frame (x right, y down, z forward, metres).

    Args:
        layout: the sensor pose, fence, cows and feed.
        intrinsics: the camera the scene is for: rails, curb and posts are built only as far along the fence
            as it sees (faster to render); default the D435 at 848x480. Pass the camera you render with.

    Returns:
        A :class:`~freespace.synth.raycast.Scene` with primitives named ``floor``, ``floor_step``, ``dirt``,
        ``back_wall``, ``post``, ``rail``, ``curb``, ``bar``, ``clutter_<kind>``, ``feed`` and ``cow_skull``,
        ``cow_muzzle``, ``cow_ear``, ``cow_neck``, ``cow_body``, ``cow_leg``, and ``info``: ``fence_distance_m``,
        ``fence_yaw_rad``, ``fence_pitch_rad``, ``sensor_roll_rad``, ``sensor_height_m``, ``fence_back_m``, the
        face plane ``face_nx``, ``face_ny``, ``face_nz`` (unit normal in S, away from the sensor) and
        ``face_offset_m`` (``n . p`` on the face), ``n_cows``,
        ``protrusion_all_m`` (analytic largest protrusion of any cow part, -inf without cows) and
        ``feed_protrusion_m`` (the same for the feed, -inf without feed), metres.
    """
    if not isinstance(layout, BarnLayout):
        raise FreespaceInputError(f"layout must be a BarnLayout, got {type(layout).__name__}")
    pose = _pose(layout)
    parts = _Parts(pose)
    floor = layout.floor
    a, b = math.tan(math.radians(floor.slope_deg)), math.tan(math.radians(floor.cross_slope_deg))
    parts.plane(
        "floor", (0.0, pose.floor_y, 0.0), (-b if b else 0.0, -1.0, -a if a else 0.0)
    )  # y = floor_y - a z - b x
    parts.plane("back_wall", (0.0, 0.0, layout.wall_behind_m), (0.0, 0.0, 1.0))
    k = intrinsics if intrinsics is not None else D435Config().intrinsics
    if floor.step_height_m > 0:
        x_lo, x_hi = _visible_x(pose, k, 0.0)
        top, depth = floor.ground_y(pose.floor_y, 0.0, -floor.step_from_m / 2), floor.step_from_m
        parts.box(
            "floor_step",
            ((x_lo + x_hi) / 2, top + 0.5, -depth / 2),
            ((x_hi - x_lo) / 2 + 0.5, 0.5, depth / 2),
        )
    for lump in floor.dirt:
        centre = (lump.x_m, floor.ground_y(pose.floor_y, lump.x_m, lump.z_m) + lump.sink * lump.radii_m[1], lump.z_m)
        parts.ellipsoid("dirt", centre, lump.radii_m, axis_angle(_EY, math.radians(lump.yaw_deg)))
    _fence_parts(layout.fence, parts, k)
    for item in layout.clutter:
        _clutter_parts(item, floor, parts)
    first_feed = len(parts.prims)
    for pile in layout.feed:
        ground = floor.ground_y(pose.floor_y, pile.x_m, pile.z_m)
        centre = (pile.x_m, ground + pile.sink * pile.radii_m[1], pile.z_m)
        parts.ellipsoid("feed", centre, pile.radii_m, axis_angle(_EY, math.radians(pile.yaw_deg)))
    feed_protrusion = parts.max_protrusion(first_feed)
    first_cow = len(parts.prims)
    for cow in layout.cows:
        _cow_parts(cow, layout.fence.back_m, parts)
    n = pose.normal
    info = {
        "fence_distance_m": layout.distance_m,
        "fence_yaw_rad": math.radians(layout.yaw_deg),
        "fence_pitch_rad": math.radians(layout.pitch_deg),
        "sensor_roll_rad": math.radians(layout.roll_deg),
        "sensor_height_m": layout.sensor_height_m,
        "fence_back_m": layout.fence.back_m,
        "face_nx": float(n[0]),
        "face_ny": float(n[1]),
        "face_nz": float(n[2]),
        "face_offset_m": pose.offset,
        "n_cows": float(len(layout.cows)),
        "protrusion_all_m": parts.max_protrusion(first_cow),
        "feed_protrusion_m": feed_protrusion,
    }
    return Scene(primitives=tuple(parts.prims), names=tuple(parts.names), info=info)


def _face(scene: Scene) -> tuple[np.ndarray, float]:
    keys = ("face_nx", "face_ny", "face_nz", "face_offset_m")
    if not isinstance(scene, Scene) or not set(keys) <= scene.info.keys():
        raise FreespaceInputError("needs a Scene made by barn_scene (with the face plane in its info)")
    return np.array([scene.info[k] for k in keys[:3]]), float(scene.info["face_offset_m"])


def face_depth(scene: Scene, x_m: np.ndarray | float, y_m: np.ndarray | float) -> np.ndarray:
    """Depth z (metres) of the fence's front-face plane at sensor (x, y) (metres; any shapes that broadcast).

    ``z = (offset - n_x x - n_y y) / n_z``: with pitch the face depth depends on y as well as x.
    """
    n, offset = _face(scene)
    return (offset - n[0] * np.asarray(x_m, dtype=np.float64) - n[1] * np.asarray(y_m, dtype=np.float64)) / n[2]


def protrusion(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Protrusion (metres, > 0 in front of the face, along the sensor's z) of (N, 3) sensor-frame points."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise FreespaceInputError(f"points must be (N, 3), got {pts.shape}")
    return face_depth(scene, pts[:, 0], pts[:, 1]) - pts[:, 2]


@dataclass(frozen=True)
class Visibility:
    """What the sensor sees of the cows, from the ideal depth image (see the label rule in the module notes).

    Attributes:
        label: 1 (collision) when ``pixels >= min_pixels``, else 0.
        protrusion_m: largest protrusion over measurable cow pixels inside the region, metres; None when no cow
            is seen there.
        point_m: (x, y, z) sensor-frame metres of that most protruding seen point; None likewise.
        pixels: number of measurable cow pixels inside the region with protrusion >= the threshold.
    """

    label: int
    protrusion_m: float | None
    point_m: tuple[float, float, float] | None
    pixels: int


def measurable(ideal_depth_m: np.ndarray, camera: D435Config) -> np.ndarray:
    """(H, W) bool: pixels whose surface the D435 can measure, from the geometry alone.

    In range (``min_range_m <= z <= max_range_m``) and, with ``camera.stereo_shadow``, seen by both imagers
    (:func:`~freespace.synth.depth_camera.stereo_occlusion`: the same pixels :func:`render_depth` drops).

    Args:
        ideal_depth_m: (H, W) ideal depth, metres, ``inf`` on a miss.
        camera: the D435 model.
    """
    z = np.asarray(ideal_depth_m, dtype=np.float64)
    surface = np.isfinite(z) & (z > 0)
    ok = surface & (z >= camera.min_range_m) & (z <= camera.max_range_m)
    if camera.stereo_shadow:
        ok &= ~stereo_occlusion(np.where(surface, z, np.inf), camera.intrinsics.fx, camera.baseline_m)
    return ok


def visible_protrusion(
    scene: Scene,
    depth_m: np.ndarray,
    ids: np.ndarray,
    intrinsics: PinholeIntrinsics,
    *,
    valid: np.ndarray | None = None,
    region: GridSpec = GridSpec(),
    threshold_m: float = COLLISION_THRESHOLD_M,
    min_pixels: int = COLLISION_MIN_PIXELS,
) -> Visibility:
    """Apply the label rule to an ideal render of ``scene``.

    Args:
        scene: a scene from :func:`barn_scene`.
        depth_m, ids: (H, W) ideal depth (metres, ``inf`` on a miss) and primitive indices (-1 on a miss), as
            :func:`~freespace.synth.raycast.render_scene_ids` returns them.
        intrinsics: the camera they were rendered with.
        valid: (H, W) bool, the pixels the depth camera can measure (:func:`measurable`); default all.
        region: the x/y/z region (sensor frame) a protrusion must lie in; default the default GridSpec's.
        threshold_m: protrusion that makes a collision, metres.
        min_pixels: pixels that must see it.
    """
    n, offset = _face(scene)
    if depth_m.shape != ids.shape or depth_m.ndim != 2 or (valid is not None and valid.shape != ids.shape):
        raise FreespaceInputError(
            f"depth_m, ids and valid must be the same (H, W), got {depth_m.shape}, {ids.shape} and "
            f"{None if valid is None else valid.shape}"
        )
    cow_ids = np.array([i for i, name in enumerate(scene.names) if name.startswith(COW_PREFIX)], dtype=np.int64)
    mask = np.isin(ids, cow_ids)
    if valid is not None:
        mask &= valid
    v, u = np.nonzero(mask)
    z = depth_m[v, u]
    x = z * ((u - intrinsics.cx) / intrinsics.fx)
    y = z * ((v - intrinsics.cy) / intrinsics.fy)
    inside = region.contains(np.stack([x, y, z], axis=-1))
    x, y, z = x[inside], y[inside], z[inside]
    if z.size == 0:
        return Visibility(0, None, None, 0)
    delta = (offset - n[0] * x - n[1] * y - n[2] * z) / n[2]
    best = int(np.argmax(delta))
    pixels = int(np.count_nonzero(delta >= threshold_m))
    point = (float(x[best]), float(y[best]), float(z[best]))
    return Visibility(int(pixels >= min_pixels), float(delta[best]), point, pixels)


# --- Random barn frames -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BarnConfig:
    """How :func:`barn_frame` draws scenes: ranges ``(low, high)`` drawn uniformly (low == high fixes one).

    With ``families`` the fence kind, camera height, pitch and roll, the feed and the sensor noise come from the
    families' ranges; ``fence_kinds``, ``sensor_height_m``, ``pitch_deg``, ``subpixel`` and ``dropout_fraction``
    are not used.
    """

    fence_kinds: tuple[str, ...] = CLASSIC_FENCE_KINDS
    """The fence kinds drawn from, uniformly: some of :data:`FENCE_KINDS` (by default the classic ones,
    :data:`CLASSIC_FENCE_KINDS`)."""
    distance_m: Range = (0.4, 1.5)
    """Depth of the fence's front face on the optical axis, metres; it starts beyond ``min_head_depth_m`` +
    0.05."""
    yaw_deg: Range = (-15.0, 15.0)
    """Sensor yaw relative to the fence, degrees, in [-45, 45]."""
    pitch_deg: Range = (-5.0, 30.0)
    """Sensor pitch relative to the fence (> 0 looks down), degrees, in [-45, 45]."""
    sensor_height_m: Range = (0.4, 1.1)
    """Sensor above the alley floor, metres (> 0)."""
    wall_behind_m: Range = (3.0, 6.0)
    """Barn wall behind the fence's face, metres (> 2.5: behind the cows)."""
    max_cows: int = 3
    """0..max_cows cows (collision frames: at least 1); with families the cow family may set its own most
    (:data:`~freespace.synth.barn_families.COW_RANGES`)."""
    feed_probability: float = 0.7
    """Chance of feed heaped on the floor in front of the fence (0-1)."""
    through_m: Range = (0.05, 0.30)
    """Protrusion of a head through the fence (>= threshold_m), metres."""
    hard_through_m: Range = (0.05, 0.07)
    """The same for the hard positives, just past the threshold, metres."""
    slight_m: Range = (0.0, 0.045)
    """Protrusion of a head slightly past the face (< threshold_m): the hard negatives, metres."""
    inside_m: Range = (-0.40, -0.005)
    """Protrusion of a head inside the fence (< 0: behind the face), metres; like ``slight_m``, it ends below
    ``threshold_m``."""
    hard_fraction: float = 0.2
    """Share of frames of each class that are hard cases (0-1): a collision frame's head in ``hard_through_m``;
    a no-collision frame with a head in view in ``slight_m``."""
    threshold_m: float = COLLISION_THRESHOLD_M
    """Protrusion that is a collision, metres (the paper's 5 cm)."""
    min_pixels: int = COLLISION_MIN_PIXELS
    """Measurable pixels that must see a protrusion >= threshold_m for a collision."""
    min_head_depth_m: float = 0.32
    """No cow comes nearer the sensor than this depth, metres (the D435 sees from 0.28 m)."""
    subpixel: Range = (0.05, 0.10)
    """Per-frame range of the D435 model's subpixel disparity error, pixels (>= 0; depth noise sigma =
    subpixel * z^2 / (f * b))."""
    dropout_fraction: Range = (0.0, 0.004)
    """Per-frame range of the D435 model's share of pixels dropped at random (0-1)."""
    max_tries: int = 40
    """Scenes drawn at most before giving up on a frame."""
    label_region: GridSpec = GridSpec()
    """The region a collision must be seen in (sensor frame); the default GridSpec's."""
    camera: D435Config = field(default_factory=D435Config)
    """The D435 model (its subpixel and dropout_fraction are replaced per frame)."""
    families: dict[str, tuple[str, ...]] | None = None
    """None (the classic scenes) or ``{axis: families}`` to draw from (:mod:`freespace.synth.barn_families`; a
    missing axis draws all its families)."""
    fence_setback_m: Range = (0.0, 0.0)
    """Range of a frame's largest fence-part setback s, metres (in [0, MAX_SETBACK_M]): the posts, the rails and
    the bars are each set back from the front face by a share of s drawn in [0, 1], the frontmost then moved
    to the face (:func:`set_back_fence`). (0, 0): every part flush with the face, nothing drawn."""

    def __post_init__(self) -> None:
        if self.families is not None:
            object.__setattr__(self, "families", check_families(self.families))
        kinds = tuple(self.fence_kinds) if isinstance(self.fence_kinds, tuple | list) else ()
        if not kinds or any(k not in FENCE_KINDS for k in kinds):
            raise FreespaceInputError(f"BarnConfig.fence_kinds must be some of {FENCE_KINDS}, got {self.fence_kinds!r}")
        object.__setattr__(self, "fence_kinds", kinds)
        ranges = (
            "distance_m",
            "yaw_deg",
            "pitch_deg",
            "sensor_height_m",
            "wall_behind_m",
            "through_m",
            "hard_through_m",
            "slight_m",
            "inside_m",
            "subpixel",
            "dropout_fraction",
            "fence_setback_m",
        )
        for name in ranges:
            object.__setattr__(self, name, check_range(getattr(self, name), f"BarnConfig.{name}"))
        for name in ("feed_probability", "hard_fraction", "threshold_m", "min_head_depth_m"):
            object.__setattr__(self, name, check_finite(getattr(self, name), f"BarnConfig.{name}"))
        for name in ("max_cows", "max_tries", "min_pixels"):
            low = 0 if name == "max_cows" else 1
            object.__setattr__(self, name, check_int(getattr(self, name), f"BarnConfig.{name}", low))
        t = self.threshold_m
        checks = [
            (self.distance_m[0] > self.min_head_depth_m + 0.05, "distance_m must start beyond min_head_depth_m + 0.05"),
            (0 < self.sensor_height_m[0], "sensor_height_m must be > 0"),
            (self.wall_behind_m[0] > 2.5, "wall_behind_m must be > 2.5 m (behind the cows)"),
            (-45 <= self.yaw_deg[0] and self.yaw_deg[1] <= 45, "yaw_deg must lie in [-45, 45]"),
            (-45 <= self.pitch_deg[0] and self.pitch_deg[1] <= 45, "pitch_deg must lie in [-45, 45]"),
            (t > 0, "threshold_m must be > 0"),
            (
                self.through_m[0] >= t and self.hard_through_m[0] >= t,
                "through_m and hard_through_m must be >= threshold_m",
            ),
            (self.slight_m[1] < t and self.inside_m[1] < t, "slight_m and inside_m must be < threshold_m"),
            (
                0 <= self.feed_probability <= 1 and 0 <= self.hard_fraction <= 1,
                "feed_probability and hard_fraction must lie in [0, 1]",
            ),
            (
                self.min_head_depth_m >= self.camera.min_range_m if isinstance(self.camera, D435Config) else False,
                "min_head_depth_m must be >= camera.min_range_m, and camera a D435Config",
            ),
            (
                0 <= self.subpixel[0] and 0 <= self.dropout_fraction[0] and self.dropout_fraction[1] <= 1,
                "subpixel must be >= 0 and dropout_fraction in [0, 1]",
            ),
            (
                0 <= self.fence_setback_m[0] and self.fence_setback_m[1] <= MAX_SETBACK_M,
                f"fence_setback_m must lie in [0, {MAX_SETBACK_M}] m",
            ),
        ]
        check_config("BarnConfig", checks, self.label_region)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields except ``camera`` (ranges as lists, label_region as GridSpec fields)."""
        out = config_record(self, exclude=("camera",))
        if self.fence_setback_m == (0.0, 0.0):
            del out["fence_setback_m"]  # flush fences: the card reads as before setbacks existed
        if self.families is None:
            del out["families"]  # the classic scenes: the card reads as before families existed
        else:
            out["families"] = {axis: list(f) for axis, f in self.families.items()}
        return out


@dataclass(frozen=True)
class BarnFrame:
    """One generated frame.

    Attributes:
        scene: the scene, sensor frame, metres.
        depth: (480, 848) uint16 z16 depth from the D435 model (metres = value * camera.depth_scale, 0 = none).
        label: 0 no_collision, 1 collision (``CLASSES[label]``).
        metadata: JSON-ready facts about the frame (see :func:`barn_frame`).
        camera: the D435 model the frame was taken with (this frame's noise parameters).
        layout: what the scene was built from (``barn_scene(layout, camera.intrinsics) == scene``).
    """

    scene: Scene
    depth: np.ndarray
    label: int
    metadata: dict[str, Any]
    camera: D435Config
    layout: BarnLayout


def _setback_record(fence: Fence) -> dict[str, list[float]]:
    """A frame's ``fence_setbacks_m`` (posts, rails, bars; metres), only where a part is set back."""
    return {"fence_setbacks_m": list(fence.setback_m)} if any(fence.setback_m) else {}


def set_back_fence(rng: np.random.Generator, fence: Fence, setback_m: Range) -> Fence:
    """``fence`` with its posts, rails and bars set back from the front face (:attr:`BarnConfig.fence_setback_m`):
    the largest setback s drawn in ``setback_m``, each kind of part's a share of s drawn in [0, 1], the frontmost
    then moved to the face (a gate: nothing set back, it hangs behind its posts' front already). ``setback_m ==
    (0, 0)``: ``fence`` itself, and nothing drawn from ``rng``."""
    if setback_m == (0.0, 0.0):
        return fence
    s = float(rng.uniform(*setback_m))
    share = rng.uniform(0.0, 1.0, size=3)
    if not fence.has_bars:
        share[2] = share[:2].min()  # no bars: the third draw is unused, their setback 0
    back = s * (share - share.min())
    if fence.kind == "gate":  # the gates hang at the hinge posts' axis (Fence.hang_m), nothing further back
        back[:] = 0.0
    return dataclasses.replace(fence, setback_m=(float(back[0]), float(back[1]), float(back[2])))


def _draw_fence(rng: np.random.Generator, kind: str) -> Fence:
    def u(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi))

    def posts(spacing: float, phase: float, lo: float, hi: float) -> dict[str, Any]:
        """Posts every ``spacing`` metres from ``phase`` on, their width and then their depth drawn in [lo, hi]."""
        return {"post_spacing_m": spacing, "post_phase_m": phase, "post_size_m": (u(lo, hi), u(lo, hi))}

    if kind == "post_and_rail":
        spacing = u(0.9, 1.3)
        return Fence(
            kind=kind,
            rail_heights_m=(u(0.35, 0.50), u(1.05, 1.20), u(1.30, 1.45)),
            rail_radius_m=u(0.024, 0.045),
            **posts(spacing, u(0.0, spacing), 0.06, 0.10),
        )
    if kind == "neck_rail":
        spacing = u(2.0, 3.0)
        curb = u(0.15, 0.50) if rng.random() < 0.8 else 0.0
        return Fence(
            kind=kind,
            rail_heights_m=(u(1.10, 1.30),),
            rail_radius_m=u(0.03, 0.05),
            **posts(spacing, u(0.0, spacing), 0.08, 0.12),
            curb_height_m=curb,
            curb_depth_m=u(0.12, 0.25),
        )
    if kind == "cable":
        spacing, n = u(2.0, 3.5), int(rng.integers(3, 7))
        low, high = u(0.25, 0.45), u(1.10, 1.40)
        gaps = rng.uniform(0.7, 1.3, size=n - 1)
        heights = low + (high - low) * np.concatenate([[0.0], np.cumsum(gaps) / gaps.sum()])
        return Fence(
            kind=kind,
            rail_heights_m=tuple(float(h) for h in heights),
            rail_radius_m=u(0.004, 0.010),
            **posts(spacing, u(0.0, spacing), 0.06, 0.12),
        )
    if kind == "diagonal":
        stall = u(0.55, 0.75)
        bottom, top = u(0.35, 0.55), u(1.20, 1.45)
        return Fence(
            kind=kind,
            rail_heights_m=(bottom, top),
            rail_radius_m=u(0.025, 0.045),
            **posts(stall * int(rng.integers(3, 6)), u(0.0, stall), 0.08, 0.12),
            curb_height_m=u(0.10, bottom - 0.05) if rng.random() < 0.4 else 0.0,
            curb_depth_m=u(0.12, 0.25),
            stall_width_m=stall,
            stall_phase_m=u(0.0, stall),
            bar_radius_m=u(0.020, 0.032),
            bar_lean_m=float(rng.choice([-1.0, 1.0])) * (top - bottom) * math.tan(math.radians(u(15.0, 30.0))),
        )
    if kind == "mesh":
        spacing = u(1.8, 3.0)
        round_posts = bool(rng.random() < 0.5)
        return Fence(
            kind=kind,
            rail_heights_m=(u(0.05, 0.25), u(0.45, 0.65), u(1.05, 1.30)),
            rail_radius_m=u(0.012, 0.035),
            **posts(spacing, u(0.0, spacing), 0.06, 0.12),
            bar_radius_m=u(0.002, 0.005),
            wire_spacing_m=(u(0.05, 0.2), u(0.05, 0.2)),
            round_posts=round_posts,
        )
    if kind == "gate":
        stall = u(0.50, 0.80)
        diameter = u(0.08, 0.14)
        rails = [u(0.10, 0.25)]
        rails.append(rails[-1] + u(0.20, 0.35))
        rails.append(rails[-1] + u(0.40, 0.55))
        while rails[-1] < 1.1:
            rails.append(rails[-1] + u(0.15, 0.30))
        phase = u(0.0, stall)
        return Fence(
            kind=kind,
            rail_heights_m=tuple(rails),
            rail_radius_m=u(0.018, 0.032),
            post_spacing_m=stall * int(rng.integers(3, 6)),
            post_phase_m=phase,
            post_size_m=(diameter, diameter),
            stall_width_m=stall,
            stall_phase_m=phase,
            bar_radius_m=u(0.014, 0.026),
        )
    stall = u(0.60, 0.76)
    phase = u(0.0, stall)
    bottom, top = u(0.40, 0.55), u(1.25, 1.40)
    lock = (u(0.16, 0.21), u(0.30, 0.38)) if rng.random() < 0.6 else (u(0.20, 0.26),) * 2
    curb = u(0.10, bottom - 0.05) if rng.random() < 0.5 else 0.0
    post_every = int(rng.integers(3, 6))
    return Fence(
        kind=kind,
        rail_heights_m=(bottom, top),
        rail_radius_m=u(0.025, 0.04),
        **posts(stall * post_every, phase + (lock[1] + stall) / 2, 0.08, 0.12),
        curb_height_m=curb,
        curb_depth_m=u(0.12, 0.25),
        stall_width_m=stall,
        stall_phase_m=phase,
        bar_radius_m=u(0.018, 0.028),
        lock_width_m=lock,
    )


def _draw_cow_shape(rng: np.random.Generator) -> dict[str, Any]:
    """Cow fields other than the placement (x_m, height_m, protrusion_m)."""

    def u(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi))

    return {
        "scale": u(0.85, 1.15),
        "head_pitch_deg": u(5.0, 60.0),
        "head_yaw_deg": u(-25.0, 25.0),
        "head_roll_deg": u(-10.0, 10.0),
        "skull_m": (u(0.10, 0.12), u(0.12, 0.14), u(0.19, 0.23)),
        "muzzle_m": (u(0.07, 0.085), u(0.06, 0.075), u(0.09, 0.11)),
        "ear_m": (u(0.04, 0.05), 0.015, u(0.075, 0.095)),
        "neck_radius_m": u(0.12, 0.16),
        "neck_length_m": u(0.45, 0.65),
        "neck_rise_m": u(0.0, 0.30),
        "body_m": (u(0.30, 0.38), u(0.35, 0.45), u(0.80, 1.00)),
        "body_height_m": u(1.00, 1.15),
        "body_dx_m": u(-0.15, 0.15),
        "body_yaw_deg": u(-12.0, 12.0),
    }


def _extreme_point(prim: Primitive, direction: np.ndarray) -> np.ndarray | None:
    """The point of an ellipsoid furthest along ``direction`` (S, metres); None for other solids."""
    if not isinstance(prim, raycast.Ellipsoid):
        return None
    rot, radii = np.asarray(prim.rotation), np.asarray(prim.radii)
    local = rot.T @ direction
    return np.asarray(prim.center) + rot @ (radii * radii * local / np.linalg.norm(radii * local))


def _place_cow(
    rng: np.random.Generator,
    pose: _Pose,
    fence: Fence,
    others: list[Cow],
    target: Range,
    in_view: bool,
    config: BarnConfig,
    shape: dict[str, Any] | None = None,
) -> Cow | None:
    """A cow at a free place in the fence with protrusion drawn from ``target``; with ``in_view`` its most
    protruding head point lies (analytically) inside the label region. None when no place is found.
    ``shape``: the cow's other fields (default drawn by :func:`_draw_cow_shape`)."""
    shape = _draw_cow_shape(rng) if shape is None else shape
    lo_h, hi_h = fence.head_heights()
    region, margin = config.label_region, 0.02
    for _ in range(12):
        if in_view:  # aim the skull at a face point the grid sees; the muzzle ends up lower
            p = pose.face_point_f(
                float(rng.uniform(region.x_min + 0.15, region.x_max - 0.15)),
                float(rng.uniform(region.y_min + 0.08, region.y_max - 0.2)),
            )
            x, height = float(p[0]), pose.floor_y - float(p[1])
        else:
            x, height = float(rng.uniform(-2.5, 2.5)), float(rng.uniform(lo_h, hi_h))
        height = min(max(height, lo_h), hi_h)
        x = fence.head_x(x, height)
        if any(abs(x - o.x_m) < 0.32 * (o.scale + shape["scale"]) for o in others):
            continue
        face_z = float(pose.point((x, pose.floor_y - height, 0.0))[2])
        hi = min(target[1], face_z - config.min_head_depth_m - 0.05)  # the muzzle may reach ~5 cm nearer
        if hi < target[0]:
            continue
        cow = Cow(x_m=x, height_m=height, protrusion_m=float(rng.uniform(target[0], hi)), **shape)
        if not in_view:
            return cow
        parts = _Parts(pose)
        _cow_parts(cow, fence.back_m, parts)
        head = [p for p, n in zip(parts.prims, parts.names, strict=True) if n in ("cow_skull", "cow_muzzle")]
        tips = [_extreme_point(p, -pose.normal) for p in head]
        tip = max((t for t in tips if t is not None), key=lambda t: float(pose.protrusion(t)))
        k = config.camera.intrinsics
        u_tip = k.cx + k.fx * tip[0] / tip[2]  # the right imager does not see u < f B / z (left band)
        if (
            region.x_min + margin <= tip[0] < region.x_max - margin
            and region.y_min + margin <= tip[1] < region.y_max - margin
            and config.min_head_depth_m <= tip[2] <= region.z_max - margin
            and u_tip > k.fx * config.camera.baseline_m / tip[2] + 5
        ):
            return cow
    return None


def _draw_cows(
    rng: np.random.Generator,
    pose: _Pose,
    fence: Fence,
    collision: bool,
    hard: bool,
    max_cows: int,
    config: BarnConfig,
    shape: Callable[[], dict[str, Any]],
) -> list[Cow] | None:
    """The cows of a frame of the class: a collision frame's first cow reaches through (a hard one just past the
    threshold), a hard no-collision frame's first is slightly out, the rest inside, at random places; None when
    the deciding cow cannot be placed. ``shape`` draws each cow's fields other than its placement."""
    if collision:
        n_cows = int(rng.integers(1, max(max_cows, 1) + 1))
        others = rng.choice(["inside", "slight", "through"], size=n_cows - 1, p=[0.5, 0.2, 0.3]).tolist()
        states = ["through", *others]
    else:
        n_cows = int(rng.integers(0, max_cows + 1))
        if hard:
            n_cows = max(n_cows, 1)
        states = (["slight"] if hard else []) + ["inside"] * (n_cows - int(hard))
    ranges = {"through": config.through_m, "slight": config.slight_m, "inside": config.inside_m}
    cows: list[Cow] = []
    for i, state in enumerate(states):
        key = i == 0 and (collision or hard)
        target = config.hard_through_m if (key and collision and hard) else ranges[state]
        cow = _place_cow(rng, pose, fence, cows, target, key, config, shape=shape())
        if cow is None and key:
            return None
        if cow is not None:
            cows.append(cow)
    return cows


def _draw_heaps(rng: np.random.Generator, pose: _Pose) -> tuple[FeedPile, ...]:
    """1-6 heaps of feed around one place in front of the face, never under the sensor."""

    def u(r: Range) -> float:
        return float(rng.uniform(r[0], r[1]))

    feed = []
    centre = u((-0.6, 0.6))
    for _ in range(int(rng.integers(1, 7))):
        radii = (u((0.15, 0.50)), u((0.05, 0.25)), u((0.12, 0.30)))
        z = max(u((-0.45, -0.05)), float(pose.centre[2]) + 0.15 + radii[2])  # not under the sensor
        feed.append(
            FeedPile(x_m=centre + u((-1.2, 1.2)), z_m=z, radii_m=radii, sink=u((0.2, 0.6)), yaw_deg=u((-30.0, 30.0)))
        )
    return tuple(feed)


def _draw_layout(rng: np.random.Generator, collision: bool, config: BarnConfig) -> tuple[BarnLayout, bool] | None:
    """One random layout for the class and whether it is a hard case; None when the draw cannot be placed."""

    def u(r: Range) -> float:
        return float(rng.uniform(r[0], r[1]))

    kind = config.fence_kinds[int(rng.integers(len(config.fence_kinds)))]
    distance, yaw, pitch = u(config.distance_m), u(config.yaw_deg), u(config.pitch_deg)
    height, wall = u(config.sensor_height_m), u(config.wall_behind_m)
    fence = set_back_fence(rng, _draw_fence(rng, kind), config.fence_setback_m)
    pose = _Pose(distance, yaw, pitch, height)
    if pose.floor_y <= 0.05:  # the floor would be above the sensor
        return None
    hard = bool(rng.random() < config.hard_fraction) and config.max_cows >= 1
    cows = _draw_cows(rng, pose, fence, collision, hard, config.max_cows, config, lambda: _draw_cow_shape(rng))
    if cows is None:
        return None
    feed = _draw_heaps(rng, pose) if rng.random() < config.feed_probability else ()
    return BarnLayout(**pose.fields, wall_behind_m=wall, fence=fence, cows=tuple(cows), feed=tuple(feed)), hard


def _none_if_inf(value: float) -> float | None:
    return None if not math.isfinite(value) else float(value)


def barn_frame(seed: int, collision: bool, config: BarnConfig = BarnConfig()) -> BarnFrame:
    """A random barn frame of the requested class, as a D435 on the feeding robot sees it.

    Scenes are drawn (at most ``config.max_tries``) until the label computed from the geometry (module notes)
    is the requested one; a no-collision frame must also have no cow part protruding ``threshold_m`` anywhere.
    Everything comes from ``numpy.random.SeedSequence(seed)``: one child stream draws the scenes, the other
    the D435's noise, so the same seed and class give the same bytes.

    Args:
        seed: integer >= 0.
        collision: the class wanted: True collision (label 1), False no collision (label 0).
        config: the ranges drawn from and the camera model.

    Returns:
        A :class:`BarnFrame`. ``metadata`` holds: ``seed``, ``label``, ``class``, ``fence_kind``,
        ``fence_distance_m``, ``yaw_deg``, ``pitch_deg``, ``sensor_height_m``, ``fence_back_m``, ``n_cows``,
        ``cow_protrusions_m`` (per cow, as placed), ``protrusion_m`` (largest protrusion seen inside the label
        region: what the label uses; None when no cow is seen there), ``protrusion_all_m`` (analytic, any cow
        part, seen or not; None without cows), ``head_x_m``, ``head_y_m``, ``head_z_m`` (sensor frame, the
        most protruding seen point; None likewise), ``collision_pixels``, ``hard_case``, ``feed``,
        ``n_feed_piles``, ``feed_protrusion_m`` (None without feed), ``subpixel``, ``dropout_fraction``
        (this frame's D435 noise) and ``tries`` (scenes drawn). Lengths in metres, angles in degrees.

    Raises:
        FreespaceInputError: bad arguments, or no scene of the class in ``config.max_tries`` draws.

    Long on purpose: one seeded sequence of draws, whose order the same-seed-same-bytes guarantee rests on.
    """
    collision = check_frame_args(seed, collision, config, BarnConfig)
    if collision and config.max_cows < 1:
        raise FreespaceInputError("collision frames need BarnConfig.max_cows >= 1")
    scene_seq, noise_seq = np.random.SeedSequence(int(seed)).spawn(2)
    rng = np.random.default_rng(scene_seq)
    intrinsics = config.camera.intrinsics
    tries = 0
    while True:
        tries += 1
        if tries > config.max_tries:
            raise FreespaceInputError(
                f"no {CLASSES[int(collision)]} scene in {config.max_tries} draws for seed {seed}; widen the BarnConfig"
            )
        if config.families is None:
            drawn = _draw_layout(rng, collision, config)
        else:
            drawn = draw_family_layout(rng, collision, config)
        if drawn is None:
            continue
        layout, hard = drawn[0], drawn[1]
        scene = barn_scene(layout, intrinsics)
        if not collision and scene.info["protrusion_all_m"] >= config.threshold_m:
            continue
        ideal, ids = render_scene_ids(scene, intrinsics)
        seen = visible_protrusion(
            scene,
            ideal,
            ids,
            intrinsics,
            valid=measurable(ideal, config.camera),
            region=config.label_region,
            threshold_m=config.threshold_m,
            min_pixels=config.min_pixels,
        )
        if seen.label == int(collision):
            break

    noise = np.random.default_rng(noise_seq)
    families: dict[str, str] | None = drawn[2] if len(drawn) > 2 else None  # type: ignore[misc]
    if families is None:
        camera = dataclasses.replace(
            config.camera,
            subpixel=float(noise.uniform(*config.subpixel)),
            dropout_fraction=float(noise.uniform(*config.dropout_fraction)),
        )
        depth = render_depth(ideal, camera, noise)
    else:
        camera = family_camera(families["sensor"], noise, config)
        depth = render_depth(ideal, camera, noise)
        depth = apply_family_artefacts(depth, ideal, ids, scene, layout, families["sensor"], camera, noise)
    point: Sequence[float | None] = seen.point_m if seen.point_m is not None else (None, None, None)
    metadata: dict[str, Any] = {
        "seed": int(seed),
        "label": seen.label,
        "class": CLASSES[seen.label],
        "fence_kind": layout.fence.kind,
        "fence_distance_m": layout.distance_m,
        "yaw_deg": layout.yaw_deg,
        "pitch_deg": layout.pitch_deg,
        "sensor_height_m": layout.sensor_height_m,
        "fence_back_m": layout.fence.back_m,
        **_setback_record(layout.fence),
        "n_cows": len(layout.cows),
        "cow_protrusions_m": [c.protrusion_m for c in layout.cows],
        "protrusion_m": seen.protrusion_m,
        "protrusion_all_m": _none_if_inf(scene.info["protrusion_all_m"]),
        "head_x_m": point[0],
        "head_y_m": point[1],
        "head_z_m": point[2],
        "collision_pixels": seen.pixels,
        "hard_case": hard,
        "feed": bool(layout.feed),
        "n_feed_piles": len(layout.feed),
        "feed_protrusion_m": _none_if_inf(scene.info["feed_protrusion_m"]),
        "subpixel": camera.subpixel,
        "dropout_fraction": camera.dropout_fraction,
        "tries": tries,
    }
    if families is not None:
        metadata["families"] = dict(families)
        metadata["roll_deg"] = layout.roll_deg
    return BarnFrame(scene=scene, depth=depth, label=seen.label, metadata=metadata, camera=camera, layout=layout)


# --- Scene families (freespace.synth.barn_families) ----------------------------------------------------


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _draw_floor(rng: np.random.Generator, family: str, pose: _Pose) -> Floor:
    if family == "sloped":
        return Floor(slope_deg=_u(rng, (-5.0, 5.0)), cross_slope_deg=_u(rng, (-3.0, 3.0)))
    if family == "step":
        front = max(_u(rng, (0.3, 1.2)), 0.1)
        return Floor(step_height_m=_u(rng, (0.05, 0.25)), step_from_m=min(front, -float(pose.centre[2]) - 0.05))
    if family == "rough":
        lumps = []
        for _ in range(int(rng.integers(10, 41))):
            radii = (_u(rng, (0.03, 0.12)), _u(rng, (0.01, 0.05)), _u(rng, (0.03, 0.12)))
            z = max(_u(rng, (-1.5, -0.05)), float(pose.centre[2]) + 0.1 + radii[2])
            lumps.append(
                FeedPile(x_m=_u(rng, (-1.5, 1.5)), z_m=z, radii_m=radii, sink=_u(rng, (0.3, 0.7)), yaw_deg=0.0)
            )
        return Floor(dirt=tuple(lumps))
    if family == "wet":
        n = int(rng.integers(1, 5))
        return Floor(wet=tuple((_u(rng, (-1.0, 1.0)), _u(rng, (-1.2, -0.1)), _u(rng, (0.1, 0.5))) for _ in range(n)))
    return Floor()


def _draw_feed(rng: np.random.Generator, family: str, pose: _Pose) -> tuple[FeedPile, ...]:
    """Feed on the floor in front of the face, never under the sensor."""
    near = float(pose.centre[2]) + 0.15
    piles: list[FeedPile] = []
    if family == "heaps":  # the classic heaps
        piles.extend(_draw_heaps(rng, pose))
    elif family == "windrow":  # the ridge a feed pusher leaves against the fence
        for _ in range(int(rng.integers(1, 3))):
            radii = (_u(rng, (1.5, 3.5)), _u(rng, (0.08, 0.22)), _u(rng, (0.15, 0.35)))
            z = max(-radii[2] * _u(rng, (0.3, 0.9)), near + radii[2])
            piles.append(
                FeedPile(
                    x_m=_u(rng, (-0.5, 0.5)), z_m=z, radii_m=radii, sink=_u(rng, (0.3, 0.6)), yaw_deg=_u(rng, (-5, 5))
                )
            )
    elif family == "heavy":  # a tall ridge or heap of fresh feed, pushed up to the fence or left out in the alley
        height = _u(rng, (0.18, 0.42))
        reach = _u(rng, (0.35, 0.85))
        n = int(rng.integers(2, 7))
        length = _u(rng, (0.5, 3.0))
        x0 = _u(rng, (-0.6, 0.6))
        gap = _u(rng, (0.0, 0.25)) if rng.random() < 0.4 else 0.0  # off the fence by this much
        for i in range(n):
            sink = _u(rng, (0.1, 0.45))
            radii = (
                length / n * _u(rng, (0.6, 1.3)),
                height / (1.0 - sink) * _u(rng, (0.6, 1.0)),
                reach / 2.0 * _u(rng, (0.7, 1.2)),
            )
            z = max(-gap - radii[2] * _u(rng, (0.6, 1.05)), near + radii[2])
            x = x0 + (i - (n - 1) / 2.0) * length / n + _u(rng, (-0.1, 0.1))
            piles.append(FeedPile(x_m=x, z_m=z, radii_m=radii, sink=sink, yaw_deg=_u(rng, (-20.0, 20.0))))
    elif family == "spread":
        for _ in range(int(rng.integers(20, 61))):
            radii = (_u(rng, (0.04, 0.18)), _u(rng, (0.01, 0.05)), _u(rng, (0.04, 0.15)))
            z = max(_u(rng, (-1.0, -0.02)), near + radii[2])
            piles.append(
                FeedPile(
                    x_m=_u(rng, (-1.5, 1.5)),
                    z_m=z,
                    radii_m=radii,
                    sink=_u(rng, (0.2, 0.5)),
                    yaw_deg=_u(rng, (-90.0, 90.0)),
                )
            )
    return tuple(piles)


def _draw_clutter(rng: np.random.Generator, family: str, pose: _Pose) -> tuple[Clutter, ...]:
    near = float(pose.centre[2]) + 0.6  # at least 0.6 m in front of the sensor along z_F
    if family == "gripper":
        position = (_u(rng, (-0.12, 0.12)), _u(rng, (0.12, 0.17)), _u(rng, (0.30, 0.42)))
        size = (_u(rng, (0.08, 0.14)), _u(rng, (0.03, 0.06)), _u(rng, (0.08, 0.15)))
        return (Clutter("gripper", position, size),)
    if family == "trough":
        width = _u(rng, (0.3, 0.5))
        z = max(-_u(rng, (0.05, 0.4)) - width / 2, near + width / 2)
        return (Clutter("trough", (_u(rng, (-0.8, 0.8)), 0.0, z), (_u(rng, (0.8, 2.0)), _u(rng, (0.2, 0.45)), width)),)
    if family == "post":
        z = max(-_u(rng, (0.2, 0.8)), near)
        return (Clutter("post", (_u(rng, (-0.6, 0.6)), 0.0, z), (_u(rng, (0.04, 0.08)), 2.0, 1.0)),)
    if family == "column":  # its back at the fence line or up to 0.3 m in front of it
        width, depth = _u(rng, (0.12, 0.35)), _u(rng, (0.12, 0.35))
        z = max(-_u(rng, (0.0, 0.3)) - depth / 2, near + depth / 2)
        return (Clutter("column", (_u(rng, (-0.6, 0.6)), 0.0, z), (width, depth, 3.0)),)
    if family == "legs":
        z = max(-_u(rng, (0.3, 0.9)), near)
        size = (_u(rng, (0.055, 0.08)), _u(rng, (0.80, 0.95)), _u(rng, (0.15, 0.30)))
        return (Clutter("legs", (_u(rng, (-0.6, 0.6)), 0.0, z), size),)
    return ()


def _cow_shape(rng: np.random.Generator, family: str) -> dict[str, Any]:
    shape = _draw_cow_shape(rng)
    scale, _, pitch, yaw = COW_RANGES[family]
    if scale is not None:
        shape["scale"] = _u(rng, scale)
    if pitch is not None:
        shape["head_pitch_deg"] = _u(rng, pitch)
    if yaw is not None:
        shape["head_yaw_deg"] = _u(rng, (-yaw, yaw))
    return shape


def draw_family_layout(
    rng: np.random.Generator, collision: bool, config: BarnConfig
) -> tuple[BarnLayout, bool, dict[str, str]] | None:
    """One random layout of ``config.families``: the layout, whether it is a hard case, and the family drawn
    on each axis. None when the draw cannot be placed (the caller draws again).

    Long on purpose: one seeded sequence of draws, whose order the same-seed-same-bytes guarantee rests on.
    """
    families = config.families
    assert families is not None
    chosen = {axis: f[int(rng.integers(len(f)))] if len(f) > 1 else f[0] for axis, f in families.items()}
    height_r, pitch_r, roll_r = CAMERA_RANGES[chosen["camera"]]
    distance, yaw = _u(rng, config.distance_m), _u(rng, config.yaw_deg)
    pitch, roll, height = _u(rng, pitch_r), _u(rng, roll_r), _u(rng, height_r)
    wall = _u(rng, config.wall_behind_m)
    fence = set_back_fence(rng, _draw_fence(rng, chosen["fence"]), config.fence_setback_m)
    pose = _Pose(distance, yaw, pitch, height, roll)
    if pose.floor_y <= 0.05:  # the floor would be above the sensor
        return None
    floor = _draw_floor(rng, chosen["floor"], pose)
    max_cows = COW_RANGES[chosen["cows"]][1] or config.max_cows
    hard = bool(rng.random() < config.hard_fraction) and max_cows >= 1
    cows = _draw_cows(rng, pose, fence, collision, hard, max_cows, config, lambda: _cow_shape(rng, chosen["cows"]))
    if cows is None:
        return None
    feed = _draw_feed(rng, chosen["feed"], pose)
    clutter = _draw_clutter(rng, chosen["clutter"], pose)
    layout = BarnLayout(
        **pose.fields, wall_behind_m=wall, fence=fence, cows=tuple(cows), feed=feed, floor=floor, clutter=clutter
    )
    return layout, hard, chosen


def family_camera(family: str, rng: np.random.Generator, config: BarnConfig) -> D435Config:
    """The D435 model of one frame of a sensor family (its noise parameters drawn from ``rng``)."""
    base = config.camera
    if family == "noisy":
        return dataclasses.replace(base, subpixel=_u(rng, (0.12, 0.25)), dropout_fraction=_u(rng, (0.003, 0.012)))
    if family == "real":  # fitted to real D435 frames, with its correlated noise and dropouts varied a little
        return dataclasses.replace(
            base,
            **{
                **TUNED_TO_REAL,
                "correlated_subpixel": _u(rng, (0.02, 0.045)),
                "dropout_fraction": _u(rng, (0.01, 0.03)),
            },
        )
    if family == "holes":
        return dataclasses.replace(
            base,
            subpixel=_u(rng, config.subpixel),
            dropout_fraction=_u(rng, (0.01, 0.04)),
            edge_radius_px=int(rng.integers(2, 4)),
            edge_dropout_prob=_u(rng, (0.7, 0.95)),
        )
    return dataclasses.replace(
        base, subpixel=_u(rng, config.subpixel), dropout_fraction=_u(rng, config.dropout_fraction)
    )


def wet_mask(scene: Scene, layout: BarnLayout, ideal_m: np.ndarray, ids: np.ndarray, camera: D435Config) -> np.ndarray:
    """(H, W) bool: pixels that see the floor inside one of ``layout.floor.wet``'s patches."""
    out = np.zeros(ids.shape, dtype=bool)
    if not layout.floor.wet:
        return out
    floor_ids = [i for i, name in enumerate(scene.names) if name in ("floor", "floor_step")]
    v, u = np.nonzero(np.isin(ids, floor_ids))
    k = camera.intrinsics
    z = ideal_m[v, u]
    p_s = np.stack([z * (u - k.cx) / k.fx, z * (v - k.cy) / k.fy, z], axis=1)
    pose = _pose(layout)
    p_f = pose.centre + p_s @ pose.rot.T
    hit = np.zeros(len(z), dtype=bool)
    for x, zc, r in layout.floor.wet:
        hit |= (p_f[:, 0] - x) ** 2 + (p_f[:, 2] - zc) ** 2 < r * r
    out[v[hit], u[hit]] = True
    return out


def apply_family_artefacts(
    depth: np.ndarray,
    ideal_m: np.ndarray,
    ids: np.ndarray,
    scene: Scene,
    layout: BarnLayout,
    family: str,
    camera: D435Config,
    rng: np.random.Generator,
) -> np.ndarray:
    """What the sensor and floor families add to a rendered z16 frame (a new (H, W) uint16 array).

    Wet floor patches read no depth; ``speckle`` drops blotches; ``flying`` mixes depths across edges. The
    other sensor families act through :func:`sensor_camera` alone.
    """
    out = depth.copy()
    out[wet_mask(scene, layout, ideal_m, ids, camera)] = 0
    if family == "speckle":
        speckle(out, rng)
    elif family == "flying":
        flying_pixels(out, ideal_m, camera.depth_scale, rng)
    return out
