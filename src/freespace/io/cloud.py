"""The point cloud every reader returns, and the file and array checks the readers and writers share."""

from __future__ import annotations

import io
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Literal

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import check_input_file, one_line, read_input_bytes

#: What a reader knows about the frame of the coordinates it returns.
#: ``sensor``: freespace's sensor frame, x right, y down, z forward, metres (depth images, by construction).
#: ``kitti_velodyne``: KITTI's LiDAR frame, x forward, y left, z up, metres (as stored, never re-axed).
#: ``file``: whatever frame the file was written in (PLY, PCD, NPY, LAS carry no frame tag).
Frame = Literal["sensor", "kitti_velodyne", "file"]

#: Largest trailing run of zero bytes tolerated after a binary payload: PCL pads its binary PCD files up to a
#: memory page (4 KiB, 16 KiB or 64 KiB).
MAX_ZERO_PADDING = 1 << 16


@dataclass(frozen=True)
class PointCloud:
    """A point cloud read from a file.

    Attributes:
        points: (N, 3) float32 or float64, C-contiguous, metres; float64 only where the file holds float64
            coordinates (or scaled LAS coordinates). NaN rows are kept (organized clouds mark misses so).
        fields: per-point extras by name (intensity, rgb, reflectance, ...): each (N,) or (N, k), in the
            file's own dtype, native byte order, C-contiguous.
        path: the file the cloud came from ("" when built in memory).
        frame: which frame the coordinates are in, see :data:`Frame`.
        organized: (height, width) of an organized cloud (PCD with HEIGHT > 1), else None; row-major, so
            ``points.reshape(height, width, 3)`` restores the image layout.
    """

    points: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    path: str = ""
    frame: Frame = "file"
    organized: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        pts = self.points
        if not isinstance(pts, np.ndarray) or pts.ndim != 2 or pts.shape[1] != 3:
            raise FreespaceInputError(f"PointCloud points must be (N, 3), got {_describe(pts)}", self.path or None)
        if pts.dtype not in (np.float32, np.float64) or not pts.dtype.isnative or not pts.flags.c_contiguous:
            raise FreespaceInputError(
                f"PointCloud points must be C-contiguous native float32 or float64, got {_describe(pts)}",
                self.path or None,
            )
        for name, values in self.fields.items():
            if not isinstance(values, np.ndarray) or values.ndim not in (1, 2) or len(values) != len(pts):
                raise FreespaceInputError(
                    f"PointCloud field {name!r} must be ({len(pts)},) or ({len(pts)}, k), got {_describe(values)}",
                    self.path or None,
                )
        if self.organized is not None:
            height, width = self.organized
            if height * width != len(pts):
                raise FreespaceInputError(
                    f"PointCloud organized {height}x{width} does not match {len(pts)} points",
                    self.path or None,
                )

    def __len__(self) -> int:
        return len(self.points)


def _describe(array: object) -> str:
    if isinstance(array, np.ndarray):
        return f"{array.shape} {array.dtype}"
    return type(array).__name__


def check_file(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as a Path after checking it is a non-empty regular file.

    Raises:
        FreespaceInputError: missing, a broken symbolic link or a loop of them, not readable, a directory, not a
            regular file (a FIFO would block), or empty.
    """
    return check_input_file(path)


def read_file_bytes(path: str | os.PathLike[str], max_bytes: int | None = None) -> tuple[Path, bytes]:
    """Check ``path`` with :func:`check_file` and return it with its whole content (refused over ``max_bytes``)."""
    return read_input_bytes(path, max_bytes)


def header_line(raw: bytes, line_no: int, path: os.PathLike[str], fmt: str, hint: str = "") -> tuple[str, list[str]]:
    """Header line ``line_no`` of a ``fmt`` ("PLY", "PCD") file (``raw``: its bytes, no newline): text and tokens.

    Raises:
        FreespaceInputError: the line is not UTF-8 text (``hint`` ends the message).
    """
    try:
        line = raw.rstrip(b"\r").decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FreespaceInputError(f"{fmt} header line {line_no} is not UTF-8 text{hint}", path) from exc
    return line, line.split()


def check_trailing(data: bytes, end: int, path: Path, what: str) -> None:
    """Reject bytes after ``end`` unless they are a short run of zeros (page padding some writers add)."""
    extra = len(data) - end
    if extra <= 0:
        return
    tail = data[end:]
    if extra <= MAX_ZERO_PADDING and not tail.strip(b"\0"):
        return
    raise FreespaceInputError(
        f"{extra} unexpected bytes after the {what} (header counts too small, or the file holds other data)",
        path,
    )


def checked_points(points: object, what: str = "points") -> np.ndarray:
    """Return ``points`` as a C-contiguous native (N, 3) float32 or float64 array, or raise.

    Args:
        points: (N, 3) float32 or float64 array, metres.
        what: how to name the argument in the error.
    """
    if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] != 3:
        raise FreespaceInputError(f"{what} must be an (N, 3) float32 or float64 array, got {_describe(points)}")
    if points.dtype.kind != "f" or points.dtype.itemsize not in (4, 8):
        raise FreespaceInputError(f"{what} must be an (N, 3) float32 or float64 array, got {_describe(points)}")
    return np.ascontiguousarray(points, dtype=points.dtype.newbyteorder("="))


def checked_fields(
    fields: dict[str, np.ndarray] | None, n: int, allowed: frozenset[str], format_name: str, allow_2d: bool
) -> dict[str, np.ndarray]:
    """Validate extra per-point fields for a writer; returns native-order contiguous arrays.

    Args:
        fields: name -> (N,) (or (N, k) where ``allow_2d``) numeric array.
        n: number of points N.
        allowed: dtype strings (``"u1"``, ``"f4"``, ...) the format can store.
        format_name: for the messages.
        allow_2d: whether (N, k) fields are allowed.
    """
    out: dict[str, np.ndarray] = {}
    for name, values in (fields or {}).items():
        if not isinstance(name, str) or not name or not name.isascii() or not name.isprintable() or " " in name:
            raise FreespaceInputError(f"{format_name} field names must be printable ASCII without spaces, got {name!r}")
        if name in ("x", "y", "z", "_"):
            raise FreespaceInputError(f"{format_name} field name {name!r} is reserved")
        values = np.asarray(values)
        ok_shape = values.ndim == 1 or (allow_2d and values.ndim == 2 and values.shape[1] >= 1)
        if not ok_shape or len(values) != n:
            shape = f"({n},) or ({n}, k)" if allow_2d else f"({n},)"
            raise FreespaceInputError(f"{format_name} field {name!r} must be {shape}, got {_describe(values)}")
        code = f"{values.dtype.kind}{values.dtype.itemsize}"
        if code not in allowed:
            raise FreespaceInputError(
                f"{format_name} cannot store field {name!r} of dtype {values.dtype}; "
                f"allowed: {', '.join(sorted(allowed))}"
            )
        out[name] = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("="))
    return out


def writer_columns(
    points: object, fields: dict[str, np.ndarray] | None, allowed: frozenset[str], format_name: str, allow_2d: bool
) -> dict[str, np.ndarray]:
    """What a writer stores, checked: ``x``, ``y``, ``z`` (N,) columns of :func:`checked_points`, then the extra
    fields of :func:`checked_fields` (arguments as there), in order.

    Returns:
        name -> (N,) (or (N, k)) native-order contiguous array; the coordinates in metres.
    """
    pts = checked_points(points)
    extra = checked_fields(fields, len(pts), allowed, format_name, allow_2d)
    return {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], **extra}


def float_tokens(values: np.ndarray) -> list[str]:
    """Decimal strings that read back to exactly these float32 / float64 values (shortest float64 repr)."""
    return [repr(v) for v in values.astype(np.float64).tolist()]


def ascii_rows(columns: Sequence[np.ndarray]) -> bytes:
    """The ascii body of a cloud file: a line per point of the (N,) ``columns``, values separated by spaces
    (floats as :func:`float_tokens`, integers in decimal)."""
    text = [float_tokens(c) if c.dtype.kind == "f" else [str(i) for i in c.tolist()] for c in columns]
    return "".join(" ".join(row) + "\n" for row in zip(*text, strict=True)).encode("ascii")


def packed_rows(columns: Sequence[np.ndarray], endian: str) -> bytes:
    """The binary body of a cloud file: a packed record per point of the (N,) or (N, k) ``columns``, each value in
    its column's dtype with byte order ``endian`` ("<" or ">")."""
    n = len(columns[0])
    dtype = np.dtype(
        [(f"p{i}", endian + c.dtype.str[1:], (1 if c.ndim == 1 else c.shape[1],)) for i, c in enumerate(columns)]
    )
    table = np.empty(n, dtype=dtype)
    for i, c in enumerate(columns):
        table[f"p{i}"] = c.reshape(n, -1)
    return table.tobytes()


def stack_xyz(x: np.ndarray, y: np.ndarray, z: np.ndarray, float64: bool) -> np.ndarray:
    """(N,) x, y, z of any numeric dtype -> (N, 3) C-contiguous float64 (if ``float64``) or float32."""
    points = np.empty((len(x), 3), dtype=np.float64 if float64 else np.float32)
    points[:, 0] = x
    points[:, 1] = y
    points[:, 2] = z
    return points


#: Bytes of an ascii body read at a time: the parse keeps one block and its (rows, columns) table in memory.
ASCII_BLOCK = 1 << 22
#: Longest line of an ascii payload, bytes (a row of a few dozen values takes a few hundred).
MAX_ASCII_LINE = 1 << 20
_BLANK_LINES = re.compile(rb"(?m)^[ \t\r\x0b\x0c]*\n")


class AsciiLines:
    """The non-blank lines of an ascii payload (PLY, PCD), read from an open file in blocks of whole lines.

    Args:
        f: the file, positioned at the payload's first byte.
        path: the file's name, for the messages.
        what: how messages name the payload ("PLY ascii body").
        block_bytes: bytes read at a time.

    Attributes:
        rows: lines handed out so far.
    """

    def __init__(self, f: BinaryIO, path: os.PathLike[str], what: str, block_bytes: int = ASCII_BLOCK) -> None:
        self._f = f
        self._path = path
        self._what = what
        self._block = block_bytes
        self._offset = f.tell()  # file offset of the next byte read
        self._carry = b""
        self._pending = b""  # whole non-blank lines, each ending with a newline
        self._eof = False
        self.rows = 0

    def _fill(self) -> bool:
        """Read the next block of lines into ``_pending``; False once the file is exhausted."""
        while not self._pending:
            if self._eof:
                return False
            chunk = self._f.read(self._block)
            start = self._offset - len(self._carry)  # file offset of data[0]
            self._offset += len(chunk)
            data = self._carry + chunk
            if chunk:
                cut = data.rfind(b"\n") + 1
                data, self._carry = data[:cut], data[cut:]
                if len(self._carry) > MAX_ASCII_LINE:
                    raise FreespaceInputError(
                        f"{self._what} has a line of more than {MAX_ASCII_LINE} bytes at byte {start + cut} "
                        "(binary data, or not one row a line?)",
                        self._path,
                    )
            else:
                self._eof = True
                self._carry = b""
                if data and not data.endswith(b"\n"):
                    data += b"\n"
            if not data.isascii():
                self._check_text(data, start)
            self._pending = _BLANK_LINES.sub(b"", data)
        return True

    def _check_text(self, data: bytes, start: int) -> None:
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise FreespaceInputError(
                f"{self._what} is not text (byte {start + exc.start} is not UTF-8); is it binary data?", self._path
            ) from exc

    def take(self, count: int) -> Iterator[bytes]:
        """Blocks of the next ``count`` lines (fewer where the payload ends first: compare :attr:`rows`)."""
        left = count
        while left > 0 and self._fill():
            block = self._pending
            n = block.count(b"\n")
            if n > left:
                ends = np.flatnonzero(np.frombuffer(block, dtype=np.uint8) == 10)
                cut = int(ends[left - 1]) + 1
                block, self._pending = block[:cut], block[cut:]
                n = left
            else:
                self._pending = b""
            left -= n
            self.rows += n
            yield block

    def rest(self) -> int:
        """How many lines are left (reads them all, keeping none)."""
        left = 0
        while self._fill():
            left += self._pending.count(b"\n")
            self._pending = b""
        return left


def parse_block(
    block: bytes,
    dtype: np.dtype | type,
    columns: int,
    diagnose: Callable[[int, list[bytes]], None],
    path: os.PathLike[str],
    what: str,
) -> np.ndarray:
    """The table of one block of ascii rows, parsed by NumPy's C reader.

    Args:
        block: whole lines, each ending with a newline, none blank.
        dtype: float64 for a (rows, ``columns``) table, or a structured dtype for (rows,) records.
        columns: values per row.
        diagnose: called with (row in the block, its tokens) for each row when the fast parse fails, to raise the
            reader's own message for the first bad row; if it finds none, NumPy's message is raised.
        path: the file, for the messages.
        what: how messages name the values ("PLY ascii vertex data").

    Raises:
        FreespaceInputError: a row with another number of values, or a value that does not parse (NumPy's
            message, as one line, when ``diagnose`` names nothing).
    """
    try:
        table = np.loadtxt(io.BytesIO(block), dtype=dtype, ndmin=2 if np.dtype(dtype).names is None else 1,
                           comments=None)  # fmt: skip
    except ValueError as exc:
        error: Exception = exc
    else:
        width = table.shape[1] if table.ndim == 2 else columns
        if width == columns and len(table) == block.count(b"\n"):
            return table
        error = ValueError(f"{width} values a row, expected {columns}")
    for k, line in enumerate(block.split(b"\n")[:-1]):
        diagnose(k, line.split())
    raise FreespaceInputError(f"{what} does not parse ({type(error).__name__}: {one_line(error)})", path)
