"""Image files and arrays: photos and label PNGs read with their errors named, PNG bytes, resizing.

Readers return uint8 arrays, (H, W, 3) RGB or (H, W) ids, and refuse, with a FreespaceInputError naming the file,
what is missing, empty, corrupt, truncated (a PNG's chunks and CRCs are walked: Pillow alone accepts a PNG cut
after its last complete IDAT), not 8-bit, or over :data:`~freespace.core.limits.MAX_PIXELS` (read from the
header, before any pixel is decoded).
"""

from __future__ import annotations

import io
import os
import warnings
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import one_line
from freespace.core.limits import MAX_PIXELS
from freespace.io.cloud import read_file_bytes

PathLike = str | os.PathLike[str]

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png_chunks(data: bytes, path: Path) -> None:
    """Walk a PNG's chunks: each must fit the file and match its CRC, and IEND must end it.

    Pillow decodes a PNG cut after its last complete IDAT without complaint, and does not check IDAT CRCs; a
    label cut short or bit-flipped must not pass as a valid map.
    """
    pos = len(_PNG_MAGIC)
    while pos + 12 <= len(data):
        length = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8]
        end = pos + 12 + length
        if end > len(data):
            raise FreespaceInputError(
                f"PNG is truncated: chunk {kind.decode('latin-1')!r} at byte {pos} needs {length} bytes, "
                f"the file ends first",
                path,
            )
        crc = int.from_bytes(data[end - 4 : end], "big")
        if zlib.crc32(data[pos + 4 : end - 4]) != crc:
            raise FreespaceInputError(f"PNG is corrupt: CRC mismatch in chunk {kind.decode('latin-1')!r}", path)
        if kind == b"IEND":
            return
        pos = end
    raise FreespaceInputError("PNG is truncated: no IEND chunk", path)


def open_image(path: Path) -> Any:
    """The Pillow image of ``path``, opened and size-checked but not loaded (the caller loads and closes it).

    The file is read whole, a PNG's chunks are checked, and an image with no pixels or over
    :data:`~freespace.core.limits.MAX_PIXELS` is refused before any pixel is decoded.
    """
    path, data = read_file_bytes(path)  # missing, a folder, not a regular file, unreadable, empty: refused
    if data.startswith(_PNG_MAGIC):
        _check_png_chunks(data, path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # MAX_PIXELS is checked below
            image = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError as exc:
        raise FreespaceInputError(f"image is over Pillow's decompression-bomb limit ({one_line(exc)})", path) from exc
    except Exception as exc:  # UnidentifiedImageError, OSError, ...
        reason = f"cannot read image: not an image, or corrupt or truncated ({type(exc).__name__}: {one_line(exc)})"
        raise FreespaceInputError(reason, path) from exc
    width, height = image.size
    try:
        if width < 1 or height < 1:
            raise FreespaceInputError(f"image of {width} x {height} pixels is empty", path)
        MAX_PIXELS.check(width * height, path, f"{width} x {height} image")
    except FreespaceInputError:
        image.close()
        raise
    return image


def _decode(path: Path, convert: Callable[[Any], np.ndarray]) -> np.ndarray:
    image = open_image(path)
    try:
        with image:
            image.load()
            return convert(image)
    except FreespaceInputError:
        raise
    except Exception as exc:  # Pillow raises OSError (truncated), SyntaxError, ValueError, zlib errors, ...
        reason = f"cannot decode image, corrupt or truncated ({type(exc).__name__}: {one_line(exc)})"
        raise FreespaceInputError(reason, path) from exc


def read_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a photo (JPEG, PNG, ...) as RGB.

    8-bit greyscale, palette and CMYK images are converted to RGB, an alpha channel is dropped.

    Returns:
        (H, W, 3) uint8 RGB.

    Raises:
        FreespaceInputError: naming the file: missing, empty, not an image, corrupt or truncated, over
            :data:`~freespace.core.limits.MAX_PIXELS`, or more than 8 bits per sample (16-bit PNG, float TIFF).
    """
    p = Path(path)

    def convert(image: Any) -> np.ndarray:
        if image.mode not in ("RGB", "RGBA", "L", "LA", "P", "PA", "CMYK", "YCbCr", "1"):
            raise FreespaceInputError(f"image mode {image.mode} is not 8-bit; expected an 8-bit RGB photo", p)
        return np.ascontiguousarray(np.asarray(image.convert("RGB"), dtype=np.uint8))

    return _decode(p, convert)


def read_label_ids(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an 8-bit single-channel label PNG (greyscale, or palette whose indices are the labels).

    Returns:
        (H, W) uint8 label values, as stored.

    Raises:
        FreespaceInputError: naming the file: missing, not a PNG, corrupt or truncated, colour, or not 8-bit.
    """
    p = Path(path)

    def convert(image: Any) -> np.ndarray:
        if image.format != "PNG":
            raise FreespaceInputError(f"label must be a PNG file, got {image.format or 'an unknown format'}", p)
        if image.mode not in ("L", "P"):
            what = "colour (RGB)" if image.mode in ("RGB", "RGBA") else f"mode {image.mode}, not 8-bit"
            raise FreespaceInputError(f"label image is {what}; expected an 8-bit single-channel PNG of label values", p)
        return np.ascontiguousarray(np.asarray(image, dtype=np.uint8))

    return _decode(p, convert)


def read_label_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an 8-bit colour label PNG (RGB, RGBA with the alpha dropped, or palette converted to RGB).

    Returns:
        (H, W, 3) uint8 RGB.

    Raises:
        FreespaceInputError: naming the file: missing, not a PNG, corrupt or truncated, or not 8-bit RGB.
    """
    p = Path(path)

    def convert(image: Any) -> np.ndarray:
        if image.format != "PNG":
            raise FreespaceInputError(f"label must be a PNG file, got {image.format or 'an unknown format'}", p)
        if image.mode not in ("RGB", "RGBA", "P"):
            raise FreespaceInputError(f"colour label image is mode {image.mode}; expected an 8-bit RGB PNG", p)
        return np.ascontiguousarray(np.asarray(image.convert("RGB"), dtype=np.uint8))

    return _decode(p, convert)


def check_image_size(size: object, what: str) -> tuple[int, int]:
    """``size`` as (height, width), two integers >= 1; else FreespaceInputError saying what came."""
    if (
        not isinstance(size, tuple | list)
        or len(size) != 2
        or not all(isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= 1 for v in size)
    ):
        raise FreespaceInputError(f"{what} must be (height, width) in pixels, two integers >= 1, got {size!r}")
    return int(size[0]), int(size[1])


def check_rgb(image: object, what: str = "image") -> np.ndarray:
    """``image`` if it is a non-empty (H, W, 3) uint8 RGB array; else FreespaceInputError saying what came."""
    if isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8:
        if image.shape[0] and image.shape[1]:
            return image
    got = f"{image.shape} {image.dtype}" if isinstance(image, np.ndarray) else type(image).__name__
    raise FreespaceInputError(f"{what} must be an (H, W, 3) uint8 RGB array, got {got}")


def resize_image(image: np.ndarray, size: Sequence[int]) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (h, w, 3) uint8, bilinear (Pillow's, antialiased when shrinking); ``size`` (h, w)."""
    h, w = check_image_size(size, "size")
    check_rgb(image)
    if image.shape[:2] == (h, w):
        return image
    return np.asarray(Image.fromarray(image).resize((w, h), Image.Resampling.BILINEAR), dtype=np.uint8)


def resize_labels(labels: np.ndarray, size: Sequence[int]) -> np.ndarray:
    """(H, W) uint8 class ids -> (h, w), nearest neighbour (no new values appear); ``size`` (h, w)."""
    return resize_nearest(labels, check_image_size(size, "size"), np.uint8, "labels must be an (H, W) uint8 class map")


def resize_nearest(array: object, size: tuple[int, int], dtype: type, expected: str) -> np.ndarray:
    """An (H, W) map of ``dtype`` (class ids, metres...) at ``size`` (h, w), nearest neighbour: no value is made
    up between two neighbours (the array itself when it has that size already).

    Raises:
        FreespaceInputError: ``array`` is not an (H, W) array of ``dtype``; ``expected`` says what it must be.
    """
    if not isinstance(array, np.ndarray) or array.ndim != 2 or array.dtype != dtype:
        got = f"{array.shape} {array.dtype}" if isinstance(array, np.ndarray) else type(array).__name__
        raise FreespaceInputError(f"{expected}, got {got}")
    h, w = size
    if array.shape == (h, w):
        return array
    return np.asarray(Image.fromarray(array).resize((w, h), Image.Resampling.NEAREST), dtype=dtype)


def png_bytes(array: np.ndarray) -> bytes:
    """PNG file bytes of an (H, W) uint8 (8-bit greyscale) or (H, W, 3) uint8 (RGB) array."""
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def write_png(path: PathLike, picture: np.ndarray) -> Path:
    """Write an (H, W, 3) or (H, W) uint8 picture as PNG, atomically; returns the path."""
    final = Path(path)
    data = png_bytes(picture)
    with atomic_write(final) as tmp:
        tmp.write_bytes(data)
    return final
