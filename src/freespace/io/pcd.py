"""PCD (Point Cloud Library) point clouds, v0.7 and v0.6 headers; DATA ascii, binary and binary_compressed.

Layouts, as PCL writes and reads them:

* ``binary``: little-endian records, one per point, fields in header order (padding fields ``_`` included).
* ``binary_compressed``: uint32 compressed size, uint32 uncompressed size, then an LZF stream that expands to
  the fields one after the other, each field's whole column (N x COUNT values) in turn; padding fields ``_``
  have no column there.
* PCL pads binary files with zero bytes up to a memory page; such padding is accepted, anything else after the
  payload is an error.
"""

from __future__ import annotations

import os
import re
import struct
from dataclasses import dataclass
from typing import BinaryIO, Literal

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import input_errors
from freespace.core.limits import MAX_POINTS
from freespace.io import cloud
from freespace.io.cloud import AsciiLines, PointCloud
from freespace.io.lzf import MAX_RATIO, lzf_compress, lzf_decompress

PcdData = Literal["ascii", "binary", "binary_compressed"]

#: (TYPE, SIZE) -> NumPy dtype code (little-endian on disk).
PCD_TYPES: dict[tuple[str, int], str] = {
    ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
    ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8",
    ("F", 4): "f4", ("F", 8): "f8",
}  # fmt: skip
_CODE_TO_TYPE = {code: key for key, code in PCD_TYPES.items()}
_VERSIONS = ("0.7", ".7", "0.6", ".6")
_DATA = ("ascii", "binary", "binary_compressed")
_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_MAX_HEADER = 1 << 20
_MAX_COUNT = 1 << 20  # values per field; PCL's largest descriptors hold a few thousand
_MAX_RECORD = 1 << 24  # bytes per point
_UINT = re.compile(r"[0-9]{1,19}")
_INT = re.compile(r"[+-]?[0-9]{1,40}")


@dataclass(frozen=True)
class _Field:
    name: str
    code: str  # NumPy dtype code, e.g. "f4"
    count: int

    @property
    def nbytes(self) -> int:
        return np.dtype(self.code).itemsize * self.count


@dataclass(frozen=True)
class _Header:
    fields: tuple[_Field, ...]
    width: int
    height: int
    data: str
    body: int  # offset of the first payload byte

    @property
    def points(self) -> int:
        return self.width * self.height


def read_pcd(path: str | os.PathLike[str]) -> PointCloud:
    """Read a PCD file.

    Args:
        path: a ``.pcd`` file (VERSION 0.7 or 0.6; DATA ascii, binary or binary_compressed).

    Returns:
        PointCloud with ``points`` (N, 3), N = WIDTH x HEIGHT, float64 if any of x, y, z is ``F 8`` else
        float32; NaN points are kept. Other fields go to ``fields`` in their own dtype, (N,) or (N, COUNT);
        padding fields ``_`` are dropped. ``organized`` is (HEIGHT, WIDTH) when HEIGHT > 1. VIEWPOINT is read
        and checked but not applied: coordinates are returned as stored (``frame="file"``).

    Raises:
        FreespaceInputError: naming the file, for a malformed header (unknown keys, types or sizes, lists of
            different lengths, no x/y/z, WIDTH x HEIGHT != POINTS, non-UTF-8), a payload that does not
            match it (truncated, extra rows or bytes), non-numeric ascii values, or a corrupt LZF stream.
    """
    p = cloud.check_file(path)
    with input_errors(p), open(p, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        header = _parse_header(f.read(_MAX_HEADER), size, p)
        _check_room(header, size - header.body, p)
        if header.data == "ascii":
            MAX_POINTS.check(header.points, p, "PCD cloud")
            f.seek(header.body)
            columns = _read_ascii(f, header, p)
        else:
            f.seek(0)
            data = f.read()
    if header.data == "binary":
        MAX_POINTS.check(header.points, p, "PCD cloud")
        columns = _read_binary(data, header, p)
    elif header.data == "binary_compressed":
        columns = _read_compressed(data, header, p)
    codes = {f.name: f.code for f in header.fields}
    float64 = "f8" in (codes["x"], codes["y"], codes["z"])
    points = np.empty((header.points, 3), dtype=np.float64 if float64 else np.float32)
    for i, axis in enumerate("xyz"):
        points[:, i] = columns[axis].reshape(-1)
    fields = {}
    for f in header.fields:
        if f.name in ("x", "y", "z", "_"):
            continue
        values = columns[f.name]
        values = values.reshape(-1) if f.count == 1 else values.reshape(header.points, f.count)
        fields[f.name] = np.array(values, dtype=np.dtype(f.code), order="C")  # native order, own memory
    organized = (header.height, header.width) if header.height > 1 else None
    return PointCloud(points=points, fields=fields, path=str(p), organized=organized)


def _parse_header(data: bytes, size: int, path: os.PathLike[str]) -> _Header:
    """The header at the start of ``data`` (the file's first bytes; ``size``: the whole file's)."""
    entries: dict[str, list[str]] = {}
    pos = 0
    line_no = 0
    while True:
        if pos >= len(data):
            raise FreespaceInputError("PCD header has no DATA line (truncated file, or not a PCD file)", path)
        nl = data.find(b"\n", pos, _MAX_HEADER)
        if nl < 0:
            if size > len(data):
                raise FreespaceInputError(
                    f"PCD header has no DATA line within the first {_MAX_HEADER} bytes (not a PCD file?)",
                    path,
                )
            nl = len(data)  # last line without a newline
        raw = data[pos:nl]
        pos = nl + 1
        line_no += 1
        _, tokens = cloud.header_line(raw, line_no, path, "PCD", " (not a PCD file?)")
        if not tokens or tokens[0].startswith("#"):
            continue
        key = tokens[0].upper()
        if key not in _KEYS:
            raise FreespaceInputError(f"PCD header line {line_no}: unknown entry {tokens[0]!r}", path)
        if key in entries:
            raise FreespaceInputError(f"PCD header line {line_no}: a second {key} entry", path)
        if len(tokens) < 2:
            raise FreespaceInputError(f"PCD header line {line_no}: {key} has no value", path)
        entries[key] = tokens[1:]
        if key == "DATA":
            break
    return _build_header(entries, min(pos, len(data)), path)


def _build_header(entries: dict[str, list[str]], body: int, path: os.PathLike[str]) -> _Header:
    if "VERSION" in entries and (len(entries["VERSION"]) != 1 or entries["VERSION"][0] not in _VERSIONS):
        raise FreespaceInputError(f"PCD VERSION {' '.join(entries['VERSION'])!r} is not supported (0.7 or 0.6)", path)
    for key in ("FIELDS", "SIZE", "TYPE"):
        if key not in entries:
            raise FreespaceInputError(f"PCD header has no {key} line", path)
    names = entries["FIELDS"]
    sizes = [_uint(s, "SIZE", path) for s in entries["SIZE"]]
    types = entries["TYPE"]
    counts = [_uint(s, "COUNT", path) for s in entries["COUNT"]] if "COUNT" in entries else [1] * len(names)
    for key, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != len(names):
            raise FreespaceInputError(f"PCD {key} has {len(values)} entries but FIELDS has {len(names)}", path)
    fields = []
    for name, size, type_, count in zip(names, sizes, types, counts, strict=True):
        code = PCD_TYPES.get((type_.upper(), size))
        if code is None:
            raise FreespaceInputError(
                f"PCD field {name!r} has TYPE {type_!r} SIZE {size}: not one of I1 I2 I4 I8 U1 U2 U4 U8 F4 F8",
                path,
            )
        if not 1 <= count <= _MAX_COUNT:
            raise FreespaceInputError(f"PCD field {name!r} has COUNT {count}, must be in 1..{_MAX_COUNT}", path)
        if name != "_" and any(f.name == name for f in fields):
            raise FreespaceInputError(f"PCD FIELDS names {name!r} twice", path)
        fields.append(_Field(name, code, count))
    record = sum(f.nbytes for f in fields)
    if record > _MAX_RECORD:
        raise FreespaceInputError(f"PCD point record of {record} bytes is absurd (at most {_MAX_RECORD})", path)
    by_name = {f.name: f for f in fields}
    missing = [c for c in "xyz" if c not in by_name]
    if missing:
        raise FreespaceInputError(f"PCD file lacks fields {', '.join(missing)} (has {' '.join(names)})", path)
    for axis in "xyz":
        if by_name[axis].count != 1:
            raise FreespaceInputError(f"PCD field {axis!r} has COUNT {by_name[axis].count}, must be 1", path)
    width = _single_uint(entries, "WIDTH", path)
    height = _single_uint(entries, "HEIGHT", path)
    points = _single_uint(entries, "POINTS", path)
    if width is None and points is None:
        raise FreespaceInputError("PCD header has neither WIDTH nor POINTS", path)
    if height is None:
        height = 1
    if width is None:
        width = points // height if height else 0
    if points is None:
        points = width * height
    if width * height != points:
        raise FreespaceInputError(f"PCD WIDTH x HEIGHT = {width} x {height} does not match POINTS {points}", path)
    if "VIEWPOINT" in entries:
        viewpoint = entries["VIEWPOINT"]
        try:
            ok = len(viewpoint) == 7 and all(np.isfinite(float(v)) for v in viewpoint)
        except ValueError:
            ok = False
        if not ok:
            raise FreespaceInputError(
                f"PCD VIEWPOINT must be 7 numbers (tx ty tz qw qx qy qz), got {' '.join(viewpoint)!r}", path
            )
    data = entries["DATA"]
    if len(data) != 1 or data[0].lower() not in _DATA:
        raise FreespaceInputError(f"PCD DATA must be one of {', '.join(_DATA)}, got {' '.join(data)!r}", path)
    return _Header(tuple(fields), width, height, data[0].lower(), body)


def _check_room(header: _Header, remaining: int, path: os.PathLike[str]) -> None:
    """Refuse a POINTS the payload has no room for, before anything is read or allocated: binary records take
    their bytes; an ascii row at least two (a digit and a line end)."""
    if header.data == "binary":
        record = sum(f.nbytes for f in header.fields)
        needed = header.points * record
        if needed > remaining:
            raise FreespaceInputError(
                f"PCD binary payload needs {needed} bytes ({header.points} points of {record}) but only "
                f"{remaining} follow the header (truncated file or wrong POINTS)",
                path,
            )
    elif header.data == "ascii" and 2 * header.points > remaining:
        raise FreespaceInputError(
            f"PCD header declares POINTS {header.points} but the {remaining}-byte ascii payload holds at most "
            f"{remaining // 2} rows (truncated file or wrong POINTS)",
            path,
        )


def _uint(token: str, key: str, path: os.PathLike[str]) -> int:
    if not _UINT.fullmatch(token):
        raise FreespaceInputError(f"PCD {key} value {token!r} is not a non-negative integer", path)
    return int(token)


def _single_uint(entries: dict[str, list[str]], key: str, path: os.PathLike[str]) -> int | None:
    if key not in entries:
        return None
    if len(entries[key]) != 1:
        raise FreespaceInputError(f"PCD {key} must be one integer, got {' '.join(entries[key])!r}", path)
    return _uint(entries[key][0], key, path)


def _record_dtype(fields: tuple[_Field, ...]) -> np.dtype:
    parts: list[tuple[str, str] | tuple[str, str, tuple[int]]] = []
    for i, f in enumerate(fields):
        name = f" pad{i}" if f.name == "_" else f.name  # a space: no PCD field name can hold one
        parts.append((name, "<" + f.code) if f.count == 1 else (name, "<" + f.code, (f.count,)))
    return np.dtype(parts)


def _read_binary(data: bytes, header: _Header, path: os.PathLike[str]) -> dict[str, np.ndarray]:
    dtype = _record_dtype(header.fields)
    needed = header.points * dtype.itemsize
    remaining = len(data) - header.body
    if needed > remaining:
        raise FreespaceInputError(
            f"PCD binary payload needs {needed} bytes ({header.points} points of {dtype.itemsize}) but only "
            f"{remaining} follow the header (truncated file or wrong POINTS)",
            path,
        )
    cloud.check_trailing(data, header.body + needed, path, f"{header.points} PCD points")
    table = np.frombuffer(data, dtype=dtype, count=header.points, offset=header.body)
    return {f.name: table[f.name] for f in header.fields if f.name != "_"}


def _read_compressed(data: bytes, header: _Header, path: os.PathLike[str]) -> dict[str, np.ndarray]:
    start = header.body
    if header.points == 0 and start >= len(data):
        return {f.name: np.empty(0, dtype=f.code) for f in header.fields if f.name != "_"}
    if len(data) - start < 8:
        raise FreespaceInputError("PCD binary_compressed payload is truncated: no room for its two uint32 sizes", path)
    compressed, uncompressed = struct.unpack_from("<II", data, start)
    packed = [f for f in header.fields if f.name != "_"]
    expected = header.points * sum(f.nbytes for f in packed)
    if uncompressed != expected:
        raise FreespaceInputError(
            f"PCD binary_compressed payload claims {uncompressed} uncompressed bytes but "
            f"{header.points} points "
            f"of the declared fields need {expected}",
            path,
        )
    if compressed > len(data) - start - 8:
        raise FreespaceInputError(
            f"PCD binary_compressed payload claims {compressed} compressed bytes but only "
            f"{len(data) - start - 8} follow (truncated file)",
            path,
        )
    if uncompressed > MAX_RATIO * compressed:
        raise FreespaceInputError(
            f"PCD binary_compressed payload: {compressed} LZF bytes cannot expand to {uncompressed}", path
        )
    cloud.check_trailing(data, start + 8 + compressed, path, "PCD binary_compressed payload")
    MAX_POINTS.check(header.points, path, "PCD cloud")
    try:
        raw = lzf_decompress(data[start + 8 : start + 8 + compressed], uncompressed)
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"PCD binary_compressed payload is corrupt: {exc.reason}", path) from exc
    columns = {}
    offset = 0
    for f in packed:
        n = header.points * f.count
        columns[f.name] = np.frombuffer(raw, dtype="<" + f.code, count=n, offset=offset)
        offset += n * np.dtype(f.code).itemsize
    return columns


def _read_ascii(f: BinaryIO, header: _Header, path: os.PathLike[str]) -> dict[str, np.ndarray]:
    """The columns of an ascii payload, parsed block by block into a table of POINTS records (padding fields
    ``_`` are parsed as numbers and dropped)."""
    parts: list[tuple[str, str] | tuple[str, str, tuple[int]]] = []
    for i, fld in enumerate(header.fields):
        name, code = (f" pad{i}", "f8") if fld.name == "_" else (fld.name, fld.code)
        parts.append((name, code) if fld.count == 1 else (name, code, (fld.count,)))
    dtype = np.dtype(parts)
    width = sum(fld.count for fld in header.fields)
    table = np.empty(header.points, dtype=dtype)
    lines = AsciiLines(f, path, "PCD ascii payload")
    row = 0
    for block in lines.take(header.points):

        def diagnose(k: int, tokens: list[bytes], row: int = row) -> None:
            _diagnose_row(tokens, row + k, header.fields, width, path)

        rows = cloud.parse_block(block, dtype, width, diagnose, path, "PCD ascii payload")
        table[row : row + len(rows)] = rows
        row += len(rows)
    extra = lines.rest()
    if row != header.points or extra:
        raise FreespaceInputError(
            f"PCD ascii payload has {row + extra} rows but the header declares POINTS {header.points}", path
        )
    return {fld.name: table[fld.name] for fld in header.fields if fld.name != "_"}


def _diagnose_row(
    tokens: list[bytes], row: int, fields: tuple[_Field, ...], width: int, path: os.PathLike[str]
) -> None:
    """Raise for an ascii row (0-based ``row``) with the wrong number of values, or a value its field's type
    cannot hold."""
    if len(tokens) != width:
        raise FreespaceInputError(f"PCD ascii row {row + 1} has {len(tokens)} values, expected {width}", path)
    col = 0
    for fld in fields:
        for token in tokens[col : col + fld.count]:
            _check_token(token.decode("latin-1"), fld, row, path)
        col += fld.count


def _check_token(token: str, fld: _Field, row: int, path: os.PathLike[str]) -> None:
    dtype = np.dtype("f8" if fld.name == "_" else fld.code)
    if dtype.kind in "iu" and _INT.fullmatch(token):
        info = np.iinfo(dtype)
        if not info.min <= int(token) <= info.max:
            raise FreespaceInputError(
                f"PCD ascii field {fld.name!r} ({fld.code}) holds {token[:40]!r} in row {row + 1}, outside "
                f"[{info.min}, {info.max}]",
                path,
            )
        return
    if dtype.kind == "f":
        try:
            float(token)
            return
        except ValueError:
            pass
    raise FreespaceInputError(
        f"PCD ascii field {fld.name!r} ({fld.code}) holds {token[:40]!r} in row {row + 1}: not a number of that type",
        path,
    )


# --- writer -------------------------------------------------------------------------------------------------


def write_pcd(
    path: str | os.PathLike[str],
    points: np.ndarray,
    fields: dict[str, np.ndarray] | None = None,
    data: PcdData = "binary",
    organized: tuple[int, int] | None = None,
) -> None:
    """Write a point cloud as a PCD v0.7 file (atomically: never a half-written file).

    Args:
        path: output file.
        points: (N, 3) float32 or float64, metres (``F 4`` or ``F 8`` fields x, y, z); NaN rows allowed.
        fields: extra fields, name -> (N,) or (N, k) array (COUNT k) of any 1-8 byte integer, float32 or
            float64 dtype.
        data: ``binary`` (default), ``binary_compressed`` (LZF, column by column) or ``ascii`` (floats as the
            shortest decimal that reads back exactly).
        organized: (height, width) with height x width = N for an organized cloud; default (1, N).
    """
    if data not in _DATA:
        raise FreespaceInputError(f"PCD data must be one of {', '.join(_DATA)}, got {data!r}")
    columns = cloud.writer_columns(points, fields, frozenset(_CODE_TO_TYPE), "PCD", allow_2d=True)
    n = len(columns["x"])
    height, width = (1, n) if organized is None else organized
    if height < 0 or width < 0 or height * width != n:
        raise FreespaceInputError(f"PCD organized (height, width) = {organized} does not hold {n} points")
    specs = [(name, v.dtype.str[1:], 1 if v.ndim == 1 else v.shape[1]) for name, v in columns.items()]
    header = (
        "\n".join(
            [
                "# .PCD v0.7 - Point Cloud Data file format (written by freespace)",
                "VERSION 0.7",
                "FIELDS " + " ".join(name for name, _, _ in specs),
                "SIZE " + " ".join(str(_CODE_TO_TYPE[code][1]) for _, code, _ in specs),
                "TYPE " + " ".join(_CODE_TO_TYPE[code][0] for _, code, _ in specs),
                "COUNT " + " ".join(str(count) for _, _, count in specs),
                f"WIDTH {width}",
                f"HEIGHT {height}",
                "VIEWPOINT 0 0 0 1 0 0 0",
                f"POINTS {n}",
                f"DATA {data}",
            ]
        )
        + "\n"
    )
    if data == "ascii":
        body = cloud.ascii_rows([c for v in columns.values() for c in (v[:, None] if v.ndim == 1 else v).T])
    elif data == "binary":
        body = cloud.packed_rows(list(columns.values()), "<")
    else:
        raw = b"".join(np.ascontiguousarray(v, dtype="<" + v.dtype.str[1:]).tobytes() for v in columns.values())
        compressed = lzf_compress(raw)
        body = struct.pack("<II", len(compressed), len(raw)) + compressed
    with atomic_write(path) as tmp:
        tmp.write_bytes(header.encode("ascii") + body)


__all__ = ["PCD_TYPES", "read_pcd", "write_pcd"]
