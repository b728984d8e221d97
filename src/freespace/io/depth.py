"""Depth images: raw 16-bit samples (PNG, binary PGM), their encodings into metres, and back-projection.

Every data set stores depth its own way; :class:`DepthEncoding` says how as data (scale, bit rotation, inverse
model, invalid values, byte order), and :data:`DEPTH_ENCODINGS` names the usual ones. The pipeline is

    raw = read_depth_raw(path, byte_order=encoding.byte_order)     # (H, W) uint16, as stored
    depth_m = decode_depth(raw, encoding)                          # (H, W) float32 metres, NaN = no depth
    points = depth_to_points(depth_m, intrinsics)                  # (N, 3) float64, sensor frame

and, for linear encodings, ``to_z16(raw, encoding)`` gives the (uint16, metres per unit) pair the native grid
kernel consumes directly.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import one_line
from freespace.core.limits import MAX_DEPTH_PIXELS
from freespace.io.cloud import check_file, read_file_bytes
from freespace.io.jsonfile import parse_settings

DepthModel = Literal["linear", "inverse"]
ByteOrder = Literal["native", "little", "big"]

_MAX_JSON = 1 << 20  # bytes
#: Pixels decoded into metres or points at a time (bounds the float64 temporaries to a few megabytes).
_CHUNK_PIXELS = 1 << 18
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_WHITESPACE = b" \t\r\n\x0b\x0c"


@dataclass(frozen=True)
class DepthEncoding:
    """How raw uint16 depth samples become metres.

    Applied to each raw sample ``v`` (as stored in the file, read with ``byte_order``), in this order:

    1. ``v in invalid``: no depth (NaN from :func:`decode_depth`, 0 from :func:`to_z16`);
    2. rotate right by ``rotate_right_bits`` within 16 bits: ``v = ((v >> r) | (v << (16 - r))) & 0xFFFF``
       (SUN RGB-D: r = 3);
    3. ``model="linear"``: ``metres = v * scale``; ``model="inverse"``: ``metres = a / (b - v)`` (raw Kinect
       disparity; ``scale`` is not used), no depth where ``b - v <= 0``.

    Attributes:
        scale: metres per unit of the linear model (> 0), e.g. 0.001 for millimetres.
        rotate_right_bits: 0..15.
        model: ``"linear"`` or ``"inverse"``.
        a, b: the inverse model's constants (a > 0), e.g. a = 351.3, b = 1092.5 for NYU v2 raw frames.
        invalid: raw values that mean "no depth".
        byte_order: byte order of the 2-byte samples in the file; ``"native"`` means the format's own rule
            (big-endian for both PNG and PGM); ``"little"`` where a writer broke it (NYU v2's PGM files).
    """

    scale: float = 0.001
    rotate_right_bits: int = 0
    model: DepthModel = "linear"
    a: float = 0.0
    b: float = 0.0
    invalid: tuple[int, ...] = (0,)
    byte_order: ByteOrder = "native"

    def __post_init__(self) -> None:
        if not _is_number(self.scale) or not self.scale > 0 or not math.isfinite(self.scale):
            raise FreespaceInputError(f"depth scale must be a finite number > 0 (metres per unit), got {self.scale!r}")
        r = self.rotate_right_bits
        if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r <= 15:
            raise FreespaceInputError(f"depth rotate_right_bits must be an integer in 0..15, got {r!r}")
        if self.model not in ("linear", "inverse"):
            raise FreespaceInputError(f"depth model must be 'linear' or 'inverse', got {self.model!r}")
        if self.model == "inverse" and not (
            _is_number(self.a) and _is_number(self.b) and self.a > 0 and math.isfinite(self.a)
            and math.isfinite(self.b)
        ):  # fmt: skip
            raise FreespaceInputError(
                f"inverse depth model needs finite a > 0 and finite b, got a={self.a!r}, b={self.b!r}"
            )
        if not isinstance(self.invalid, tuple) or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 0xFFFF for v in self.invalid
        ):
            raise FreespaceInputError(f"depth invalid must be a tuple of integers in 0..65535, got {self.invalid!r}")
        if self.byte_order not in ("native", "little", "big"):
            raise FreespaceInputError(f"depth byte_order must be 'native', 'little' or 'big', got {self.byte_order!r}")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


#: Named encodings. ``z16``: RealSense (D435) depth stream, millimetres. ``tum``: TUM RGB-D, 1/5000 m.
#: ``sun``: SUN RGB-D, millimetres rotated right by 3 bits. ``nyu-raw``: NYU Depth v2 raw Kinect disparity
#: in little-endian PGM, metres = 351.3 / (1092.5 - d), 2047 = no depth. ``kitti``: KITTI depth PNG, 1/256 m.
DEPTH_ENCODINGS: Mapping[str, DepthEncoding] = MappingProxyType(
    {
        "z16": DepthEncoding(scale=0.001),
        "tum": DepthEncoding(scale=1.0 / 5000.0),
        "sun": DepthEncoding(scale=0.001, rotate_right_bits=3),
        "nyu-raw": DepthEncoding(model="inverse", a=351.3, b=1092.5, invalid=(2047,), byte_order="little"),
        "kitti": DepthEncoding(scale=1.0 / 256.0),
    }
)


def is_linear(encoding: DepthEncoding) -> bool:
    """Whether metres = (rotated raw value) x ``encoding.scale``, i.e. :func:`to_z16` applies."""
    return encoding.model == "linear"


def _checked_raw(raw: object) -> np.ndarray:
    if not isinstance(raw, np.ndarray) or raw.ndim != 2 or raw.dtype.kind != "u" or raw.dtype.itemsize != 2:
        got = f"{raw.shape} {raw.dtype}" if isinstance(raw, np.ndarray) else type(raw).__name__
        raise FreespaceInputError(f"raw depth must be an (H, W) uint16 array, got {got}")
    return raw.astype(np.uint16, copy=False)


def _rotated(raw: np.ndarray, bits: int) -> np.ndarray:
    if bits == 0:
        return raw
    return ((raw >> np.uint16(bits)) | (raw << np.uint16(16 - bits))).astype(np.uint16)


def decode_depth(raw: np.ndarray, encoding: DepthEncoding, dtype: type[np.floating] = np.float32) -> np.ndarray:
    """Raw samples -> metres.

    Args:
        raw: (H, W) uint16 as read by :func:`read_depth_raw`.
        encoding: how the samples encode depth.
        dtype: ``np.float32`` (default) or ``np.float64``. Metres are computed in float64 and rounded once;
            with float64, linear depths are exactly ``float64(v) * scale``, the value the native kernel
            computes from :func:`to_z16`'s output.

    Returns:
        (H, W) metres, NaN where there is no depth (invalid raw values; inverse model: also b - v <= 0).
    """
    raw = _checked_raw(raw)
    if np.dtype(dtype) not in (np.float32, np.float64):
        raise FreespaceInputError(f"decode_depth dtype must be float32 or float64, got {dtype!r}")
    out = np.empty(raw.shape, dtype=dtype)
    invalid = np.asarray(encoding.invalid, dtype=np.uint16)
    flat_raw, flat_out = raw.reshape(-1), out.reshape(-1)
    for start in range(0, raw.size, _CHUNK_PIXELS):  # float64 temporaries of one chunk, not of the image
        part = flat_raw[start : start + _CHUNK_PIXELS]
        v = _rotated(part, encoding.rotate_right_bits).astype(np.float64)
        if encoding.model == "linear":
            metres = v * encoding.scale
        else:
            denominator = encoding.b - v
            with np.errstate(divide="ignore", invalid="ignore"):
                metres = encoding.a / denominator
            metres[denominator <= 0] = np.nan
        if encoding.invalid:
            metres[np.isin(part, invalid)] = np.nan
        flat_out[start : start + _CHUNK_PIXELS] = metres
    return out


def to_z16(raw: np.ndarray, encoding: DepthEncoding) -> tuple[np.ndarray, float]:
    """Raw samples of a linear encoding -> (z16, scale) with metres = z16 x scale and z16 = 0 for no depth.

    Args:
        raw: (H, W) uint16 as read by :func:`read_depth_raw`.
        encoding: a linear encoding (see :func:`is_linear`).

    Returns:
        (H, W) uint16 (bit rotation applied, invalid raw values set to 0) and the scale in metres per unit.

    Raises:
        FreespaceInputError: the encoding is not linear (use :func:`decode_depth` instead).
    """
    raw = _checked_raw(raw)
    if not is_linear(encoding):
        raise FreespaceInputError(
            f"depth encoding with model {encoding.model!r} is not linear: no uint16 x scale form; "
            "use decode_depth for metres"
        )
    z16 = np.array(_rotated(raw, encoding.rotate_right_bits), dtype=np.uint16, order="C")
    if encoding.invalid:
        z16[np.isin(raw, np.asarray(encoding.invalid, dtype=np.uint16))] = 0
    return z16, float(encoding.scale)


# --- raw images ---------------------------------------------------------------------------------------------


def read_depth_raw(path: str | os.PathLike[str], byte_order: ByteOrder = "native") -> np.ndarray:
    """Read the raw 16-bit samples of a depth image.

    Args:
        path: a 16-bit single-channel PNG, or a binary PGM (P5) with maxval > 255. The content decides, not
            the suffix.
        byte_order: byte order of the samples in the file: ``"native"`` is the format's rule (big-endian for
            PNG and PGM); ``"little"`` reads byte-swapped files (NYU v2's PGM frames).

    Returns:
        (H, W) uint16, native byte order, values as stored (no scaling).

    Raises:
        FreespaceInputError: naming the file, for 8-bit or colour images, other formats, truncated or
            oversized payloads, no pixels, more than :data:`~freespace.core.limits.MAX_DEPTH_PIXELS` (read from
            the header, before decoding), samples above a PGM's maxval, or anything the PNG decoder rejects.
    """
    if byte_order not in ("native", "little", "big"):
        raise FreespaceInputError(f"byte_order must be 'native', 'little' or 'big', got {byte_order!r}", path)
    p, data = read_file_bytes(path)
    if data.startswith(_PNG_MAGIC):
        raw = _read_png16(data, p)
        return raw.byteswap() if byte_order == "little" else raw
    if data[:2] == b"P5":
        return _read_pgm16(data, p, byte_order)
    if data[:2] in (b"P2", b"P3", b"P6"):
        kind = "an ascii PGM (P2)" if data[:2] == b"P2" else "a colour PPM image"
        raise FreespaceInputError(f"is {kind}; expected a binary PGM (P5) or 16-bit PNG depth image", p)
    raise FreespaceInputError("is not a 16-bit PNG or binary PGM (P5) depth image", p)


def _check_dimensions(width: int, height: int, p: os.PathLike[str]) -> None:
    if width < 1 or height < 1:
        raise FreespaceInputError(f"depth image of {width} x {height} pixels is empty", p)
    MAX_DEPTH_PIXELS.check(width * height, p, f"{width} x {height} depth image")


def _read_png16(data: bytes, p: os.PathLike[str]) -> np.ndarray:
    import warnings

    from PIL import Image

    if len(data) < 33 or data[12:16] != b"IHDR":
        raise FreespaceInputError("PNG is truncated or corrupt: no IHDR chunk after the signature", p)
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    _check_dimensions(width, height, p)  # before Pillow allocates anything
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # the limit above is ours
            image = Image.open(io.BytesIO(data))
        with image:
            if image.size != (width, height):
                raise FreespaceInputError(f"PNG size {image.size} differs from its IHDR ({width}, {height})", p)
            mode = image.mode
            if mode not in ("I;16", "I;16B", "I;16L", "I"):
                what = "an 8-bit greyscale" if mode in ("L", "1") else f"a colour or 8-bit (mode {mode})"
                raise FreespaceInputError(
                    f"is {what} PNG; depth must be a 16-bit single-channel PNG (a visualisation, not raw depth?)",
                    p,
                )
            image.load()
            array = np.array(image)
    except FreespaceInputError:
        raise
    except Image.DecompressionBombError as exc:
        raise FreespaceInputError(
            f"PNG of {width} x {height} pixels is over Pillow's decompression-bomb limit ({one_line(exc)})", p
        ) from exc
    except Exception as exc:  # Pillow raises OSError, SyntaxError, ValueError, zlib.error, struct.error, ...
        raise FreespaceInputError(f"cannot decode PNG ({type(exc).__name__}: {one_line(exc)})", p) from exc
    if array.shape != (height, width):
        raise FreespaceInputError(f"PNG decoded to shape {array.shape}, expected ({height}, {width})", p)
    if array.dtype.kind not in "ui" or (array.size and (array.min() < 0 or array.max() > 0xFFFF)):
        raise FreespaceInputError(f"PNG samples ({array.dtype}) do not fit 16 bits", p)
    return np.ascontiguousarray(array, dtype=np.uint16)


def _read_pgm16(data: bytes, p: os.PathLike[str], byte_order: ByteOrder) -> np.ndarray:
    pos = 2
    if pos >= len(data) or data[pos] not in _WHITESPACE:
        raise FreespaceInputError("PGM magic 'P5' is not followed by whitespace", p)
    values: list[int] = []
    while len(values) < 3:
        while pos < len(data) and (data[pos] in _WHITESPACE or data[pos] == ord("#")):
            if data[pos] == ord("#"):  # a comment runs to the end of its line
                while pos < len(data) and data[pos] not in b"\r\n":
                    pos += 1
            else:
                pos += 1
        start = pos
        while pos < len(data) and 48 <= data[pos] <= 57 and pos - start <= 9:
            pos += 1
        if pos == start or pos - start > 9:
            name = ("width", "height", "maxval")[len(values)]
            raise FreespaceInputError(f"PGM header: expected the {name} as a decimal number at byte {start}", p)
        values.append(int(data[start:pos]))
    width, height, maxval = values
    if pos >= len(data) or data[pos] not in _WHITESPACE:
        raise FreespaceInputError("PGM header: maxval must be followed by one whitespace byte", p)
    pos += 1
    if width < 1 or height < 1:
        raise FreespaceInputError(f"depth image of {width} x {height} pixels is empty", p)
    if not 1 <= maxval <= 0xFFFF:
        raise FreespaceInputError(f"PGM maxval {maxval} is outside 1..65535", p)
    if maxval <= 0xFF:
        raise FreespaceInputError(
            f"PGM has 8-bit samples (maxval {maxval}); depth must have 16-bit samples (maxval > 255)", p
        )
    needed = width * height * 2
    available = len(data) - pos
    if needed != available:
        problem = "truncated file" if available < needed else "extra bytes after the image"
        raise FreespaceInputError(
            f"PGM {width} x {height} with 2-byte samples needs {needed} bytes but {available} follow "
            f"the header ({problem})",
            p,
        )
    _check_dimensions(width, height, p)
    order = "<" if byte_order == "little" else ">"
    raw = np.frombuffer(data, dtype=order + "u2", count=width * height, offset=pos).reshape(height, width)
    raw = raw.astype(np.uint16)
    if maxval < 0xFFFF and raw.size and int(raw.max()) > maxval:
        raise FreespaceInputError(
            f"PGM sample {int(raw.max())} exceeds maxval {maxval} (wrong byte order? try byte_order='little')",
            p,
        )
    return raw


# --- intrinsics and back-projection -------------------------------------------------------------------------


def read_intrinsics_json(path: str | os.PathLike[str]) -> tuple[PinholeIntrinsics, float | None]:
    """Read pinhole intrinsics (pixels) and an optional depth scale (metres per unit) from a JSON file.

    Accepted: ``{"fx", "fy", "cx", "cy"[, "width", "height"][, "depth_scale"]}``, or the same object under a
    key ``"intrinsics"`` (``depth_scale`` may then sit beside it, at the top level).

    Raises:
        FreespaceInputError: naming the file, for bad JSON, a missing key, a value that is not a finite number
            (or, for width/height, not an integer), fx/fy <= 0, or depth_scale <= 0.
    """
    p = check_file(path)
    size = p.stat().st_size
    if size > _MAX_JSON:  # refused before reading
        raise FreespaceInputError(f"{size} bytes is too large for an intrinsics JSON file", p)
    p, data = read_file_bytes(p, _MAX_JSON)
    obj = parse_settings(data, p, what="intrinsics file")  # no NaN / Infinity, not too deep, 64-bit integers
    if not isinstance(obj, dict):
        raise FreespaceInputError(f"intrinsics JSON must be an object, got {type(obj).__name__}", p)
    inner = obj.get("intrinsics", obj)
    if not isinstance(inner, dict):
        raise FreespaceInputError(f"'intrinsics' must be a JSON object, got {type(inner).__name__}", p)
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in inner]
    if missing:
        raise FreespaceInputError(f"intrinsics JSON lacks {', '.join(missing)}", p)
    values = {}
    for key in ("fx", "fy", "cx", "cy"):
        value = inner[key]
        if not _is_number(value) or not math.isfinite(value):
            raise FreespaceInputError(f"intrinsics {key} must be a finite number, got {value!r}", p)
        values[key] = float(value)
    for key in ("width", "height"):
        value = inner.get(key, 0)
        if _is_number(value) and math.isfinite(value) and value == int(value):
            values[key] = int(value)
        else:
            raise FreespaceInputError(f"intrinsics {key} must be an integer, got {value!r}", p)
    try:
        intrinsics = PinholeIntrinsics(**values)
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, p) from exc
    depth_scale = inner.get("depth_scale", obj.get("depth_scale"))
    if depth_scale is not None and (not _is_number(depth_scale) or not math.isfinite(depth_scale) or depth_scale <= 0):
        raise FreespaceInputError(f"depth_scale must be a finite number > 0, got {depth_scale!r}", p)
    return intrinsics, None if depth_scale is None else float(depth_scale)


def depth_to_points(depth_m: np.ndarray, intrinsics: PinholeIntrinsics) -> np.ndarray:
    """Back-project a depth image into the sensor frame (x right, y down, z forward, metres).

    For each valid pixel (finite depth > 0), row by row (v), then column by column (u), in float64 exactly as
    ``x = z * ((u - cx) / fx)``, ``y = z * ((v - cy) / fy)``: the native kernel repeats this operation order
    and must match it bit for bit.

    Args:
        depth_m: (H, W) float32 or float64 depth along z, metres; NaN, inf, 0 and negatives mean no depth.
        intrinsics: pinhole intrinsics in pixels; their width/height, when set, must match (W, H).

    Returns:
        (N, 3) float64 C-contiguous, N = number of valid pixels.
    """
    return _back_project(depth_m, intrinsics)[0]


def _back_project(depth_m: np.ndarray, intrinsics: PinholeIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N, 3) float64, u (N,) int32, v (N,) int32) of the valid pixels."""
    if not isinstance(depth_m, np.ndarray) or depth_m.ndim != 2 or depth_m.dtype.kind != "f":
        got = f"{depth_m.shape} {depth_m.dtype}" if isinstance(depth_m, np.ndarray) else type(depth_m).__name__
        raise FreespaceInputError(
            f"depth must be an (H, W) float array in metres, got {got} (decode raw samples with decode_depth)"
        )
    height, width = depth_m.shape
    if intrinsics.width and (intrinsics.width, intrinsics.height) != (width, height):
        raise FreespaceInputError(
            f"depth image is {width} x {height} but the intrinsics are for {intrinsics.width} x {intrinsics.height}"
        )
    # Per-column and per-row factors: the same float64 operations as per pixel, computed once.
    x_factor = (np.arange(width, dtype=np.float64) - float(intrinsics.cx)) / float(intrinsics.fx)
    y_factor = (np.arange(height, dtype=np.float64) - float(intrinsics.cy)) / float(intrinsics.fy)
    rows = max(1, _CHUNK_PIXELS // max(width, 1))  # image rows per chunk: temporaries of one chunk only
    with np.errstate(invalid="ignore"):
        n = sum(
            int(np.count_nonzero(np.isfinite(part) & (part > 0)))
            for part in (depth_m[r : r + rows] for r in range(0, height, rows))
        )
    points = np.empty((n, 3), dtype=np.float64)
    u_out = np.empty(n, dtype=np.int32)
    v_out = np.empty(n, dtype=np.int32)
    k = 0
    for r in range(0, height, rows):
        z = depth_m[r : r + rows].astype(np.float64, copy=False)
        with np.errstate(invalid="ignore"):
            v, u = np.nonzero(np.isfinite(z) & (z > 0))
        zs = z[v, u]
        m = len(zs)
        v += r
        points[k : k + m, 0] = zs * x_factor[u]
        points[k : k + m, 1] = zs * y_factor[v]
        points[k : k + m, 2] = zs
        u_out[k : k + m] = u
        v_out[k : k + m] = v
        k += m
    return points, u_out, v_out


__all__ = [
    "DEPTH_ENCODINGS",
    "ByteOrder",
    "DepthEncoding",
    "DepthModel",
    "decode_depth",
    "depth_to_points",
    "is_linear",
    "read_depth_raw",
    "read_intrinsics_json",
    "to_z16",
]
