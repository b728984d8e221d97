"""LAS / LAZ point clouds through laspy (the optional extra ``freespace[las]``; LAZ also needs lazrs)."""

from __future__ import annotations

import os
import struct
from typing import BinaryIO

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import input_errors, one_line
from freespace.core.limits import MAX_POINTS
from freespace.io.cloud import PointCloud, check_file

_INSTALL = "install freespace[las] (laspy and lazrs)"
_HEADER_MIN = 227  # bytes of a LAS 1.0-1.2 public header
_HEADER_14 = 375  # bytes of a LAS 1.4 public header
_VLR_HEADER = 54
_EVLR_HEADER = 60
_VARIABLE_CHUNKS = 0xFFFFFFFF
_MAX_CHUNK = 10_000_000  # points per LAZ chunk (laszip writes 50 000); lazrs slows down with the claim
#: LAZ compresses point records by ~5-10x in practice; a claim beyond this ratio is corrupt, not compressed
#: (and would make laspy allocate it before decompressing).
_LAZ_MAX_RATIO = 200


def _check_header(f: BinaryIO, size: int, p: os.PathLike[str]) -> None:
    """Check the header's counts and offsets (and a LAZ chunk table's) against the file before laspy reads it.

    laspy and lazrs trust them: a corrupt VLR count of 4e9 keeps laspy looping for hours over an 8 KiB file,
    and a corrupt LAZ chunk count makes lazrs allocate tens of GiB and abort the process.
    """
    head = f.read(_HEADER_14)
    if len(head) < _HEADER_MIN or head[:4] != b"LASF":
        raise FreespaceInputError("not a LAS/LAZ file (no LASF signature and 227-byte header)", p)
    major, minor = head[24], head[25]
    if major != 1 or minor > 4:
        raise FreespaceInputError(f"LAS version {major}.{minor} is not supported (1.0 to 1.4)", p)
    header_size, point_offset, n_vlrs = struct.unpack_from("<HII", head, 94)
    format_id = head[104]
    (count,) = struct.unpack_from("<I", head, 107)
    if not _HEADER_MIN <= header_size <= size or not header_size <= point_offset <= size:
        raise FreespaceInputError(
            f"LAS header size {header_size} or point data offset {point_offset} does not fit the {size}-byte file",
            p,
        )
    if n_vlrs * _VLR_HEADER > point_offset - header_size:
        raise FreespaceInputError(
            f"LAS header claims {n_vlrs} VLRs but only {point_offset - header_size} bytes lie between the "
            "header and the points",
            p,
        )
    if minor >= 4 and header_size >= _HEADER_14 and len(head) >= _HEADER_14:
        evlr_start, n_evlrs, extended_count = struct.unpack_from("<QIQ", head, 235)
        count = count or extended_count
        if n_evlrs and (evlr_start > size or n_evlrs * _EVLR_HEADER > size - evlr_start):
            raise FreespaceInputError(
                f"LAS header claims {n_evlrs} extended VLRs from byte {evlr_start} in a {size}-byte file", p
            )
    (record,) = struct.unpack_from("<H", head, 105)
    if format_id & 0xC0:  # LAZ: laszip sets the top bits of the point format id
        _check_laz(f, header_size, n_vlrs, point_offset, count, size, p)
        if count * record > _LAZ_MAX_RATIO * size:
            raise FreespaceInputError(
                f"LAZ header claims {count} points ({count * record} bytes) in a {size}-byte file", p
            )
    elif count * record > size - point_offset:
        raise FreespaceInputError(
            f"LAS header claims {count} points of {record} bytes from byte {point_offset} but the file has "
            f"{size} bytes (truncated file or wrong count)",
            p,
        )
    MAX_POINTS.check(count, p, "LAS cloud")


def _check_laz(
    f: BinaryIO, header_size: int, n_vlrs: int, point_offset: int, count: int, size: int, p: os.PathLike[str]
) -> None:
    compressor = None
    pos = header_size
    for _ in range(n_vlrs):  # bounded: checked against the bytes before the points
        f.seek(pos)
        vlr = f.read(_VLR_HEADER)
        if len(vlr) < _VLR_HEADER:
            raise FreespaceInputError("LAZ VLRs run past the end of the file", p)
        (length,) = struct.unpack_from("<H", vlr, 20)
        if vlr[2:18].rstrip(b"\0") == b"laszip encoded" and struct.unpack_from("<H", vlr, 18)[0] == 22204:
            body = f.read(min(length, 16))
            if len(body) < 16:
                raise FreespaceInputError("LAZ laszip VLR is truncated", p)
            (compressor,) = struct.unpack_from("<H", body, 0)
            (chunk_size,) = struct.unpack_from("<I", body, 12)
            if chunk_size != _VARIABLE_CHUNKS and not 1 <= chunk_size <= _MAX_CHUNK:
                raise FreespaceInputError(f"LAZ chunk size {chunk_size} points is corrupt", p)
        pos += _VLR_HEADER + length
    if compressor is None:
        raise FreespaceInputError("compressed points (LAZ) but no laszip VLR describes them", p)
    if compressor not in (2, 3):  # 1 (point-wise, no chunks) is never written by current tools
        return
    f.seek(point_offset)
    raw = f.read(8)
    if len(raw) < 8:
        raise FreespaceInputError("LAZ point data is truncated (no chunk table offset)", p)
    table = int.from_bytes(raw, "little", signed=True)
    if table == -1:  # the writer could not seek back: the offset is in the file's last 8 bytes
        f.seek(size - 8)
        table = int.from_bytes(f.read(8), "little", signed=True)
    if not point_offset + 8 <= table <= size - 8:
        raise FreespaceInputError(f"LAZ chunk table offset {table} lies outside the {size}-byte file", p)
    f.seek(table)
    version, n_chunks = struct.unpack("<II", f.read(8))
    if version != 0 or n_chunks > size or (count and n_chunks > count):
        raise FreespaceInputError(
            f"LAZ chunk table (version {version}) claims {n_chunks} chunks for {count} points in a "
            f"{size}-byte file: corrupt",
            p,
        )


def read_las(path: str | os.PathLike[str]) -> PointCloud:
    """Read a ``.las`` or ``.laz`` file.

    Args:
        path: the file; LAZ needs a laspy LAZ backend (lazrs).

    Returns:
        PointCloud with ``points`` (N, 3) float64: the scaled coordinates ``x, y, z`` (integer record times
        scale plus offset), in the file's own frame (usually a map frame, metres or feet as its CRS says;
        ``frame="file"``). Every other point dimension (``intensity``, ``classification``, ``gps_time``,
        ``red``, ...) is in ``fields`` under laspy's name.

    The header's counts and offsets, and a LAZ file's chunk table, are checked against the file before laspy
    sees it. The compressed point stream itself is lazrs's to decode: a corrupt one is reported as an error,
    but may first cost lazrs a few seconds and a transient buffer of up to a few GiB.

    Raises:
        FreespaceInputError: naming the file, when laspy (or a LAZ backend) is not installed, or the
            file is not a readable LAS/LAZ file, or its header claims more points than the file holds or more
            than :data:`~freespace.core.limits.MAX_POINTS`.
    """
    p = check_file(path)
    try:
        import laspy  # optional dependency: only this reader needs it
    except ImportError as exc:
        raise FreespaceInputError(f"reading LAS/LAZ files needs laspy: {_INSTALL}", p) from exc
    size = p.stat().st_size
    with input_errors(p), open(p, "rb") as f:
        _check_header(f, size, p)
    try:
        with laspy.open(p) as reader:
            header = reader.header
            n = int(header.point_count)
            record = int(header.point_format.size)
            if header.are_points_compressed:
                if n * record > _LAZ_MAX_RATIO * size:
                    raise FreespaceInputError(
                        f"LAZ header claims {n} points ({n * record} bytes) in a {size}-byte file", p
                    )
            elif int(header.offset_to_point_data) + n * record > size:
                raise FreespaceInputError(
                    f"LAS header claims {n} points of {record} bytes from byte {header.offset_to_point_data} "
                    f"but the file has {size} bytes (truncated file or wrong count)",
                    p,
                )
            las = reader.read()
    except FreespaceInputError:
        raise
    except laspy.errors.LazError as exc:
        raise FreespaceInputError(f"cannot decompress LAZ ({one_line(exc)}); {_INSTALL}", p) from exc
    except Exception as exc:  # laspy raises many types (struct, ValueError, its own) on malformed files
        raise FreespaceInputError(f"not a readable LAS/LAZ file ({type(exc).__name__}: {one_line(exc)})", p) from exc
    if len(las.points) != n:
        raise FreespaceInputError(f"LAS header claims {n} points but {len(las.points)} were read", p)
    points = np.empty((n, 3), dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):  # a corrupt scale overflows; rejected just below
        points[:, 0] = np.asarray(las.x, dtype=np.float64)
        points[:, 1] = np.asarray(las.y, dtype=np.float64)
        points[:, 2] = np.asarray(las.z, dtype=np.float64)
    if not np.isfinite(points).all():
        raise FreespaceInputError("LAS coordinates are not finite (corrupt scale or offset in the header)", p)
    fields = {}
    for name in las.point_format.dimension_names:
        if name in ("X", "Y", "Z"):
            continue
        values = np.asarray(las[name])
        fields[name] = np.array(values, dtype=values.dtype.newbyteorder("="), order="C")
    return PointCloud(points=points, fields=fields, path=str(p))


__all__ = ["read_las"]
