"""Scene families of the barn simulator: named kinds of barn that a data set can draw from or leave out whole.

A collision network trained on one simulator learns that simulator; what shows whether it learned barns is how
it does on kinds of scene it never saw. :data:`FAMILY_AXES` names seven axes of a barn scene and the kinds
(*families*) of each: a frame draws one family per axis, and a data set can be restricted to some families of
an axis (``freespace barn generate --families fence=cable``) or leave some out (``--hold-out fence=cable``),
so that a model trained without, say, cable fences is measured on cable fences alone.

=========  ================================================================================================
axis       families
=========  ================================================================================================
fence      ``post_and_rail``, ``neck_rail``, ``headlock``, ``diagonal`` (leaning bars), ``cable`` (3-6 wires),
           ``mesh`` (a welded wire panel under a neck opening), ``gate`` (tubular gates hung between round posts)
camera     ``low`` (0.3-0.6 m above the floor), ``mid`` (0.6-0.95 m), ``high`` (0.95-1.4 m, looking down
           more), every one rolled up to 6 degrees; ``steep`` (1.0-1.5 m, 30-45 degrees down: an arm reaching
           over the feed) and ``up`` (0.25-0.6 m, 5-20 degrees up), both rolled up to 12 degrees
floor      ``flat``, ``sloped`` (up to 5 degrees each way), ``step`` (a raised feed table before the fence),
           ``rough`` (lumps of dirt), ``wet`` (shiny patches without depth)
feed       ``none``, ``heaps`` (the classic heaps), ``windrow`` (a long ridge pushed against the fence),
           ``spread`` (many thin patches), ``heavy`` (a tall ridge or heap of fresh feed, 0.18-0.42 m high,
           reaching 0.35-0.85 m out, against the fence or off it)
cows       ``standard``, ``small`` (calves and heifers), ``large``, ``crowd`` (up to 5 cows, heads lowered
           and turned further)
clutter    ``none``, ``trough``, ``post`` (a standing pipe), ``legs`` (a person in the alley), ``gripper``
           (the robot's own tool at the bottom of the view), ``column`` (a building column at or in front of the
           fence line); clutter never makes a collision
sensor     ``standard`` (the classic D435 model), ``noisy`` (2-3 x the depth noise), ``holes`` (wide edge
           holes and dropouts), ``speckle`` (blotches without depth, as the IR pattern fails on dark or shiny
           hide), ``flying`` (flying pixels mixing the near and far depth across edges), ``real`` (the
           D435 model fitted to real D435 frames, :meth:`~freespace.synth.depth_camera.D435Config.tuned_to_real`)
=========  ================================================================================================

A :class:`~freespace.synth.barn.BarnConfig` without families (``families=None``, the default) draws the
classic scenes, the same bytes as before families existed; with families every frame records the family it
drew on each axis in its metadata (``families``), which ``freespace collision eval`` breaks accuracy down by.
The label rule does not change: only cow parts make a collision, seen on the ideal render.

This module holds the families' names, ranges and selection, and the sensor artefacts as array operations;
the scenes of a family are drawn in :mod:`freespace.synth.barn` (``draw_family_layout``, ``family_camera``,
``apply_family_artefacts``), next to the classic draws whose helpers they share.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.synth.depth_camera import depth_edges

#: The axes of a barn scene and the families of each, in draw order.
FAMILY_AXES: dict[str, tuple[str, ...]] = {
    "fence": ("post_and_rail", "neck_rail", "headlock", "diagonal", "cable", "mesh", "gate"),
    "camera": ("low", "mid", "high", "steep", "up"),
    "floor": ("flat", "sloped", "step", "rough", "wet"),
    "feed": ("none", "heaps", "windrow", "spread", "heavy"),
    "cows": ("standard", "small", "large", "crowd"),
    "clutter": ("none", "trough", "post", "legs", "gripper", "column"),
    "sensor": ("standard", "noisy", "holes", "speckle", "flying", "real"),
}

Families = dict[str, tuple[str, ...]]

#: camera family -> (sensor height above the floor [m], pitch [deg], roll [deg]) ranges.
CAMERA_RANGES: dict[str, tuple[tuple[float, float], ...]] = {
    "low": ((0.30, 0.60), (-10.0, 12.0), (-6.0, 6.0)),
    "mid": ((0.60, 0.95), (-5.0, 30.0), (-6.0, 6.0)),
    "high": ((0.95, 1.40), (10.0, 35.0), (-6.0, 6.0)),
    "steep": ((1.00, 1.50), (30.0, 45.0), (-12.0, 12.0)),
    "up": ((0.25, 0.60), (-20.0, -5.0), (-12.0, 12.0)),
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


# --- The sensor families -----------------------------------------------------------------------------------


def speckle(depth: np.ndarray, rng: np.random.Generator) -> None:
    """Blotches without depth, 3-12 % of the image: a coarse random field, upsampled and thresholded."""
    h, w = depth.shape
    share = float(rng.uniform(0.03, 0.12))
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


def flying_pixels(depth: np.ndarray, ideal_m: np.ndarray, scale: float, rng: np.random.Generator) -> None:
    """Flying pixels: beside a depth jump, pixels report a depth between the near and the far side."""
    z = np.where(np.isfinite(ideal_m) & (ideal_m > 0), ideal_m, np.inf)
    edges = depth_edges(z, 0.05, 1)
    pad = np.pad(np.where(np.isfinite(z), z, np.nan), 1, mode="edge")
    h, w = z.shape
    stack = np.stack([pad[dy : dy + h, dx : dx + w] for dy in range(3) for dx in range(3)])
    near, far = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)  # all-NaN windows give NaN: dropped below
    prob, t = float(rng.uniform(0.3, 0.7)), rng.random((h, w))
    pick = edges & (rng.random((h, w)) < prob) & np.isfinite(near) & np.isfinite(far)
    mixed = near + t * (far - near)
    depth[pick] = np.clip(np.rint(mixed[pick] / scale), 0, 65535).astype(np.uint16)


__all__ = [
    "CAMERA_RANGES",
    "COW_RANGES",
    "FAMILY_AXES",
    "all_families",
    "check_families",
    "describe",
    "flying_pixels",
    "parse_families",
    "speckle",
]
