"""Flat-ground inverse perspective: pixels <-> points on the road plane, exactly (no small-angle approximation).

The road is the plane Z = 0 of the road frame, the camera centre at (0, 0, h) (frames and angle signs:
:mod:`freespace.geometry.camera`). Pixel (u, v) has the camera ray ``d_cam = ((u - cx) / fx, (v - cy) / fy, 1)``,
in road coordinates ``d = R @ d_cam``; it meets the road at ``t = h / (-d_Z)`` when it points down (``d_Z < 0``),
at ``(X, Y) = t * (d_X, d_Y)``. A ray with ``d_Z >= 0`` (a pixel at or above the horizon) never meets the road:
every function here returns NaN for it, never a large or negative number.

With roll the horizon is a line across the image, not a row (:func:`horizon_row`).

Distances are metres in the road frame: **longitudinal** Y (forward, along the road frame's Y axis, measured
from the point below the camera) and **lateral** X (right of the camera).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import MAX_PITCH_DEG, RoadCamera

#: A ray is taken as meeting the road only when it points down by more than this (road-frame d_Z of a ray whose
#: camera z component is 1): a ray 1e-12 below the horizon meets the road 1e12 h away, beyond any use.
_MIN_DOWN = 1e-12


class GroundDistance(NamedTuple):
    """Road-plane coordinates of every pixel centre, metres, NaN at or above the horizon.

    Attributes:
        longitudinal: (H, W) float64, Y forward.
        lateral: (H, W) float64, X right.
    """

    longitudinal: np.ndarray
    lateral: np.ndarray


def _check_camera(camera: object) -> RoadCamera:
    if not isinstance(camera, RoadCamera):
        raise FreespaceInputError(f"camera must be a RoadCamera, got {type(camera).__name__}")
    return camera


def _as_float_array(value: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FreespaceInputError(f"{name} must be numbers (array-like), got {type(value).__name__}") from None
    return arr


def _rays(camera: RoadCamera, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Road-frame ray components (d_X, d_Y, d_Z) of pixels (u, v), broadcast, for a camera z component of 1."""
    k = camera.intrinsics
    x = (u - k.cx) / k.fx
    y = (v - k.cy) / k.fy
    r = camera.rotation
    return (
        r[0, 0] * x + r[0, 1] * y + r[0, 2],
        r[1, 0] * x + r[1, 1] * y + r[1, 2],
        r[2, 0] * x + r[2, 1] * y + r[2, 2],
    )


def _intersect(
    camera: RoadCamera, u: np.ndarray, v: np.ndarray, max_distance_m: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    d_x, d_y, d_z = _rays(camera, u, v)
    down = d_z < -_MIN_DOWN
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(down, camera.height_m / np.where(down, -d_z, 1.0), np.nan)
    lateral, longitudinal = t * d_x, t * d_y
    if max_distance_m is not None:
        far = ~(longitudinal <= max_distance_m)
        lateral = np.where(far, np.nan, lateral)
        longitudinal = np.where(far, np.nan, longitudinal)
    return lateral, longitudinal


def _check_max_distance(max_distance_m: float | None) -> float | None:
    if max_distance_m is None:
        return None
    if isinstance(max_distance_m, bool) or not isinstance(max_distance_m, int | float) or not max_distance_m > 0:
        raise FreespaceInputError(f"max_distance_m must be a positive number of metres or None, got {max_distance_m!r}")
    return float(max_distance_m)


def ground_distance(camera: RoadCamera, max_distance_m: float | None = None) -> GroundDistance:
    """Road-plane position of every pixel centre.

    Args:
        camera: the road camera; its image size gives H and W.
        max_distance_m: longitudinal distances beyond this (metres) become NaN too; None keeps them all (pixels
            just below the horizon map to thousands of metres: correct for a flat plane, rarely useful).

    Returns:
        :class:`GroundDistance` ``(longitudinal (H, W), lateral (H, W))``, float64 metres; NaN for pixels at or
        above the horizon (no ground intersection) and beyond ``max_distance_m``.
    """
    camera = _check_camera(camera)
    max_distance_m = _check_max_distance(max_distance_m)
    height, width = camera.shape
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    lateral, longitudinal = _intersect(camera, u, v, max_distance_m)
    return GroundDistance(longitudinal=longitudinal, lateral=lateral)


def ground_inverse_depth(camera: RoadCamera, size: Sequence[int] | None = None) -> np.ndarray:
    """Inverse depth of the flat road at every pixel centre: the ground prior of a calibrated camera.

    Pixel (u, v)'s ray ``t * d_cam`` (camera z component 1) meets the road at ``t = h / (-d_Z)``, and its depth
    along the optical axis is ``z = t``; so ``1 / z = max(0, -d_Z) / h``, affine in (u, v) below the horizon and
    0 at or above it (no ground there: "infinitely far", never a negative or huge number). Being affine, it
    survives bilinear resizing, cropping and mirroring of the image exactly, which is what lets a depth network
    take it as a second input (``freespace.models.depthnet``, ``ground_prior``).

    Args:
        camera: the road camera; its image size is the frame's.
        size: (h, w) of a resized copy of the whole frame (the field of view kept): the map is evaluated at the
            resized pixel centres, ``u_src = (u + 0.5) * W / w - 0.5`` (and alike for v), as a bilinear resize
            samples; None: the camera's own (H, W).

    Returns:
        (h, w) float32, 1 / metres; 0 at or above the horizon.
    """
    camera = _check_camera(camera)
    height, width = camera.shape
    if size is None:
        h, w = height, width
    else:
        if (
            not isinstance(size, tuple | list)
            or len(size) != 2
            or not all(isinstance(n, int | np.integer) and not isinstance(n, bool) and n >= 1 for n in size)
        ):
            raise FreespaceInputError(f"size must be (height, width), two integers >= 1, got {size!r}")
        h, w = int(size[0]), int(size[1])
    v = (np.arange(h, dtype=np.float64) + 0.5) * (height / h) - 0.5
    u = (np.arange(w, dtype=np.float64) + 0.5) * (width / w) - 0.5
    _, _, d_z = _rays(camera, u[None, :], v[:, None])
    return (np.maximum(-d_z, 0.0) / camera.height_m).astype(np.float32)


def pixel_to_ground(camera: RoadCamera, u: object, v: object) -> tuple[np.ndarray, np.ndarray]:
    """Where the rays of pixels (u, v) meet the road.

    Args:
        camera: the road camera.
        u, v: pixel coordinates (columns, rows; any broadcastable shapes; fractional allowed, pixel centres at
            integers). Pixels outside the image are computed all the same.

    Returns:
        ``(X, Y)``: lateral and longitudinal road coordinates, metres, float64 of the broadcast shape; NaN where
        the ray does not point below the horizon. The order matches :func:`ground_to_pixel`'s arguments, so
        ``ground_to_pixel(camera, *pixel_to_ground(camera, u, v))`` gives (u, v) back.
    """
    camera = _check_camera(camera)
    return _intersect(camera, _as_float_array(u, "u"), _as_float_array(v, "v"))


def ground_to_pixel(camera: RoadCamera, X: object, Y: object) -> tuple[np.ndarray, np.ndarray]:
    """Project road points (X, Y, 0) into the image.

    Args:
        camera: the road camera.
        X, Y: lateral (right) and longitudinal (forward) road coordinates, metres, broadcastable shapes.

    Returns:
        ``(u, v)`` pixel coordinates, float64 of the broadcast shape, not clipped to the image; NaN for points
        at or behind the camera's image plane (camera z <= 0). Every road point in front of the camera projects
        below the horizon.
    """
    camera = _check_camera(camera)
    x = _as_float_array(X, "X")
    y = _as_float_array(Y, "Y")
    r = camera.rotation  # road from camera; camera from road is r.T
    z_rel = -camera.height_m
    cam = [r[0, i] * x + r[1, i] * y + r[2, i] * z_rel for i in range(3)]
    k = camera.intrinsics
    in_front = cam[2] > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(in_front, cam[2], np.nan)
        return k.cx + k.fx * cam[0] / z, k.cy + k.fy * cam[1] / z


def horizon_row(camera: RoadCamera, u: object) -> np.ndarray:
    """Image row of the horizon at column(s) u (fractional, pixels).

    The horizon is where a ray is parallel to the road: ``cos(p) sin(r) x + cos(p) cos(r) y + sin(p) = 0`` with
    ``x = (u - cx) / fx``, ``y = (v - cy) / fy`` (p pitch, r roll; yaw does not move it), a straight line::

        v = cy - fy * (tan(p) / cos(r) + tan(r) * (u - cx) / fx)

    Pixels with ``v <= horizon_row(u)`` are at or above it and have no ground point. With roll > 0 (right side
    down) the horizon rises toward the right of the image.

    Returns:
        float64 array of u's shape.
    """
    camera = _check_camera(camera)
    k = camera.intrinsics
    uu = _as_float_array(u, "u")
    p, r = camera.pitch_rad, camera.roll_rad
    return k.cy - k.fy * (math.tan(p) / math.cos(r) + math.tan(r) * (uu - k.cx) / k.fx)


@dataclass(frozen=True)
class PitchErrorRow:
    """How a pitch error moves the flat-ground distance of a road point straight ahead.

    Attributes:
        distance_m: the true longitudinal distance, metres (point at X = 0, Y = distance_m).
        row_px: its image row with the true pitch, pixels (may lie outside the image).
        error_deg: the pitch error, degrees.
        estimate_plus_m: distance estimated with pitch = true + error (the camera believed to look further
            down): nearer than the truth; inf when that makes the ray miss the road.
        estimate_minus_m: distance estimated with pitch = true - error: farther; inf when the ray would be at or
            above the believed horizon.
        delta_plus_m, delta_minus_m: estimate - truth, metres (< 0: metres lost, > 0: metres gained).
    """

    distance_m: float
    row_px: float
    error_deg: float
    estimate_plus_m: float
    estimate_minus_m: float
    delta_plus_m: float
    delta_minus_m: float


def pitch_error_sensitivity(
    camera: RoadCamera, distances: Sequence[float] = (10.0, 30.0, 50.0), error_deg: float = 1.0
) -> tuple[PitchErrorRow, ...]:
    """Metres lost or gained at each true distance when the pitch is off by ±``error_deg``.

    A road point at distance Y straight ahead is seen ``atan(h / Y)`` below the horizon, i.e. at the ray angle
    ``theta + atan((v - cy) / fy)`` below the horizontal for pitch theta (roll 0), so the flat-ground distance of
    row v is ``Y = h / tan(theta + atan((v - cy) / fy))``. Believing the pitch is ``theta + e`` turns the same row
    into ``Y' = h / tan(atan(h / Y) + e)``: the error grows roughly with ``Y^2 e / h`` (its derivative at
    e = 0 is ``-(h^2 + Y^2) / h``), and is asymmetric: a pitch believed too small (e < 0) pushes far points
    toward the horizon, to infinity once ``e <= -atan(h / Y)``. The closed form does not depend on fy or on the
    true pitch; it is computed here through the exact projection (:func:`ground_to_pixel`, then
    :func:`pixel_to_ground` with the perturbed pitch), so it holds with roll and yaw as well.

    Args:
        camera: the camera with its true pose.
        distances: true longitudinal distances, metres (> 0).
        error_deg: the pitch error, degrees (> 0; both signs are reported).

    Returns:
        One :class:`PitchErrorRow` per distance, in order.

    Raises:
        FreespaceInputError: distances not positive finite, error not positive, or a perturbed pitch beyond
            :data:`~freespace.geometry.camera.MAX_PITCH_DEG`.
    """
    camera = _check_camera(camera)
    if isinstance(error_deg, bool) or not isinstance(error_deg, int | float) or not 0 < error_deg < 90:
        raise FreespaceInputError(f"error_deg must be a number in (0, 90) degrees, got {error_deg!r}")
    dist = _as_float_array(distances, "distances")
    if dist.ndim != 1 or dist.size == 0 or not (np.isfinite(dist) & (dist > 0)).all():
        raise FreespaceInputError(f"distances must be a non-empty list of positive metres, got {distances!r}")
    e = math.radians(error_deg)
    perturbed = []
    for sign in (1.0, -1.0):
        pitch = camera.pitch_rad + sign * e
        if abs(pitch) >= math.radians(MAX_PITCH_DEG):
            raise FreespaceInputError(
                f"pitch {math.degrees(camera.pitch_rad):.3g} {'+-'[sign < 0]} {error_deg} degrees is beyond "
                f"the {MAX_PITCH_DEG:g} degree limit"
            )
        perturbed.append(replace(camera, pitch_rad=pitch))
    u, v = ground_to_pixel(camera, np.zeros_like(dist), dist)
    estimates = []
    for cam in perturbed:
        _, y = pixel_to_ground(cam, u, v)
        estimates.append(np.where(np.isnan(y), np.inf, y))
    return tuple(
        PitchErrorRow(
            distance_m=float(d),
            row_px=float(vv),
            error_deg=float(error_deg),
            estimate_plus_m=float(ep),
            estimate_minus_m=float(em),
            delta_plus_m=float(ep - d),
            delta_minus_m=float(em - d),
        )
        for d, vv, ep, em in zip(dist, v, estimates[0], estimates[1], strict=True)
    )


def format_pitch_sensitivity(rows: Sequence[PitchErrorRow]) -> str:
    """A plain-text table of :func:`pitch_error_sensitivity` rows (metres, one decimal)."""
    lines = ["distance_m  row_px  error_deg  est(+e)_m  delta(+e)_m  est(-e)_m  delta(-e)_m"]
    for r in rows:
        lines.append(
            f"{r.distance_m:10.1f}  {r.row_px:6.1f}  {r.error_deg:9.2f}  {r.estimate_plus_m:9.1f}  "
            f"{r.delta_plus_m:+11.1f}  {r.estimate_minus_m:9.1f}  {r.delta_minus_m:+11.1f}"
        )
    return "\n".join(lines)


__all__ = [
    "GroundDistance",
    "PitchErrorRow",
    "format_pitch_sensitivity",
    "ground_distance",
    "ground_to_pixel",
    "horizon_row",
    "pitch_error_sensitivity",
    "pixel_to_ground",
]
