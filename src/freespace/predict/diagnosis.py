"""The car's hood in a class map, and why a free-space measurement found nothing.

A dash camera sees its own car's hood at the bottom of the frame. A segmenter calls it background, so nothing is
"reachable from the bottom" (the free-space boundary) and the corridor ahead starts blocked (the free distance):
the measurement is empty although the road is plain to see. Two remedies, both in
:func:`~freespace.predict.measure.measure_free_space`: skip the hood's rows (``hood_rows`` of the calibration,
:class:`~freespace.geometry.camera.RoadCamera`), or find them in each frame (``"auto"``, :func:`detect_hood_rows`).
Whatever the cause, :func:`explain_empty` says in one sentence why a measurement came out empty.

Hood detection, from the class map alone (``detect_hood_rows``), over the middle half of the columns
(W / 4 .. 3 W / 4), where the road ahead is::

    per column      the rows under its lowest run of k = max(2, H // 100) drivable pixels, scanning up from the
                    bottom row over the bottom max_fraction (30 %) of the image
    hood rows       the most of those over the columns that have such a run (a hood bulges up in the middle,
                    where the corridor ahead is), plus k (the segmentation blurs the hood's edge over a few rows);
                    0 when the road starts at the bottom row, when fewer than half of the middle columns have a
                    run (a vehicle or a wall right ahead is not a hood), or when fewer than 3 in 4 of those have
                    the band (an obstacle right ahead, with road beside it, is not a hood either)

It finds a hood the segmenter calls background, dark or light. A glossy hood that mirrors the road, labelled
drivable, reads as road: the free space then ends at the hood's edge, short rather than long. A low obstacle
filling the middle of the bottom rows with road visible right above it would read as a hood: where the hood is
fixed, give ``hood_rows`` as a number instead.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import MAX_HOOD_FRACTION, RoadCamera
from freespace.geometry.freespace import DEFAULT_CORRIDOR_M
from freespace.geometry.ground import horizon_row, pixel_to_ground

#: Share of the middle columns in which the road ahead must be found above the bottom band.
HOOD_COLUMNS_FOUND = 0.5
#: Share of those in which the band must be (a hood spans the image; a glossy one mirrors the road in some).
HOOD_COLUMNS_COVERED = 0.75
#: The hood is looked for in the bottom this share of the rows.
HOOD_MAX_FRACTION = 0.3
#: The codes :func:`explain_empty` gives, in the order it tries them.
REASON_CODES: tuple[str, ...] = (
    "horizon_below_image",
    "no_drivable",
    "hood_covers_road",
    "hood",
    "blocked_at_bottom",
    "no_ego_lane",
    "blocked_ahead",
)


def _class_map(class_map: object) -> np.ndarray:
    if not isinstance(class_map, np.ndarray) or class_map.ndim != 2 or not np.issubdtype(class_map.dtype, np.integer):
        got = f"{class_map.shape} {class_map.dtype}" if isinstance(class_map, np.ndarray) else type(class_map).__name__
        raise FreespaceInputError(f"class_map must be an (H, W) integer array, got {got}")
    if class_map.size == 0:
        raise FreespaceInputError(f"class_map must not be empty, got {class_map.shape}")
    return class_map


def detect_hood_rows(
    class_map: np.ndarray, drivable_ids: Iterable[int], *, max_fraction: float = HOOD_MAX_FRACTION
) -> int:
    """How many bottom rows of a class map the car's hood covers (module docstring).

    Args:
        class_map: (H, W) integer class ids.
        drivable_ids: the drivable classes ({1, 2} for ``default`` ids, {1} for a binary map).
        max_fraction: the hood is looked for in the bottom ``max_fraction`` of the rows (0 < f <= 0.5).

    Returns:
        Rows, 0..``max_fraction * H``; 0 when the road starts at the bottom row or no road is found above a band.

    Raises:
        FreespaceInputError: a class map that is not an (H, W) integer array, or ``max_fraction`` out of range.
    """
    cmap = _class_map(class_map)
    if isinstance(max_fraction, bool) or not isinstance(max_fraction, int | float) or not 0 < max_fraction <= 0.5:
        raise FreespaceInputError(f"max_fraction must be a number in (0, 0.5], got {max_fraction!r}")
    height, width = cmap.shape
    run = max(2, height // 100)
    deepest = min(int(max_fraction * height), height - run)
    if deepest < 0:
        return 0
    middle = cmap[:, width // 4 : width - width // 4] if width >= 4 else cmap
    drivable = np.isin(middle, sorted({int(i) for i in drivable_ids}))  # (H, C)
    # road[i, c]: rows i .. i + run - 1 of column c all drivable
    road = sliding_window_view(drivable, run, axis=0).all(axis=2)  # (H - run + 1, C)
    # the run ending `below` rows above the bottom row starts at row H - 1 - below - (run - 1)
    starts = road[height - run - np.arange(deepest + 1)]  # (deepest + 1, C), from the bottom up
    found = starts.any(axis=0)
    if found.mean() < HOOD_COLUMNS_FOUND:
        return 0
    below = np.argmax(starts, axis=0)[found]  # per column: rows under its lowest run of road
    if (below > 0).mean() < HOOD_COLUMNS_COVERED:  # a hood spans the width; an obstacle right ahead need not
        return 0
    deepest_hood = int(below.max())
    # the hood's edge is blurred over a few rows in a segmentation: skip a run more
    return 0 if deepest_hood == 0 else min(deepest_hood + run, int(MAX_HOOD_FRACTION * height))


@dataclass(frozen=True)
class Reason:
    """Why a measurement found nothing.

    Attributes:
        code: one of :data:`REASON_CODES`.
        message: one sentence for the user: what is wrong and what to change.
    """

    code: str
    message: str

    def to_dict(self) -> dict[str, str]:
        return {"code": self.code, "message": self.message}


def explain_empty(
    class_map: np.ndarray,
    camera: RoadCamera,
    *,
    ego_available: bool,
    free_ahead_m: float | None,
    boundary_rows: np.ndarray,
    skipped_rows: int = 0,
    ignore_mask: np.ndarray | None = None,
    corridor_m: float = DEFAULT_CORRIDOR_M,
) -> Reason | None:
    """Why a measurement has no free distance ahead, or no boundary in any column; None when it has both.
    Long because its docstring lists every reason in the order they are tried; the body is 61 lines.

    The first of these that holds (codes of :data:`REASON_CODES`): the horizon lies at or below the bottom row
    (no pixel sees the road: the pitch is wrong); no drivable pixel at all; every drivable pixel in the skipped
    rows; a band at the bottom without road (:func:`detect_hood_rows`) deeper than the rows skipped: the hood;
    nothing drivable in the bottom row; no ego-lane pixel (free ahead counts the ego lane); else the corridor
    starts on a pixel that is not free.

    Args:
        class_map: (H, W) the measured class map (``default`` ids with ``ego_available``, else binary).
        camera: the road camera.
        ego_available: whether the map has an ego lane.
        free_ahead_m: the free distance ahead found, metres, or None.
        boundary_rows: (W,) the boundary's rows (H: none).
        skipped_rows: bottom rows skipped (the hood).
        ignore_mask: (H, W) bool pixels skipped, or None.
        corridor_m: the corridor's width, metres.

    Returns:
        A :class:`Reason`, or None when nothing is missing.
    """
    cmap = _class_map(class_map)
    height, width = cmap.shape
    rows = np.asarray(boundary_rows)
    nothing_reachable = bool((rows >= height).all())
    if free_ahead_m is not None and not nothing_reachable:
        return None
    drivable_ids = (1, 2) if ego_available else (1,)
    ignored = np.zeros(cmap.shape, dtype=bool)
    if skipped_rows:
        ignored[height - skipped_rows :] = True
    if ignore_mask is not None:
        ignored |= np.asarray(ignore_mask, dtype=bool)
    drivable = np.isin(cmap, drivable_ids)
    horizon = horizon_row(camera, np.array([0.0, width - 1.0]))  # a straight line: its two ends
    pitch = math.degrees(camera.pitch_rad)
    if (horizon >= height - 1).all():
        return Reason(
            "horizon_below_image",
            f"the horizon lies at or below the image's bottom row (row {horizon.min():.0f} of {height}): no pixel "
            f"sees the road; check the calibration's pitch_deg ({pitch:.2f}; > 0 looks down)",
        )
    if not drivable.any():
        return Reason("no_drivable", "the segmentation found no drivable pixel in the image")
    if not (drivable & ~ignored).any():
        return Reason(
            "hood_covers_road",
            f"every drivable pixel lies in the {skipped_rows} bottom rows skipped as the hood: hood_rows is too large",
        )
    hood = detect_hood_rows(cmap, drivable_ids)
    if hood > skipped_rows and (nothing_reachable or free_ahead_m is None):
        return Reason(
            "hood",
            f"the bottom {hood} rows hold no road ahead (the car's hood?), "
            + ("and" if skipped_rows == 0 else f"{skipped_rows} of them skipped;")
            + f' nothing past them can be measured: set hood_rows to {hood} or "auto" (the calibration\'s '
            "hood_rows, or --hood-rows)",
        )
    if nothing_reachable:
        return Reason(
            "blocked_at_bottom",
            "no column is drivable at the bottom of the image (past the skipped rows): an obstacle, or the car's "
            "own hood, right ahead",
        )
    if ego_available and not ((cmap == 1) & ~ignored).any():
        return Reason(
            "no_ego_lane",
            "the segmentation found no ego lane (free ahead follows the ego lane; the boundary counts every lane)",
        )
    # free ahead is None with the road reachable: the corridor starts on a pixel that is not free
    return _blocked_ahead(cmap, camera, ego_available, skipped_rows, corridor_m)


#: How :func:`explain_empty` names a class of the measured map that is not free ahead.
_NOT_FREE_NAMES = {0: "background", 2: "another lane", 3: "an obstacle"}


def _blocked_ahead(
    cmap: np.ndarray, camera: RoadCamera, ego_available: bool, skipped_rows: int, corridor_m: float
) -> Reason:
    """The "blocked_ahead" reason, naming what the corridor's first visible row is where it is not free."""
    height, width = cmap.shape
    row = height - 1 - skipped_rows
    x, y = pixel_to_ground(camera, np.arange(width, dtype=np.float64), np.full(width, float(row)))
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(y) & (np.abs(x) <= corridor_m / 2)
    classes = cmap[row, inside]
    blocking = classes[classes != 1]
    if not inside.any() or blocking.size == 0:
        return Reason(
            "blocked_ahead",
            "the corridor ahead starts on a pixel that is not free (an obstacle, the lane's edge or the car's hood "
            "right ahead)",
        )
    worst = int(np.bincount(blocking).argmax())
    what = _NOT_FREE_NAMES.get(worst, f"class {worst}") if ego_available else "ground that is not drivable"
    return Reason(
        "blocked_ahead",
        f"the {corridor_m:g} m corridor ahead starts on {what} ({blocking.size / classes.size:.0%} of its width in "
        f"the lowest row measured, {float(np.nanmin(y[inside])):.1f} m ahead): "
        + ("the ego lane does not fill the corridor there" if worst in (0, 2) and ego_available else "not free"),
    )


__all__ = [
    "HOOD_COLUMNS_COVERED",
    "HOOD_COLUMNS_FOUND",
    "HOOD_MAX_FRACTION",
    "REASON_CODES",
    "Reason",
    "detect_hood_rows",
    "explain_empty",
]
