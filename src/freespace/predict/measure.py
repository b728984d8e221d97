"""How far the road is free: the free distance ahead, the free-space boundary per column, and a picture of both.

From a class map (what a segmenter says each pixel is) and a calibrated road camera
(:class:`~freespace.geometry.camera.RoadCamera`), metres in the road frame (X right, Y forward, Z up)::

    class_map (H, W) uint8      ``default`` ids (0 background, 1 ego lane, 2 other lanes, 3 obstacle) when
                                ``ego_available``, else binary (0 not drivable, 1 drivable)
    free ahead                  :func:`~freespace.geometry.freespace.free_ahead` in a straight corridor of
                                ``corridor_m`` (the vehicle's width) centred ahead: free = the ego lane (class 1)
                                with an ego lane, the drivable area (class 1) in a binary map; the distance Y of
                                the near edge of the ground footprint of the nearest corridor pixel that is not
                                free (a pixel is in the corridor when its footprint overlaps it; None when nothing
                                is free); ground beyond ``max_distance_m`` (100 m) does not count, and a corridor
                                free that far reads as a lower bound (``free_ahead_ended`` False)
    boundary                    :func:`~freespace.geometry.freespace.free_boundary` over every drivable class
                                ({1, 2} with an ego lane, {1} binary): per column the last free row reachable from
                                the bottom, and its flat-ground distance Y (None at or above the horizon, or
                                where the column has no free pixel)
    depth (optional)            a metric depth map ``depth_m`` (H, W), z along the optical axis in metres (e.g. a
                                depth network's): each boundary pixel is back-projected, ``p_cam = z * ((u - cx) /
                                fx, (v - cy) / fy, 1)``, moved to the road frame, ``p_road = R p_cam + (0, 0, h)``,
                                and its Y is the column's depth distance; unlike flat ground it needs no road plane
    fused (with depth)          per column, :class:`FusionRule`
    hood                        the bottom rows the car's hood covers are skipped by all of the above: the
                                camera's ``hood_rows``, or found in the class map (``"auto"``,
                                :func:`~freespace.predict.diagnosis.detect_hood_rows`)
    reason                      when free ahead or every column's boundary is missing, why
                                (:func:`~freespace.predict.diagnosis.explain_empty`: the hood, no drivable pixel,
                                the horizon, ...)

Fusion rule (:class:`FusionRule`, defaults 20 m and 25 %): flat-ground geometry is exact on a flat road and its
error grows with the square of the distance (a pitch error e moves a point at Y by about ``Y^2 e / h``: 1 degree at
1.5 m height is 0.5 m at 7 m but 10 m at 30 m; :func:`~freespace.geometry.ground.pitch_error_sensitivity`), while
a depth network's error is roughly a constant fraction of the distance. So per column:

* geometry when it is at most ``geometry_trust_m`` (20 m) **and** the depth distance agrees with it within
  ``max_disagreement`` (25 %) of the geometric distance;
* otherwise the depth distance: beyond 20 m, or where the two disagree by more than 25 %, which flat ground cannot
  explain (a slope, a crest, the car pitching under braking);
* where only one of them exists (geometry has none at or above the horizon; depth none where it is 0, NaN or
  negative), that one; neither: None.

``fused_source`` records which one each column took.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from freespace.core.annotate import (
    Box,
    LegendEntry,
    Placer,
    draw_label,
    font_size,
    label_box,
    paint_legend,
    place_legend,
)
from freespace.core.errors import FreespaceInputError
from freespace.drive.labels import LabelScheme, overlay
from freespace.drive.pictures import class_legend
from freespace.geometry.camera import HOOD_AUTO, RoadCamera, check_hood_rows
from freespace.geometry.freespace import (
    DEFAULT_CORRIDOR_M,
    DEFAULT_MAX_DISTANCE_M,
    boundary_distances,
    free_ahead_extent,
    free_boundary,
)
from freespace.geometry.ground import _check_max_distance, ground_to_pixel
from freespace.io.images import check_rgb
from freespace.predict.diagnosis import Reason, detect_hood_rows, explain_empty
from freespace.predict.onnx_segmenter import ClassMapping
from freespace.predict.segmentation import drivable_ids

#: The ego-lane id (``default`` scheme) and the drivable id (``binary``): the class free_ahead counts as free.
EGO_OR_DRIVABLE = 1
#: Drivable ids of the boundary: ego lane + other lanes (``default``), drivable (``binary``).
DRIVABLE_WITH_EGO: tuple[int, ...] = (1, 2)
DRIVABLE_BINARY: tuple[int, ...] = (1,)
#: Drawing colours (RGB).
RING_COLOUR = (255, 255, 255)
BOUNDARY_COLOUR = (255, 48, 48)
CAPTION_COLOUR = (255, 255, 255)
CAPTION_BACKGROUND = (0, 0, 0)
_DECIMALS = 3  # JSON distances to the millimetre
#: Non-free pixels higher than this above the road (metres) do not block the depth estimate (tree crowns, lamps).
DEPTH_MAX_HEIGHT_M = 2.0
#: Rings closer than this to the previous one straight ahead (pixels) are not drawn, nor any beyond them.
MIN_RING_GAP_PX = 4.0
#: Legend entries of the lines drawn over the class colours.
BOUNDARY_ENTRY = LegendEntry("free-space boundary", BOUNDARY_COLOUR, "line")
RING_ENTRY = LegendEntry("distance rings on the road", RING_COLOUR, "line")


@dataclass(frozen=True)
class FusionRule:
    """When to trust flat-ground geometry and when the depth map (module docstring).

    Attributes:
        geometry_trust_m: geometry is used up to this distance, metres (> 0).
        max_disagreement: largest relative difference |depth - geometry| / geometry at which geometry is still
            used (> 0; 0.25 = 25 %).
    """

    geometry_trust_m: float = 20.0
    max_disagreement: float = 0.25

    def __post_init__(self) -> None:
        for name in ("geometry_trust_m", "max_disagreement"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
                raise FreespaceInputError(f"FusionRule.{name} must be a positive number, got {v!r}")
            object.__setattr__(self, name, float(v))

    def to_dict(self) -> dict[str, float]:
        return {"geometry_trust_m": self.geometry_trust_m, "max_disagreement": self.max_disagreement}


def fuse_distances(
    geometry_m: np.ndarray, depth_m: np.ndarray, rule: FusionRule | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-column fused distance and its source (:class:`FusionRule`).

    Args:
        geometry_m: (W,) flat-ground distances, metres, NaN where none.
        depth_m: (W,) depth-map distances, metres, NaN where none.
        rule: the thresholds; None: ``FusionRule()`` (20 m, 25 %).

    Returns:
        ``(fused (W,) float64 metres, NaN where neither; source (W,) object: "geometry", "depth" or None)``.
    """
    rule = FusionRule() if rule is None else rule
    g = np.asarray(geometry_m, dtype=np.float64)
    d = np.asarray(depth_m, dtype=np.float64)
    if g.shape != d.shape or g.ndim != 1:
        raise FreespaceInputError(f"geometry and depth distances must be (W,) alike, got {g.shape} and {d.shape}")
    has_g, has_d = np.isfinite(g), np.isfinite(d)
    with np.errstate(invalid="ignore"):
        agree = np.abs(d - g) <= rule.max_disagreement * np.abs(g)
    use_geometry = has_g & (~has_d | ((g <= rule.geometry_trust_m) & agree))
    use_depth = has_d & ~use_geometry
    fused = np.where(use_geometry, g, np.where(use_depth, d, np.nan))
    source = np.full(g.shape, None, dtype=object)
    source[use_geometry] = "geometry"
    source[use_depth] = "depth"
    return fused, source


def fuse_distance(geometry_m: float | None, depth_m: float | None, rule: FusionRule | None = None) -> float | None:
    """:func:`fuse_distances` of one pair of distances (metres, None: none); None when neither is there."""
    pair = [np.array([np.nan if v is None else v], np.float64) for v in (geometry_m, depth_m)]
    fused, _ = fuse_distances(*pair, rule)
    return float(fused[0]) if np.isfinite(fused[0]) else None


def depth_ground_distance(camera: RoadCamera, depth_m: np.ndarray) -> np.ndarray:
    """Longitudinal road distance Y of every pixel of a metric depth map, without the flat-ground assumption.

    Pixel (u, v) with depth z (metres along the optical axis) is the camera point
    ``z * ((u - cx) / fx, (v - cy) / fy, 1)``; in the road frame ``R @ p_cam + (0, 0, h)``, whose Y (forward)
    is returned. The centre's Y is 0, so Y is ``z * (R @ d_cam)_Y``.

    Args:
        camera: the road camera (its image size is the depth map's).
        depth_m: (H, W) float depth, metres, z along the optical axis; 0, negative or non-finite = no depth.

    Returns:
        (H, W) float64 metres, NaN where there is no depth.
    """
    if not isinstance(camera, RoadCamera):
        raise FreespaceInputError(f"camera must be a RoadCamera, got {type(camera).__name__}")
    z = np.asarray(depth_m)
    if z.shape != camera.shape or not np.issubdtype(z.dtype, np.floating):
        raise FreespaceInputError(
            f"depth_m must be a float (H, W) = {camera.shape} map in metres, got {z.shape} {z.dtype}"
        )
    k = camera.intrinsics
    height, width = camera.shape
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    r = camera.rotation
    forward = r[1, 0] * (u - k.cx) / k.fx + r[1, 1] * (v - k.cy) / k.fy + r[1, 2]  # (R d_cam)_Y, d_cam z = 1
    z = z.astype(np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z > 0)
    return np.where(valid, z * forward, np.nan)


def standard_class_map(class_map: np.ndarray, scheme: LabelScheme) -> tuple[np.ndarray, bool]:
    """A class map of any label scheme in the form :func:`measure_free_space` takes.

    Schemes with an ``ego_lane`` class give ``default`` ids (``ego_lane`` 1, ``other_lanes`` and ``drivable`` 2,
    ``obstacle`` 3, anything else 0), with ``ego_available`` True; the others give binary ids (1 for the scheme's
    drivable classes: those BDD100K's direct and alternative areas map to), False.

    Args:
        class_map: (H, W) uint8 ids of ``scheme`` (the ignore index becomes 0).
        scheme: the label scheme.

    Returns:
        ``(class map (H, W) uint8, ego_available)``.
    """
    if not isinstance(class_map, np.ndarray) or class_map.ndim != 2 or class_map.dtype != np.uint8:
        got = f"{class_map.shape} {class_map.dtype}" if isinstance(class_map, np.ndarray) else type(class_map).__name__
        raise FreespaceInputError(f"class_map must be an (H, W) uint8 array, got {got}")
    mapping = ClassMapping.from_classes(scheme.classes)
    if mapping is None or not mapping.ego_available:
        mapping = ClassMapping(drivable=drivable_ids(scheme))
    lut = np.zeros(256, dtype=np.uint8)
    table = mapping.lut(scheme.num_classes)
    lut[: table.size] = table
    return lut[class_map], mapping.ego_available


def _clean(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), _DECIMALS)


def depth_free_ahead(
    camera: RoadCamera,
    class_map: np.ndarray,
    depth_m: np.ndarray,
    free_ids: Iterable[int],
    corridor_m: float | None = None,
    *,
    corridor_offset_m: float = 0.0,
    max_height_m: float = DEPTH_MAX_HEIGHT_M,
    max_distance_m: float | None = None,
) -> float | None:
    """Free distance ahead from a metric depth map: :func:`free_ahead` without the flat-ground assumption.

    Each pixel with depth z (metres along the optical axis) is the road point ``R @ (z d_cam) + (0, 0, h)``
    (:mod:`freespace.geometry.camera`); the pixels whose point is in the corridor ``|X - corridor_offset_m| <=
    corridor_m / 2``, ahead (Y > 0) and at most ``max_height_m`` above the road count, and the result is the Y
    of the nearest non-free one, as in :func:`free_ahead` (the farthest free one when none is blocked; None when
    no free one is nearer than the nearest block).

    Args:
        camera: the road camera (its image size is the maps').
        class_map: (H, W) integer class ids.
        depth_m: (H, W) float metres; 0, negative or non-finite: no depth (sky, hood): skipped.
        free_ids: the free class ids.
        corridor_m: corridor width, metres; None: 1.8 m.
        corridor_offset_m: lateral position of the corridor's centre line, metres.
        max_height_m: highest point that counts, metres above the road (overhanging tree crowns do not block).
        max_distance_m: points farther ahead than this (Y, metres) do not count; None: all.

    Returns:
        Metres, or None.
    """
    if not isinstance(camera, RoadCamera):
        raise FreespaceInputError(f"camera must be a RoadCamera, got {type(camera).__name__}")
    cmap, z = np.asarray(class_map), np.asarray(depth_m)
    if cmap.shape != camera.shape or not np.issubdtype(cmap.dtype, np.integer):
        raise FreespaceInputError(f"class_map must be {camera.shape} integer ids, got {cmap.shape} {cmap.dtype}")
    if z.shape != camera.shape or not np.issubdtype(z.dtype, np.floating):
        raise FreespaceInputError(f"depth_m must be a {camera.shape} float map in metres, got {z.shape} {z.dtype}")
    width = DEFAULT_CORRIDOR_M if corridor_m is None else float(corridor_m)
    if not 0 < width < math.inf:
        raise FreespaceInputError(f"corridor_m must be a positive number of metres or None, got {corridor_m!r}")
    far = _check_max_distance(max_distance_m)
    k = camera.intrinsics
    height, w = camera.shape
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    ray = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1) @ camera.rotation.T
    zz = z.astype(np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(zz) & (zz > 0)
    zz = np.where(valid, zz, 0.0)
    lateral, longitudinal, up = zz * ray[..., 0], zz * ray[..., 1], zz * ray[..., 2] + camera.height_m
    corridor = valid & (longitudinal > 0) & (up <= max_height_m) & (np.abs(lateral - corridor_offset_m) <= width / 2)
    if far is not None:
        corridor &= longitudinal <= far
    free = np.isin(cmap, sorted({int(i) for i in free_ids}))
    blocked = corridor & ~free
    nearest = float(longitudinal[blocked].min()) if blocked.any() else math.inf
    before = longitudinal[corridor & free & (longitudinal < nearest)]
    if before.size == 0:
        return None
    return nearest if math.isfinite(nearest) else float(before.max())


@dataclass(frozen=True, eq=False)
class FreeSpaceMeasurement:
    """What :func:`measure_free_space` found (metres, road frame: Y forward).

    Attributes:
        free_ahead_m: free distance straight ahead in the corridor (ego lane or drivable area), metres; None
            when nothing is free.
        ego_available: whether the class map had an ego lane (else the corridor runs over the drivable area).
        corridor_m: the corridor's width, metres.
        image_size: (H, W) of the class map, pixels.
        boundary_rows: (W,) int64 last free row per column; H where the column has no free pixel.
        geometry_m: (W,) float64 flat-ground distance of each boundary pixel, NaN where none.
        depth_distance_m: (W,) float64 depth-map distance of each boundary pixel, NaN where none; None without a
            depth map.
        fused_m: (W,) float64 fused distance (:class:`FusionRule`); None without a depth map.
        fused_source: (W,) object "geometry" / "depth" / None per column; None without a depth map.
        fusion: the rule used, or None without a depth map.
        free_ids: the class ids the boundary counted as free.
        free_ahead_depth_m: free distance ahead from the depth map (:func:`depth_free_ahead`, no flat-ground
            assumption), metres; None without a depth map or when nothing is free by it.
        free_ahead_fused_m: the two free distances ahead fused by ``fusion``; None without a depth map.
        free_ahead_ended: whether the corridor's free space was seen to end within range (a non-free pixel in it);
            False: ``free_ahead_m`` is a lower bound (free up to the range limit, the horizon or the image edge).
        max_distance_m: the range limit of ``free_ahead_m`` (and of the depth free distance), metres; None: none.
        hood_rows: the bottom rows skipped as the car's hood.
        hood_source: where they came from: ``"calibration"`` (the camera's ``hood_rows``), ``"detected"``
            (:func:`~freespace.predict.diagnosis.detect_hood_rows`, ``"auto"``), ``"given"`` (the caller's), or
            ``"none"`` (no hood).
        reason: why ``free_ahead_m`` is None or no column has a boundary
            (:func:`~freespace.predict.diagnosis.explain_empty`); None when both were measured.
    """

    free_ahead_m: float | None
    ego_available: bool
    corridor_m: float
    image_size: tuple[int, int]
    boundary_rows: np.ndarray
    geometry_m: np.ndarray
    depth_distance_m: np.ndarray | None = None
    fused_m: np.ndarray | None = None
    fused_source: np.ndarray | None = None
    fusion: FusionRule | None = None
    free_ids: tuple[int, ...] = field(default=DRIVABLE_WITH_EGO)
    free_ahead_depth_m: float | None = None
    free_ahead_fused_m: float | None = None
    free_ahead_ended: bool = True
    max_distance_m: float | None = DEFAULT_MAX_DISTANCE_M
    hood_rows: int = 0
    hood_source: str = "none"
    reason: Reason | None = None

    @property
    def distances_m(self) -> np.ndarray:
        """(W,) the best per-column distance: fused with a depth map, else flat-ground geometry (NaN: none)."""
        return self.geometry_m if self.fused_m is None else self.fused_m

    def nearest_boundary_m(self) -> float | None:
        """The nearest boundary distance over all columns (:attr:`distances_m`), metres; None when none."""
        d = self.distances_m[np.isfinite(self.distances_m)]
        return float(d.min()) if d.size else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``free_ahead_m``, basis, corridor, image size, per-column ``boundary`` entries
        ``{"column", "row", "distance_m", "beyond_range"}`` (plus ``depth_distance_m``, ``fused_distance_m``,
        ``fused_source`` with a depth map; ``beyond_range``: the column's free space reaches past
        ``max_distance_m``, its best distance farther or its row above the horizon); ``hood_rows`` and
        ``hood_source``; ``reason`` (``{"code", "message"}``: why free ahead or every boundary row is null;
        null when both were measured); NaN and missing rows as null, metres to the millimetre."""
        height, _ = self.image_size
        columns = []
        best = self.distances_m
        far = self.max_distance_m
        for u, row in enumerate(self.boundary_rows.tolist()):
            entry: dict[str, Any] = {
                "column": u,
                "row": None if row >= height else int(row),
                "distance_m": _clean(self.geometry_m[u]),
                # near the horizon a pixel spans tens of metres of road: past the range limit a distance is
                # reported, but flagged as beyond the range that free_ahead_m counts; a column free up to the
                # horizon (a row, no ground distance) reaches past any range
                "beyond_range": bool(far is not None and row < height and (not np.isfinite(best[u]) or best[u] > far)),
            }
            if self.depth_distance_m is not None and self.fused_m is not None and self.fused_source is not None:
                entry["depth_distance_m"] = _clean(self.depth_distance_m[u])
                entry["fused_distance_m"] = _clean(self.fused_m[u])
                entry["fused_source"] = self.fused_source[u]
            columns.append(entry)
        nearest = self.nearest_boundary_m()
        return {
            "free_ahead_m": None if self.free_ahead_m is None else _clean(self.free_ahead_m),
            "free_ahead_ended": self.free_ahead_ended,
            "max_distance_m": self.max_distance_m,
            "free_ahead_basis": "ego_lane" if self.ego_available else "drivable_corridor",
            "ego_available": self.ego_available,
            "corridor_m": self.corridor_m,
            "image_size": list(self.image_size),
            "nearest_boundary_m": None if nearest is None else _clean(nearest),
            "hood_rows": self.hood_rows,
            "hood_source": self.hood_source,
            "reason": None if self.reason is None else self.reason.to_dict(),
            "fusion": None if self.fusion is None else self.fusion.to_dict(),
            **(
                {}
                if self.depth_distance_m is None
                else {
                    "free_ahead_depth_m": _clean(self.free_ahead_depth_m),
                    "free_ahead_fused_m": _clean(self.free_ahead_fused_m),
                }
            ),
            "boundary": columns,
        }


def measure_free_space(
    class_map: np.ndarray,
    camera: RoadCamera,
    *,
    ego_available: bool,
    corridor_m: float = DEFAULT_CORRIDOR_M,
    bottom_ignore_rows: int = 0,
    ignore_mask: np.ndarray | None = None,
    depth_m: np.ndarray | None = None,
    max_distance_m: float | None = DEFAULT_MAX_DISTANCE_M,
    fusion: FusionRule | None = None,
    hood_rows: int | str | None = None,
) -> FreeSpaceMeasurement:
    """Free distance ahead and the per-column free-space boundary of one class map (module docstring).

    Long because its docstring documents ten keywords; the body is 75 lines, the checks and one call per stage.

    Args:
        class_map: (H, W) uint8: ``default`` ids (0 background, 1 ego lane, 2 other lanes, 3 obstacle) when
            ``ego_available``, else binary (1 drivable); H, W the camera's image size.
        camera: the road camera.
        ego_available: whether the map distinguishes the ego lane.
        corridor_m: width of the straight corridor ahead (the vehicle's), metres.
        bottom_ignore_rows: bottom rows to skip besides the hood (the larger of the two counts is skipped).
        ignore_mask: (H, W) bool, True where a pixel is skipped; None: none.
        depth_m: (H, W) float metric depth, metres along the optical axis, for the depth and fused distances;
            None: geometry only.
        max_distance_m: ground points beyond this (metres ahead) do not count for ``free_ahead_m`` and the depth
            free distance: a corridor free as far as that reads ``max_distance_m`` at most, with
            ``free_ahead_ended`` False. Default 100 m (:data:`DEFAULT_MAX_DISTANCE_M`); None: all below the
            horizon, where the rows next to it reach hundreds of metres on flat ground.
        fusion: the rule of the fused distance; None: ``FusionRule()`` (20 m, 25 %).
        hood_rows: the car's hood: bottom rows skipped (0..H / 2), or ``"auto"``: found in this class map
            (:func:`~freespace.predict.diagnosis.detect_hood_rows`); None: the camera's ``hood_rows``.

    Returns:
        :class:`FreeSpaceMeasurement`, with the hood it skipped and, when it found nothing, the reason.

    Raises:
        FreespaceInputError: a class map, mask or depth map of the wrong shape or type, bad corridor or rows.
    """
    fusion = _check_measure_inputs(class_map, camera, ego_available, fusion)
    max_distance_m = _check_max_distance(max_distance_m)
    free_ids = DRIVABLE_WITH_EGO if ego_available else DRIVABLE_BINARY
    hood = camera.hood_rows if hood_rows is None else check_hood_rows(hood_rows, camera.height)
    if hood == HOOD_AUTO:
        hood, hood_source = detect_hood_rows(class_map, free_ids), "detected"
    else:
        hood_source = "none" if not hood else "calibration" if hood_rows is None else "given"
    if isinstance(bottom_ignore_rows, bool) or not isinstance(bottom_ignore_rows, int | np.integer):
        raise FreespaceInputError(f"bottom_ignore_rows must be an integer, got {bottom_ignore_rows!r}")
    skipped = max(int(bottom_ignore_rows), int(hood))
    ahead, ended = free_ahead_extent(
        camera,
        class_map,
        {EGO_OR_DRIVABLE},
        corridor_m,
        bottom_ignore_rows=skipped,
        ignore_mask=ignore_mask,
        max_distance_m=max_distance_m,
    )
    rows = free_boundary(class_map, free_ids, skipped, ignore_mask)
    geometry = boundary_distances(camera, rows)
    depth = None
    if depth_m is not None:
        z = np.array(depth_m, dtype=np.float64)  # the ignored pixels (hood) carry no depth
        if skipped:
            z[z.shape[0] - skipped :] = 0.0
        if ignore_mask is not None:
            z[np.asarray(ignore_mask, dtype=bool)] = 0.0
        ahead_depth = depth_free_ahead(
            camera, class_map, z, {EGO_OR_DRIVABLE}, corridor_m, max_distance_m=max_distance_m
        )
        depth = _DepthDistances.of(camera, depth_m, rows, geometry, (ahead, ahead_depth), fusion)
    return FreeSpaceMeasurement(
        free_ahead_m=ahead,
        ego_available=bool(ego_available),
        corridor_m=float(corridor_m),
        image_size=camera.shape,
        boundary_rows=rows,
        geometry_m=geometry,
        depth_distance_m=None if depth is None else depth.boundary_m,
        fused_m=None if depth is None else depth.fused_m,
        fused_source=None if depth is None else depth.source,
        fusion=None if depth is None else fusion,
        free_ids=free_ids,
        free_ahead_depth_m=None if depth is None else depth.ahead_m,
        free_ahead_fused_m=None if depth is None else depth.ahead_fused_m,
        free_ahead_ended=bool(ended),
        max_distance_m=max_distance_m,
        hood_rows=int(hood),
        hood_source=hood_source,
        reason=explain_empty(
            class_map,
            camera,
            ego_available=bool(ego_available),
            free_ahead_m=ahead,
            boundary_rows=rows,
            skipped_rows=skipped,
            ignore_mask=ignore_mask,
            corridor_m=float(corridor_m),
        ),
    )


def _check_measure_inputs(
    class_map: np.ndarray, camera: RoadCamera, ego_available: object, fusion: FusionRule | None
) -> FusionRule:
    """The fusion rule to use (``FusionRule()`` for None), once the class map fits the camera.

    Raises:
        FreespaceInputError: a camera that is not a RoadCamera, a class map that is not an (H, W) integer array of
            the camera's image size, an ``ego_available`` that is not a bool, a fusion that is not a FusionRule.
    """
    if not isinstance(camera, RoadCamera):
        raise FreespaceInputError(f"camera must be a RoadCamera, got {type(camera).__name__}")
    if not isinstance(class_map, np.ndarray) or class_map.ndim != 2 or not np.issubdtype(class_map.dtype, np.integer):
        got = f"{class_map.shape} {class_map.dtype}" if isinstance(class_map, np.ndarray) else type(class_map).__name__
        raise FreespaceInputError(f"class_map must be an (H, W) integer array, got {got}")
    if class_map.shape != camera.shape:
        raise FreespaceInputError(
            f"class_map is {class_map.shape[0]} x {class_map.shape[1]} (H x W), the camera's image is "
            f"{camera.shape[0]} x {camera.shape[1]}"
        )
    if not isinstance(ego_available, bool | np.bool_):
        raise FreespaceInputError(f"ego_available must be True or False, got {ego_available!r}")
    fusion = FusionRule() if fusion is None else fusion
    if not isinstance(fusion, FusionRule):
        raise FreespaceInputError(f"fusion must be a FusionRule, got {type(fusion).__name__}")
    return fusion


@dataclass(frozen=True)
class _DepthDistances:
    """What a depth map adds to a measurement: the free distance ahead by depth and fused with the geometric one,
    and per column (W,) the boundary's ground distance by depth (NaN where a column has no boundary), fused,
    and which of the two each fused value came from."""

    ahead_m: float | None
    ahead_fused_m: float | None
    boundary_m: np.ndarray
    fused_m: np.ndarray
    source: np.ndarray

    @classmethod
    def of(
        cls,
        camera: RoadCamera,
        depth_m: np.ndarray,
        rows: np.ndarray,
        geometry: np.ndarray,
        ahead: tuple[float | None, float | None],
        fusion: FusionRule,
    ) -> _DepthDistances:
        """The distances of ``depth_m`` (H, W) metres at the boundary ``rows`` (W,) whose geometric distances are
        ``geometry`` (W,) metres, with ``ahead`` the free distance ahead (geometric, by depth)."""
        ground = depth_ground_distance(camera, depth_m)
        height, width = camera.shape
        has = rows < height
        depth_d = np.full(width, np.nan)
        depth_d[has] = ground[rows[has], np.arange(width)[has]]
        fused, source = fuse_distances(geometry, depth_d, fusion)
        return cls(ahead[1], fuse_distance(ahead[0], ahead[1], fusion), depth_d, fused, source)


def format_free_ahead(distance_m: float | None, ended: bool = True) -> str:
    """``"23.4 m"``, ``"none"`` (nothing free), or ``"at least 100.0 m"`` where the end was not seen."""
    if distance_m is None:
        return "none"
    return f"{distance_m:.1f} m" if ended else f"at least {distance_m:.1f} m"


# --------------------------------------------------------------------------------------------------- drawing


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs of a 1-D mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))


def ring_points(camera: RoadCamera, radius_m: float, samples: int = 721) -> tuple[np.ndarray, np.ndarray]:
    """Image points of the ground circle of ``radius_m`` around the point below the camera, in front of it.

    The circle X = r sin(a), Y = r cos(a) for a in (-90, 90) degrees (``samples`` angles, odd: a = 0, straight
    ahead, is the middle one), projected with :func:`~freespace.geometry.ground.ground_to_pixel`.

    Returns:
        ``(u, v)`` (samples,) float64 pixels, NaN where a point is behind the image plane.
    """
    a = np.linspace(-0.4999 * math.pi, 0.4999 * math.pi, samples)
    a[samples // 2] = 0.0
    return ground_to_pixel(camera, radius_m * np.sin(a), radius_m * np.cos(a))


def _polyline(draw: ImageDraw.ImageDraw, u: np.ndarray, v: np.ndarray, keep: np.ndarray, colour, width: int) -> None:
    for start, stop in _runs(keep):
        xy = np.rint(np.stack([u[start:stop], v[start:stop]], axis=1)).astype(np.int64)  # half to even, as round()
        pts = [tuple(p) for p in xy.tolist()]
        if len(pts) == 1:
            draw.point(pts, fill=colour)
        else:
            draw.line(pts, fill=colour, width=width)


def draw_measurement(
    image: np.ndarray,
    class_map: np.ndarray,
    measurement: FreeSpaceMeasurement,
    camera: RoadCamera,
    scheme: LabelScheme,
    *,
    ring_step_m: float = 10.0,
    max_ring_m: float = 100.0,
) -> np.ndarray:
    """A picture of a measurement: class colours, the boundary, distance rings, the free distance and a legend.

    Drawn over ``overlay(image, class_map, scheme)``: the caption "free ahead in ego lane: 23.4 m" (or "...:
    none", or "...: at least 100.0 m" where the corridor is free to the range limit, :func:`format_free_ahead`;
    measured with a depth map, followed by "; depth 22.9 m, fused 23.4 m") in the top-left corner, white on
    black; a legend naming each class colour, the boundary and the rings (top right, or below the caption where
    the caption leaves no room); distance rings every ``ring_step_m`` (ground circles around the point below
    the camera, 1 px white), each labelled "10 m", "20 m"... (:func:`ring_labels`: a ring whose label finds no
    place clear of the caption, the legend, the other rings and their labels is not drawn; rings crowding the
    horizon, closer than :data:`MIN_RING_GAP_PX` to the previous one, end the rings); and the free-space
    boundary (2 px red polyline through each column's last free row, broken where a column has none). Text is
    Pillow's default font, :func:`~freespace.core.annotate.font_size` (H / 40 pixels, at least 10).

    Args:
        image: (H, W, 3) uint8 RGB, the camera's image size.
        class_map: (H, W) uint8 ids of ``scheme``.
        measurement: from :func:`measure_free_space` on that map.
        camera: the road camera.
        scheme: the class map's scheme (``SCHEMES["default"]`` or ``SCHEMES["binary"]``), for its colours.
        ring_step_m: ring spacing, metres (> 0).
        max_ring_m: the farthest ring, metres.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    check_rgb(image)
    if image.shape[:2] != camera.shape or measurement.image_size != camera.shape:
        raise FreespaceInputError(
            f"image {image.shape[:2]}, measurement {measurement.image_size} and camera {camera.shape} sizes differ"
        )
    if isinstance(ring_step_m, bool) or not isinstance(ring_step_m, int | float) or not ring_step_m > 0:
        raise FreespaceInputError(f"ring_step_m must be a positive number of metres, got {ring_step_m!r}")
    if isinstance(max_ring_m, bool) or not isinstance(max_ring_m, int | float) or not max_ring_m > 0:
        raise FreespaceInputError(f"max_ring_m must be a positive number of metres, got {max_ring_m!r}")
    height, width = camera.shape
    picture = Image.fromarray(overlay(image, class_map, scheme))
    draw = ImageDraw.Draw(picture, "RGBA")
    font_px = font_size(height)
    # Place the words first (caption, legend, ring labels: none overlaps another), then draw lines, then words.
    placer = Placer(width, height)
    caption = _caption(measurement)
    caption_box = placer.take(label_box(4, 4, caption, font_px, pad=3))
    legend = place_legend(
        picture.size, [*class_legend(scheme, [class_map]), BOUNDARY_ENTRY, RING_ENTRY], font_px, placer
    )
    rings = ring_labels(camera, ring_step_m, max_ring_m, font_px, placer)
    for radius, _ in rings:
        u, v = ring_points(camera, radius)
        with np.errstate(invalid="ignore"):
            near = np.isfinite(u) & np.isfinite(v) & (u > -width) & (u < 2 * width) & (v > -height) & (v < 2 * height)
        _polyline(draw, u, v, near, RING_COLOUR, 1)
    rows = measurement.boundary_rows
    has = rows < height
    _polyline(draw, np.arange(width, dtype=np.float64), rows.astype(np.float64), has, BOUNDARY_COLOUR, 2)
    draw_label(draw, caption_box, caption, font_px, fill=CAPTION_COLOUR, backing=(*CAPTION_BACKGROUND, 255), pad=3)
    if legend is not None:
        paint_legend(picture, legend, font_px)
    for radius, box in rings:
        draw_label(draw, box, f"{radius:g} m", font_px, fill=RING_COLOUR)
    return np.asarray(picture, dtype=np.uint8).copy()


def ring_labels(
    camera: RoadCamera, step_m: float, max_ring_m: float, font_px: int, placer: Placer | None = None
) -> list[tuple[float, Box]]:
    """Which distance rings are drawn and where their labels go: ``[(radius in metres, label box), ...]``,
    nearest ring first.

    Rings every ``step_m`` up to ``max_ring_m``. A label ("10 m") sits just below and right of a point of its
    ring, between it and the nearer ring (farther apart in the image than the next ring out): at the
    straight-ahead point, else the visible point nearest to it, else points farther along the ring (about 1.5
    label heights apart, alternately right and left); the first place that lies in the image, crosses no ring
    line drawn (its own included) and keeps clear of every box ``placer`` holds (the caption, the legend, nearer
    rings' labels) is taken. A ring with no such place is not drawn, so every ring drawn is labelled and rings
    near the horizon thin out instead of piling up. A ring closer than :data:`MIN_RING_GAP_PX` to the previous
    one straight ahead ends the rings.

    Args:
        camera: the road camera.
        step_m, max_ring_m: ring spacing and the farthest ring, metres.
        font_px: label text size, pixels.
        placer: boxes already drawn (default: none); the labels' boxes are added to it.

    Returns:
        The rings to draw and their labels' :data:`~freespace.core.annotate.Box` in pixels: no two labels
        overlap, and no label crosses a ring drawn.
    """
    height, width = camera.shape
    placer = placer if placer is not None else Placer(width, height)
    lines = Image.new("L", (width, height), 0)  # the rings taken so far, 1 px
    pen = ImageDraw.Draw(lines)
    out: list[tuple[float, Box]] = []
    last_mid: float | None = None
    for i in range(1, math.floor(max_ring_m / step_m + 1e-9) + 1):
        radius = i * step_m
        u, v = ring_points(camera, radius)
        mid = len(u) // 2
        # Rings crowd toward the horizon: stop once the next one is closer than MIN_RING_GAP_PX straight ahead.
        if last_mid is not None and np.isfinite(v[mid]) and abs(v[mid] - last_mid) < MIN_RING_GAP_PX:
            break
        if np.isfinite(v[mid]):
            last_mid = float(v[mid])
        with np.errstate(invalid="ignore"):
            near = np.isfinite(u) & np.isfinite(v) & (u > -width) & (u < 2 * width) & (v > -height) & (v < 2 * height)
            inside = near & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
        visible = np.flatnonzero(inside)
        if not len(visible):
            continue
        trial = lines.copy()
        _polyline(ImageDraw.Draw(trial), u, v, near, 255, 1)
        mask = np.asarray(trial) > 0  # (H, W): the rings so far and this one
        label = f"{radius:g} m"
        first = int(visible[np.argmin(np.abs(visible - mid))])
        spots = _label_spots(u, v, visible, first, label, font_px)
        box = placer.place(b for b in spots if placer.inside(b) and not mask[b[1] : b[3], b[0] : b[2]].any())
        if box is not None:
            out.append((radius, box))
            _polyline(pen, u, v, near, 255, 1)
    return out


def _label_spots(u: np.ndarray, v: np.ndarray, visible: np.ndarray, first: int, label: str, font_px: int):
    """Label boxes just below and right of points of a ring, best first: at sample ``first``, then at points
    about 1.5 label heights apart along the ring, alternately right and left of it (lazily: most rings take one
    of the first few)."""
    left, top, right, bottom = label_box(0, 0, label, font_px)
    x = np.round(u[visible]).astype(np.int64)
    y = np.round(v[visible]).astype(np.int64)
    start = int(np.searchsorted(visible, first))
    step = max(1.5 * (bottom - top), 1.0)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])  # pixels along the ring
    offsets = np.stack([np.arange(64), -np.arange(64)], axis=1).reshape(-1)[1:] * step  # 0, +1, -1, +2, -2...
    spots = np.searchsorted(along, along[start] + offsets)
    spots[0] = start
    spots = spots[(spots >= 0) & (spots < len(along))]
    _, first_seen = np.unique(spots, return_index=True)
    for j in spots[np.sort(first_seen)].tolist():
        ox, oy = int(x[j]) + 3 - left, int(y[j]) + 3 - top  # the box's top-left corner 3 px right of and below
        yield (ox + left, oy + top, ox + right, oy + bottom)


def _caption(measurement: FreeSpaceMeasurement) -> str:
    """ "free ahead in ego lane: 23.4 m" (with the corridor's width where there is no ego lane, and the depth and
    fused figures where a depth map was measured)."""
    caption = f"free ahead in ego lane: {format_free_ahead(measurement.free_ahead_m, measurement.free_ahead_ended)}"
    if not measurement.ego_available:
        caption += f" ({measurement.corridor_m:g} m corridor)"
    if measurement.depth_distance_m is not None:  # measured with a depth map too: its and the fused figure
        depth_ahead, fused_ahead = measurement.free_ahead_depth_m, measurement.free_ahead_fused_m
        caption += f"; depth {'none' if depth_ahead is None else f'{depth_ahead:.1f} m'}"
        caption += f", fused {'none' if fused_ahead is None else f'{fused_ahead:.1f} m'}"
    return caption


__all__ = [
    "BOUNDARY_COLOUR",
    "DEPTH_MAX_HEIGHT_M",
    "RING_COLOUR",
    "FreeSpaceMeasurement",
    "FusionRule",
    "depth_free_ahead",
    "depth_ground_distance",
    "draw_measurement",
    "format_free_ahead",
    "fuse_distance",
    "fuse_distances",
    "measure_free_space",
    "ring_labels",
    "ring_points",
    "standard_class_map",
]
