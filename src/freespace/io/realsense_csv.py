"""Depth frames as the RealSense Viewer exports them to CSV: one text line per image row, depths in metres.

The format (what the Viewer's "Export to CSV" of a depth frame writes, checked on D435 exports):

* no header; H lines of W comma-separated decimal numbers, line 1 the top image row, value 1 the left column;
* each number is the depth z along the optical axis in **metres** (the Viewer writes up to 3 decimals: the
  z16 stream's millimetres), ``0`` = no depth;
* ``\\n`` line ends (``\\r\\n`` is accepted too), an optional final line end, no trailing commas (a trailing
  comma on every line is tolerated), no intrinsics: read them from a preset or a sidecar JSON.

:func:`read_realsense_csv` gives (H, W) float32 metres, :func:`read_realsense_csv_z16` the z16 image (uint16 at a
``depth_scale``), and :func:`write_realsense_csv` writes the format back (atomically).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.limits import MAX_DEPTH_PIXELS
from freespace.io.cloud import check_file

#: Bytes a value may take on average, with its comma: the Viewer writes at most 8 ("100.000,"); a file larger
#: than this many bytes per pixel of :data:`~freespace.core.limits.MAX_DEPTH_PIXELS` is refused before reading.
MAX_CSV_BYTES_PER_VALUE = 16
#: Depths above this many metres are refused: the Viewer writes metres, and a file in millimetres (1304 for
#: 1.304 m) would otherwise read as a scene a kilometre away.
MAX_DEPTH_M = 100.0

_BOM = b"\xef\xbb\xbf"
_ALLOWED = b"0123456789.,+-eE\n"  # after CRLF -> LF; NaN, inf, spaces, quotes and letters are refused
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def read_realsense_csv(
    path: str | os.PathLike[str],
    *,
    dtype: type[np.floating] = np.float32,
    max_depth_m: float = MAX_DEPTH_M,
) -> np.ndarray:
    """Read a RealSense Viewer depth CSV.

    Args:
        path: a ``.csv`` file of H lines of W comma-separated depths in metres (the module docstring has the
            format).
        dtype: ``np.float32`` (default) or ``np.float64``; each value is parsed in float64 and rounded once, so
            float64 gives the nearest double to the decimal written (``1.304``, not float32's 1.30400002).
        max_depth_m: largest depth accepted, metres (default 100: a file in millimetres is refused).

    Returns:
        (H, W) depth z in metres (sensor frame: x right, y down, z forward), 0 = no depth; row v is line v + 1 of
        the file.

    Raises:
        FreespaceInputError: naming the file, and the line and value (1-based) where it applies: an empty or
            blank file, not ASCII text, an empty line, ragged rows, a value that is not a decimal number (NaN,
            inf, a header line, an empty field), a negative depth or one over ``max_depth_m``, or more values than
            :data:`~freespace.core.limits.MAX_DEPTH_PIXELS` (or more than :data:`MAX_CSV_BYTES_PER_VALUE` bytes
            for each of them, checked before reading).
    """
    if np.dtype(dtype) not in (np.float32, np.float64):
        raise FreespaceInputError(f"read_realsense_csv dtype must be float32 or float64, got {dtype!r}", path)
    return _read_metres(path, max_depth_m)[1].astype(dtype, copy=False)


def read_realsense_csv_z16(
    path: str | os.PathLike[str], depth_scale: float = 0.001, *, max_depth_m: float = MAX_DEPTH_M
) -> np.ndarray:
    """Read a RealSense Viewer depth CSV as a z16 image: ``round(metres / depth_scale)``, 0 = no depth.

    Args:
        path: the CSV file (see :func:`read_realsense_csv`).
        depth_scale: metres per z16 unit (> 0); 0.001 (the D435's default) gives back the camera's millimetres
            exactly, since the Viewer writes 3 decimals.
        max_depth_m: largest depth accepted, metres.

    Returns:
        (H, W) uint16; metres = value * ``depth_scale``. A depth under half a unit becomes 0 (no depth).

    Raises:
        FreespaceInputError: what :func:`read_realsense_csv` raises, a bad ``depth_scale``, or a depth that does not
            fit 16 bits at that scale (naming its line and value).
    """
    if isinstance(depth_scale, bool) or not isinstance(depth_scale, int | float) or not depth_scale > 0:
        raise FreespaceInputError(f"depth_scale must be a number > 0 (metres per unit), got {depth_scale!r}", path)
    if not math.isfinite(depth_scale):
        raise FreespaceInputError(f"depth_scale must be finite, got {depth_scale!r}", path)
    p, metres = _read_metres(path, max_depth_m)
    units = np.rint(metres / depth_scale)
    if units.size and units.max() > 65535:
        v, u = np.unravel_index(int(np.argmax(units)), units.shape)
        raise FreespaceInputError(
            f"line {v + 1}, value {u + 1}: depth {metres[v, u]:g} m does not fit z16 at depth_scale {depth_scale:g} m "
            f"(at most {65535 * depth_scale:g} m)",
            p,
        )
    return units.astype(np.uint16)


def write_realsense_csv(path: str | os.PathLike[str], depth_m: np.ndarray) -> None:
    """Write a depth frame as a RealSense Viewer CSV (atomically: never a half-written file).

    Each value is the shortest decimal that reads back to the same number in the array's own precision, so
    ``read_realsense_csv(write(d)) == d`` for float32 ``d``; whole metres are written without a point, like the
    Viewer (``0``, ``1``).

    Args:
        path: output file.
        depth_m: (H, W) float32 or float64 depth in metres; 0 or NaN = no depth (written as ``0``).

    Raises:
        FreespaceInputError: ``depth_m`` is not a non-empty (H, W) float array, or holds a negative or infinite
            value.
    """
    if not isinstance(depth_m, np.ndarray) or depth_m.ndim != 2 or depth_m.dtype not in (np.float32, np.float64):
        got = f"{depth_m.shape} {depth_m.dtype}" if isinstance(depth_m, np.ndarray) else type(depth_m).__name__
        raise FreespaceInputError(f"depth_m must be an (H, W) float32 or float64 array in metres, got {got}")
    if depth_m.size == 0:
        raise FreespaceInputError(f"depth_m must not be empty, got shape {depth_m.shape}")
    x = np.where(np.isnan(depth_m), 0, depth_m).astype(depth_m.dtype.newbyteorder("="))
    bad = np.isinf(x) | (x < 0)
    if bad.any():
        v, u = np.unravel_index(int(np.argmax(bad)), x.shape)
        raise FreespaceInputError(f"depth_m[{v}, {u}] is {float(x[v, u])!r}: depths must be >= 0 metres or NaN")
    tokens = _shortest_decimals(x.reshape(-1))
    width = x.shape[1]
    text = "".join(",".join(tokens[i : i + width]) + "\n" for i in range(0, len(tokens), width))
    with atomic_write(path) as tmp:
        tmp.write_bytes(text.encode("ascii"))


def _shortest_decimals(x: np.ndarray) -> list[str]:
    """(N,) float32/float64 >= 0 -> N strings: fixed-point with the fewest decimals (0-9) that read back to the
    same value in ``x``'s dtype, else Python's shortest float64 repr (exact for both dtypes)."""
    x64 = x.astype(np.float64)
    decimals = np.full(x.shape, -1, dtype=np.int64)
    rounded = x64.copy()
    for d in range(10):
        todo = decimals < 0
        if not todo.any():
            break
        scaled = x64[todo] * 10.0**d
        units = np.rint(scaled)
        # units / 10^d is the float64 nearest the decimal units * 10^-d (both exact below 2^53): what a reader gets
        value = units / 10.0**d
        ok = (units < 2.0**53) & (value.astype(x.dtype) == x[todo])
        idx = np.flatnonzero(todo)[ok]
        decimals[idx] = d
        rounded[idx] = value[ok]
    return [
        "%.*f" % (d, v) if d >= 0 else repr(v)  # noqa: UP031 (a per-value precision)
        for d, v in zip(decimals.tolist(), rounded.tolist(), strict=True)
    ]


def _read_metres(path: str | os.PathLike[str], max_depth_m: float) -> tuple[Path, np.ndarray]:
    """(path, (H, W) float64 metres as written, 0 = no depth), every check of the public readers done."""
    if isinstance(max_depth_m, bool) or not isinstance(max_depth_m, int | float) or not max_depth_m > 0:
        raise FreespaceInputError(f"max_depth_m must be a number > 0 (metres), got {max_depth_m!r}", path)
    p = check_file(path)
    limit = MAX_DEPTH_PIXELS.value()
    most = MAX_CSV_BYTES_PER_VALUE * limit
    try:
        size = p.stat().st_size
        if size > most:
            raise FreespaceInputError(
                f"is {size:,} bytes, too large for a RealSense depth CSV (at most {most:,}: "
                f"{MAX_CSV_BYTES_PER_VALUE} bytes a value of {MAX_DEPTH_PIXELS.amount(limit)}; raise it with "
                f"{MAX_DEPTH_PIXELS.env}=<pixels> if the file is genuine)",
                p,
            )
        with open(p, "rb") as f:
            data = f.read(most + 1)
    except OSError as exc:
        raise FreespaceInputError(f"cannot read: {exc.strerror or exc}", p) from exc
    if len(data) > most:
        raise FreespaceInputError(f"grew past {most:,} bytes while being read", p)
    if data.startswith(_BOM):  # a spreadsheet's UTF-8 byte-order mark
        data = data[len(_BOM) :]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n")
    lines = data.split(b"\n")
    while lines and not lines[-1]:  # final line ends
        lines.pop()
    if not lines:
        raise FreespaceInputError("holds no depth values (only line ends)", p)
    if all(line.endswith(b",") for line in lines):  # a writer that ends every value with a comma
        lines = [line[:-1] for line in lines]
    counts = [line.count(b",") + 1 for line in lines]
    height, width = len(lines), counts[0]
    MAX_DEPTH_PIXELS.check(height * width, p, f"{width} x {height} depth frame")
    stray = data.translate(None, _ALLOWED)
    if stray:
        offset = data.index(stray[:1])
        row = data.count(b"\n", 0, offset)
        line = lines[row]
        column = data[data.rfind(b"\n", 0, offset) + 1 : offset].count(b",")
        char = stray[:1].decode("latin-1")
        raise FreespaceInputError(
            f"line {row + 1}, value {column + 1}: {_token(line, column)!r} is not a depth in metres "
            f"(unexpected character {char!r}; values must be plain decimal numbers, 0 = no depth"
            f"{', and the RealSense Viewer writes no header line' if row == 0 else ''})",
            p,
        )
    for row, (line, count) in enumerate(zip(lines, counts, strict=True)):
        if not line:
            raise FreespaceInputError(f"line {row + 1} is empty (a depth frame has no blank lines)", p)
        if count != width:
            raise FreespaceInputError(f"ragged rows: line {row + 1} has {count} values, line 1 has {width}", p)
    metres = np.empty((height, width), dtype=np.float64)
    for row, line in enumerate(lines):
        fields = line.split(b",")
        try:
            metres[row] = np.array(fields, dtype=np.float64)
        except ValueError:
            column = next((i for i, f in enumerate(fields) if not _NUMBER.fullmatch(f.decode("ascii"))), 0)
            what = "empty (two commas in a row, or one at the line end?)" if not fields[column] else "not a number"
            raise FreespaceInputError(
                f"line {row + 1}, value {column + 1}: {fields[column].decode('ascii')!r} is {what}", p
            ) from None
    bad = ~np.isfinite(metres) | (metres < 0) | (metres > max_depth_m)
    if bad.any():
        v, u = np.unravel_index(int(np.argmax(bad)), metres.shape)
        z = float(metres[v, u])
        if not math.isfinite(z):
            why = "overflows to infinity"
        elif z < 0:
            why = "is negative (0 means no depth)"
        else:
            why = f"is over {max_depth_m:g} m (the RealSense Viewer writes metres: is this file in millimetres?)"
        raise FreespaceInputError(f"line {v + 1}, value {u + 1}: depth {lines[v].split(b',')[u].decode()} {why}", p)
    return p, metres


def _token(line: bytes, column: int) -> str:
    fields = line.split(b",")
    token = fields[column] if column < len(fields) else b""
    return token[:40].decode("latin-1")


__all__ = [
    "MAX_CSV_BYTES_PER_VALUE",
    "MAX_DEPTH_M",
    "read_realsense_csv",
    "read_realsense_csv_z16",
    "write_realsense_csv",
]
