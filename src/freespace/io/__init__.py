"""Readers and writers of point clouds and depth images, and :func:`read_points`, which picks one by suffix.

Every reader checks what a file claims (counts, sizes, types) against what it holds before allocating, and
rejects a malformed file with a :class:`~freespace.core.errors.FreespaceInputError` that names the file.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.io.cloud import Frame, PointCloud, check_file
from freespace.io.depth import (
    DEPTH_ENCODINGS,
    DepthEncoding,
    _back_project,
    decode_depth,
    depth_to_points,
    is_linear,
    read_depth_raw,
    read_intrinsics_json,
    to_z16,
)
from freespace.io.kitti import read_kitti_bin
from freespace.io.las import read_las
from freespace.io.lzf import lzf_compress, lzf_decompress
from freespace.io.npy import read_npy
from freespace.io.pcd import read_pcd, write_pcd
from freespace.io.ply import read_ply, write_ply
from freespace.io.realsense_csv import read_realsense_csv, read_realsense_csv_z16, write_realsense_csv

#: Point cloud suffix -> reader (read-only).
CLOUD_READERS: Mapping[str, Callable[[Path], PointCloud]] = MappingProxyType(
    {
        ".ply": read_ply,
        ".pcd": read_pcd,
        ".npy": read_npy,
        ".npz": read_npy,
        ".bin": read_kitti_bin,
        ".las": read_las,
        ".laz": read_las,
    }
)
#: Depth images: 16-bit PNG and PGM (raw samples and an encoding), and the RealSense Viewer's CSV (metres).
DEPTH_SUFFIXES = (".png", ".pgm", ".csv")


def read_points(
    path: str | os.PathLike[str],
    *,
    intrinsics: PinholeIntrinsics | str | None = None,
    depth_encoding: DepthEncoding | str | None = None,
) -> PointCloud:
    """Read a point cloud from any supported file, chosen by its suffix (case-insensitive).

    * ``.ply .pcd .npy .npz .bin .las .laz``: :func:`read_ply`, :func:`read_pcd`, :func:`read_npy`,
      :func:`read_kitti_bin` (KITTI frame, not re-axed: see ``frame``), :func:`read_las`.
    * ``.png .pgm``: a depth image, back-projected with the intrinsics into the sensor frame (x right, y down,
      z forward, metres); ``points`` float64, fields ``u``, ``v`` (int32 pixel column and row).
    * ``.csv``: a RealSense Viewer depth CSV (:func:`read_realsense_csv`, metres), back-projected the same way;
      without intrinsics or a sidecar, through the D435 preset of its size (``d435-848x480``, ``d435-1280x720``).

    Args:
        path: the file.
        intrinsics: depth images only: a :class:`PinholeIntrinsics`, a preset name from
            :data:`freespace.core.camera.PRESETS` (e.g. ``"primesense"``), or a JSON file path; default: the
            sidecar ``<stem>.json``, else ``intrinsics.json``, in the image's folder.
        depth_encoding: depth images only: a :class:`DepthEncoding` or a name in :data:`DEPTH_ENCODINGS`;
            default: linear with the JSON's ``depth_scale`` when it has one, else ``"z16"`` (millimetres).
            A CSV holds metres: it takes no encoding (and a sidecar's ``depth_scale`` does not apply to it).

    Raises:
        FreespaceInputError: naming the file: missing, a directory, an unknown suffix, no intrinsics for a
            depth image, or anything its reader rejects.
    """
    p = check_file(path)
    suffix = p.suffix.lower()
    reader = CLOUD_READERS.get(suffix)
    if reader is not None:
        return reader(p)
    if suffix == ".csv":
        return _read_csv_cloud(p, intrinsics, depth_encoding)
    if suffix in DEPTH_SUFFIXES:
        return _read_depth_cloud(p, intrinsics, depth_encoding)
    known = " ".join((*CLOUD_READERS, *DEPTH_SUFFIXES))
    raise FreespaceInputError(f"unknown point cloud suffix {p.suffix!r}; supported: {known}", p)


def _read_depth_cloud(
    p: Path, intrinsics: PinholeIntrinsics | str | None, depth_encoding: DepthEncoding | str | None
) -> PointCloud:
    camera, depth_scale = _resolve_intrinsics(p, intrinsics)
    if isinstance(depth_encoding, DepthEncoding):
        encoding = depth_encoding
    elif isinstance(depth_encoding, str):
        if depth_encoding not in DEPTH_ENCODINGS:
            raise FreespaceInputError(
                f"unknown depth encoding {depth_encoding!r}; named encodings: {', '.join(DEPTH_ENCODINGS)}", p
            )
        encoding = DEPTH_ENCODINGS[depth_encoding]
    elif depth_encoding is None:
        encoding = DepthEncoding(scale=depth_scale) if depth_scale is not None else DEPTH_ENCODINGS["z16"]
    else:
        raise FreespaceInputError(
            f"depth_encoding must be a DepthEncoding or a name, got {type(depth_encoding).__name__}", p
        )
    raw = read_depth_raw(p, byte_order=encoding.byte_order)
    depth = decode_depth(raw, encoding, dtype=np.float64)
    try:
        points, u, v = _back_project(depth, camera)
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, p) from exc
    return PointCloud(points=points, fields={"u": u, "v": v}, path=str(p), frame="sensor")


def _read_csv_cloud(
    p: Path, intrinsics: PinholeIntrinsics | str | None, depth_encoding: DepthEncoding | str | None
) -> PointCloud:
    if depth_encoding is not None:
        raise FreespaceInputError(
            "a RealSense CSV holds depths in metres: a depth encoding or depth scale does not apply to it", p
        )
    metres = read_realsense_csv(p, dtype=np.float64)
    if intrinsics is None and intrinsics_sidecar(p) is None:
        camera = _d435_preset(p, metres.shape)
    else:
        camera, _ = _resolve_intrinsics(p, intrinsics)  # a sidecar's depth_scale is for raw samples, not metres
    try:
        points, u, v = _back_project(metres, camera)
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, p) from exc
    return PointCloud(points=points, fields={"u": u, "v": v}, path=str(p), frame="sensor")


def _d435_preset(p: Path, shape: tuple[int, int]) -> PinholeIntrinsics:
    """The D435 preset of a (H, W) frame: RealSense Viewer CSVs carry no intrinsics, and the D435 is the camera
    freespace models; its presets are near any D43x unit's depth stream."""
    height, width = shape
    for name, camera in PRESETS.items():
        if name.startswith("d435-") and (camera.width, camera.height) == (width, height):
            return camera
    sizes = ", ".join(f"{c.width} x {c.height}" for n, c in PRESETS.items() if n.startswith("d435-"))
    raise FreespaceInputError(
        f"a RealSense CSV of {width} x {height} has no D435 preset (those are {sizes}); give intrinsics "
        f"(--intrinsics, or intrinsics= in Python), or put {p.stem}.json or intrinsics.json beside it",
        p,
    )


def intrinsics_sidecar(path: str | os.PathLike[str]) -> Path | None:
    """The intrinsics JSON a depth image brings along: ``<stem>.json`` beside it, else ``intrinsics.json`` in its
    folder; None when neither is there."""
    p = Path(path)
    for sidecar in (p.with_suffix(".json"), p.parent / "intrinsics.json"):
        if sidecar.is_file():
            return sidecar
    return None


def _resolve_intrinsics(p: Path, intrinsics: PinholeIntrinsics | str | None) -> tuple[PinholeIntrinsics, float | None]:
    if isinstance(intrinsics, PinholeIntrinsics):
        return intrinsics, None
    if isinstance(intrinsics, str | os.PathLike):
        if isinstance(intrinsics, str) and intrinsics in PRESETS:
            return PRESETS[intrinsics], None
        if Path(intrinsics).suffix.lower() == ".json" or Path(intrinsics).exists():
            return read_intrinsics_json(intrinsics)
        raise FreespaceInputError(
            f"intrinsics {str(intrinsics)!r} is neither a preset ({', '.join(PRESETS)}) nor a JSON file", p
        )
    if intrinsics is not None:
        raise FreespaceInputError(
            f"intrinsics must be PinholeIntrinsics, a preset name or a JSON path, got {type(intrinsics).__name__}",
            p,
        )
    sidecar = intrinsics_sidecar(p)
    if sidecar is not None:
        return read_intrinsics_json(sidecar)
    raise FreespaceInputError(
        f"a depth image needs intrinsics: give a preset such as 'primesense' or a JSON file (--intrinsics, or "
        f"intrinsics= in Python), or put {p.stem}.json or intrinsics.json beside it",
        p,
    )


__all__ = [
    "CLOUD_READERS",
    "DEPTH_ENCODINGS",
    "DEPTH_SUFFIXES",
    "DepthEncoding",
    "Frame",
    "PointCloud",
    "decode_depth",
    "depth_to_points",
    "intrinsics_sidecar",
    "is_linear",
    "lzf_compress",
    "lzf_decompress",
    "read_depth_raw",
    "read_intrinsics_json",
    "read_kitti_bin",
    "read_las",
    "read_npy",
    "read_pcd",
    "read_ply",
    "read_points",
    "read_realsense_csv",
    "read_realsense_csv_z16",
    "to_z16",
    "write_pcd",
    "write_ply",
    "write_realsense_csv",
]
