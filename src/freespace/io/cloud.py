"""The point cloud every reader returns, and the file and array checks the readers and writers share."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from freespace.core.errors import FreespaceInputError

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
        FreespaceInputError: missing, a directory, not a regular file (a FIFO would block), or empty.
    """
    p = Path(path)
    try:
        if not p.exists():
            raise FreespaceInputError("no such file", p)
        if p.is_dir():
            raise FreespaceInputError("is a directory, expected a file", p)
        if not p.is_file():
            raise FreespaceInputError("is not a regular file", p)
        size = p.stat().st_size
    except OSError as exc:
        raise FreespaceInputError(f"cannot access: {exc.strerror or exc}", p) from exc
    if size == 0:
        raise FreespaceInputError("file is empty", p)
    return p


def read_file_bytes(path: str | os.PathLike[str]) -> tuple[Path, bytes]:
    """Check ``path`` with :func:`check_file` and return it with its whole content."""
    p = check_file(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise FreespaceInputError(f"cannot read: {exc.strerror or exc}", p) from exc
    if not data:
        raise FreespaceInputError("file is empty", p)
    return p, data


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
