"""Scene families of the barn simulator: named kinds of barn that a data set can draw from or leave out whole.

A collision network trained on one simulator learns that simulator; what shows whether it learned barns is how
it does on kinds of scene it never saw. :data:`FAMILY_AXES` names seven axes of a barn scene and the kinds
(*families*) of each: a frame draws one family per axis, and a data set can be restricted to some families of
an axis (``freespace barn generate --families fence=cable``) or leave some out (``--hold-out fence=cable``),
so that a model trained without, say, cable fences is measured on cable fences alone.

=========  ================================================================================================
axis       families
=========  ================================================================================================
fence      ``post_and_rail``, ``neck_rail``, ``headlock``, ``diagonal`` (leaning bars), ``cable`` (3-6 wires)
camera     ``low`` (0.3-0.6 m above the floor), ``mid`` (0.6-0.95 m), ``high`` (0.95-1.4 m, looking down
           more); every one rolled up to a few degrees
floor      ``flat``, ``sloped`` (up to 5 degrees each way), ``step`` (a raised feed table before the fence),
           ``rough`` (lumps of dirt), ``wet`` (shiny patches without depth)
feed       ``none``, ``heaps`` (the classic heaps), ``windrow`` (a long ridge pushed against the fence),
           ``spread`` (many thin patches)
cows       ``standard``, ``small`` (calves and heifers), ``large``, ``crowd`` (up to 5 cows, heads lowered
           and turned further)
clutter    ``none``, ``trough``, ``post`` (a standing pipe), ``legs`` (a person in the alley), ``gripper``
           (the robot's own tool at the bottom of the view); clutter never makes a collision
sensor     ``standard`` (the classic D435 model), ``noisy`` (2-3 x the depth noise), ``holes`` (wide edge
           holes and dropouts), ``speckle`` (blotches without depth, as the IR pattern fails on dark or shiny
           hide), ``flying`` (flying pixels mixing the near and far depth across edges)
=========  ================================================================================================

A :class:`~freespace.synth.barn.BarnConfig` without families (``families=None``, the default) draws the
classic scenes, the same bytes as before families existed; with families every frame records the family it
drew on each axis in its metadata (``families``), which ``freespace collision eval`` breaks accuracy down by.
The label rule does not change: only cow parts make a collision, seen on the ideal render.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.synth.barn import (
    FENCE_KINDS,
    BarnConfig,
    BarnLayout,
    Clutter,
    Cow,
    FeedPile,
    Floor,
    _draw_cow_shape,
    _draw_fence,
    _place_cow,
    _Pose,
)
from freespace.synth.depth_camera import D435Config, depth_edges
from freespace.synth.raycast import Scene

#: The axes of a barn scene and the families of each, in draw order.
FAMILY_AXES: dict[str, tuple[str, ...]] = {
    "fence": FENCE_KINDS,
    "camera": ("low", "mid", "high"),
    "floor": ("flat", "sloped", "step", "rough", "wet"),
    "feed": ("none", "heaps", "windrow", "spread"),
    "cows": ("standard", "small", "large", "crowd"),
    "clutter": ("none", "trough", "post", "legs", "gripper"),
    "sensor": ("standard", "noisy", "holes", "speckle", "flying"),
}

Families = dict[str, tuple[str, ...]]

#: camera family -> (sensor height above the floor [m], pitch [deg], roll [deg]) ranges.
CAMERA_RANGES: dict[str, tuple[tuple[float, float], ...]] = {
    "low": ((0.30, 0.60), (-10.0, 12.0), (-6.0, 6.0)),
    "mid": ((0.60, 0.95), (-5.0, 30.0), (-6.0, 6.0)),
    "high": ((0.95, 1.40), (10.0, 35.0), (-6.0, 6.0)),
}

#: cows family -> (scale range, largest number of cows, head pitch range [deg], head yaw range [deg]);
#: None keeps the classic draw.
COW_RANGES: dict[str, tuple[tuple[float, float] | None, int | None, tuple[float, float] | None, float | None]] = {
    "standard": (None, None, None, None),
    "small": ((0.65, 0.85), None, None, None),
    "large": ((1.12, 1.30), None, None, None),
    "crowd": (None, 5, (35.0, 70.0), 40.0),
}


def all_families() -> Families:
    """Every family of every axis."""
    return dict(FAMILY_AXES)


def check_families(families: object) -> Families:
    """A validated ``{axis: families}`` with every axis present (a missing axis gets all its families).

    Raises:
        FreespaceInputError: an unknown axis or family, or an axis with none.
    """
    if not isinstance(families, Mapping):
        raise FreespaceInputError(f"families must map an axis to its families, got {type(families).__name__}")
    out: Families = {}
    for axis, known in FAMILY_AXES.items():
        chosen = families.get(axis, known)
        if isinstance(chosen, str) or not isinstance(chosen, Sequence):
            raise FreespaceInputError(f"families[{axis!r}] must be a list of families, got {chosen!r}")
        chosen = tuple(dict.fromkeys(chosen))
        unknown = [c for c in chosen if c not in known]
        if unknown or not chosen:
            raise FreespaceInputError(
                f"families[{axis!r}] must be some of {', '.join(known)}; got {', '.join(map(str, chosen)) or 'none'}"
            )
        out[axis] = tuple(c for c in known if c in chosen)  # canonical order: the same set, the same draws
    extra = sorted(set(families) - set(FAMILY_AXES))
    if extra:
        raise FreespaceInputError(f"unknown family axis {extra[0]!r}; the axes are {', '.join(FAMILY_AXES)}")
    return out


def _parse_item(item: str, what: str) -> tuple[str, tuple[str, ...]]:
    axis, sep, values = item.partition("=")
    axis = axis.strip()
    if not sep or axis not in FAMILY_AXES:
        raise FreespaceInputError(
            f"{what} {item!r}: expected AXIS=FAMILY[,FAMILY...] with AXIS one of {', '.join(FAMILY_AXES)}"
        )
    names = tuple(v.strip() for v in values.split(",") if v.strip())
    if names == ("all",):
        names = FAMILY_AXES[axis]
    unknown = [n for n in names if n not in FAMILY_AXES[axis]]
    if unknown or not names:
        raise FreespaceInputError(
            f"{what} {item!r}: the {axis} families are {', '.join(FAMILY_AXES[axis])} (or all), "
            f"got {', '.join(unknown) or 'none'}"
        )
    return axis, names


def parse_families(specs: Sequence[str] | None, hold_out: Sequence[str] = ()) -> Families | None:
    """The families that ``--families`` and ``--hold-out`` ask for; None for the classic scenes.

    Args:
        specs: ``"all"`` (every family), ``"classic"`` (alone: the classic draw, no families), or
            ``"AXIS=F1,F2"`` items that restrict one axis each (``AXIS=all`` keeps it whole); axes not named keep
            every family. None or empty with no ``hold_out``: the classic draw.
        hold_out: ``"AXIS=F1,F2"`` items: families left out of what ``specs`` chose.

    Raises:
        FreespaceInputError: an unknown axis or family, or an axis left with no family.
    """
    specs = list(specs or ())
    if specs == ["classic"] and not hold_out:
        return None
    if "classic" in specs:
        raise FreespaceInputError("--families classic stands alone (the classic scenes have no families)")
    if not specs and not hold_out:
        return None
    out = all_families()
    for item in specs:
        if item == "all":
            continue
        axis, names = _parse_item(item, "--families")
        out[axis] = names
    for item in hold_out:
        axis, names = _parse_item(item, "--hold-out")
        out[axis] = tuple(f for f in out[axis] if f not in names)
        if not out[axis]:
            raise FreespaceInputError(f"--hold-out {item!r} leaves no {axis} family to draw")
    return check_families(out)


def describe(families: Families | None) -> str:
    """A short text of a selection: ``"classic"``, ``"all"`` or the restricted axes (``fence=cable; ...``)."""
    if families is None:
        return "classic"
    parts = [f"{a}={','.join(v)}" for a, v in families.items() if tuple(v) != FAMILY_AXES[a]]
    return "; ".join(parts) or "all"


# --- Drawing a layout --------------------------------------------------------------------------------------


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
        centre = _u(rng, (-0.6, 0.6))
        for _ in range(int(rng.integers(1, 7))):
            radii = (_u(rng, (0.15, 0.50)), _u(rng, (0.05, 0.25)), _u(rng, (0.12, 0.30)))
            z = max(_u(rng, (-0.45, -0.05)), near + radii[2])
            piles.append(
                FeedPile(
                    x_m=centre + _u(rng, (-1.2, 1.2)),
                    z_m=z,
                    radii_m=radii,
                    sink=_u(rng, (0.2, 0.6)),
                    yaw_deg=_u(rng, (-30.0, 30.0)),
                )
            )
    elif family == "windrow":  # the ridge a feed pusher leaves against the fence
        for _ in range(int(rng.integers(1, 3))):
            radii = (_u(rng, (1.5, 3.5)), _u(rng, (0.08, 0.22)), _u(rng, (0.15, 0.35)))
            z = max(-radii[2] * _u(rng, (0.3, 0.9)), near + radii[2])
            piles.append(
                FeedPile(
                    x_m=_u(rng, (-0.5, 0.5)), z_m=z, radii_m=radii, sink=_u(rng, (0.3, 0.6)), yaw_deg=_u(rng, (-5, 5))
                )
            )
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
    fence = _draw_fence(rng, chosen["fence"])
    pose = _Pose(distance, yaw, pitch, height, roll)
    if pose.floor_y <= 0.05:  # the floor would be above the sensor
        return None
    floor = _draw_floor(rng, chosen["floor"], pose)
    max_cows = COW_RANGES[chosen["cows"]][1] or config.max_cows
    hard = bool(rng.random() < config.hard_fraction) and max_cows >= 1
    if collision:
        n_cows = int(rng.integers(1, max(max_cows, 1) + 1))
        states = ["through", *rng.choice(["inside", "slight", "through"], size=n_cows - 1, p=[0.5, 0.2, 0.3])]
    else:
        n_cows = int(rng.integers(0, max_cows + 1))
        if hard:
            n_cows = max(n_cows, 1)
        states = (["slight"] if hard else []) + ["inside"] * (n_cows - int(hard))
    ranges = {"through": config.through_m, "slight": config.slight_m, "inside": config.inside_m}
    cows: list[Cow] = []
    for i, state in enumerate(states):
        key = i == 0 and (collision or hard)
        target = config.hard_through_m if (key and collision and hard) else ranges[str(state)]
        shape = _cow_shape(rng, chosen["cows"])
        cow = _place_cow(rng, pose, fence, cows, target, key, config, shape=shape)
        if cow is None and key:
            return None
        if cow is not None:
            cows.append(cow)
    feed = _draw_feed(rng, chosen["feed"], pose)
    clutter = _draw_clutter(rng, chosen["clutter"], pose)
    layout = BarnLayout(
        distance_m=distance,
        yaw_deg=yaw,
        pitch_deg=pitch,
        sensor_height_m=height,
        wall_behind_m=wall,
        fence=fence,
        cows=tuple(cows),
        feed=feed,
        roll_deg=roll,
        floor=floor,
        clutter=clutter,
    )
    return layout, hard, chosen


# --- The sensor families -----------------------------------------------------------------------------------


def sensor_camera(family: str, rng: np.random.Generator, config: BarnConfig) -> D435Config:
    """The D435 model of one frame of a sensor family (its noise parameters drawn from ``rng``)."""
    base = config.camera
    if family == "noisy":
        return dataclasses.replace(base, subpixel=_u(rng, (0.12, 0.25)), dropout_fraction=_u(rng, (0.003, 0.012)))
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


def _speckle(depth: np.ndarray, rng: np.random.Generator) -> None:
    """Blotches without depth, 3-12 % of the image: a coarse random field, upsampled and thresholded."""
    h, w = depth.shape
    share = _u(rng, (0.03, 0.12))
    cell = int(rng.integers(6, 17))
    coarse = rng.random((h // cell + 2, w // cell + 2))
    rows = np.arange(h) / cell  # bilinear upsampling: soft blotches, not squares
    cols = np.arange(w) / cell
    r0, c0 = rows.astype(int), cols.astype(int)
    fr, fc = (rows - r0)[:, None], (cols - c0)[None, :]
    field = (
        coarse[r0][:, c0] * (1 - fr) * (1 - fc)
        + coarse[r0 + 1][:, c0] * fr * (1 - fc)
        + coarse[r0][:, c0 + 1] * (1 - fr) * fc
        + coarse[r0 + 1][:, c0 + 1] * fr * fc
    )
    jitter = rng.random((h, w))
    field = 0.7 * field + 0.3 * jitter
    depth[field < np.quantile(field, share)] = 0


def _flying(depth: np.ndarray, ideal_m: np.ndarray, scale: float, rng: np.random.Generator) -> None:
    """Flying pixels: beside a depth jump, pixels report a depth between the near and the far side."""
    z = np.where(np.isfinite(ideal_m) & (ideal_m > 0), ideal_m, np.inf)
    edges = depth_edges(z, 0.05, 1)
    pad = np.pad(np.where(np.isfinite(z), z, np.nan), 1, mode="edge")
    h, w = z.shape
    stack = np.stack([pad[dy : dy + h, dx : dx + w] for dy in range(3) for dx in range(3)])
    near, far = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)  # all-NaN windows give NaN: dropped below
    prob, t = _u(rng, (0.3, 0.7)), rng.random((h, w))
    pick = edges & (rng.random((h, w)) < prob) & np.isfinite(near) & np.isfinite(far)
    mixed = near + t * (far - near)
    depth[pick] = np.clip(np.rint(mixed[pick] / scale), 0, 65535).astype(np.uint16)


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
    pose = _Pose(layout.distance_m, layout.yaw_deg, layout.pitch_deg, layout.sensor_height_m, layout.roll_deg)
    p_f = pose.centre + p_s @ pose.rot.T
    hit = np.zeros(len(z), dtype=bool)
    for x, zc, r in layout.floor.wet:
        hit |= (p_f[:, 0] - x) ** 2 + (p_f[:, 2] - zc) ** 2 < r * r
    out[v[hit], u[hit]] = True
    return out


def apply_artefacts(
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
        _speckle(out, rng)
    elif family == "flying":
        _flying(out, ideal_m, camera.depth_scale, rng)
    return out


def family_of(metadata: Mapping[str, Any], axis: str) -> str | None:
    """The family a frame drew on ``axis`` (None for classic frames)."""
    families = metadata.get("families")
    return str(families[axis]) if isinstance(families, Mapping) and axis in families else None


__all__ = [
    "CAMERA_RANGES",
    "FAMILY_AXES",
    "all_families",
    "apply_artefacts",
    "check_families",
    "describe",
    "draw_family_layout",
    "family_of",
    "parse_families",
    "sensor_camera",
    "wet_mask",
]
