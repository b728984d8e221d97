"""NumPy point clouds: ``.npy`` arrays and ``.npz`` archives, loaded without pickles.

The array header is read and checked against the bytes that are really there before NumPy allocates anything,
so a header claiming 10^12 points fails at once instead of exhausting memory.
"""

from __future__ import annotations

import io
import math
import os
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.io.cloud import PointCloud, check_file, stack_xyz

_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK\x03\x04"
_MAX_HEADER = 1 << 16  # bytes; NumPy's own limit is 10000
_DEFLATE_MAX_RATIO = 1100  # deflate expands by at most ~1032x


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
            holds objects (pickles are never loaded), has no usable array, or one of the wrong shape/dtype.
    """
    p = check_file(path)
    try:
        with open(p, "rb") as f:
            magic = f.read(8)
            if magic.startswith(_NPY_MAGIC):
                f.seek(0)
                return _to_cloud(_read_checked_array(f, p.stat().st_size, p, "array"), {}, p)
    except OSError as exc:
        raise FreespaceInputError(f"cannot read: {exc.strerror or exc}", p) from exc
    if magic.startswith(_ZIP_MAGIC):
        return _read_npz(p)
    raise FreespaceInputError("not a NumPy .npy or .npz file (no NUMPY or zip magic bytes)", p)


def _read_npz(p: Path) -> PointCloud:
    try:
        with zipfile.ZipFile(p) as archive:
            members = {
                info.filename.removesuffix(".npy"): info
                for info in archive.infolist()
                if info.filename.endswith(".npy") and not info.is_dir()
            }
            if not members:
                raise FreespaceInputError("npz archive holds no .npy arrays", p)
            if "points" in members:
                key = "points"
            elif len(members) == 1:
                key = next(iter(members))
            else:
                raise FreespaceInputError(
                    f"npz archive holds {len(members)} arrays ({', '.join(sorted(members))}) "
                    "and none is named 'points'",
                    p,
                )
            array = _read_member(archive, members[key], p)
            extras = {}
            for name, info in members.items():
                if name == key:
                    continue
                extra = _read_member(archive, info, p)
                if extra.ndim >= 1 and extra.dtype.kind in "biuf" and len(extra) == len(array):
                    extras[name] = extra
    except FreespaceInputError:
        raise
    except Exception as exc:  # zipfile raises BadZipFile, zlib.error, EOFError, RuntimeError (encrypted), ...
        raise FreespaceInputError(f"npz archive is corrupt or unsupported ({exc})", p) from exc
    return _to_cloud(array, extras, p)


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, p: Path) -> np.ndarray:
    what = f"array {info.filename!r}"
    if info.compress_type == zipfile.ZIP_STORED:
        if info.file_size != info.compress_size:
            raise FreespaceInputError(f"npz {what} has inconsistent stored sizes", p)
    elif info.compress_type == zipfile.ZIP_DEFLATED:
        if info.file_size > _DEFLATE_MAX_RATIO * info.compress_size + 1024:
            raise FreespaceInputError(
                f"npz {what} claims {info.file_size} bytes from {info.compress_size} compressed: impossible",
                p,
            )
    else:
        raise FreespaceInputError(f"npz {what} uses an unsupported compression method {info.compress_type}", p)
    with archive.open(info) as member:
        # zipfile stops at file_size and checks the CRC at the end of the member.
        data = member.read(_MAX_HEADER)
        header = _read_header(io.BytesIO(data), p, what)
        _check_size(header, info.file_size - header.offset, p, what)
        payload = data[header.offset :] + member.read()
    return _array_from(payload, header, p, what)


def _read_checked_array(f: IO[bytes], file_size: int, p: Path, what: str) -> np.ndarray:
    data = f.read(_MAX_HEADER)
    header = _read_header(io.BytesIO(data), p, what)
    _check_size(header, file_size - header.offset, p, what)
    payload = data[header.offset :] + f.read()
    return _array_from(payload, header, p, what)


@dataclass(frozen=True)
class _NpyHeader:
    shape: tuple[int, ...]
    fortran: bool
    dtype: np.dtype
    offset: int  # bytes before the payload

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize


def _read_header(f: IO[bytes], p: Path, what: str) -> _NpyHeader:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NumPy warns while it repairs Python 2 headers; checks follow
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise FreespaceInputError(f"npy {what}: format version {version} is not supported", p)
    except FreespaceInputError:
        raise
    except Exception as exc:  # NumPy's header parser raises ValueError, SyntaxError, tokenize errors, ...
        raise FreespaceInputError(f"npy {what} has a malformed header ({type(exc).__name__}: {exc})", p) from exc
    if dtype.hasobject:
        raise FreespaceInputError(f"npy {what} holds Python objects; pickles are never loaded", p)
    if any(not isinstance(d, int) or d < 0 for d in shape):
        raise FreespaceInputError(f"npy {what} has an invalid shape {shape}", p)
    return _NpyHeader(tuple(shape), bool(fortran), dtype, f.tell())


def _check_size(header: _NpyHeader, available: int, p: Path, what: str) -> None:
    """Compare the header's claim with the bytes really there, before anything is allocated."""
    needed = header.nbytes
    if needed != available:
        problem = "truncated file" if needed > available else "extra bytes after the array"
        raise FreespaceInputError(
            f"npy {what} of shape {header.shape} {header.dtype} needs {needed} bytes but {available} follow "
            f"its header ({problem})",
            p,
        )


def _array_from(payload: bytes, header: _NpyHeader, p: Path, what: str) -> np.ndarray:
    if len(payload) != header.nbytes:
        raise FreespaceInputError(f"npy {what}: {len(payload)} payload bytes, expected {header.nbytes}", p)
    count = math.prod(header.shape)
    if header.fortran:
        return np.frombuffer(payload, dtype=header.dtype, count=count).reshape(header.shape[::-1]).T
    return np.frombuffer(payload, dtype=header.dtype, count=count).reshape(header.shape)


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
