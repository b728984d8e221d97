"""Z-buffer rasterisation of triangle meshes in NumPy: an ideal depth image and the face seen at every pixel.

Frame: sensor frame, metres: x right, y down, z forward, camera at the origin. Pixel (u, v) is the ray through
``((u - cx) / fx, (v - cy) / fy, 1)``; its depth is z on that ray (not the ray length), as
:class:`~freespace.core.camera.PinholeIntrinsics` has it. A face covers the pixels whose centres lie inside its
projection; 1 / z is linear in the image over a planar face, so the depth of a pixel is exact (to float
rounding) for the face that wins it.

The work is vectorised as scanlines: every face is expanded (``np.repeat``) into its image rows, each row's span
of pixel centres inside the face is solved from the three edge functions, the spans are expanded into pixels
with 1 / z stepping along the row, and the nearest per pixel wins through one ``np.minimum.at`` on a packed
(depth, face) key. Faces turned away from the camera are skipped (meshes are wound
outward, :mod:`freespace.synth.meshbarn.mesh`); faces reaching nearer than ``near_m`` are clipped at that
depth (:func:`clip_near`), so a large floor or wall passing beside or behind the camera is drawn whole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.synth.meshbarn.mesh import Mesh

#: Pixels of spans processed at once (memory: about 50 bytes each).
_CHUNK = 1 << 21
#: Depth quantum of the packed z-buffer key, metres (ties closer than this go to the lower face index).
_KEY_QUANTUM_M = 1e-6
_FACE_BITS = 24


def rasterize(
    mesh: Mesh, intrinsics: PinholeIntrinsics, *, near_m: float = 0.05, cull: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Render ``mesh`` (sensor frame, metres) into an ideal depth image.

    Args:
        mesh: the triangles; at most 2^24 faces.
        intrinsics: the camera (pixels); width and height must be set.
        near_m: faces are clipped at this depth, metres (> 0).
        cull: skip faces whose outward side is turned away from the camera.

    Returns:
        depth (H, W) float64 metres, ``inf`` where nothing is hit, and face (H, W) int64, the index of the face
        seen there, -1 where nothing is hit.
    """
    if not isinstance(mesh, Mesh):
        raise FreespaceInputError(f"mesh must be a Mesh, got {type(mesh).__name__}")
    width, height = intrinsics.width, intrinsics.height
    if not width or not height:
        raise FreespaceInputError(f"intrinsics must have a width and height, got {width} x {height}")
    if mesh.faces.shape[0] >= 1 << _FACE_BITS:
        raise FreespaceInputError(f"at most {1 << _FACE_BITS} faces, got {mesh.faces.shape[0]}")
    faces = _project(mesh, intrinsics, near_m, cull)
    spans = _spans(faces, width)
    key = _zbuffer(spans, width * height)
    face = np.where(key == np.iinfo(np.int64).max, -1, key & ((1 << _FACE_BITS) - 1)).reshape(height, width)
    return _exact_depth(mesh, intrinsics, face, key.reshape(height, width)), face


@dataclass(frozen=True)
class _Faces:
    """The faces left to draw after culling, clipping and the image bounds, as planes over the image.

    Barycentric coordinates l1, l2 (l0 = 1 - l1 - l2) and 1/z are affine in (u, v): for each face (M,) and
    corner (M, 3), ``l_i = alpha_i u + beta_c_i + beta_v_i v`` and ``1/z = inv_u u + inv_v v + inv_c``.
    Inside the face all three l_i are >= 0: on one image row, an interval of u.
    """

    ids: np.ndarray  # (M,) int64, the mesh face each came from
    v_lo: np.ndarray  # (M,) int64, first image row
    rows: np.ndarray  # (M,) int64, image rows it spans
    alpha: np.ndarray  # (M, 3)
    beta_c: np.ndarray  # (M, 3)
    beta_v: np.ndarray  # (M, 3)
    inv_u: np.ndarray  # (M,) d(1/z)/du
    inv_v: np.ndarray  # (M,) d(1/z)/dv
    inv_c: np.ndarray  # (M,)


def _project(mesh: Mesh, intrinsics: PinholeIntrinsics, near_m: float, cull: bool) -> _Faces:
    """Cull, clip at ``near_m`` and project the faces; keep those that reach the image's pixel centres."""
    width, height = intrinsics.width, intrinsics.height
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    tri = mesh.vertices[mesh.faces]  # (M, 3 corners, 3) sensor frame
    keep = np.ones(len(tri), dtype=bool)
    if cull:
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        keep &= np.einsum("ij,ij->i", normal, tri[:, 0]) < 0  # the outward side faces the camera
    tri, ids = clip_near(tri[keep], np.nonzero(keep)[0], near_m)
    z = tri[:, :, 2]
    u = fx * tri[:, :, 0] / z + cx  # (M, 3) image coordinates of the corners, pixels
    w = cy + fy * tri[:, :, 1] / z
    inv = 1.0 / z
    v_lo = np.maximum(np.ceil(w.min(axis=1)), 0).astype(np.int64)
    v_hi = np.minimum(np.floor(w.max(axis=1)), height - 1).astype(np.int64)
    u_min, u_max = u.min(axis=1), u.max(axis=1)
    area = (u[:, 1] - u[:, 0]) * (w[:, 2] - w[:, 0]) - (u[:, 2] - u[:, 0]) * (w[:, 1] - w[:, 0])
    ok = (v_lo <= v_hi) & (u_max >= 0) & (u_min <= width - 1) & (np.abs(area) > 1e-12)
    ids, u, w, inv, area, v_lo, rows = ids[ok], u[ok], w[ok], inv[ok], area[ok], v_lo[ok], (v_hi - v_lo + 1)[ok]

    du1, du2, dw1, dw2 = u[:, 1] - u[:, 0], u[:, 2] - u[:, 0], w[:, 1] - w[:, 0], w[:, 2] - w[:, 0]
    a1, a2 = dw2 / area, -dw1 / area
    bv1, bv2 = -du2 / area, du1 / area
    bc1, bc2 = (-u[:, 0] * dw2 + du2 * w[:, 0]) / area, (-du1 * w[:, 0] + u[:, 0] * dw1) / area
    d1, d2 = inv[:, 1] - inv[:, 0], inv[:, 2] - inv[:, 0]
    return _Faces(
        ids=ids,
        v_lo=v_lo,
        rows=rows,
        alpha=np.stack([-(a1 + a2), a1, a2], axis=1),
        beta_c=np.stack([1 - bc1 - bc2, bc1, bc2], axis=1),
        beta_v=np.stack([-(bv1 + bv2), bv1, bv2], axis=1),
        inv_u=a1 * d1 + a2 * d2,
        inv_v=bv1 * d1 + bv2 * d2,
        inv_c=inv[:, 0] + bc1 * d1 + bc2 * d2,
    )


@dataclass(frozen=True)
class _Spans:
    """Runs of pixels on one image row inside one face (R spans): every pixel of a span is a candidate."""

    base: np.ndarray  # (R,) int64, flat pixel index of the span's first pixel
    n: np.ndarray  # (R,) int64, its pixels
    inv0: np.ndarray  # (R,) 1/z at its first pixel, 1/metres
    slope: np.ndarray  # (R,) d(1/z)/du along it
    face_id: np.ndarray  # (R,) int64, the mesh face


def _spans(faces: _Faces, width: int) -> _Spans:
    """Expand every face into its (face, row) pairs and solve each row's span of pixel centres inside it."""
    face_of_row = np.repeat(np.arange(len(faces.ids)), faces.rows)
    v = faces.v_lo[face_of_row] + (
        np.arange(len(face_of_row)) - np.repeat(np.cumsum(faces.rows) - faces.rows, faces.rows)
    )
    al = faces.alpha[face_of_row]
    be = faces.beta_c[face_of_row] + faces.beta_v[face_of_row] * v[:, None]
    eps = 1e-7  # closes cracks between faces sharing an edge; the depth test picks one
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = (-eps - be) / al
    lo = np.where(al > 0, bound, -np.inf).max(axis=1)
    hi = np.where(al < 0, bound, np.inf).min(axis=1)
    flat_ok = np.where(al == 0, be >= -eps, True).all(axis=1)
    u0 = np.maximum(np.ceil(lo), 0)
    u1 = np.minimum(np.floor(hi), width - 1)
    n = np.where(flat_ok & (u1 >= u0), u1 - u0 + 1, 0).astype(np.int64)
    keep_rows = n > 0
    face_of_row, v, u0, n = face_of_row[keep_rows], v[keep_rows], u0[keep_rows].astype(np.int64), n[keep_rows]
    inv0 = faces.inv_u[face_of_row] * u0 + faces.inv_v[face_of_row] * v + faces.inv_c[face_of_row]
    return _Spans(v * width + u0, n, inv0, faces.inv_u[face_of_row], faces.ids[face_of_row])


def _zbuffer(spans: _Spans, pixels: int) -> np.ndarray:
    """The packed z-buffer (``pixels``,) int64: quantised depth << 24 | face of the nearest candidate, int64 max
    where none; the spans' pixels are expanded in chunks of whole spans of at most ``_CHUNK`` pixels."""
    n = spans.n
    key = np.full(pixels, np.iinfo(np.int64).max, dtype=np.int64)
    ends = np.cumsum(n)
    start = 0
    while start < len(n):
        stop = max(int(np.searchsorted(ends, (ends[start - 1] if start else 0) + _CHUNK, side="right")), start + 1)
        part = slice(start, stop)
        m = n[part]
        k = np.arange(int(m.sum()), dtype=np.int64) - np.repeat(np.cumsum(m) - m, m)
        inv_px = np.repeat(spans.inv0[part], m) + np.repeat(spans.slope[part], m) * k
        zq = np.rint(1.0 / (np.maximum(inv_px, 1e-9) * _KEY_QUANTUM_M))
        packed = (np.minimum(zq, (1 << 38) - 1).astype(np.int64) << _FACE_BITS) | np.repeat(spans.face_id[part], m)
        np.minimum.at(key, np.repeat(spans.base[part], m) + k, packed)
        start = stop
    return key


def _exact_depth(mesh: Mesh, intrinsics: PinholeIntrinsics, face: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Depth (H, W) float64 metres of the winning ``face`` (H, W) at each pixel: its plane through the pixel ray,
    in float64 (the z-buffer's quantised depth where that fails); ``inf`` where nothing is hit."""
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    depth = np.full(face.shape, np.inf)
    hit = face >= 0
    if hit.any():
        vv, uu = np.nonzero(hit)
        t = mesh.vertices[mesh.faces[face[hit]]]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        ray = np.stack([(uu - cx) / fx, (vv - cy) / fy, np.ones(len(uu))], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            zz = np.einsum("ij,ij->i", n, t[:, 0]) / np.einsum("ij,ij->i", n, ray)
        coarse = (key[hit] >> _FACE_BITS) * _KEY_QUANTUM_M
        depth[hit] = np.where(np.isfinite(zz) & (np.abs(zz - coarse) < 1e-3 + 1e-3 * coarse), zz, coarse)
    return depth


def clip_near(tri: np.ndarray, ids: np.ndarray, near_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip triangles (M, 3, 3) at the plane z = ``near_m``: the parts at z >= near_m, as triangles wound as
    the originals, with the index ``ids`` of the face each came from. One corner in front gives one triangle,
    two give two."""
    front = tri[:, :, 2] >= near_m
    n = front.sum(axis=1)
    out, out_ids = [tri[n == 3]], [ids[n == 3]]
    for count in (1, 2):
        sel = np.nonzero(n == count)[0]
        if not len(sel):
            continue
        t, f = tri[sel], front[sel]
        # Turn each triangle's corners cyclically (keeps the winding) so that corner 0 is the odd one out:
        # the one in front (count 1) or the one behind (count 2).
        odd = f if count == 1 else ~f
        first = np.argmax(odd, axis=1)
        order = (first[:, None] + np.arange(3)[None, :]) % 3
        t = np.take_along_axis(t, order[:, :, None], axis=1)
        p0, p1, p2 = t[:, 0], t[:, 1], t[:, 2]

        def cut(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            s = (near_m - a[:, 2]) / (b[:, 2] - a[:, 2])
            return a + s[:, None] * (b - a)

        q1, q2 = cut(p0, p1), cut(p0, p2)
        if count == 1:
            out.append(np.stack([p0, q1, q2], axis=1))
            out_ids.append(ids[sel])
        else:
            out += [np.stack([q1, p1, p2], axis=1), np.stack([q1, p2, q2], axis=1)]
            out_ids += [ids[sel], ids[sel]]
    return np.concatenate(out), np.concatenate(out_ids)
