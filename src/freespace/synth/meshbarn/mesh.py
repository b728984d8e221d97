"""Triangle meshes of named parts, built from rings of vertices: tubes, lofts, superquadrics, boxes, height fields.

Every closed surface here is wound so that ``(b - a) x (c - a)`` of a face ``(a, b, c)`` points out of the solid
(a height field: up), which :func:`~freespace.synth.meshbarn.raster.rasterize` relies on to skip faces turned
away from the camera. The builders work in any right-handed frame, metres; a rotation (det +1) keeps the winding.

The basic shape is a *ring mesh*: K rings of S vertices each, ring k+1 further along the direction of travel,
each ring wound counter-clockwise seen from ahead (looking back along the travel direction the vertices turn
the right-hand way about it). A ring may collapse to a point (a pole).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from freespace.core.errors import FreespaceInputError


@dataclass(frozen=True)
class Mesh:
    """Triangles of one or more parts.

    Attributes:
        vertices: (N, 3) float64, metres.
        faces: (M, 3) int64 vertex indices, wound outward (module notes).
        parts: (M,) int64, each face's part index into the scene's part names.
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: np.ndarray

    def __post_init__(self) -> None:
        v, f, p = self.vertices, self.faces, self.parts
        if not (isinstance(v, np.ndarray) and v.ndim == 2 and v.shape[1] == 3 and v.dtype == np.float64):
            raise FreespaceInputError(f"Mesh.vertices must be (N, 3) float64, got {getattr(v, 'shape', v)!r}")
        if not (isinstance(f, np.ndarray) and f.ndim == 2 and f.shape[1] == 3 and f.dtype == np.int64):
            raise FreespaceInputError(f"Mesh.faces must be (M, 3) int64, got {getattr(f, 'shape', f)!r}")
        if not (isinstance(p, np.ndarray) and p.shape == (f.shape[0],) and p.dtype == np.int64):
            raise FreespaceInputError(f"Mesh.parts must be ({f.shape[0]},) int64, got {getattr(p, 'shape', p)!r}")
        if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
            raise FreespaceInputError(f"Mesh.faces index vertices outside 0..{v.shape[0] - 1}")

    def transformed(self, rotation: np.ndarray, translation: Sequence[float] | np.ndarray) -> Mesh:
        """The mesh with vertices ``R v + t`` (R a (3, 3) rotation, t (3,) metres)."""
        r = np.asarray(rotation, dtype=np.float64)
        return Mesh(self.vertices @ r.T + np.asarray(translation, dtype=np.float64), self.faces, self.parts)


def merge(meshes: Sequence[Mesh]) -> Mesh:
    """One mesh holding every face of ``meshes`` (faces and parts in the order given)."""
    if not meshes:
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64))
    offsets = np.cumsum([0] + [m.vertices.shape[0] for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
        np.concatenate([m.parts for m in meshes]),
    )


def ring_mesh(rings: np.ndarray, part: int, *, cap_start: bool = True, cap_end: bool = True) -> Mesh:
    """A closed (with both caps) surface through ``rings`` (K, S, 3) (module notes: winding), part ``part``.

    Caps are fans from each end ring's centroid; leave them off where a ring is a pole.
    """
    rings = np.asarray(rings, dtype=np.float64)
    if rings.ndim != 3 or rings.shape[0] < 2 or rings.shape[1] < 3 or rings.shape[2] != 3:
        raise FreespaceInputError(f"rings must be (K >= 2, S >= 3, 3), got {rings.shape}")
    k, s, _ = rings.shape
    idx = np.arange(k * s).reshape(k, s)
    a, b = idx[:-1], np.roll(idx, -1, axis=1)[:-1]
    c, d = np.roll(idx, -1, axis=1)[1:], idx[1:]
    faces = [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    vertices = [rings.reshape(-1, 3)]
    n = k * s
    ring = np.arange(s)
    if cap_start:
        vertices.append(rings[0].mean(axis=0, keepdims=True))
        faces.append(np.stack([np.full(s, n), np.roll(ring, -1), ring], -1))
        n += 1
    if cap_end:
        vertices.append(rings[-1].mean(axis=0, keepdims=True))
        last = idx[-1]
        faces.append(np.stack([np.full(s, n), last, np.roll(last, -1)], -1))
    f = np.concatenate(faces).astype(np.int64)
    return Mesh(np.concatenate(vertices), f, np.full(f.shape[0], part, dtype=np.int64))


def _frames_along(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals n1, n2 (K, 3) with ``n1 x n2 = t`` along a polyline (parallel transport, no twist)."""
    tangents = np.gradient(points, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    t0 = tangents[0]
    helper = np.array([0.0, 0.0, 1.0]) if abs(t0[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n1 = np.empty_like(points)
    n1[0] = np.cross(helper, t0)
    n1[0] /= np.linalg.norm(n1[0])
    for i in range(1, len(points)):  # K is a few dozen: the loop is cheap and keeps the frames untwisted
        v = n1[i - 1] - tangents[i] * float(n1[i - 1] @ tangents[i])
        norm = float(np.linalg.norm(v))
        n1[i] = v / norm if norm > 1e-9 else n1[i - 1]
    n2 = np.cross(tangents, n1)
    return n1, n2


def resample_polyline(points: Sequence[Sequence[float]] | np.ndarray, max_step_m: float) -> np.ndarray:
    """The polyline with extra points so that no segment is longer than ``max_step_m`` (corners kept)."""
    p = np.asarray(points, dtype=np.float64)
    out = [p[:1]]
    for a, b in itertools.pairwise(p):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / max_step_m))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def loft(
    spine: np.ndarray,
    half_widths: np.ndarray,
    half_heights: np.ndarray,
    part: int,
    *,
    sides: int = 10,
    exponent: float = 2.0,
    up: Sequence[float] | None = None,
    caps: bool = True,
) -> Mesh:
    """A swept superellipse profile along ``spine`` (K, 3): at point k the half axes ``half_widths[k]`` (along
    n1) and ``half_heights[k]`` (along n2), ``|x/a|^e + |y/b|^e = 1`` (e = 2 an ellipse, larger: boxier).

    ``up``: n2 is the component of this direction normal to the spine (the profile's "height" axis; e.g. up for
    a neck); default parallel transport from an arbitrary start. Metres throughout.
    """
    spine = np.asarray(spine, dtype=np.float64)
    if spine.ndim != 2 or spine.shape[0] < 2 or spine.shape[1] != 3:
        raise FreespaceInputError(f"spine must be (K >= 2, 3), got {spine.shape}")
    if up is None:
        n1, n2 = _frames_along(spine)
    else:
        t = np.gradient(spine, axis=0)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        u = np.asarray(up, dtype=np.float64)
        n2 = u[None, :] - t * (t @ u)[:, None]
        n2 /= np.maximum(np.linalg.norm(n2, axis=1, keepdims=True), 1e-12)
        n1 = np.cross(n2, t)
    theta = np.linspace(0.0, 2 * math.pi, sides, endpoint=False)
    c, s = np.cos(theta), np.sin(theta)
    power = 2.0 / exponent
    px = np.sign(c) * np.abs(c) ** power  # (S,) superellipse in the profile plane
    py = np.sign(s) * np.abs(s) ** power
    a = np.asarray(half_widths, dtype=np.float64)[:, None, None]
    b = np.asarray(half_heights, dtype=np.float64)[:, None, None]
    rings = spine[:, None, :] + a * px[None, :, None] * n1[:, None, :] + b * py[None, :, None] * n2[:, None, :]
    return ring_mesh(rings, part, cap_start=caps, cap_end=caps)


def tube(
    points: Sequence[Sequence[float]] | np.ndarray,
    radius: float,
    part: int,
    *,
    sides: int = 8,
    max_step_m: float = 0.08,
) -> Mesh:
    """A round pipe of ``radius`` (metres) along the polyline ``points`` (K >= 2, 3), capped, cut into pieces
    no longer than ``max_step_m`` (short faces keep the rasteriser's bounding boxes small)."""
    p = resample_polyline(points, max_step_m)
    r = np.full(len(p), float(radius))
    return loft(p, r, r, part, sides=sides)


def superquadric(
    radii: Sequence[float], exponents: tuple[float, float], part: int, *, rings: int = 12, sides: int = 14
) -> Mesh:
    """A superquadric at the origin: semi-axes ``radii`` (x, y, z; metres), ``(e_ns, e_ew)`` its north-south
    and east-west shape exponents (1: an ellipsoid; < 1 boxier; > 1 pinched), poles on the z axis."""
    ax, ay, az = (float(r) for r in radii)
    e1, e2 = exponents
    eta = np.linspace(-math.pi / 2, math.pi / 2, rings)
    omega = np.linspace(0.0, 2 * math.pi, sides, endpoint=False)

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    ce, se = spow(np.cos(eta), e1), spow(np.sin(eta), e1)
    cw, sw = spow(np.cos(omega), e2), spow(np.sin(omega), e2)
    ring = np.stack(
        [
            ax * ce[:, None] * cw[None, :],
            ay * ce[:, None] * sw[None, :],
            az * np.broadcast_to(se[:, None], (rings, sides)),
        ],
        axis=-1,
    )
    return ring_mesh(ring, part, cap_start=False, cap_end=False)


def box(half_size: Sequence[float], part: int) -> Mesh:
    """An axis-aligned box at the origin with half extents ``half_size`` (x, y, z; metres)."""
    hx, hy, hz = (float(h) for h in half_size)
    corners = np.array([[sx * hx, sy * hy, sz * hz] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)])
    # corner index = 4 * (z > 0) + 2 * (y > 0) + (x > 0); each quad wound outward
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    faces = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads], dtype=np.int64)
    return Mesh(corners, faces, np.full(12, part, dtype=np.int64))


def height_field(xs: np.ndarray, ys: np.ndarray, heights: np.ndarray, cell_parts: np.ndarray) -> Mesh:
    """The surface ``z = heights[i, j]`` over ``(xs[j], ys[i])`` (metres, z up), wound upward; each grid cell's
    two faces get ``cell_parts[i, j]`` ((len(ys) - 1, len(xs) - 1) part indices)."""
    ny, nx = heights.shape
    if (len(ys), len(xs)) != (ny, nx) or cell_parts.shape != (ny - 1, nx - 1) or nx < 2 or ny < 2:
        raise FreespaceInputError(
            f"heights must be (len(ys), len(xs)) >= (2, 2) and cell_parts one less each way, got {heights.shape}, "
            f"{cell_parts.shape} for {len(ys)} x {len(xs)}"
        )
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.stack([gx, gy, heights], axis=-1).reshape(-1, 3).astype(np.float64)
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    parts = np.concatenate([cell_parts.reshape(-1), cell_parts.reshape(-1)]).astype(np.int64)
    return Mesh(vertices, faces.astype(np.int64), parts)


def rotation_between(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """The (3, 3) rotation turning unit direction ``a`` onto ``b`` the short way."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:  # opposite: half a turn about any axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1 + c)


def rotation_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """``Rz(rz) @ Ry(ry) @ Rx(rx)`` (radians, right hand)."""
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    r_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    r_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return r_z @ r_y @ r_x
