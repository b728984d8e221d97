"""Free space from a class map: the boundary per column, its distance in metres, the free distance ahead, the BEV.

A class map is (H, W) integer class ids (uint8 from the segmentation models and label readers); ``free_ids`` says
which ids are free, e.g. ``{1, 2}`` (ego lane and other lanes: drivable) or ``{1}`` (ego lane only) in the
``default`` scheme, ``{1}`` in ``binary`` (see :mod:`freespace.drive.labels`).

**Boundary**: walking up column u from the bottom row, skipping *ignored* pixels (``bottom_ignore_rows`` bottom
rows, e.g. the car's hood, and pixels where ``ignore_mask`` is True), the walk stops at the first pixel that is
neither free nor ignored. ``boundary[u]`` is the topmost free pixel passed on the way (the *last free row*), or
``H`` when there is none (the first non-ignored pixel is not free, or the column is all ignored). So
``boundary[u] == v < H`` means rows v..H-1 of column u are all free or ignored, row v is free, and row v - 1 (if
any) is not free. Non-free pixels above the first one (and free pixels above it: a road seen past a car) do not
count: the boundary is the free space reachable from the bottom of the image.

Distances come from the flat-ground model of :mod:`freespace.geometry.ground` (metres, road frame: X lateral,
right; Y longitudinal, forward); pixels at or above the horizon have none (NaN).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Iterable
from typing import TypedDict, Unpack

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import RoadCamera
from freespace.geometry.ground import _check_camera, _check_max_distance, ground_distance, pixel_to_ground

#: Default far limit of the free distance ahead and of the bird's-eye polygon, metres. The flat-ground model puts
#: rows just below the horizon hundreds of metres away, where one pixel spans tens of metres and a tenth of a
#: degree of pitch moves the point by hundreds; 100 m is beyond a car's stopping distance at motorway speed.
DEFAULT_MAX_DISTANCE_M = 100.0

#: Default ego corridor width, metres: a passenger car's width (about 1.8 m without mirrors).
DEFAULT_CORRIDOR_M = 1.8


def _check_class_map(class_map: object) -> np.ndarray:
    if not isinstance(class_map, np.ndarray) or class_map.ndim != 2 or class_map.size == 0:
        desc = f"{class_map.shape} {class_map.dtype}" if isinstance(class_map, np.ndarray) else type(class_map).__name__
        raise FreespaceInputError(f"class_map must be a non-empty (H, W) integer array, got {desc}")
    if not np.issubdtype(class_map.dtype, np.integer):
        raise FreespaceInputError(f"class_map must hold integer class ids (uint8), got dtype {class_map.dtype}")
    return class_map


def _check_free_ids(free_ids: Iterable[int]) -> np.ndarray:
    try:
        ids = sorted({int(i) for i in free_ids})
    except (TypeError, ValueError):
        raise FreespaceInputError(f"free_ids must be a set of integer class ids, got {free_ids!r}") from None
    if not ids:
        raise FreespaceInputError("free_ids must name at least one free class id")
    return np.array(ids)


def _ignored(shape: tuple[int, int], bottom_ignore_rows: int, ignore_mask: np.ndarray | None) -> np.ndarray:
    height, _ = shape
    if isinstance(bottom_ignore_rows, bool) or not isinstance(bottom_ignore_rows, int | np.integer):
        raise FreespaceInputError(f"bottom_ignore_rows must be an integer, got {bottom_ignore_rows!r}")
    if not 0 <= bottom_ignore_rows <= height:
        raise FreespaceInputError(f"bottom_ignore_rows must be in [0, {height}] (image rows), got {bottom_ignore_rows}")
    ignored = np.zeros(shape, dtype=bool)
    ignored[height - int(bottom_ignore_rows) :] = True
    if ignore_mask is not None:
        mask = np.asarray(ignore_mask)
        if mask.shape != shape or mask.dtype != bool:
            raise FreespaceInputError(f"ignore_mask must be a {shape} bool array, got {mask.shape} {mask.dtype}")
        ignored |= mask
    return ignored


def _free_and_ignored(
    class_map: object, free_ids: Iterable[int], bottom_ignore_rows: int, ignore_mask: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    cmap = _check_class_map(class_map)
    free = np.isin(cmap, _check_free_ids(free_ids))
    ignored = _ignored(cmap.shape, bottom_ignore_rows, ignore_mask)
    return free & ~ignored, ignored


def free_boundary(
    class_map: np.ndarray,
    free_ids: Iterable[int],
    bottom_ignore_rows: int = 0,
    ignore_mask: np.ndarray | None = None,
) -> np.ndarray:
    """The free-space boundary row of every column (definition in the module docstring).

    Args:
        class_map: (H, W) integer class ids.
        free_ids: the class ids that are free.
        bottom_ignore_rows: the bottom rows to skip (the car's hood), 0..H.
        ignore_mask: (H, W) bool, True where a pixel is skipped (a hood of any shape, a label's ignore index:
            ``class_map == 255``); None skips none.

    Returns:
        (W,) int64: the last free row of each column, in [0, H - 1], or H when the column has no free pixel
        reachable from the bottom.
    """
    free, ignored = _free_and_ignored(class_map, free_ids, bottom_ignore_rows, ignore_mask)
    height, _ = free.shape
    rows = np.arange(height)[:, None]
    blocked = ~free & ~ignored
    # Lowest blocking pixel per column (largest row index), -1 where none.
    lowest_block = np.where(blocked.any(axis=0), height - 1 - np.argmax(blocked[::-1], axis=0), -1)
    reachable = free & (rows > lowest_block[None, :])
    return np.where(reachable, rows, height).min(axis=0).astype(np.int64)


def _check_boundary(camera: RoadCamera, boundary: object) -> np.ndarray:
    height, width = camera.shape
    b = np.asarray(boundary)
    if b.shape != (width,) or not np.issubdtype(b.dtype, np.integer):
        raise FreespaceInputError(
            f"boundary must be ({width},) integer rows (the camera's width), got {b.shape} {b.dtype}"
        )
    if b.size and (b.min() < 0 or b.max() > height):
        raise FreespaceInputError(f"boundary rows must be in [0, {height}], got {b.min()}..{b.max()}")
    return b.astype(np.int64)


def boundary_distances(camera: RoadCamera, boundary: np.ndarray) -> np.ndarray:
    """Longitudinal distance of each column's boundary pixel.

    The distance is that of the boundary pixel's centre (the last free pixel), so it is on the near side of the
    free/non-free edge by at most half a pixel's footprint: conservative.

    Args:
        camera: the road camera; its image size must match the class map the boundary came from.
        boundary: (W,) rows from :func:`free_boundary`, in [0, H].

    Returns:
        (W,) float64 metres (road Y, forward); NaN where the column has no free pixel (``boundary == H``) or the
        boundary pixel is at or above the horizon (free up to the horizon: no finite distance).
    """
    camera = _check_camera(camera)
    height, width = camera.shape
    b = _check_boundary(camera, boundary)
    valid = b < height
    _, y = pixel_to_ground(camera, np.arange(width, dtype=np.float64), np.where(valid, b, 0).astype(np.float64))
    return np.where(valid, y, np.nan)


class FreeAheadOptions(TypedDict, total=False):
    """The keywords of :func:`free_ahead` (those of :func:`free_ahead_extent`, with its defaults)."""

    corridor_offset_m: float
    """Lateral position of the corridor's centre line, metres (> 0: right of the camera); default 0."""
    bottom_ignore_rows: int
    """Bottom rows to skip (the hood), as in :func:`free_boundary`; default 0."""
    ignore_mask: np.ndarray | None
    """(H, W) bool, pixels to skip, as in :func:`free_boundary`; default None."""
    max_distance_m: float | None
    """Ground points farther than this are ignored, metres; None (default): all below the horizon."""


def free_ahead(
    camera: RoadCamera,
    class_map: np.ndarray,
    free_ids: Iterable[int],
    corridor_m: float | None = None,
    **options: Unpack[FreeAheadOptions],
) -> float | None:
    """Free distance straight ahead, metres: how far the ego corridor is free before the first non-free point.

    The corridor is the road strip ``|X - corridor_offset_m| <= corridor_m / 2`` (lateral X, metres) ahead of
    the camera, along road Y. Every pixel whose centre is below the horizon (and that is not ignored, nor with its
    centre beyond ``max_distance_m``) and whose ground footprint overlaps the strip is looked at; the result is the
    longitudinal distance Y of the near edge of the nearest non-free one's footprint. Use it

    * with a four-class map (``default`` scheme): ``free_ids={ego_lane}``, so leaving the ego lane (its end, an
      obstacle in it, or its edge where the lane curves away from the straight corridor) ends the free space;
    * with a binary drivable map: ``free_ids={drivable}``, corridor of the vehicle's width.

    The corridor is straight: on a curve it reports where the straight path leaves the lane (shorter than the
    distance along the lane: conservative). A pixel is in the corridor when its ground footprint (the quadrilateral
    of its four corners on the road) overlaps the strip, and a non-free pixel stops the free space at the near edge
    of its footprint (the smallest Y of its corners), so where every pixel that any non-free ground touches is
    labelled non-free the result errs short by at most one pixel's footprint, never long: a lane edge that meets
    the corridor at a shallow angle is found at the first pixel it touches, not when it covers a pixel centre.
    With labels sampled at pixel centres (a renderer's, a segmenter's) the first non-free pixel may be partly
    free, and the true edge may then lie up to about half a footprint beyond the result as well as before it.

    Args:
        camera: the road camera; its image size must be the class map's.
        class_map: (H, W) integer class ids.
        free_ids: the free class ids.
        corridor_m: corridor width, metres (> 0); None: :data:`DEFAULT_CORRIDOR_M` (1.8 m).
        corridor_offset_m: lateral position of the corridor's centre line, metres (> 0: right of the camera).
        bottom_ignore_rows, ignore_mask: pixels to skip (the hood), as in :func:`free_boundary`.
        max_distance_m: ignore ground points farther than this, metres; None: all below the horizon.

    Returns:
        The distance in metres; when no non-free pixel is seen in the corridor, the distance of the farthest free
        pixel centre whose ground point lies in the strip (the free space reaches at least that far; set
        ``max_distance_m`` to bound it), or, where no free pixel centre does (a strip narrower than the pixels'
        footprints), the farthest near edge of a free footprint that overlaps it.
        None when nothing is free: no free corridor pixel nearer than the nearest non-free one (including a
        corridor that is not visible at all).
    """
    return free_ahead_extent(camera, class_map, free_ids, corridor_m, **options)[0]


def free_ahead_extent(
    camera: RoadCamera,
    class_map: np.ndarray,
    free_ids: Iterable[int],
    corridor_m: float | None = None,
    *,
    corridor_offset_m: float = 0.0,
    bottom_ignore_rows: int = 0,
    ignore_mask: np.ndarray | None = None,
    max_distance_m: float | None = None,
) -> tuple[float | None, bool]:
    """:func:`free_ahead` and whether its end was seen: ``(distance_m, ended)``.

    ``ended`` is True when a non-free pixel lies in the corridor within range (the distance is where the free
    space ends), False when none does (the distance is a lower bound: the free space reaches at least that far,
    up to ``max_distance_m`` or the horizon), or when nothing is free and no block is seen either. Arguments as
    :func:`free_ahead`.
    """
    camera = _check_camera(camera)
    width_m = DEFAULT_CORRIDOR_M if corridor_m is None else corridor_m
    if isinstance(width_m, bool) or not isinstance(width_m, int | float) or not 0 < width_m < float("inf"):
        raise FreespaceInputError(f"corridor_m must be a positive number of metres or None, got {corridor_m!r}")
    if (
        isinstance(corridor_offset_m, bool)
        or not isinstance(corridor_offset_m, int | float)
        or not np.isfinite(corridor_offset_m)
    ):
        raise FreespaceInputError(f"corridor_offset_m must be a finite number of metres, got {corridor_offset_m!r}")
    free, ignored = _free_and_ignored(class_map, free_ids, bottom_ignore_rows, ignore_mask)
    if free.shape != camera.shape:
        raise FreespaceInputError(f"class_map is {free.shape}, the camera's image (H, W) is {camera.shape}")
    longitudinal, lateral = _ground_grid(camera, _check_max_distance(max_distance_m))
    near, lat_lo, lat_hi = _footprints(camera)
    with np.errstate(invalid="ignore"):
        half = width_m / 2.0
        overlaps = (lat_hi >= corridor_offset_m - half) & (lat_lo <= corridor_offset_m + half)
        corridor = np.isfinite(longitudinal) & ~ignored & overlaps
        centre_in = np.abs(lateral - corridor_offset_m) <= half
    blocked = corridor & ~free
    open_ = corridor & free
    if blocked.any():
        # A blocked pixel counts from the near edge of its footprint: the answer errs short, never long.
        nearest_block = float(near[blocked].min())
        return (nearest_block if (open_ & (longitudinal < nearest_block)).any() else None), True
    if not open_.any():
        return None, False
    # Nothing blocks: a free pixel's centre is a corridor distance only when it lies in the strip (a footprint
    # that merely overlaps it can have its centre far to the side, near the horizon thousands of metres away).
    inside = open_ & centre_in
    return (float(longitudinal[inside].max()) if inside.any() else float(near[open_].max())), False


@functools.lru_cache(maxsize=4)
def _ground_grid(camera: RoadCamera, max_distance_m: float | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ground_distance`'s (H, W) longitudinal and lateral metres, kept for the last few cameras (the
    frames of a video share one): read-only arrays."""
    longitudinal, lateral = ground_distance(camera, max_distance_m)
    return _read_only(longitudinal), _read_only(lateral)


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@functools.lru_cache(maxsize=4)
def _footprints(camera: RoadCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, W) near-edge longitudinal distance and lateral extent (low, high) of each pixel's ground footprint.

    From the ground points of the pixel's four corners (u +- 0.5, v +- 0.5) and of its centre, metres; points at
    or above the horizon are left out (a pixel whose points all are gets NaN). Below the horizon the footprint is
    the convex quadrilateral of the corners (the centre inside it changes nothing); for a pixel the horizon
    crosses (an unbounded footprint) the points below it give part of its extent, the centre included.
    """
    h, w = camera.shape
    cu = np.arange(w + 1, dtype=np.float64) - 0.5
    cv = np.arange(h + 1, dtype=np.float64) - 0.5
    x, y = pixel_to_ground(camera, cu[None, :], cv[:, None])  # (H + 1, W + 1) corner ground points
    centre_x, centre_y = pixel_to_ground(camera, cu[None, 1:] - 0.5, cv[1:, None] - 0.5)  # (H, W) pixel centres
    corners_x = np.stack([x[:-1, :-1], x[:-1, 1:], x[1:, :-1], x[1:, 1:], centre_x])  # (5, H, W)
    corners_y = np.stack([y[:-1, :-1], y[:-1, 1:], y[1:, :-1], y[1:, 1:], centre_y])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels above the horizon
        near = np.nanmin(corners_y, axis=0)
        return _read_only(near), _read_only(np.nanmin(corners_x, axis=0)), _read_only(np.nanmax(corners_x, axis=0))


def birdseye_polygon(
    camera: RoadCamera,
    boundary: np.ndarray,
    *,
    bottom_row: int | None = None,
    max_distance_m: float = DEFAULT_MAX_DISTANCE_M,
) -> np.ndarray:
    """The free space on the road as a polygon in metres (bird's-eye view).

    Vertices, in order: for every column u from left to right, the ground point of its boundary pixel
    (u, boundary[u]); then the ground points of the bottom row's two corner pixels (W - 1, bottom_row) and
    (0, bottom_row). A column without free pixels contributes its bottom-row point instead, so the outline dips to
    the near edge there. A boundary at or above the horizon, or farther than ``max_distance_m``, is clipped to the
    point of that column at longitudinal distance ``max_distance_m`` (exactly: the column is a line on the road).
    The image rows below ``bottom_row`` (the hood) are not in the polygon; an image row maps to a straight road
    line, so the near edge is exact with two vertices.

    Args:
        camera: the road camera.
        boundary: (W,) rows from :func:`free_boundary`.
        bottom_row: the nearest image row of the free space (default H - 1; use H - 1 - ``bottom_ignore_rows``
            with a hood).
        max_distance_m: far clip, metres (> 0).

    Returns:
        (N, 2) float64 vertices (X lateral, Y longitudinal), metres, N = W + 2, not repeating the first vertex;
        (0, 2) when no column has a free pixel or the bottom row is at or above the horizon.
    """
    camera = _check_camera(camera)
    height, width = camera.shape
    b = _check_boundary(camera, boundary)
    max_d = _check_max_distance(max_distance_m)
    if max_d is None:
        raise FreespaceInputError("max_distance_m must be a positive number of metres")
    bottom = height - 1 if bottom_row is None else bottom_row
    if isinstance(bottom, bool) or not isinstance(bottom, int | np.integer) or not 0 <= bottom < height:
        raise FreespaceInputError(f"bottom_row must be an image row in [0, {height - 1}], got {bottom_row!r}")
    u = np.arange(width, dtype=np.float64)
    near_x, near_y = pixel_to_ground(camera, u, np.full(width, float(bottom)))
    has_free = b < height
    if not has_free.any() or not np.isfinite(near_y).all():
        return np.zeros((0, 2))
    # A boundary below the near edge (inside the hood) leaves no free space in the polygon: the near point.
    x, y = pixel_to_ground(camera, u, np.where(has_free, np.minimum(b, bottom), bottom).astype(np.float64))
    far = has_free & ~(y <= max_d)  # NaN (at or above the horizon) or beyond the clip
    if far.any():
        x[far], y[far] = pixel_to_ground(camera, u[far], _row_at_distance(camera, u[far], max_d))
    near_far = far & ~(near_y <= max_d)  # the column's nearest free point is already beyond the clip
    x[near_far], y[near_far] = near_x[near_far], near_y[near_far]
    x = np.where(has_free, x, near_x)
    y = np.where(has_free, y, near_y)
    top = np.stack([x, y], axis=1)
    corners = np.array([[near_x[-1], near_y[-1]], [near_x[0], near_y[0]]])
    return np.concatenate([top, corners], axis=0)


def _row_at_distance(camera: RoadCamera, u: np.ndarray, distance_m: float) -> np.ndarray:
    """Fractional image row where column u sees the road at longitudinal distance ``distance_m``.

    Y = -h (r_Y . d) / (r_Z . d) = D  <=>  (h r_Y + D r_Z) . (x, y, 1) = 0, linear in y = (v - cy) / fy.
    """
    k = camera.intrinsics
    r = camera.rotation
    q = camera.height_m * r[1] + distance_m * r[2]
    x = (u - k.cx) / k.fx
    with np.errstate(divide="ignore", invalid="ignore"):
        y = -(q[0] * x + q[2]) / q[1]
    return k.cy + k.fy * y


__all__ = [
    "DEFAULT_CORRIDOR_M",
    "DEFAULT_MAX_DISTANCE_M",
    "birdseye_polygon",
    "boundary_distances",
    "free_ahead",
    "free_ahead_extent",
    "free_boundary",
]
