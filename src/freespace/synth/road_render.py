"""Render a :class:`~freespace.synth.road_scene.RoadScene` by ray casting, vectorised over all pixels in NumPy.

Every pixel casts one ray through its centre (direction ``((u - cx) / fx, (v - cy) / fy, 1)`` in the camera frame,
so the ray parameter of a hit is its depth along the optical axis). Rays are intersected analytically with

* the ground plane y = 0 (depth ``h / d_y``), whose material and drivable label come from the hit's road
  coordinates (s, d): lateral bands, painted lines, a crossing street;
* road-following walls (kerb faces, barriers, guard rails, tree lines): a wall at constant ``d`` is a vertical
  circular cylinder (a plane on a straight road), a quadratic in the depth;
* the parts of objects and scenery (boxes, cylinders, wheels, cones, ellipsoids), each only over the pixels of
  its projected bounding box.

The nearest hit wins (a z-buffer). Shading is linear RGB radiance: albedo times sun (with ground shadows cast by
boxes, trees and walls) and sky light, plus point lights at night, emissive lamps and windows, sky reflections on
glass and wet roads, and haze with distance. :mod:`freespace.synth.road_post` turns it into a camera image.

Textures are value noise hashed from world coordinates (stable under camera motion); fine octaves fade out where
a pixel's ground footprint is larger than their wavelength, and painted lines are box-filtered over the footprint,
so far road does not alias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from freespace.synth.road_scene import ALTERNATIVE, BACKGROUND, DIRECT, Part, Road, RoadScene, Wall

F32 = np.float32
#: Hits nearer than this depth (metres) are ignored (the camera's own glass).
NEAR = 0.3
#: Kinds of surface in :attr:`Hits.kind`.
SKY, GROUND, WALL, PART = 0, 1, 2, 3

_MATERIAL_ALBEDO = {
    "shoulder": (1.08, 1.08, 1.08),
    "gutter": (0.26, 0.255, 0.25),
    "sidewalk": (0.3, 0.29, 0.28),
    "grass": (0.05, 0.085, 0.03),
    "dirt": (0.16, 0.13, 0.095),
    "gravel": (0.2, 0.19, 0.17),
}
_MARK = {"white": (0.62, 0.62, 0.6), "yellow": (0.62, 0.42, 0.07)}


# --- noise ---


def _hash(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Integer lattice (any int arrays) -> uniform float32 in [0, 1), a fixed function of (ix, iy, seed)."""
    h = ix.astype(np.uint32) * np.uint32(0x8DA6B343) ^ iy.astype(np.uint32) * np.uint32(0xD8163841)
    h ^= np.uint32((seed * 0x9E3779B1) & 0xFFFFFFFF)
    h ^= h >> np.uint32(13)
    h *= np.uint32(0x5BD1E995)
    h ^= h >> np.uint32(15)
    return (h >> np.uint32(8)).astype(F32) * F32(1.0 / (1 << 24))


def value_noise(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1) at float coordinates x, y (same shape), lattice spacing 1."""
    fx, fy = np.floor(x), np.floor(y)
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    tx, ty = (x - fx).astype(F32), (y - fy).astype(F32)
    tx = tx * tx * (3 - 2 * tx)
    ty = ty * ty * (3 - 2 * ty)
    a = _hash(ix, iy, seed)
    b = _hash(ix + 1, iy, seed)
    c = _hash(ix, iy + 1, seed)
    d = _hash(ix + 1, iy + 1, seed)
    top = a + (b - a) * tx
    return top + ((c + (d - c) * tx) - top) * ty


def fbm(x: np.ndarray, y: np.ndarray, seed: int, octaves: int, footprint: np.ndarray | float = 0.0) -> np.ndarray:
    """Fractal noise in about [-0.5, 0.5]: octaves of doubling frequency and halving amplitude from wavelength 1.

    Octaves whose wavelength is below ~2 ``footprint`` (same units as x, y; a pixel's size on the surface) fade out,
    which keeps far textures from aliasing.
    """
    out = np.zeros(np.shape(x), dtype=F32)
    amp, freq = 0.5, 1.0
    fp = np.asarray(footprint, dtype=F32)
    for o in range(octaves):
        fade = np.clip(2.0 - 2.0 * fp * F32(freq), 0.0, 1.0).astype(F32) if fp.ndim or fp > 0 else F32(1.0)
        out += F32(amp) * fade * (value_noise(x * freq, y * freq, seed + 7919 * o) - F32(0.5))
        amp *= 0.5
        freq *= 2.0
    return out


def _stripe(dist: np.ndarray, half_width: float, footprint: np.ndarray) -> np.ndarray:
    """Coverage 0..1 of a stripe |dist| < half_width, box-filtered over a pixel footprint (same units)."""
    fp = np.maximum(footprint, F32(1e-4))
    return np.clip((F32(half_width) - np.abs(dist)) / fp + F32(0.5), 0.0, 1.0).astype(F32) * np.minimum(
        F32(1.0), F32(2 * half_width) / fp
    ).clip(0.0, 1.0)


# --- ray set-up ---


@dataclass
class Hits:
    """Per-pixel z-buffer, (H, W) each.

    Attributes:
        t: depth of the nearest hit along the optical axis, metres (inf: none).
        kind: SKY, GROUND, WALL or PART.
        index: the wall or part index.
        face: box face (0..5: -x, +x, -y, +y, -z, +z), 6 side of a round solid, 7 a cap.
        local: (H, W, 3) hit point in the part's own frame, metres (walls: s, y, 0).
        t_scenery: depth of the nearest wall or scenery part (objects left out), metres: for the road hidden by
            objects.
    """

    t: np.ndarray
    kind: np.ndarray
    index: np.ndarray
    face: np.ndarray
    local: np.ndarray
    t_scenery: np.ndarray


def pixel_directions(scene: RoadScene) -> np.ndarray:
    """(H, W, 3) float32 world ray directions (camera-frame z component 1: the ray parameter is depth)."""
    cam = scene.camera
    u = (np.arange(cam.width, dtype=np.float64) - cam.cx) / cam.fx
    v = (np.arange(cam.height, dtype=np.float64) - cam.cy) / cam.fy
    r = cam.world_rotation
    d = r[:, 0][None, None, :] * u[None, :, None] + r[:, 1][None, None, :] * v[:, None, None] + r[:, 2][None, None, :]
    return d.astype(F32)


def _part_axes(part: Part) -> np.ndarray:
    """(3, 3) world-from-part rotation: columns are the part's x (right), y (down), z (forward) in the world."""
    c, s = math.cos(part.yaw), math.sin(part.yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _part_bounds(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Local axis-aligned bounds (lo, hi) of a part, metres."""
    sx, sy, sz = part.size
    if part.shape in ("box", "hull"):
        h = np.array([sx, sy, sz]) / 2.0
        return -h, h
    if part.shape == "cyl":
        return np.array([-sx, -sy, -sx]), np.array([sx, 0.0, sx])
    if part.shape == "cone":
        return np.array([-sx, -sy, -sx]), np.array([sx, 0.0, sx])
    if part.shape == "wheel":
        return np.array([-sx / 2.0, -sy, -sy]), np.array([sx / 2.0, sy, sy])
    return -np.array(part.size), np.array(part.size)  # ellipsoid


def _screen_rect(scene: RoadScene, corners: np.ndarray) -> tuple[int, int, int, int] | None:
    """Pixel rectangle (r0, r1, c0, c1), end-exclusive, covering world points' convex hull; None when not seen."""
    found = _screen_rect_depth(scene, corners)
    return None if found is None else found[0]


def _screen_rect_depth(scene: RoadScene, corners: np.ndarray) -> tuple[tuple[int, int, int, int], float] | None:
    """:func:`_screen_rect` and the smallest depth (metres) of the points' hull in front of the near plane."""
    cam = scene.camera
    pc = (corners - cam.world_centre) @ cam.world_rotation  # (N, 3) camera frame
    z = pc[:, 2]
    front = z >= NEAR
    if not front.any():
        return None
    pts = [pc[front]]
    if not front.all():  # clip the hull's edges against the near plane: every pair of points brackets it
        a, b = pc[front], pc[~front]
        w = (NEAR - a[:, None, 2]) / (b[None, :, 2] - a[:, None, 2])
        pts.append((a[:, None, :] + w[..., None] * (b[None, :, :] - a[:, None, :])).reshape(-1, 3))
    p = np.concatenate(pts)
    u = cam.fx * p[:, 0] / p[:, 2] + cam.cx
    v = cam.fy * p[:, 1] / p[:, 2] + cam.cy
    c0 = max(math.floor(u.min()) - 1, 0)
    c1 = min(math.ceil(u.max()) + 2, cam.width)
    r0 = max(math.floor(v.min()) - 1, 0)
    r1 = min(math.ceil(v.max()) + 2, cam.height)
    if c0 >= c1 or r0 >= r1:
        return None
    return (r0, r1, c0, c1), float(p[:, 2].min())


def part_rect(scene: RoadScene, part: Part) -> tuple[int, int, int, int] | None:
    """The pixel rectangle a part can cover (see :func:`_screen_rect`)."""
    found = part_rect_depth(scene, part)
    return None if found is None else found[0]


def part_rect_depth(scene: RoadScene, part: Part) -> tuple[tuple[int, int, int, int], float] | None:
    """The pixel rectangle a part can cover and the least depth any of its points can have (metres)."""
    lo, hi = _part_bounds(part)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    world = corners @ _part_axes(part).T + np.asarray(part.center)
    return _screen_rect_depth(scene, world)


# --- intersections in a part's frame: origin o (3,), directions (M, 3) -> t (M,), face (M,) int8 ---


def _hit_box(o: np.ndarray, dirs: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slab test, one axis at a time (reductions over a short axis are slow in NumPy)."""
    m = dirs.shape[0]
    tn = np.full(m, -np.inf, dtype=F32)
    tf = np.full(m, np.inf, dtype=F32)
    face = np.zeros(m, dtype=np.int8)
    for k in range(3):
        dk = np.ascontiguousarray(dirs[:, k])
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = F32(1.0) / dk
            t1 = F32(-half[k] - o[k]) * inv
            t2 = F32(half[k] - o[k]) * inv
        lo = np.minimum(t1, t2)
        hi = np.maximum(t1, t2)
        better = lo > tn
        tn = np.where(better, lo, tn)
        face = np.where(better, (2 * k + (dk < 0)).astype(np.int8), face)  # entering a +k face: moving towards -k
        tf = np.minimum(tf, hi)
    hit = (tn <= tf) & (tn > NEAR)
    return np.where(hit, tn, np.inf).astype(F32), face


def hull_planes(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (K, 3) and offsets (K,) of a ``hull`` part (``n . p <= c`` inside), its local frame.

    Faces 0..5 as a box's (-x, +x, -y top, +y bottom, -z rear, +z front), 6 the windscreen, 7 the rear window,
    8..11 the chamfers of the vertical edges (rear-left, front-left, rear-right, front-right).
    """
    hx, hy, hz = (v / 2.0 for v in part.size)
    a, b, c = part.cuts
    normals = [(-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)]
    offsets = [hx, hx, hy, hy, hz, hz]
    for inset, sign in ((a, 1.0), (b, -1.0)):
        # Through the bottom edge (y = hy, z = sign hz) and the top edge moved in by inset (y = -hy).
        n = np.array([0.0, -inset, sign * 2.0 * hy])
        normals.append(tuple(n))
        offsets.append(float(n @ np.array([0.0, hy, sign * hz])))
    for sx in (-1.0, 1.0):
        for sz in (-1.0, 1.0):
            normals.append((sx, 0.0, sz))
            offsets.append(hx + hz - c)
    nn = np.asarray(normals, dtype=np.float64)
    norm = np.linalg.norm(nn, axis=1)
    norm[norm == 0] = 1.0
    return nn / norm[:, None], np.asarray(offsets) / norm


def _hit_hull(o: np.ndarray, dirs: np.ndarray, part: Part) -> tuple[np.ndarray, np.ndarray]:
    normals, offsets = hull_planes(part)
    nd_all = normals.astype(F32) @ dirs.T  # (K, M): one contiguous row per plane
    gap = (offsets - normals @ o).astype(F32)  # (K,) > 0 where the origin is inside the plane
    m = dirs.shape[0]
    t_in = np.full(m, -np.inf, dtype=F32)
    t_out = np.full(m, np.inf, dtype=F32)
    face = np.zeros(m, dtype=np.int8)
    miss = np.zeros(m, dtype=bool)
    for k in range(len(offsets)):
        nd = nd_all[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = gap[k] / nd
        entering = nd < 0
        better = entering & (tt > t_in)
        t_in = np.where(better, tt, t_in)
        face[better] = k
        t_out = np.where(nd > 0, np.minimum(t_out, tt), t_out)
        if gap[k] < 0:
            miss |= nd == 0
    hit = (t_in <= t_out) & (t_in > NEAR) & ~miss
    return np.where(hit, t_in, np.inf).astype(F32), face


def _quadratic_near(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both roots (smaller first) of a t^2 + b t + c = 0, NaN where none; stable for a -> 0."""
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(disc)
        q = -0.5 * (b + np.copysign(sq, b))
        r1 = q / a
        r2 = c / q
    lo = np.fmin(r1, r2)
    hi = np.fmax(r1, r2)
    bad = disc < 0
    lo[bad] = np.nan
    hi[bad] = np.nan
    return lo, hi


def _hit_round(o: np.ndarray, dirs: np.ndarray, part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Vertical cylinder, cone (base at local y = 0, up to -height) or wheel (axis along local x)."""
    sx, sy, sz = part.size
    if part.shape == "wheel":  # swap x and y: the axis becomes the vertical one, centred
        o = np.array([o[1], o[0], o[2]])
        dirs = dirs[:, [1, 0, 2]]
        r0 = r1 = sy
        y_lo, y_hi = -sx / 2.0, sx / 2.0
    else:
        r0, r1 = sx, (sx if part.shape == "cyl" else sz)
        y_lo, y_hi = -sy, 0.0
    height = y_hi - y_lo
    g = (r0 - r1) / height  # radius(y) = r0 + g (y - y_hi): shrinks upwards (towards y_lo)
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    rad_o = r0 + g * (o[1] - y_hi)
    a = dx * dx + dz * dz - F32(g * g) * dy * dy
    b = 2.0 * (F32(o[0]) * dx + F32(o[2]) * dz - F32(g * rad_o) * dy)
    c = F32(o[0] ** 2 + o[2] ** 2 - rad_o**2)
    t_lo, t_hi = _quadratic_near(a, b, np.full_like(a, c))
    best = np.full(dirs.shape[0], np.inf, dtype=F32)
    for t in (t_hi, t_lo):
        y = F32(o[1]) + t * dy
        rad = F32(r0) + F32(g) * (y - F32(y_hi))
        ok = (t > NEAR) & (y >= y_lo) & (y <= y_hi) & (rad >= 0)
        best = np.where(ok & (t < best), t, best)
    face = np.full(dirs.shape[0], 6, dtype=np.int8)
    caps = [(y_lo, r1)] + ([(y_hi, r0)] if part.shape == "wheel" else [])
    for y_cap, r_cap in caps:
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = (F32(y_cap) - F32(o[1])) / dy
        px = F32(o[0]) + tc * dx
        pz = F32(o[2]) + tc * dz
        ok = (tc > NEAR) & (px * px + pz * pz <= F32(r_cap * r_cap)) & (tc < best)
        best = np.where(ok, tc, best)
        face[ok] = 7
    return best.astype(F32), face


def _hit_ellipsoid(o: np.ndarray, dirs: np.ndarray, part: Part) -> tuple[np.ndarray, np.ndarray]:
    radii = np.asarray(part.size, dtype=np.float64)
    os_ = (o / radii).astype(F32)
    ds = dirs / radii.astype(F32)
    a = (ds * ds).sum(axis=1)
    b = 2.0 * (ds @ os_)
    c = F32(float(os_ @ os_) - 1.0)
    t_lo, t_hi = _quadratic_near(a, b, np.full_like(a, c))
    t = np.where(t_lo > NEAR, t_lo, np.where(t_hi > NEAR, t_hi, np.nan))
    if part.material == "foliage":
        # Ragged crowns: drop hits near the silhouette where a noise says "gap between leaves".
        closest2 = F32(float(os_ @ os_)) - (b * b) / (4.0 * a)  # squared distance of the ray from the centre
        p = os_ + np.nan_to_num(t)[:, None] * ds
        n = value_noise(p[:, 0] * 3.0 + p[:, 2] * 2.0, p[:, 1] * 3.0, part.seed)
        t = np.where(closest2 > F32(0.55) + F32(0.45) * n, np.nan, t)
    t = np.where(np.isnan(t), np.inf, t).astype(F32)
    return t, np.full(dirs.shape[0], 6, dtype=np.int8)


def hit_part(part: Part, origin_world: np.ndarray, dirs_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intersect rays with a part.

    Args:
        part: the part.
        origin_world: (3,) ray origin, world metres.
        dirs_world: (M, 3) float32 world directions.

    Returns:
        t (M,) float32 ray parameter (inf: miss) and face (M,) int8 (see :class:`Hits`).
    """
    axes = _part_axes(part)
    o = (origin_world - np.asarray(part.center)) @ axes
    dirs = dirs_world @ axes.astype(F32)
    if part.shape == "box":
        return _hit_box(o, dirs, np.asarray(part.size) / 2.0)
    if part.shape == "hull":
        return _hit_hull(o, dirs, part)
    if part.shape == "ellipsoid":
        return _hit_ellipsoid(o, dirs, part)
    return _hit_round(o, dirs, part)


def _wall_height(wall: Wall, s: np.ndarray) -> np.ndarray:
    """Top of a wall (world y, negative up) at arc lengths s: tree lines and hedges are ragged."""
    top = np.full(s.shape, wall.y_top, dtype=F32)
    if wall.jag > 0:
        n = fbm(s / F32(6.0), np.full_like(s, 0.5), wall.seed, 5)
        top = top - F32(wall.jag) * (n * F32(2.0))
    return top


def hit_wall(scene: RoadScene, wall: Wall, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rays (N, 3) world against a road-following wall: depth t (N,) float32 (inf: miss) and the hit's arc length.

    In the road-aligned frame (X, Z) with the camera's ground point at (d_cam, 0), ``d(X, Z) = d_w`` reads
    ``kappa (X^2 + Z^2) - 2 X + 2 d_w - kappa d_w^2 = 0`` (see :func:`~freespace.synth.road_scene.arc_sd`); with
    ``X = d_cam + t DX``, ``Z = t DZ`` it is a quadratic in t.
    """
    road = scene.road
    k = road.curvature
    c, sn = math.cos(road.yaw), math.sin(road.yaw)
    dxw, dyw, dzw = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    DX = dxw * F32(c) + dzw * F32(sn)
    DZ = -dxw * F32(sn) + dzw * F32(c)
    a = F32(k) * (DX * DX + DZ * DZ)
    b = F32(2.0 * (k * road.d_cam - 1.0)) * DX
    cc = (road.d_cam - wall.d) * (k * (road.d_cam + wall.d) - 2.0)
    t_lo, t_hi = _quadratic_near(a, b, np.full_like(a, F32(cc)))
    h = scene.camera.height_m
    best = np.full(dirs.shape[0], np.inf, dtype=F32)
    best_s = np.zeros(dirs.shape[0], dtype=F32)
    for t in (t_hi, t_lo):
        ok = t > NEAR
        y = F32(-h) + t * dyw
        X = F32(road.d_cam) + t * DX
        Z = t * DZ
        if k == 0.0:
            s = Z
        else:
            s = (np.arctan2(F32(k) * Z, F32(1.0) - F32(k) * X) / F32(k)).astype(F32)
        ok &= (s >= wall.s0) & (s <= wall.s1) & (y <= wall.y_bottom) & (y >= wall.y_top - 2.0 * wall.jag)
        if wall.jag > 0:
            cand = np.flatnonzero(ok)
            ok[cand] = y[cand] >= _wall_height(wall, s[cand])
        for g0, g1 in wall.gaps:
            ok &= (s < g0) | (s > g1)
        take = ok & (t < best)
        best = np.where(take, t, best)
        best_s = np.where(take, s, best_s)
    return best.astype(F32), best_s


def wall_rect(scene: RoadScene, wall: Wall) -> tuple[int, int, int, int] | None:
    """The pixel rectangle a wall can cover: its top and bottom edges sampled along the road, projected.

    The samples are dense (every 1 m near the camera, geometric further on), so the arc between two of them
    bulges out of their hull by far less than the rectangle's 1-pixel margin.
    """
    road = scene.road
    s0, s1 = max(wall.s0, -15.0), wall.s1
    if s1 <= s0:
        return None
    near = np.arange(s0, min(s1, 30.0), 1.0)
    far = np.geomspace(max(30.0, s0), s1, 48) if s1 > 30.0 else np.zeros(0)
    s = np.concatenate([near, far, [s1]])
    x, z = road.to_world(s, np.full_like(s, wall.d))
    top = wall.y_top - 2.0 * wall.jag
    pts = np.concatenate([np.stack([x, np.full_like(x, y), z], axis=1) for y in (top, wall.y_bottom)])
    return _screen_rect(scene, pts)


def cast(scene: RoadScene, dirs: np.ndarray) -> tuple[Hits, np.ndarray]:
    """Z-buffer all walls and parts; returns the hits and the ground depth (H, W) float32 (inf above the horizon)."""
    cam = scene.camera
    H, W = cam.height, cam.width
    origin = cam.world_centre
    with np.errstate(divide="ignore"):
        t_ground = np.where(dirs[..., 1] > 1e-7, F32(cam.height_m) / dirs[..., 1], np.inf).astype(F32)
    t = np.full((H, W), np.inf, dtype=F32)
    kind = np.zeros((H, W), dtype=np.int8)
    index = np.full((H, W), -1, dtype=np.int32)
    face = np.zeros((H, W), dtype=np.int8)
    local = np.zeros((H, W, 3), dtype=F32)
    # Walls, each over the rectangle its sampled outline projects to.
    for i, wall in enumerate(scene.road.walls):
        rect = wall_rect(scene, wall)
        if rect is None:
            continue
        r0, r1, c0, c1 = rect
        tw, sw = hit_wall(scene, wall, dirs[r0:r1, c0:c1].reshape(-1, 3))
        tw, sw = tw.reshape(r1 - r0, c1 - c0), sw.reshape(r1 - r0, c1 - c0)
        tv = t[r0:r1, c0:c1]
        take = tw < np.minimum(tv, t_ground[r0:r1, c0:c1])
        tv[take] = tw[take]
        kind[r0:r1, c0:c1][take] = WALL
        index[r0:r1, c0:c1][take] = i
        local[r0:r1, c0:c1, 0][take] = sw[take]
        local[r0:r1, c0:c1, 1][take] = (F32(-cam.height_m) + tw * dirs[r0:r1, c0:c1, 1])[take]
    scenery_done = False
    t_scenery = t.copy()
    nearest = np.minimum(t, t_ground)
    # Scenery first (t_scenery is the z-buffer without objects), each group near to far, so that parts hidden
    # behind nearer ones everywhere in their rectangle are skipped without casting.
    found = [part_rect_depth(scene, p) for p in scene.parts]
    order = sorted(
        (j for j in range(len(scene.parts)) if found[j] is not None),
        key=lambda j: (scene.parts[j].obj >= 0, found[j][1]),  # type: ignore[index]
    )
    for j in order:
        part = scene.parts[j]
        (r0, r1, c0, c1), z_min = found[j]  # type: ignore[misc]
        if part.obj >= 0 and not scenery_done:
            t_scenery = t.copy()
            scenery_done = True
        near_view = nearest[r0:r1, c0:c1]
        if z_min >= near_view.max():
            continue  # hidden everywhere
        sub = dirs[r0:r1, c0:c1].reshape(-1, 3)
        tp, fp = hit_part(part, origin, sub)
        tp = tp.reshape(r1 - r0, c1 - c0)
        take = tp < near_view
        if not take.any():
            continue
        tv = t[r0:r1, c0:c1]
        tv[take] = tp[take]
        near_view[take] = tp[take]
        kind[r0:r1, c0:c1][take] = PART
        index[r0:r1, c0:c1][take] = j
        face[r0:r1, c0:c1][take] = fp.reshape(r1 - r0, c1 - c0)[take]
        pts = origin.astype(F32) + tp[take][:, None] * dirs[r0:r1, c0:c1][take]
        local[r0:r1, c0:c1][take] = (pts - np.asarray(part.center, dtype=F32)) @ _part_axes(part).astype(F32)
    if not scenery_done:
        t_scenery = t.copy()
    ground = t_ground < t
    t = np.where(ground, t_ground, t)
    kind[ground] = GROUND
    index[ground] = -1
    return Hits(t, kind, index, face, local, t_scenery), t_ground


# --- ground: materials, labels, lights ---


@dataclass
class GroundCoords:
    """Where each pixel's ray meets the ground plane, (H, W) float32 each (0 where it does not: above the horizon).

    Attributes:
        x, z: world ground coordinates, metres.
        s, d: road coordinates, metres.
        hit: bool, the ray meets the ground ahead.
    """

    x: np.ndarray
    z: np.ndarray
    s: np.ndarray
    d: np.ndarray
    hit: np.ndarray


def ground_coords(scene: RoadScene, dirs: np.ndarray, t_ground: np.ndarray) -> GroundCoords:
    """Ground and road coordinates of each pixel's ground hit (depth ``t_ground``, inf for none)."""
    hit = np.isfinite(t_ground)
    tg = np.where(hit, t_ground, 0.0).astype(np.float64)
    c = scene.camera.world_centre
    x = c[0] + tg * dirs[..., 0]
    z = c[2] + tg * dirs[..., 2]
    s, d = scene.road.to_road(x, z)
    return GroundCoords(x.astype(F32), z.astype(F32), s.astype(F32), d.astype(F32), hit)


def ground_lights(scene: RoadScene, gc: GroundCoords) -> np.ndarray:
    """Irradiance (H, W, 3) of the ground from the point lights, computed on a 4x coarser grid and interpolated.

    Point lights over a plane give smooth irradiance, so a coarse grid loses nothing visible; off the ground
    (above the horizon) the coarse samples are 0.
    """
    from freespace.synth.road_post import _upsample  # the one resampler, shared with bloom

    H, W = gc.x.shape
    k = 4 if min(H, W) >= 32 else 1
    xs, zs, hit = gc.x[k // 2 :: k, k // 2 :: k], gc.z[k // 2 :: k, k // 2 :: k], gc.hit[k // 2 :: k, k // 2 :: k]
    pts = np.stack([xs.ravel(), np.zeros(xs.size, dtype=F32), zs.ravel()], axis=1)
    irr = _light_on_points(scene, pts, None) * hit.reshape(-1, 1)
    coarse = irr.reshape(xs.shape[0], xs.shape[1], 3)
    if k == 1:
        return coarse.astype(F32)
    return _upsample(coarse.astype(F32), (H, W))


def ground_labels(scene: RoadScene, s: np.ndarray, d: np.ndarray, *, stop_at_lead: bool = True) -> np.ndarray:
    """2018 BDD100K drivable ids of ground points at road coordinates s, d (metres): (N,) uint8.

    ``stop_at_lead``: the ego lane beyond the rear of the vehicle ahead is background (as BDD100K labels it).
    """
    road = scene.road
    edges = np.array([b.d0 for b in road.bands] + [road.bands[-1].d1], dtype=F32)
    labels = np.array([BACKGROUND] + [b.label for b in road.bands] + [BACKGROUND], dtype=np.uint8)
    out = labels[np.searchsorted(edges, d, side="right")]
    e0, e1 = road.ego_lane
    ego = (d >= e0) & (d < e1)
    out[ego] = np.where((s[ego] < road.lead_s) | (not stop_at_lead), DIRECT, BACKGROUND)
    if road.crossing is not None:
        c0, c1 = road.crossing
        road_lo = min(b.d0 for b in road.bands if b.material in ("asphalt", "shoulder"))
        road_hi = max(b.d1 for b in road.bands if b.material in ("asphalt", "shoulder"))
        cross = (s >= c0) & (s <= c1) & ((d < road_lo) | (d > road_hi))
        out[cross] = ALTERNATIVE
    out[(s > road.s_end) | (s < -50.0)] = BACKGROUND
    return out


def _ground_albedo(
    scene: RoadScene, s: np.ndarray, d: np.ndarray, fp: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Albedo (N, 3), gloss (N,) 0..1 and asphalt-ness (N,) of ground points; fp: footprint, metres."""
    road = scene.road
    seed = scene.look.seed
    alb, is_asphalt, is_grass, is_walk = _ground_materials(scene, s, d)
    # Texture: large patches, mid mottling, fine grain.
    big = fbm(s / F32(23.0), d / F32(7.0), seed, 2, fp / 20.0)
    mid = fbm(s / F32(2.1), d / F32(1.3), seed + 11, 2, fp / 1.5)
    fine = fbm(s / F32(0.25), d / F32(0.25), seed + 23, 1, fp / 0.2)
    var = F32(scene.look.asphalt_var)
    tex = F32(1.0) + var * (F32(1.2) * big + F32(0.8) * mid) + F32(0.35) * fine
    # Repaired patches (a darker or lighter shade with sharp edges) and sealed cracks along the lanes.
    patch = _stripe(big - F32(0.17), 0.06, np.maximum(fp / F32(20.0), F32(0.01)))
    tex = tex * (F32(1.0) + F32(0.22 * (1.0 if seed % 2 else -1.0)) * patch)
    crack = _stripe(mid + F32(0.02) * fine, 0.005, np.maximum(fp / F32(1.5), F32(0.002)))
    tex = tex * (F32(1.0) - F32(0.25) * crack * (big > F32(0.08)))
    grass_tex = F32(1.0) + F32(1.4) * big + F32(1.0) * mid + F32(0.8) * fine
    walk_tex = F32(1.0) + F32(0.5) * big + F32(0.3) * mid + F32(0.25) * fine
    f = np.where(is_asphalt, tex, np.where(is_grass, grass_tex, walk_tex))
    alb = alb * f[:, None]
    if is_grass.any():  # dry, yellowed patches
        g = np.flatnonzero(is_grass)
        dry = np.clip(F32(3.0) * (fbm(s[g] / F32(13.0), d[g] / F32(5.0), seed + 5, 1) + F32(0.1)), 0.0, 1.0)
        dry_col = np.array((0.2, 0.17, 0.08), dtype=F32)
        alb[g] = alb[g] * (1 - dry[:, None]) + dry_col * (dry * f[g])[:, None]
    # Tyre tracks: darker bands 0.8 m either side of lane centres.
    lanes = [b for b in road.bands if b.material == "asphalt"]
    if lanes:
        centres = np.array([(b.d0 + b.d1) / 2.0 for b in lanes], dtype=F32)
        k = np.clip(np.searchsorted((centres[1:] + centres[:-1]) / 2.0, d), 0, len(centres) - 1)
        off = np.abs(np.abs(d - centres[k]) - F32(0.85))
        track = np.exp(-((off / F32(0.32)) ** 2)) * is_asphalt
        alb = alb * (F32(1.0) - F32(0.12) * track)[:, None]
    # Sidewalk joints every 1.5 m.
    if is_walk.any():
        joint = _stripe(((s + F32(0.75)) % F32(1.5)) - F32(0.75), 0.02, fp)
        alb = alb * (F32(1.0) - F32(0.35) * joint * is_walk)[:, None]
    # Painted lines.
    paint, paint_col = _road_paint(road, s, d, fp)
    wear = np.clip(F32(0.8) + F32(1.1) * mid - F32(0.6) * fine, 0.2, 1.0)  # worn paint, from the asphalt's noise
    col_avg = paint_col / np.maximum(paint, F32(1e-6))[:, None]
    cover = (np.clip(paint, 0.0, 1.0) * wear)[:, None]
    alb = alb * (F32(1.0) - cover) + col_avg * cover * (F32(1.0) + F32(0.3) * mid)[:, None]
    gloss = np.where(is_asphalt, F32(1.0), F32(0.25)).astype(F32)
    return np.clip(alb, 0.0, 1.0).astype(F32), gloss, is_asphalt


def _ground_materials(
    scene: RoadScene, s: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(base albedo (N, 3) of each ground point's band, and (N,) bool: asphalt, grass, sidewalk) at road
    coordinates ``s``, ``d`` (N,) metres; a crossing street is asphalt."""
    road = scene.road
    edges = np.array([b.d0 for b in road.bands] + [road.bands[-1].d1], dtype=F32)
    mats = [road.outside] + [b.material for b in road.bands] + [road.outside]
    band = np.searchsorted(edges, d, side="right")
    asphalt = np.array(scene.look.asphalt, dtype=F32)
    table = []
    for m in mats:
        if m in ("asphalt", "median_asphalt"):
            table.append(asphalt)
        elif m == "shoulder":
            table.append(asphalt * F32(1.1))
        elif m == "median":
            table.append(np.array(_MATERIAL_ALBEDO["grass"], dtype=F32))
        else:
            table.append(np.array(_MATERIAL_ALBEDO.get(m, _MATERIAL_ALBEDO["grass"]), dtype=F32))
    table_a = np.stack(table)
    is_asphalt = np.array([m in ("asphalt", "shoulder") for m in mats])[band]
    is_grass = np.array([m in ("grass", "median") for m in mats])[band]
    is_walk = np.array([m in ("sidewalk", "gutter") for m in mats])[band]
    if road.crossing is not None:
        c0, c1 = road.crossing
        cross = (s >= c0) & (s <= c1)
        is_asphalt = is_asphalt | cross
        is_grass &= ~cross
        is_walk &= ~cross
        band = np.where(cross, 1 + int(np.argmax([b.material == "asphalt" for b in road.bands])), band)
    return table_a[band], is_asphalt, is_grass, is_walk


def _road_paint(road: Road, s: np.ndarray, d: np.ndarray, fp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(paint coverage (N,), its colour times coverage (N, 3)) of the markings and the crosswalk at road
    coordinates ``s``, ``d`` (N,) metres, each blurred over the point's footprint ``fp`` (N,) metres."""
    n = s.shape[0]
    paint = np.zeros(n, dtype=F32)
    paint_col = np.zeros((n, 3), dtype=F32)
    fp_d = fp
    fp_s = np.minimum(fp * F32(6.0), F32(20.0))
    in_cross = np.zeros(n, dtype=bool)
    if road.crossing is not None:
        in_cross = (s >= road.crossing[0]) & (s <= road.crossing[1])
    for m in road.markings:
        # Only pixels whose footprint reaches the line: a thin set.
        near = np.flatnonzero((np.abs(d - F32(m.d)) < F32(m.width / 2.0) + fp_d) & ~in_cross)
        if not near.size:
            continue
        cov = _stripe(d[near] - F32(m.d), m.width / 2.0, fp_d[near])
        if m.dash > 0:
            period = m.dash + m.gap
            ph = (s[near] - F32(m.phase)) % F32(period)
            cov = cov * _stripe(ph - F32(m.dash / 2.0), m.dash / 2.0, fp_s[near])
        paint_col[near] += cov[:, None] * np.array(_MARK[m.color], dtype=F32)
        paint[near] += cov
    if road.crosswalk is not None:
        a0, a1 = road.crosswalk
        lo = min(b.d0 for b in road.bands if b.material == "asphalt")
        hi = max(b.d1 for b in road.bands if b.material == "asphalt")
        zebra = _stripe(((d - F32(lo)) % F32(1.2)) - F32(0.6), 0.3, fp_d)
        zebra = zebra * _stripe(s - F32((a0 + a1) / 2.0), (a1 - a0) / 2.0, fp_s) * (d > lo) * (d < hi)
        paint_col += zebra[:, None] * np.array(_MARK["white"], dtype=F32)
        paint += zebra
    return paint, paint_col


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """(N, 2) -> counter-clockwise hull vertices (K, 2) (monotone chain)."""
    pts = sorted(set(map(tuple, np.round(points, 6).tolist())))
    if len(pts) <= 2:
        return np.asarray(pts)

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.asarray(lower[:-1] + upper[:-1])


def _part_points(part: Part) -> np.ndarray:
    """World points whose hull bounds the part (box corners, or points on a round solid), (N, 3)."""
    lo, hi = _part_bounds(part)
    if part.shape == "ellipsoid":
        ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        ring = []
        for el in (-0.7, 0.0, 0.7):
            ring += [(math.cos(a) * math.cos(el), math.sin(el), math.sin(a) * math.cos(el)) for a in ang]
        local = np.asarray(ring) * np.asarray(part.size)
    else:
        local = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return local @ _part_axes(part).T + np.asarray(part.center)


def _shadow_casters(scene: RoadScene) -> list[np.ndarray]:
    """Ground shadow polygons (K, 2) in world (x, z): one per object (its parts together) and per scenery part."""
    sun = np.asarray(scene.look.sun_dir)
    if sun[1] > -0.02:
        return []
    groups: dict[int, list[np.ndarray]] = {}
    singles: list[np.ndarray] = []
    for part in scene.parts:
        if part.shape == "wheel" or part.material == "lamp":
            continue
        pts = _part_points(part)
        if part.obj >= 0:
            groups.setdefault(part.obj, []).append(pts)
        else:
            singles.append(pts)
    polys = []
    for pts in [np.concatenate(g) for g in groups.values()] + singles:
        ground = pts - (pts[:, 1:2] / sun[1]) * sun[None, :]
        hull = _convex_hull(ground[:, [0, 2]])
        if len(hull) >= 3:
            polys.append(hull)
    return polys


def _in_convex(px: np.ndarray, pz: np.ndarray, hull: np.ndarray) -> np.ndarray:
    inside = np.ones(px.shape, dtype=bool)
    n = len(hull)
    for i in range(n):
        ax, az = hull[i]
        bx, bz = hull[(i + 1) % n]
        inside &= (bx - ax) * (pz - az) - (bz - az) * (px - ax) >= 0
    return inside


def _ground_rect(scene: RoadScene, corners: np.ndarray, ground: np.ndarray) -> tuple[int, int, int, int] | None:
    """The screen rectangle (r0, r1, c0, c1) of world points ``corners`` (K, 3) on the ground, or None where it is
    off screen or holds no pixel of the (H, W) bool mask ``ground``."""
    rect = _screen_rect(scene, corners)
    if rect is None:
        return None
    r0, r1, c0, c1 = rect
    return rect if ground[r0:r1, c0:c1].any() else None


def ground_shadow(
    scene: RoadScene, gx: np.ndarray, gz: np.ndarray, s: np.ndarray, d: np.ndarray, ground: np.ndarray
) -> np.ndarray:
    """Sun visibility 0..1 (H, W) of ground points, from parts and walls.

    Args:
        gx, gz: (H, W) world ground coordinates of each pixel's ground hit, metres.
        s, d: (H, W) their road coordinates, metres.
        ground: (H, W) bool, the pixels that see the ground.
    """
    vis = np.ones(gx.shape, dtype=F32)
    if not scene.look.shadows:
        return vis
    sun = np.asarray(scene.look.sun_dir)
    for hull in _shadow_casters(scene):
        rect = _ground_rect(scene, np.stack([hull[:, 0], np.zeros(len(hull)), hull[:, 1]], axis=1), ground)
        if rect is None:
            continue
        r0, r1, c0, c1 = rect
        inside = _in_convex(gx[r0:r1, c0:c1], gz[r0:r1, c0:c1], hull) & ground[r0:r1, c0:c1]
        vis[r0:r1, c0:c1][inside] = 0.0
    # Walls: the ray to the sun crosses d = d_w at horizontal distance (d_w - d) / (sun_h . normal).
    road = scene.road
    idx = np.flatnonzero(ground)
    sg, dg = s.reshape(-1)[idx], d.reshape(-1)[idx]
    heading = road.heading(np.clip(sg, -50, road.s_end)).astype(F32)
    nx, nz = np.cos(heading), -np.sin(heading)  # road normal (towards +d) in the world
    horiz = max(math.hypot(sun[0], sun[2]), 1e-6)
    elev_tan = F32(-sun[1] / horiz)
    across = F32(sun[0] / horiz) * nx + F32(sun[2] / horiz) * nz
    flat = vis.reshape(-1)
    for wall in road.walls:
        if wall.material == "kerb":
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = (F32(wall.d) - dg) / across
        height = dist * elev_tan
        ok = (dist > 0) & (height < -wall.y_top + 2.0 * wall.jag) & (height > -wall.y_bottom)
        ok &= (sg >= wall.s0) & (sg <= wall.s1)
        cand = np.flatnonzero(ok)
        if wall.jag > 0 and cand.size:
            cand = cand[height[cand] < -_wall_height(wall, sg[cand])]
        flat[idx[cand]] = 0.0
    return vis


def vehicle_ao(scene: RoadScene, gx: np.ndarray, gz: np.ndarray, ground: np.ndarray) -> np.ndarray:
    """Sky visibility 0..1 (H, W) of ground points near and under vehicles: their dark contact shadows."""
    ao = np.ones(gx.shape, dtype=F32)
    for ob in scene.objects:
        if ob.category not in ("car", "truck", "bus"):
            continue
        x0, z0 = (float(v) for v in scene.road.to_world(ob.s, ob.d))
        c, s = math.cos(ob.yaw), math.sin(ob.yaw)
        hw, hl = ob.width / 2.0 + 0.7, ob.length / 2.0 + 0.7
        corners = np.array(
            [[x0 + a * hw * c + b * hl * s, 0.0, z0 - a * hw * s + b * hl * c] for a in (-1, 1) for b in (-1, 1)]
        )
        rect = _ground_rect(scene, corners, ground)
        if rect is None:
            continue
        r0, r1, c0, c1 = rect
        sub = ground[r0:r1, c0:c1]
        dx, dz = gx[r0:r1, c0:c1] - F32(x0), gz[r0:r1, c0:c1] - F32(z0)
        lat = np.abs(dx * F32(c) - dz * F32(s)) - F32(ob.width / 2.0)
        lon = np.abs(dx * F32(s) + dz * F32(c)) - F32(ob.length / 2.0)
        outside = np.sqrt(np.maximum(lat, 0) ** 2 + np.maximum(lon, 0) ** 2)
        inside = np.minimum(np.maximum(lat, lon), 0.0)
        occ = np.clip(F32(0.12) + (outside + inside) / F32(0.6), 0.0, 1.0) ** 0.7
        view = ao[r0:r1, c0:c1]
        np.minimum(view, np.where(sub, F32(0.08) + F32(0.92) * occ, F32(1.0)), out=view)
    return ao


def _light_on_points(scene: RoadScene, pts: np.ndarray, normals: np.ndarray | None) -> np.ndarray:
    """Irradiance (N, 3) from the scene's point lights at world points (N, 3) with unit normals (N, 3) or up."""
    out = np.zeros(pts.shape, dtype=F32)
    px, py, pz = (np.ascontiguousarray(pts[:, k]) for k in range(3))
    if normals is not None:
        nx, ny, nz = (np.ascontiguousarray(normals[:, k]) for k in range(3))
    for light in scene.lights:
        lx, ly, lz = (F32(c) for c in light.position)
        vx, vy, vz = lx - px, ly - py, lz - pz
        r2 = vx * vx + vy * vy + vz * vz + F32(0.5)
        inv_r = F32(1.0) / np.sqrt(r2)
        if normals is None:
            cos = np.clip(-vy * inv_r, 0.0, 1.0)
        else:
            cos = np.clip((nx * vx + ny * vy + nz * vz) * inv_r, 0.0, 1.0)
        e = F32(light.intensity) * cos / r2
        if light.spot is not None:
            ax = np.asarray(light.spot, dtype=np.float64)
            ax = (ax / np.linalg.norm(ax)).astype(F32)
            ca = np.clip(-(vx * ax[0] + vy * ax[1] + vz * ax[2]) * inv_r, -1.0, 1.0)
            e = e * np.exp(-((np.arccos(ca) / F32(light.spot_width)) ** 2))
        out += e[:, None] * np.asarray(light.color, dtype=F32)
    return out


# --- sky ---


def sky_color(scene: RoadScene, dirs: np.ndarray, clouds: bool = True) -> np.ndarray:
    """Sky radiance (N, 3) for world directions (N, 3) (any length): gradient, sun glow, clouds (if ``clouds``)."""
    look = scene.look
    n = dirs / np.sqrt(dirs[:, 0] ** 2 + dirs[:, 1] ** 2 + dirs[:, 2] ** 2)[:, None]
    e = np.clip(-n[:, 1], -1.0, 1.0)
    zen = np.asarray(look.sky_zenith, dtype=F32)
    hor = np.asarray(look.sky_horizon, dtype=F32)
    w = (F32(1.0) - np.exp(-np.maximum(e, 0.0) * F32(6.0)))[:, None]
    col = hor + (zen - hor) * w
    sun = np.asarray(look.sun_dir, dtype=F32)
    sun_col = np.asarray(look.sun_color, dtype=F32)
    if sun_col.max() > 0:
        cosang = np.clip(n @ sun, -1.0, 1.0)
        glow = F32(0.06) * np.exp((cosang - 1.0) * F32(8.0)) + F32(0.25) * np.exp((cosang - 1.0) * F32(300.0))
        col = col + glow[:, None] * sun_col
        disk = cosang > F32(math.cos(math.radians(0.6)))
        col[disk] = sun_col * F32(30.0)
    if look.clouds > 0 and clouds:
        with np.errstate(divide="ignore", invalid="ignore"):
            k = F32(1.0) / np.maximum(e, F32(0.02))
        cx, cz = n[:, 0] * k, n[:, 2] * k
        cl = fbm(cx * F32(1.2) + F32(3.0), cz * F32(0.6), look.seed + 101, 4, k * F32(0.002))
        cover = np.clip((cl + F32(look.clouds) - F32(0.45)) * F32(4.0), 0.0, 1.0) * np.clip(e * 8.0, 0.0, 1.0)
        white = hor * F32(1.15) + F32(0.15) * sun_col.mean()
        col = col * (1 - cover[:, None]) + white * cover[:, None]
    return col.astype(F32)


# --- parts ---


def _box_normals(face: np.ndarray) -> np.ndarray:
    # _hit_box: face = 2 axis + (dir component < 0): a ray moving +axis enters the -axis face (normal -axis).
    axis = face // 2
    neg_dir = face % 2 == 1
    n = np.zeros((face.shape[0], 3), dtype=F32)
    n[np.arange(face.shape[0]), axis] = np.where(neg_dir, 1.0, -1.0)
    return n


def _round_normals(part: Part, p: np.ndarray, face: np.ndarray) -> np.ndarray:
    if part.shape == "ellipsoid":
        n = p / (np.asarray(part.size, dtype=F32) ** 2)
    elif part.shape == "wheel":
        n = np.stack([np.zeros(len(p), F32), p[:, 1], p[:, 2]], axis=1)
        cap = face == 7
        n[cap] = np.stack([np.sign(p[cap, 0]), np.zeros(cap.sum(), F32), np.zeros(cap.sum(), F32)], axis=1)
    else:
        n = np.stack([p[:, 0], np.zeros(len(p), F32), p[:, 2]], axis=1)
        if part.shape == "cone":
            g = (part.size[0] - part.size[2]) / part.size[1]
            n[:, 1] = -F32(g) * np.sqrt(p[:, 0] ** 2 + p[:, 2] ** 2)
        cap = face == 7
        n[cap] = (0.0, -1.0, 0.0)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), F32(1e-6))


def _rect(u: np.ndarray, v: np.ndarray, u0: float, u1: float, v0: float, v1: float) -> np.ndarray:
    return (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)


def part_albedo(
    scene: RoadScene, part: Part, p: np.ndarray, face: np.ndarray, night: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Albedo (N, 3), emission (N, 3) and glass-ness (N,) 0..1 at local hit points p (N, 3) of a part."""
    n = p.shape[0]
    base = np.asarray(part.color, dtype=F32)
    alb = np.broadcast_to(base, (n, 3)).copy()
    emit = np.zeros((n, 3), dtype=F32)
    glass = np.zeros(n, dtype=F32)
    sx, sy, sz = part.size
    mat = part.material
    # Normalised box coordinates in -1..1 (y: -1 top, +1 bottom).
    ux = p[:, 0] / F32(max(sx / 2, 1e-6))
    uy = p[:, 1] / F32(max(sy / 2, 1e-6))
    uz = p[:, 2] / F32(max(sz / 2, 1e-6))
    surface = _PartSurface(p, face, ux, uy, uz, alb, emit, glass)
    if mat == "body":
        _paint_body(part, surface, night)
    elif mat == "cabin":
        _paint_cabin(part, surface, night)
    elif mat == "cargo":
        _paint_cargo(part, surface)
    elif mat == "bus":
        _paint_bus(part, surface, night)
    elif mat in ("building", "house"):
        alb, emit, glass = _facade(scene, part, p, face, alb, emit, glass, night)
    elif mat == "foliage":
        t = fbm(p[:, 0] * F32(1.6) + p[:, 2] * F32(0.7), p[:, 1] * F32(1.6) - p[:, 2] * F32(0.5), part.seed, 3)
        clumps = np.clip(F32(0.55) + F32(2.8) * t, 0.08, 1.6)  # dark gaps between lit clumps of leaves
        under = np.clip(F32(0.5) + uy * F32(0.5), 0.0, 1.0)  # the crown's underside is in its own shade
        alb *= (clumps * (F32(1.0) - F32(0.45) * under))[:, None]
        alb = np.clip(alb, 0.0, 1.0)
    elif mat == "cone":
        h = -p[:, 1] / F32(sy)  # 0 at the base, 1 at the top
        band = ((h > 0.45) & (h < 0.62)) | ((h > 0.75) & (h < 0.86))
        alb[band] = (0.7, 0.7, 0.68)
    elif mat == "lamp":
        bottom = face == 3
        alb[bottom] = (0.6, 0.6, 0.55)
        if part.lights > 0:
            emit[bottom] = (60.0, 45.0, 25.0)
    elif mat == "sign":
        back = face == 4
        alb[back] = (0.25, 0.25, 0.26)
        border = ~back & ((np.abs(ux) > 0.85) | (np.abs(uy) > 0.85))
        alb[border] = (0.7, 0.7, 0.7)
        glyph = ~back & ~border & (np.abs(uy) < 0.2) & (np.abs(ux) < 0.6)
        alb[glyph] = (0.75, 0.75, 0.75) if part.color[0] < 0.6 or part.color[1] < 0.3 else (0.02, 0.02, 0.02)
    if mat in ("body", "cabin", "cargo", "bus"):
        dirt = fbm(p[:, 0] * F32(2.0) + p[:, 2] * F32(1.3), p[:, 1] * F32(2.0), part.seed, 1)
        alb *= (F32(1.0) + F32(0.15) * dirt)[:, None]
    return alb, emit, glass


@dataclass
class _PartSurface:
    """The hit points of one part being painted: local points ``p`` (N, 3) metres, hit faces ``face`` (N,), box
    coordinates ``ux``, ``uy``, ``uz`` (N,) in -1..1 (y: -1 top, +1 bottom); the painters fill ``alb`` and
    ``emit`` (N, 3) and ``glass`` (N,) 0..1 in place."""

    p: np.ndarray
    face: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    uz: np.ndarray
    alb: np.ndarray
    emit: np.ndarray
    glass: np.ndarray


def _paint_body(part: Part, sf: _PartSurface, night: bool) -> None:
    """A vehicle body's bumpers, grille, number plate, tail and head lamps (lit when the part's lights are on,
    headlamps at night only), sills and underside."""
    face, ux, uy, alb, emit = sf.face, sf.ux, sf.uy, sf.alb, sf.emit
    rear = (face == 4) | (face == 8) | (face == 10)
    front = (face == 5) | (face == 9) | (face == 11)
    side = face <= 1
    corner = face >= 8
    band = (uy < -0.3) & (uy > -0.8)
    tail = ((face == 4) | (face == 5)) & (np.abs(ux) > 0.62) & band | corner & band
    plate = ((face == 4) | (face == 5)) & (np.abs(ux) < 0.22) & (uy > 0.05) & (uy < 0.6)
    grille = (face == 5) & (np.abs(ux) < 0.5) & (uy > -0.4) & (uy < 0.3)
    bumper = (rear | front) & (uy > 0.55)
    alb[bumper] *= 0.35
    alb[grille & ~plate] = (0.02, 0.02, 0.02)
    alb[plate] = (0.55, 0.55, 0.5)
    red = tail & rear
    white = tail & front
    alb[red] = (0.35, 0.02, 0.02)
    alb[white] = (0.5, 0.5, 0.48)
    if part.lights > 0:
        emit[red] = (1.2, 0.03, 0.02) if night else (0.8, 0.03, 0.02)
        if night:
            emit[white] = (12.0, 11.5, 10.0)
    sill = side & (uy > 0.55)
    alb[sill] *= 0.45
    alb[face == 3] = (0.01, 0.01, 0.01)


def _paint_cabin(part: Part, sf: _PartSurface, night: bool) -> None:
    """A cabin's side windows (framed, split by a pillar) and screens, and a truck cab's lamps."""
    p, face, ux, uy, uz, alb, emit, glass = sf.p, sf.face, sf.ux, sf.uy, sf.uz, sf.alb, sf.emit, sf.glass
    n = p.shape[0]
    _, sy, sz = part.size
    m = 0.06  # metres of frame around the glass
    if part.shape == "hull":
        normals, offsets = hull_planes(part)
        dist = p.astype(np.float64) @ normals.T - offsets  # (N, K) <= 0 inside
        inset = dist[:, [6, 7, 8, 9, 10, 11]].max(axis=1)
    else:
        inset = np.full(n, -1.0)
    side = face <= 1
    win_side = side & (inset < -m) & (uy > -0.82) & (uy < 0.7) & (np.abs(uz) < 0.9)
    pillar = side & (np.abs(uz + 0.05) < 0.04)
    screens = (face == 6) | (face == 7) | (face == 4) | (face == 5)
    win_screen = screens & (np.abs(ux) < 0.86) & (uy > -0.85) & (uy < 0.75)
    g = (win_side & ~pillar) | win_screen
    glass[g] = 1.0
    alb[g] = (0.015, 0.017, 0.02)
    if sz > 1.8 and sy > 1.5:  # a truck's cab: lamps low on its front
        lamp = ((face == 5) | (face == 6)) & (np.abs(ux) > 0.7) & (uy > 0.6)
        alb[lamp] = (0.5, 0.45, 0.4)
        if part.lights > 0 and night:
            emit[lamp] = (10.0, 9.5, 8.0)


def _paint_cargo(part: Part, sf: _PartSurface) -> None:
    """A cargo box's panel seams every 1.2 m, tail lamps and rear door gap."""
    p, face, ux, uy, alb, emit = sf.p, sf.face, sf.ux, sf.uy, sf.alb, sf.emit
    n = p.shape[0]
    panel = _stripe((p[:, 2] % F32(1.2)) - F32(0.6), 0.02, np.full(n, F32(0.01)))
    alb *= (F32(1.0) - F32(0.25) * panel)[:, None]
    rear = face == 4
    tail = rear & (np.abs(ux) > 0.75) & (uy > 0.7)
    alb[tail] = (0.35, 0.02, 0.02)
    if part.lights > 0:
        emit[tail] = (1.2, 0.03, 0.02)
    alb[rear & (np.abs(ux) < 0.02)] *= 0.3


def _paint_bus(part: Part, sf: _PartSurface, night: bool) -> None:
    """A bus's window band (framed every 1.6 m), windscreens and lamps (and its lit interior at night)."""
    p, face, ux, uy, uz, alb, emit, glass = sf.p, sf.face, sf.ux, sf.uy, sf.uz, sf.alb, sf.emit, sf.glass
    sz = part.size[2]
    side, rear, front = face <= 1, face == 4, face == 5
    band = side & (uy > -0.75) & (uy < -0.05) & (np.abs(uz) < 0.95)
    frame_ = side & (np.abs(((p[:, 2] + F32(sz / 2)) % F32(1.6)) - F32(0.8)) > 0.72)
    glass[band & ~frame_] = 1.0
    wind = (front | rear) & (np.abs(ux) < 0.85) & (uy > -0.8) & (uy < 0.1)
    glass[wind] = 1.0
    alb[glass > 0] = (0.015, 0.017, 0.02)
    lamp = (rear | front) & (np.abs(ux) > 0.7) & (uy > 0.6)
    alb[lamp & rear] = (0.35, 0.02, 0.02)
    if part.lights > 0:
        emit[lamp & rear] = (1.2, 0.03, 0.02)
        if night:
            emit[lamp & front] = (10.0, 9.5, 8.0)
            emit[glass > 0] = (0.03, 0.03, 0.025)


def _facade(
    scene: RoadScene, part: Part, p: np.ndarray, face: np.ndarray, alb: np.ndarray, emit: np.ndarray,
    glass: np.ndarray, night: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Windows on building and house walls, a roof on top, a shop front at street level."""
    sx, sy, sz = part.size
    rng = np.random.default_rng(part.seed)
    house = part.material == "house"
    floor_h = float(rng.uniform(2.8, 3.6))
    pitch_w = float(rng.uniform(2.4, 4.0))
    win_w = float(rng.uniform(0.35, 0.6)) * pitch_w
    win_h = float(rng.uniform(0.4, 0.65)) * floor_h
    height_up = p[:, 1] + F32(sy / 2)  # 0 at the roof, sy at the ground... (y down): make "up from ground"
    up = F32(sy) - height_up
    along = np.where(face <= 1, p[:, 2] + F32(sz / 2), p[:, 0] + F32(sx / 2))
    wall_face = face != 2
    fu = (along % F32(pitch_w)) - F32(pitch_w / 2)
    fv = (up % F32(floor_h)) - F32(floor_h * 0.55)
    floor_idx = np.floor(up / F32(floor_h))
    col_idx = np.floor(along / F32(pitch_w))
    win = wall_face & (np.abs(fu) < win_w / 2) & (np.abs(fv) < win_h / 2) & (up > 0.3) & (up < sy - 0.6)
    if house:
        win &= floor_idx < 2
    shop = wall_face & (not house) & (up < 3.2) & (up > 0.3) & (np.abs(fu) < pitch_w * 0.45)
    if not house and rng.random() < 0.6:
        win = (win & (up >= 3.5)) | shop
    tex = fbm(along / F32(3.0), up / F32(3.0), part.seed, 2)
    alb = alb * (F32(1.0) + F32(0.3) * tex)[:, None]
    alb[face == 2] = alb[face == 2] * F32(0.5)
    roof = wall_face & house & (up > sy - 0.9)
    alb[roof] = (0.06, 0.055, 0.05)
    glass[win] = 1.0
    alb[win] = (0.02, 0.022, 0.026)
    if night:
        h = _hash(floor_idx.astype(np.int64), col_idx.astype(np.int64) + 97 * face.astype(np.int64), part.seed)
        on = win & (h < F32(0.3 if not house else 0.2))
        warm = np.array((1.0, 0.72, 0.42), dtype=F32) * F32(rng.uniform(0.08, 0.45))
        emit[on] = warm * (F32(0.6) + h[on, None])
    return alb, emit, glass


def shade(
    scene: RoadScene, hits: Hits, dirs: np.ndarray, coords: GroundCoords | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear radiance (H, W, 3) float32, its emissive part (H, W, 3) and the ground's wetness mask (H, W).

    Args:
        scene: the scene.
        hits: from :func:`cast`.
        dirs: (H, W, 3) ray directions (:func:`pixel_directions`).
        coords: :func:`ground_coords` of the ground depth, when already computed.
    """
    cam = scene.camera
    H, W = cam.height, cam.width
    img = np.zeros((H, W, 3), dtype=F32)
    emissive = np.zeros((H, W, 3), dtype=F32)
    wet_mask = np.zeros((H, W), dtype=F32)
    flat_dirs = dirs.reshape(-1, 3)
    kind = hits.kind.reshape(-1)
    t = hits.t.reshape(-1)
    out = img.reshape(-1, 3)

    # Sky.
    sky = kind == SKY
    if sky.any():
        out[sky] = sky_color(scene, flat_dirs[sky])

    # Ground.
    ground = hits.kind == GROUND
    g = np.flatnonzero(ground)
    if g.size:
        gc = coords if coords is not None else ground_coords(scene, dirs, np.where(ground, hits.t, np.inf))
        out[g], wet_mask.reshape(-1)[g] = _shade_ground(scene, gc, ground, g, t[g], flat_dirs[g])

    # Walls.
    wmask = np.flatnonzero(kind == WALL)
    if wmask.size:
        idx = hits.index.reshape(-1)[wmask]
        loc = hits.local.reshape(-1, 3)[wmask]
        for i, wall in enumerate(scene.road.walls):
            sel = idx == i
            if not sel.any():
                continue
            col = _wall_radiance(scene, wall, loc[sel, 0], loc[sel, 1], flat_dirs[wmask[sel]], t[wmask[sel]])
            out[wmask[sel]] = col

    # Parts.
    pmask = np.flatnonzero(kind == PART)
    if pmask.size:
        alb, emit, glass, normal, paint = _part_surfaces(scene, hits, pmask)
        out[pmask] = _shade_parts(scene, flat_dirs[pmask], t[pmask], alb, glass, normal, paint) + emit
        emissive.reshape(-1, 3)[pmask] = emit

    # Haze (aerial perspective) over everything but the sky, on whole images (no gathers).
    look = scene.look
    sun = np.asarray(look.sun_dir, dtype=F32)
    sun_col = np.asarray(look.sun_color, dtype=F32)
    sky_img = hits.kind == SKY
    trans = np.exp(-np.where(sky_img, F32(0.0), hits.t) / F32(look.haze_m)).astype(F32)[..., None]
    air = np.asarray(look.sky_horizon, dtype=F32) * F32(0.95)
    haze = np.broadcast_to(air, img.shape)
    if sun_col.max() > 0:
        cosang = (dirs @ sun) / np.sqrt(dirs[..., 0] ** 2 + dirs[..., 1] ** 2 + dirs[..., 2] ** 2)
        haze = air + (F32(0.08) * np.exp((cosang - F32(1.0)) * F32(6.0)))[..., None] * sun_col
    img = img * trans + haze * (F32(1.0) - trans)
    return img, emissive, wet_mask


def _shade_ground(
    scene: RoadScene, gc: GroundCoords, ground: np.ndarray, g: np.ndarray, tg: np.ndarray, dg: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(linear radiance (N, 3), wetness (N,)) of the ground pixels ``g`` (N,) (flat indices into the (H, W)
    mask ``ground``), at depths ``tg`` (N,) metres along directions ``dg`` (N, 3): sun (with shadows and the
    vehicles' occlusion), ambient and street lights on the ground's albedo, the sky's reflection on gloss (wet:
    a mirror) and the low sun's glare streak."""
    look = scene.look
    night = look.timeofday == "night"
    sun = np.asarray(look.sun_dir, dtype=F32)
    sun_col = np.asarray(look.sun_color, dtype=F32)
    amb = np.asarray(look.ambient, dtype=F32)
    vis = ground_shadow(scene, gc.x, gc.z, gc.s, gc.d, ground).reshape(-1)[g]
    ao = vehicle_ao(scene, gc.x, gc.z, ground).reshape(-1)[g]
    s, d = gc.s.reshape(-1)[g], gc.d.reshape(-1)[g]
    # Footprint: a pixel's size on the ground across the view, metres.
    fp = tg / F32(scene.camera.fx)
    alb, gloss, asphalt = _ground_albedo(scene, s, d, fp)
    irr = (
        sun_col * np.clip(-sun[1], 0.0, 1.0) * vis[:, None] * ao[:, None] + amb * (F32(0.35) + F32(0.65) * ao)[:, None]
    )
    if scene.lights:
        irr = irr + ground_lights(scene, gc).reshape(-1, 3)[g] * ao[:, None]
    col = alb * irr
    # Gloss: asphalt reflects the sky at grazing angles (wet: a mirror); also the low sun's glare streak.
    wet = F32(look.wet)
    nd = dg / np.sqrt(dg[:, 0] ** 2 + dg[:, 1] ** 2 + dg[:, 2] ** 2)[:, None]
    cos_i = np.clip(nd[:, 1], 0.0, 1.0)
    c1 = F32(1.0) - cos_i
    c2 = c1 * c1
    fres = F32(0.04) + F32(0.96) * c2 * c2 * c1  # Schlick
    refl = nd * np.array([1.0, -1.0, 1.0], dtype=F32)
    k_refl = (F32(0.035) + F32(0.85) * wet) * gloss * fres * (asphalt * F32(0.8) + F32(0.2))
    if night:
        k_refl = k_refl * F32(0.5)
    if wet > 0:
        col = col * (F32(1.0) - F32(0.55) * wet * asphalt)[:, None]
    shiny = np.flatnonzero(k_refl > F32(0.003))  # the sky's reflection matters at grazing angles only
    if shiny.size:
        sky_r = sky_color(scene, refl[shiny], clouds=wet > 0.3)
        col[shiny] += (k_refl[shiny] * np.sqrt(vis[shiny]))[:, None] * sky_r
    if sun_col.max() > 0 and look.glare > 0:
        cosang = np.clip(refl @ sun, -1.0, 1.0)
        streak = np.exp((cosang - 1.0) * F32(25.0)) * F32(0.6 + 2.0 * wet) * gloss
        col = col + streak[:, None] * sun_col * vis[:, None]
    return col, wet * asphalt


def _part_surfaces(
    scene: RoadScene, hits: Hits, pmask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(albedo (M, 3), emission (M, 3), glass-ness (M,), world normal (M, 3), painted (M,) bool) of the part
    pixels ``pmask`` (M,) (flat indices), part by part (:func:`part_albedo`)."""
    night = scene.look.timeofday == "night"
    idx = hits.index.reshape(-1)[pmask]
    loc = hits.local.reshape(-1, 3)[pmask]
    face = hits.face.reshape(-1)[pmask]
    order = np.argsort(idx, kind="stable")
    idx_sorted = idx[order]
    starts = np.flatnonzero(np.r_[True, idx_sorted[1:] != idx_sorted[:-1]])
    ends = np.r_[starts[1:], idx_sorted.size]
    m = pmask.size
    alb = np.empty((m, 3), dtype=F32)
    emit = np.empty((m, 3), dtype=F32)
    glass = np.empty(m, dtype=F32)
    normal = np.empty((m, 3), dtype=F32)
    paint = np.zeros(m, dtype=bool)
    for a, b in zip(starts, ends, strict=True):
        sel = order[a:b]
        part = scene.parts[int(idx_sorted[a])]
        p = loc[sel]
        fc = face[sel]
        alb[sel], emit[sel], glass[sel] = part_albedo(scene, part, p, fc, night)
        if part.shape == "box":
            n_local = _box_normals(fc)
        elif part.shape == "hull":
            n_local = hull_planes(part)[0].astype(F32)[fc.astype(np.int64)]
        else:
            n_local = _round_normals(part, p, fc)
        normal[sel] = n_local @ _part_axes(part).T.astype(F32)
        paint[sel] = part.material in ("body", "cabin", "bus", "cargo")
    return alb, emit, glass, normal, paint


def _shade_parts(
    scene: RoadScene,
    dd: np.ndarray,
    tp: np.ndarray,
    alb: np.ndarray,
    glass: np.ndarray,
    normal: np.ndarray,
    paint: np.ndarray,
) -> np.ndarray:
    """Linear radiance (M, 3), emission left out, of part pixels at depths ``tp`` (M,) metres along ``dd``
    (M, 3), all at once: sun, sky (less of it low down) and street lights on the albedo, the sky's Fresnel
    reflection on glass and the sun's highlight on paint."""
    look = scene.look
    sun = np.asarray(look.sun_dir, dtype=F32)
    sun_col = np.asarray(look.sun_color, dtype=F32)
    amb = np.asarray(look.ambient, dtype=F32)
    pts = scene.camera.world_centre.astype(F32) + tp[:, None] * dd
    lam = np.clip(normal @ sun, 0.0, 1.0)
    sky_vis = F32(0.55) - F32(0.45) * np.clip(normal[:, 1], -1.0, 1.0)
    low = np.clip(-pts[:, 1] / F32(0.6), 0.25, 1.0)  # the lowest 0.6 m of a solid sees less sky
    irr = sun_col * (lam * low)[:, None] + amb * (sky_vis * low)[:, None]
    if scene.lights:
        irr = irr + _light_on_points(scene, pts, normal)
    col = alb * irr
    nd = dd / np.sqrt(dd[:, 0] ** 2 + dd[:, 1] ** 2 + dd[:, 2] ** 2)[:, None]
    cos_n = nd[:, 0] * normal[:, 0] + nd[:, 1] * normal[:, 1] + nd[:, 2] * normal[:, 2]
    refl = nd - F32(2.0) * cos_n[:, None] * normal
    gl = glass > 0
    if gl.any():
        fres = F32(0.06) + F32(0.94) * (F32(1.0) - np.clip(-cos_n[gl], 0.0, 1.0)) ** 5
        col[gl] += (fres[:, None] * F32(0.4) + F32(0.025)) * sky_color(scene, refl[gl], clouds=False)
    if sun_col.max() > 0 and paint.any():
        spec = np.exp((np.clip(refl[paint] @ sun, -1, 1) - F32(1.0)) * F32(60.0)) * F32(0.4)
        col[paint] += spec[:, None] * sun_col
    return col


def _wall_radiance(
    scene: RoadScene, wall: Wall, s: np.ndarray, y: np.ndarray, dirs: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """Radiance (N, 3) of wall hits at arc length s, world height y (metres)."""
    look = scene.look
    sun = np.asarray(look.sun_dir, dtype=F32)
    sun_col = np.asarray(look.sun_color, dtype=F32)
    amb = np.asarray(look.ambient, dtype=F32)
    up = -y
    fp = t / F32(scene.camera.fx)
    mat = wall.material
    if mat == "treeline":
        n = fbm(s / F32(1.5), up / F32(1.5), wall.seed, 4, fp / 1.5)
        base = np.array((0.03, 0.06, 0.018), dtype=F32)
        alb = base * (F32(1.0) + F32(1.8) * n)[:, None]
        lam = F32(0.35)
    elif mat == "guardrail":
        band = np.abs(((up - F32(0.45)) % F32(0.11)) - F32(0.055)) < 0.02
        post = _stripe((s % F32(2.0)) - F32(1.0), 0.06, fp)
        alb = np.where(band[:, None], F32(0.5), F32(0.38)) * np.ones((1, 3), F32)
        alb = alb * (F32(1.0) - F32(0.6) * post)[:, None]
        lam = F32(0.5)
    elif mat == "kerb":
        n = fbm(s / F32(0.7), up / F32(0.2), wall.seed + 3, 2, fp)
        alb = np.array((0.34, 0.335, 0.33), dtype=F32) * (F32(1.0) + F32(0.3) * n)[:, None]
        lam = F32(0.6)
    else:  # barrier, noisewall, hedge
        joint = _stripe((s % F32(6.0)) - F32(3.0), 0.03, fp)
        n = fbm(s / F32(2.0), up / F32(0.7), wall.seed + 5, 3, fp)
        shade_ = np.array((0.36, 0.355, 0.34), dtype=F32) if mat == "barrier" else np.array((0.3, 0.29, 0.27), F32)
        alb = shade_ * (F32(1.0) + F32(0.35) * n - F32(0.4) * joint)[:, None]
        alb = alb * np.clip(F32(0.55) + up, 0.5, 1.0)[:, None]  # road grime near the bottom
        lam = F32(0.55)
    irr = sun_col * lam * F32(max(-sun[1], 0.0) * 0.6 + 0.4) + amb
    col = alb * irr
    if scene.lights:
        road = scene.road
        xw, zw = road.to_world(s, np.full_like(s, wall.d))
        pts = np.stack([xw.astype(F32), y.astype(F32), zw.astype(F32)], axis=1)
        col = col + alb * _light_on_points(scene, pts, None) * F32(0.5)
    return col.astype(F32)
