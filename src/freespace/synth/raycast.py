"""Ray casting of a few solid primitives, vectorised over all pixels in NumPy.

Frame: the sensor frame, metres: x right, y down, z forward, the camera at the origin. Rays leave the camera
through pixel centres with directions ``((u - cx) / fx, (v - cy) / fy, 1)`` (the convention of
:class:`~freespace.core.camera.PinholeIntrinsics`); with that unnormalised direction the ray parameter of a
hit *is* its depth z along the optical axis, not the length of the ray.

Primitives are frozen dataclasses holding plain tuples (hashable, reproducible ``repr``); each has
``intersect(origin, directions) -> t`` (the smallest positive ray parameter, ``inf`` on a miss) and
``support(direction) -> float`` (the largest ``direction . p`` over the solid, ``inf`` when unbounded), which
the renderer uses to cast only the pixels a bounded primitive can cover.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Protocol, runtime_checkable

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

IDENTITY: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

#: Hits closer than this ray parameter (metres of depth for pixel rays) are ignored: a surface through the
#: camera centre is not seen.
T_MIN = 1e-9

#: Long boxes and cylinders are cast as pieces about this long (metres; at least twice their thickness),
#: at most this many, each only over the pixels it can cover.
_PIECE_M = 0.25
_MAX_PIECES = 64


def _vec3(value: object, name: str, *, positive: bool = False) -> Vec3:
    arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise FreespaceInputError(f"{name} must be 3 finite numbers, got {value!r}")
    if positive and not np.all(arr > 0):
        raise FreespaceInputError(f"{name} must be 3 numbers > 0 (metres), got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _positive(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise FreespaceInputError(f"{name} must be a number > 0 (metres), got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise FreespaceInputError(f"{name} must be a finite number > 0 (metres), got {value!r}")
    return float(value)


def _positive_vec3(value: object, name: str) -> Vec3:
    return _vec3(value, name, positive=True)


def _rotation(value: object, name: str) -> Mat3:
    arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    if arr is None or arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise FreespaceInputError(f"{name} must be a (3, 3) rotation matrix, got {value!r}")
    if not np.allclose(arr @ arr.T, np.eye(3), atol=1e-6) or np.linalg.det(arr) < 0:
        raise FreespaceInputError(f"{name} must be orthonormal with determinant +1, got {arr.tolist()}")
    return tuple(tuple(float(v) for v in row) for row in arr)  # type: ignore[return-value]


def _check_oriented(solid: object, **sizes: Callable[[object, str], object]) -> None:
    """Check and store an oriented solid's fields, in this order: ``center``, its ``sizes`` (each by its check)
    and ``rotation`` (FreespaceInputError naming the first bad one)."""
    owner = type(solid).__name__
    for name, check in {"center": _vec3, **sizes, "rotation": _rotation}.items():
        object.__setattr__(solid, name, check(getattr(solid, name), f"{owner}.{name}"))


def axis_angle(axis: Sequence[float], angle_rad: float) -> np.ndarray:
    """Rotation matrix (3, 3) turning by ``angle_rad`` (right hand) about ``axis`` (any length > 0)."""
    a = np.asarray(axis, dtype=np.float64)
    norm = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if not (math.isfinite(norm) and norm > 0):
        raise FreespaceInputError(f"axis must be 3 finite numbers, not all 0, got {axis!r}")
    x, y, z = a / norm
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)  # Rodrigues


def frame_from_axis(z_axis: Sequence[float]) -> np.ndarray:
    """A rotation (3, 3) whose third column is ``z_axis`` normalised and whose first column is horizontal.

    "Horizontal" means perpendicular to the sensor's y (down) axis; for a vertical ``z_axis`` x is taken along
    the sensor's x instead.
    """
    z = np.asarray(z_axis, dtype=np.float64)
    norm = float(np.linalg.norm(z)) if z.shape == (3,) else 0.0
    if not (math.isfinite(norm) and norm > 0):
        raise FreespaceInputError(f"axis must be 3 finite numbers, not all 0, got {z_axis!r}")
    z = z / norm
    x = np.array([z[2], 0.0, -z[0]])  # e_y x z: horizontal and perpendicular to z
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _to_local(
    center: Vec3, rotation: Mat3, origin: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and directions (N, 3) in the primitive's frame: ``R^T (p - c)`` (rows: ``(p - c) @ R``)."""
    r = np.asarray(rotation)
    return (origin - np.asarray(center)) @ r, directions @ r


@runtime_checkable
class Primitive(Protocol):
    """A solid (or an infinite plane) that rays can hit; sensor frame, metres."""

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Smallest ray parameter ``t > T_MIN`` with ``origin + t * direction`` on the surface.

        Args:
            origin: (3,) float64, metres.
            directions: (N, 3) float64, not necessarily unit length.

        Returns:
            (N,) float64, ``inf`` where the ray misses.
        """
        ...

    def support(self, direction: np.ndarray) -> float:
        """``max(direction . p)`` over the solid's points p (metres x |direction|); ``inf`` if unbounded."""
        ...


@dataclass(frozen=True)
class Plane:
    """Infinite plane through ``point`` with normal ``normal`` (any length > 0; stored unit length)."""

    point: Vec3
    normal: Vec3

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec3(self.point, "Plane.point"))
        n = np.asarray(_vec3(self.normal, "Plane.normal"))
        norm = float(np.linalg.norm(n))
        if norm == 0:
            raise FreespaceInputError("Plane.normal must not be (0, 0, 0)")
        object.__setattr__(self, "normal", _vec3(n / norm, "Plane.normal"))

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        n = np.asarray(self.normal)
        denom = directions @ n
        dist = float(n @ (np.asarray(self.point) - origin))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = dist / denom
        return np.where(np.isfinite(t) & (t > T_MIN), t, np.inf)

    def support(self, direction: np.ndarray) -> float:
        return math.inf


@dataclass(frozen=True)
class Box:
    """Oriented box: ``center`` (m), ``half_size`` (m, > 0, along the box's own axes), ``rotation`` (3, 3).

    ``rotation``'s columns are the box axes in the sensor frame (a point's box coordinates are
    ``R^T (p - center)``).
    """

    center: Vec3
    half_size: Vec3
    rotation: Mat3 = IDENTITY

    def __post_init__(self) -> None:
        _check_oriented(self, half_size=_positive_vec3)

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        o, d = _to_local(self.center, self.rotation, origin, directions)
        h = np.asarray(self.half_size)
        # Slab method; a zero component becomes a tiny one so 1/d is a huge number of the right sign.
        d = np.where(d == 0.0, 1e-300, d)
        inv = 1.0 / d  # (N, 3)
        t1 = (-h - o) * inv
        t2 = (h - o) * inv
        t_near = np.minimum(t1, t2).max(axis=1)
        t_far = np.maximum(t1, t2).min(axis=1)
        t = np.where(t_near > T_MIN, t_near, t_far)  # inside the box: the exit point
        return np.where((t_near <= t_far) & (t > T_MIN), t, np.inf)

    def support(self, direction: np.ndarray) -> float:
        local = np.asarray(direction, dtype=np.float64) @ np.asarray(self.rotation)
        return float(np.asarray(self.center) @ direction + np.abs(local) @ np.asarray(self.half_size))


@dataclass(frozen=True)
class Ellipsoid:
    """Ellipsoid: ``center`` (m), semi-axes ``radii`` (m, > 0, along the rotation's columns), ``rotation``."""

    center: Vec3
    radii: Vec3
    rotation: Mat3 = IDENTITY

    def __post_init__(self) -> None:
        _check_oriented(self, radii=_positive_vec3)

    @classmethod
    def sphere(cls, center: Sequence[float], radius: float) -> Ellipsoid:
        """A sphere of ``radius`` metres about ``center``."""
        r = _positive(radius, "sphere radius")
        return cls(center=tuple(center), radii=(r, r, r))  # type: ignore[arg-type]

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        o, d = _to_local(self.center, self.rotation, origin, directions)
        inv_r = 1.0 / np.asarray(self.radii)
        o, d = o * inv_r, d * inv_r  # now a unit sphere
        a = np.einsum("ij,ij->i", d, d)
        b = d @ o  # half the linear coefficient
        c = float(o @ o) - 1.0
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            sq = np.sqrt(disc)
        t0 = (-b - sq) / a
        t1 = (-b + sq) / a
        t = np.where(t0 > T_MIN, t0, t1)  # camera inside: the far root
        return np.where((disc >= 0) & (t > T_MIN), t, np.inf)

    def support(self, direction: np.ndarray) -> float:
        local = np.asarray(direction, dtype=np.float64) @ np.asarray(self.rotation)
        return float(np.asarray(self.center) @ direction + np.linalg.norm(local * np.asarray(self.radii)))


@dataclass(frozen=True)
class Cylinder:
    """Capped circular cylinder: ``center``, ``radius``, ``half_length`` (m) along the rotation's z column.

    Use :meth:`between` to make one from its two end points.
    """

    center: Vec3
    radius: float
    half_length: float
    rotation: Mat3 = IDENTITY

    def __post_init__(self) -> None:
        _check_oriented(self, radius=_positive, half_length=_positive)

    @classmethod
    def between(cls, p0: Sequence[float], p1: Sequence[float], radius: float) -> Cylinder:
        """The cylinder of ``radius`` metres whose cap centres are ``p0`` and ``p1`` (metres, distinct)."""
        a = np.asarray(_vec3(p0, "Cylinder p0"))
        b = np.asarray(_vec3(p1, "Cylinder p1"))
        length = float(np.linalg.norm(b - a))
        if length == 0:
            raise FreespaceInputError(f"Cylinder end points must differ, got {p0!r} twice")
        return cls(
            center=tuple((a + b) / 2),
            radius=radius,
            half_length=length / 2,  # type: ignore[arg-type]
            rotation=frame_from_axis(b - a),  # type: ignore[arg-type]
        )

    @property
    def axis(self) -> Vec3:
        """Unit axis direction in the sensor frame."""
        r = self.rotation
        return (r[0][2], r[1][2], r[2][2])

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        o, d = _to_local(self.center, self.rotation, origin, directions)
        r2, h = self.radius**2, self.half_length
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
        ox, oy, oz = o
        best = np.full(d.shape[0], np.inf)
        # Side: (ox + t dx)^2 + (oy + t dy)^2 = r^2 with |oz + t dz| <= h.
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy  # half the linear coefficient
        c = ox * ox + oy * oy - r2
        disc = b * b - a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            sq = np.sqrt(disc)
            for sign in (-1.0, 1.0):
                t = (-b + sign * sq) / a
                ok = (disc >= 0) & (a > 0) & (t > T_MIN) & (np.abs(oz + t * dz) <= h)
                best = np.where(ok & (t < best), t, best)
            # Caps: oz + t dz = +-h with (ox + t dx)^2 + (oy + t dy)^2 <= r^2.
            for cap in (-h, h):
                t = (cap - oz) / dz
                px, py = ox + t * dx, oy + t * dy
                ok = np.isfinite(t) & (t > T_MIN) & (px * px + py * py <= r2)
                best = np.where(ok & (t < best), t, best)
        return best

    def support(self, direction: np.ndarray) -> float:
        n = np.asarray(direction, dtype=np.float64)
        along = float(n @ np.asarray(self.axis))
        across = math.sqrt(max(float(n @ n) - along * along, 0.0))
        return float(np.asarray(self.center) @ n + self.half_length * abs(along) + self.radius * across)


@dataclass(frozen=True)
class Scene:
    """Primitives in the sensor frame (metres) with a name each and read-only facts about how they were drawn.

    Attributes:
        primitives: the solids and planes; where two are hit at the same depth the earlier one wins.
        names: one label per primitive (default: the class name in lower case).
        info: numbers describing the scene (e.g. ``fence_distance_m``); a read-only mapping.
    """

    primitives: tuple[Primitive, ...]
    names: tuple[str, ...] = ()
    info: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        prims = tuple(self.primitives)
        for i, p in enumerate(prims):
            if not isinstance(p, Primitive):
                raise FreespaceInputError(
                    f"Scene primitive {i} must be a Plane, Box, Ellipsoid or Cylinder, got {type(p).__name__}"
                )
        names = tuple(self.names) or tuple(type(p).__name__.lower() for p in prims)
        if len(names) != len(prims):
            raise FreespaceInputError(f"Scene has {len(prims)} primitives but {len(names)} names")
        object.__setattr__(self, "primitives", prims)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))


def pixel_rays(intrinsics: PinholeIntrinsics) -> np.ndarray:
    """Ray directions through every pixel centre: (H, W, 3) float64, ``((u - cx)/fx, (v - cy)/fy, 1)``."""
    h, w = _image_size(intrinsics)
    out = np.empty((h, w, 3), dtype=np.float64)
    out[..., 0] = ((np.arange(w) - intrinsics.cx) / intrinsics.fx)[None, :]
    out[..., 1] = ((np.arange(h) - intrinsics.cy) / intrinsics.fy)[:, None]
    out[..., 2] = 1.0
    return out


def cast_rays(
    primitives: Sequence[Primitive], directions: np.ndarray, origin: Sequence[float] = (0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray among ``primitives``.

    Args:
        primitives: solids and planes, sensor frame, metres.
        directions: (N, 3) float64 ray directions (any length > 0).
        origin: (3,) ray origin, metres.

    Returns:
        t: (N,) float64 ray parameter of the nearest hit (``inf`` on a miss); for directions with z = 1 from
        the camera centre, the depth z in metres.
        index: (N,) int64 index of the primitive hit, -1 on a miss.
    """
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise FreespaceInputError(f"directions must be (N, 3), got {d.shape}")
    o = np.asarray(_vec3(origin, "origin"))
    best = np.full(d.shape[0], np.inf)
    index = np.full(d.shape[0], -1, dtype=np.int64)
    for k, prim in enumerate(primitives):
        t = prim.intersect(o, d)
        closer = t < best
        best[closer] = t[closer]
        index[closer] = k
    return best, index


def _image_size(intrinsics: PinholeIntrinsics) -> tuple[int, int]:
    if not isinstance(intrinsics, PinholeIntrinsics):
        raise FreespaceInputError(f"intrinsics must be PinholeIntrinsics, got {type(intrinsics).__name__}")
    if intrinsics.width <= 0 or intrinsics.height <= 0:
        raise FreespaceInputError(
            f"intrinsics must give the image size to render, got {intrinsics.width}x{intrinsics.height}"
        )
    return intrinsics.height, intrinsics.width


def _pixel_window(prim: Primitive, intrinsics: PinholeIntrinsics) -> tuple[int, int, int, int] | None:
    """Rows v0:v1 and columns u0:u1 that can see ``prim`` (conservative), or None when none can.

    The solid lies in its axis-aligned bounding box, cut at z = T_MIN (no hit is nearer); the projection of
    that box lies in the hull of its projected corners. An unbounded primitive gets the whole image.
    """
    h, w = intrinsics.height, intrinsics.width
    eye = np.eye(3)
    hi = np.array([prim.support(eye[i]) for i in range(3)])
    lo = np.array([-prim.support(-eye[i]) for i in range(3)])
    if not (np.all(np.isfinite(hi)) and np.all(np.isfinite(lo))):
        return (0, h, 0, w)
    if hi[2] <= T_MIN:
        return None  # wholly behind the camera
    xs = np.array([lo[0], hi[0]])[:, None]
    ys = np.array([lo[1], hi[1]])[:, None]
    zs = np.array([max(lo[2], T_MIN), hi[2]])[None, :]
    us = intrinsics.fx * xs / zs + intrinsics.cx  # extremes of x / z over the box: at its corners
    vs = intrinsics.fy * ys / zs + intrinsics.cy
    u0, u1 = max(math.floor(us.min()) - 1, 0), min(math.ceil(us.max()) + 2, w)
    v0, v1 = max(math.floor(vs.min()) - 1, 0), min(math.ceil(vs.max()) + 2, h)
    if u0 >= u1 or v0 >= v1:
        return None
    return v0, v1, u0, u1


def _pieces(prim: Primitive) -> list[Primitive]:
    """Shorter solids whose union is ``prim``, so that a long rail or post is cast only near its image.

    From outside a solid the first hit on a union of pieces is the first hit on the whole (the cuts lie
    inside it); so a solid that contains the camera is not cut.
    """
    if isinstance(prim, Cylinder):
        length, across = 2 * prim.half_length, 2 * prim.radius
    elif isinstance(prim, Box):
        sizes = sorted(prim.half_size)
        length, across = 2 * sizes[2], 2 * sizes[1]
    else:
        return [prim]
    n = min(math.ceil(length / max(2 * across, _PIECE_M)), _MAX_PIECES)
    if n <= 1:
        return [prim]
    rot = np.asarray(prim.rotation)
    centre = np.asarray(prim.center)
    if isinstance(prim, Cylinder):
        axis, half = rot[:, 2], prim.half_length
        inside = (
            abs(float(-centre @ axis)) <= half
            and float(np.linalg.norm(-centre - (-centre @ axis) * axis)) <= prim.radius
        )
    else:
        k = int(np.argmax(prim.half_size))
        axis, half = rot[:, k], prim.half_size[k]
        inside = bool(np.all(np.abs(-centre @ rot) <= np.asarray(prim.half_size)))
    if inside:
        return [prim]
    step = 2 * half / n
    offsets = -half + step * (np.arange(n) + 0.5)
    if isinstance(prim, Cylinder):
        return [
            Cylinder(
                center=tuple(centre + o * axis),
                radius=prim.radius,
                half_length=step / 2,  # type: ignore[arg-type]
                rotation=prim.rotation,
            )
            for o in offsets
        ]
    sizes_k = list(prim.half_size)
    sizes_k[k] = step / 2
    return [
        Box(
            center=tuple(centre + o * axis),
            half_size=tuple(sizes_k),  # type: ignore[arg-type]
            rotation=prim.rotation,
        )
        for o in offsets
    ]


def render_scene_ids(scene: Scene, intrinsics: PinholeIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Ideal depth and the primitive seen at every pixel.

    Args:
        scene: primitives in the sensor frame, metres.
        intrinsics: pinhole intrinsics with the image size (width, height > 0).

    Returns:
        depth: (H, W) float64, depth z along the optical axis in metres, ``inf`` where nothing is hit.
        ids: (H, W) int16 index into ``scene.primitives`` (and ``scene.names``), -1 where nothing is hit.
    """
    if not isinstance(scene, Scene):
        raise FreespaceInputError(f"scene must be a Scene, got {type(scene).__name__}")
    h, w = _image_size(intrinsics)
    if len(scene.primitives) > np.iinfo(np.int16).max:
        raise FreespaceInputError(f"a Scene can have at most 32767 primitives, got {len(scene.primitives)}")
    ax = (np.arange(w) - intrinsics.cx) / intrinsics.fx  # (W,)
    ay = (np.arange(h) - intrinsics.cy) / intrinsics.fy  # (H,)
    depth = np.full((h, w), np.inf)
    ids = np.full((h, w), -1, dtype=np.int16)
    origin = np.zeros(3)
    for k, whole in enumerate(scene.primitives):
        for prim in _pieces(whole):
            window = _pixel_window(prim, intrinsics)
            if window is None:
                continue
            v0, v1, u0, u1 = window
            dirs = np.empty((v1 - v0, u1 - u0, 3))
            dirs[..., 0] = ax[None, u0:u1]
            dirs[..., 1] = ay[v0:v1, None]
            dirs[..., 2] = 1.0
            t = prim.intersect(origin, dirs.reshape(-1, 3)).reshape(v1 - v0, u1 - u0)
            sub_d, sub_i = depth[v0:v1, u0:u1], ids[v0:v1, u0:u1]  # views
            closer = t < sub_d
            sub_d[closer] = t[closer]
            sub_i[closer] = k
    return depth, ids


def render_scene(scene: Scene, intrinsics: PinholeIntrinsics) -> np.ndarray:
    """Ideal depth of ``scene``: (H, W) float64, z (metres) along the optical axis, ``inf`` on a miss."""
    return render_scene_ids(scene, intrinsics)[0]
