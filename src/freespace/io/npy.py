"""NumPy point clouds: ``.npy`` arrays and ``.npz`` archives, loaded without pickles.

The array header is read and checked against the bytes that are really there before NumPy allocates anything,
so a header claiming 10^12 points fails at once instead of exhausting memory; an ``.npz`` member's size in the
zip directory is checked against :data:`~freespace.core.limits.MAX_NPZ_BYTES` and
:data:`~freespace.core.limits.MAX_INFLATE_RATIO` before it is decompressed (:class:`~freespace.core.inputs.NpzArchive`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import NPY_MAGIC, ZIP_MAGIC, NpyHeader, NpzArchive, input_errors, read_npy_file
from freespace.core.limits import MAX_POINTS
from freespace.io.cloud import PointCloud, check_file, stack_xyz


def read_npy(path: str | os.PathLike[str]) -> PointCloud:
    """Read a point cloud saved by ``np.save`` (``.npy``) or ``np.savez[_compressed]`` (``.npz``).

    Accepted arrays (the content decides, not the suffix):

    * (N, C) numeric with C >= 3: columns 0, 1, 2 are x, y, z (metres); further columns become fields
      ``"column_3"``, ``"column_4"``, ... in the array's dtype;
    * (N,) structured with numeric fields ``x``, ``y``, ``z``; its other fields become fields by name.

    In an ``.npz`` the cloud is the array named ``points``, or the only array; every other array with N rows
    becomes a field under its own name.

    Returns:
        PointCloud, ``points`` float64 if the coordinates are float64, else float32; ``frame="file"``.

    Raises:
        FreespaceInputError: naming the file, when it is not an npy/npz file, is truncated or has extra bytes,
            holds objects (pickles are never loaded), has no usable array, or one of the wrong shape/dtype, or
            is over a limit of :mod:`freespace.core.limits` (points, decompressed bytes, expansion).
    """
    p = check_file(path)
    with input_errors(p), open(p, "rb") as f:
        magic = f.read(8)
    if magic.startswith(NPY_MAGIC):
        _, array = read_npy_file(p, "npy array", lambda header: _check_rows(header, p, "array"))
        return _to_cloud(array, {}, p)
    if magic.startswith(ZIP_MAGIC):
        return _read_npz(p)
    raise FreespaceInputError("not a NumPy .npy or .npz file (no NUMPY or zip magic bytes)", p)


def _read_npz(p: Path) -> PointCloud:
    with NpzArchive(p, "npz archive") as archive:
        members = archive.members
        if not members:
            raise FreespaceInputError("npz archive holds no .npy arrays", p)
        if "points" in members:
            key = "points"
        elif len(members) == 1:
            key = next(iter(members))
        else:
            raise FreespaceInputError(
                f"npz archive holds {len(members)} arrays ({', '.join(sorted(members)[:8])}) "
                "and none is named 'points'",
                p,
            )
        header = archive.header(key)
        _check_rows(header, p, f"array {key!r}")
        array = archive.read(key, header)
        extras = {}
        for name in members:
            if name == key:
                continue
            extra_header = archive.header(name)
            # Only arrays that can be fields (numeric, one row per point) are decompressed.
            if (
                extra_header.shape
                and extra_header.shape[0] == len(array)
                and extra_header.dtype.kind in "biuf"
                and len(extra_header.shape) <= 2
            ):
                extras[name] = archive.read(name, extra_header)
    return _to_cloud(array, extras, p)


def _check_rows(header: NpyHeader, p: Path, what: str) -> None:
    """Refuse an array of more rows (points) than :data:`~freespace.core.limits.MAX_POINTS`, before it is read."""
    if header.shape:
        MAX_POINTS.check(header.shape[0], p, what)


def _to_cloud(array: np.ndarray, extras: dict[str, np.ndarray], p: Path) -> PointCloud:
    fields: dict[str, np.ndarray] = {}
    if array.dtype.names is not None:
        names = array.dtype.names
        missing = [c for c in "xyz" if c not in names]
        if missing or array.ndim != 1:
            raise FreespaceInputError(
                f"structured array must be (N,) with fields x, y, z; got shape {array.shape} "
                f"with fields {', '.join(names)}",
                p,
            )
        for c in "xyz":
            sub = array.dtype.fields[c][0]
            if sub.shape != () or sub.kind not in "iuf":
                raise FreespaceInputError(f"structured field {c!r} must be a numeric scalar, got {sub}", p)
        float64 = any(array.dtype.fields[c][0] == np.float64 for c in "xyz")
        points = stack_xyz(array["x"], array["y"], array["z"], float64)
        for name in names:
            if name in ("x", "y", "z"):
                continue
            sub = array.dtype.fields[name][0]
            if sub.base.kind in "biuf" and len(sub.shape) <= 1:
                fields[name] = _native_copy(array[name])
    else:
        if array.ndim != 2 or array.shape[1] < 3 or array.dtype.kind not in "iuf":
            raise FreespaceInputError(
                f"points must be an (N, >=3) integer or float array, got {array.shape} {array.dtype}", p
            )
        points = stack_xyz(array[:, 0], array[:, 1], array[:, 2], array.dtype == np.float64)
        for j in range(3, array.shape[1]):
            fields[f"column_{j}"] = _native_copy(array[:, j])
    for name, extra in extras.items():
        if name not in fields and extra.ndim <= 2 and extra.dtype.names is None:
            fields[name] = _native_copy(extra)
    return PointCloud(points=points, fields=fields, path=str(p))


def _native_copy(values: np.ndarray) -> np.ndarray:
    return np.array(values, dtype=values.dtype.newbyteorder("="), order="C")


__all__ = ["read_npy"]
