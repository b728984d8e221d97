"""Opening input files: existence checks that say why, foreign errors turned into one line, bounded npy/npz reads.

Every reader of freespace refuses a bad file with one :class:`~freespace.core.errors.FreespaceInputError` line that
names it. What the standard library and NumPy raise on a bad file (``zlib.error``, ``zipfile.BadZipFile``,
``struct.error``, ``tokenize.TokenError`` from NumPy's header parser, ``UnicodeDecodeError``, ``OSError`` with
``ELOOP`` ...) is turned into that line by :func:`input_errors`.

NumPy arrays are read without ``np.load``: ``np.load`` allocates what a header claims before it reads, and leaks
the parser's errors (several lines long). :func:`read_npy_header` checks the header's claim against the bytes
really there, and :class:`NpzArchive` checks each member's size in the zip directory against the limits of
:mod:`freespace.core.limits` before anything is decompressed; every member is read through zipfile's stream,
which stops at the size the directory gives (a deflate stream longer than it claims cannot write more) and
checks the CRC at the end.
"""

from __future__ import annotations

import errno
import io
import math
import os
import stat
import struct
import tokenize
import warnings
import zipfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from freespace.core.errors import (
    ENVIRONMENT_ERRNOS,
    LINK_LOOP,
    FreespaceEnvironmentError,
    FreespaceError,
    FreespaceInputError,
    from_os_error,
    name_too_long,
)
from freespace.core.limits import check_inflation, memory_advice

#: What the standard library, NumPy and Pillow raise on a malformed file; :func:`input_errors` turns them into a
#: FreespaceInputError. Programming errors (TypeError, KeyError, IndexError, AttributeError) are not among them.
FOREIGN_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    EOFError,
    zlib.error,
    struct.error,
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    UnicodeError,
    tokenize.TokenError,
    SyntaxError,
    OverflowError,
    MemoryError,
    ValueError,
)
#: Longest foreign message kept in a refusal, characters.
MAX_REASON = 240
NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK\x03\x04"
#: Bytes an npy header may take (NumPy writes a few hundred; its own parser refuses more than 10,000).
MAX_NPY_HEADER = 1 << 16
#: A zip directory larger than this is refused before zipfile parses it (zipfile keeps ~0.5 KB per entry;
#: an npz archive of arrays has a handful of entries, ~100 bytes each).
MAX_ZIP_DIRECTORY = 1 << 22
_CHUNK = 1 << 20  # bytes per read of a payload
_DEFLATE_MAX_RATIO = 1100  # deflate expands by at most ~1032x: a claim beyond is corrupt, not compressed


def one_line(text: object, limit: int = MAX_REASON) -> str:
    """``text`` with every run of whitespace (newlines too) made one space, cut to ``limit`` characters."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


#: What an OSError means for an input file, by errno (a name too long says which: :func:`name_too_long`).
_INPUT_REASONS: dict[int, str] = {
    errno.ENOENT: "no such file",
    errno.ELOOP: LINK_LOOP,
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.ENOTDIR: "no such file (a part of the path is not a folder)",
    errno.EISDIR: "is a directory, expected a file",
}


def os_reason(exc: OSError) -> str:
    """What an OSError means for an input file, in a few words ("no such file", "symbolic link loop", ...)."""
    code = exc.errno
    if code == errno.ENAMETOOLONG:
        return (name_too_long(exc.filename) if isinstance(exc.filename, str) else None) or "file name too long"
    reason = _INPUT_REASONS.get(code) if code is not None else None
    return reason if reason is not None else f"cannot read: {one_line(exc.strerror or exc)}"


def input_os_error(exc: OSError, path: str | os.PathLike[str] | None, what: str = "cannot read") -> FreespaceError:
    """The error to raise for an OSError reading the input ``path``: the machine's refusals (permissions, an I/O
    error: :data:`~freespace.core.errors.ENVIRONMENT_ERRNOS`) as a FreespaceEnvironmentError, the rest as a
    FreespaceInputError saying what the error means (:func:`os_reason`)."""
    if exc.errno in ENVIRONMENT_ERRNOS:
        mapped = from_os_error(exc, path, what)
        if mapped is not None:
            return mapped
    return FreespaceInputError(os_reason(exc) if exc.errno else f"{what} ({_describe(exc)})", path)


def check_input_file(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as a Path after checking it is a non-empty regular file, saying why when it is not.

    Raises:
        FreespaceInputError: naming the file: missing, a broken symbolic link, a symbolic link loop, not
            readable, a directory, not a regular file (a FIFO would block), or empty.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        if exc.errno == errno.ENOENT and os.path.islink(p):
            reason = f"broken symbolic link (to {one_line(os.readlink(p), 120)!r}, which does not exist)"
            raise FreespaceInputError(reason, p) from exc
        raise input_os_error(exc, p) from exc
    except ValueError as exc:  # an embedded NUL byte
        raise FreespaceInputError(f"invalid file name ({one_line(exc)})", p) from exc
    if stat.S_ISDIR(st.st_mode):
        raise FreespaceInputError("is a directory, expected a file", p)
    if not stat.S_ISREG(st.st_mode):
        raise FreespaceInputError("is not a regular file", p)
    if st.st_size == 0:
        raise FreespaceInputError("file is empty", p)
    return p


def read_input_bytes(path: str | os.PathLike[str], max_bytes: int | None = None) -> tuple[Path, bytes]:
    """Check ``path`` with :func:`check_input_file` and return it with its content.

    Args:
        path: the file.
        max_bytes: refuse a file larger than this (checked before reading); None: any size.
    """
    p = check_input_file(path)
    with input_errors(p):
        with open(p, "rb") as f:
            if max_bytes is None:
                data = f.read()
            else:
                data = f.read(max_bytes + 1)
                if len(data) > max_bytes:
                    raise FreespaceInputError(f"is larger than {max_bytes:,} bytes, too large for this kind of file", p)
    if not data:
        raise FreespaceInputError("file is empty", p)
    return p, data


@contextmanager
def input_errors(path: str | os.PathLike[str] | None, what: str = "cannot read") -> Iterator[None]:
    """Turn the foreign errors (:data:`FOREIGN_ERRORS`) raised inside the block into one FreespaceInputError line
    naming ``path``: ``<what> (<type>: <message>)``; an OSError says what it means (:func:`os_reason`). The
    machine's refusals (permissions, an I/O error) and running out of memory become a FreespaceEnvironmentError
    instead (:func:`input_os_error`; the limit to lower: :func:`~freespace.core.limits.memory_advice`)."""
    try:
        yield
    except FreespaceError:
        raise
    except OSError as exc:
        raise input_os_error(exc, path, what) from exc
    except MemoryError as exc:
        raise FreespaceEnvironmentError(
            f"{what}: not enough memory for what the file claims to hold; {memory_advice(path)}", path
        ) from exc
    except RecursionError as exc:
        raise FreespaceInputError(f"{what}: nested too deeply to read (RecursionError)", path) from exc
    except FOREIGN_ERRORS as exc:
        raise FreespaceInputError(f"{what} ({_describe(exc)})", path) from exc


def _describe(exc: BaseException) -> str:
    text = one_line(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# --- npy ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NpyHeader:
    """What an npy header claims.

    Attributes:
        shape: the array's shape.
        fortran: Fortran (column-major) order on disk.
        dtype: the element type (never one holding Python objects).
        offset: bytes before the payload.
    """

    shape: tuple[int, ...]
    fortran: bool
    dtype: np.dtype
    offset: int

    @property
    def count(self) -> int:
        """Elements in the array."""
        return math.prod(self.shape)

    @property
    def nbytes(self) -> int:
        """Bytes of the payload."""
        return self.count * self.dtype.itemsize


def read_npy_header(head: bytes, path: str | os.PathLike[str], what: str) -> NpyHeader:
    """Parse the npy header at the start of ``head`` (the first :data:`MAX_NPY_HEADER` bytes of the array).

    Raises:
        FreespaceInputError: naming ``path`` and ``what`` ("npy array 'points.npy'"): no NUMPY magic, a version
            other than 1.0 and 2.0, a header NumPy cannot parse, Python objects (pickles are never loaded), a
            negative or non-integer dimension, an element of size 0.
    """
    f = io.BytesIO(head)
    if not head.startswith(NPY_MAGIC):
        raise FreespaceInputError(f"{what} is not a NumPy array (no NUMPY magic bytes)", path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NumPy warns while it repairs Python 2 headers; checks follow
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, max_header_size=MAX_NPY_HEADER)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, max_header_size=MAX_NPY_HEADER)
            else:
                raise FreespaceInputError(f"{what}: npy format version {version} is not supported (1.0, 2.0)", path)
    except FreespaceInputError:
        raise
    except (*FOREIGN_ERRORS, TypeError) as exc:  # the header parser raises ValueError, SyntaxError, TokenError, ...
        raise FreespaceInputError(f"{what} has a malformed npy header ({_describe(exc)})", path) from exc
    if dtype.hasobject:
        raise FreespaceInputError(f"{what} holds Python objects; pickles are never loaded", path)
    if not isinstance(shape, tuple) or any(isinstance(d, bool) or not isinstance(d, int) or d < 0 for d in shape):
        raise FreespaceInputError(f"{what} has an invalid shape {one_line(shape, 80)}", path)
    if dtype.itemsize == 0:
        raise FreespaceInputError(f"{what} has elements of 0 bytes ({dtype})", path)
    return NpyHeader(tuple(shape), bool(fortran), dtype, f.tell())


def check_npy_size(header: NpyHeader, available: int, path: str | os.PathLike[str], what: str) -> None:
    """Refuse a header whose payload is not exactly the ``available`` bytes after it (before allocating)."""
    needed = header.nbytes
    if needed != available:
        problem = "truncated file" if needed > available else "extra bytes after the array"
        raise FreespaceInputError(
            f"{what} of shape {header.shape} {header.dtype} needs {needed:,} bytes but {available:,} follow "
            f"its header ({problem})",
            path,
        )


def read_npy_payload(
    stream: IO[bytes], head: bytes, header: NpyHeader, path: str | os.PathLike[str], what: str, failed: str = ""
) -> np.ndarray:
    """The array whose header :func:`read_npy_header` parsed from ``head``: the payload is the rest of ``head``
    followed by ``stream``, read in chunks straight into the array (no second copy). ``failed`` begins the
    message of an error the stream raises (default ``"cannot read <what>"``).

    Raises:
        FreespaceInputError: the stream ends before the payload does.
    """
    array = np.empty(header.count, dtype=header.dtype)
    buffer = memoryview(array.view(np.uint8).reshape(-1))
    first = head[header.offset : header.offset + header.nbytes]
    buffer[: len(first)] = first
    pos = len(first)
    with input_errors(path, failed or f"cannot read {what}"):
        while pos < header.nbytes:
            n = stream.readinto(buffer[pos : pos + _CHUNK])
            if not n:
                raise FreespaceInputError(
                    f"{what} ends after {pos:,} of its {header.nbytes:,} payload bytes (truncated file)", path
                )
            pos += n
    if header.fortran:
        return array.reshape(header.shape[::-1]).T
    return array.reshape(header.shape)


def read_npy_file(
    path: str | os.PathLike[str], what: str = "npy array", check: Callable[[NpyHeader], None] | None = None
) -> tuple[Path, np.ndarray]:
    """Read a ``.npy`` file (checked by :func:`check_input_file`) without pickles, after checking its header's
    claim against its size, and with ``check`` (e.g. a limit), before its payload is read."""
    p = check_input_file(path)
    with input_errors(p), open(p, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(MAX_NPY_HEADER)
        header = read_npy_header(head, p, what)
        check_npy_size(header, size - header.offset, p, what)
        if check is not None:
            check(header)
        return p, read_npy_payload(f, head, header, p, what)


# --- npz ------------------------------------------------------------------------------------------------------


class NpzArchive:
    """An ``.npz`` archive opened for bounded reading; use as a context manager.

    Args:
        path: the file (checked by :func:`check_input_file`).
        what: how to name the archive in messages ("npz archive", "CGM file").

    Attributes:
        path: the file.
        members: array name (the member's name without ``.npy``) -> its zip entry.
    """

    def __init__(self, path: str | os.PathLike[str], what: str = "npz archive") -> None:
        self.path = check_input_file(path)
        self.what = what
        self._size = self.path.stat().st_size
        self._expanded = 0
        with input_errors(self.path, f"{what} is corrupt or not a zip archive"):
            self._check_directory()
            self._zip = zipfile.ZipFile(self.path)
        self.members = {
            info.filename.removesuffix(".npy"): info
            for info in self._zip.infolist()
            if info.filename.endswith(".npy") and not info.is_dir()
        }

    def __enter__(self) -> NpzArchive:
        return self

    def __exit__(self, *exc: object) -> None:
        self._zip.close()

    def _check_directory(self) -> None:
        """Refuse a zip directory over :data:`MAX_ZIP_DIRECTORY` before zipfile parses it entry by entry."""
        with open(self.path, "rb") as f:
            f.seek(max(0, self._size - (1 << 16) - 22))
            tail = f.read()
        end = tail.rfind(b"PK\x05\x06")
        if end < 0 or end + 22 > len(tail):
            raise FreespaceInputError(f"{self.what} is corrupt or truncated (no end of zip directory)", self.path)
        (directory,) = struct.unpack_from("<I", tail, end + 12)
        if directory != 0xFFFFFFFF and directory > MAX_ZIP_DIRECTORY:
            raise FreespaceInputError(
                f"{self.what} has a zip directory of {directory:,} bytes (at most {MAX_ZIP_DIRECTORY:,}; an npz "
                "archive holds a few arrays)",
                self.path,
            )

    def _info(self, name: str) -> zipfile.ZipInfo:
        info = self.members[name]
        label = self.label(name)
        if info.flag_bits & 0x1:
            raise FreespaceInputError(f"{label} is encrypted", self.path)
        if info.compress_type == zipfile.ZIP_STORED:
            if info.file_size != info.compress_size:
                raise FreespaceInputError(f"{label} has inconsistent stored sizes", self.path)
        elif info.compress_type == zipfile.ZIP_DEFLATED:
            if info.file_size > _DEFLATE_MAX_RATIO * info.compress_size + 1024:
                raise FreespaceInputError(
                    f"{label} claims {info.file_size:,} bytes from {info.compress_size:,} compressed: impossible",
                    self.path,
                )
        else:
            raise FreespaceInputError(f"{label} uses an unsupported compression method {info.compress_type}", self.path)
        if info.compress_size > self._size:
            raise FreespaceInputError(
                f"{label} claims {info.compress_size:,} compressed bytes in a {self._size:,}-byte file", self.path
            )
        return info

    def label(self, name: str) -> str:
        """How messages name member ``name``."""
        return f"array {name + '.npy'!r}"

    def header(self, name: str) -> NpyHeader:
        """The npy header of member ``name``, checked against the member's size (only its first bytes are read)."""
        info = self._info(name)
        label = self.label(name)
        with input_errors(self.path, f"{self.what} is corrupt ({label})"), self._zip.open(info) as member:
            head = member.read(min(MAX_NPY_HEADER, info.file_size))
        header = read_npy_header(head, self.path, label)
        check_npy_size(header, info.file_size - header.offset, self.path, label)
        return header

    def read(self, name: str, header: NpyHeader | None = None) -> np.ndarray:
        """The array of member ``name``, after charging its size against the archive's limits
        (:func:`freespace.core.limits.check_inflation`: all members read so far count together)."""
        info = self._info(name)
        if header is None:
            header = self.header(name)
        self._charge(info.file_size)
        label = self.label(name)
        failed = f"{self.what} is corrupt ({label})"
        with input_errors(self.path, failed), self._zip.open(info) as member:
            head = member.read(header.offset)
            array = read_npy_payload(member, head, header, self.path, label, failed)
            if member.read(1):  # never: zipfile stops at file_size; reading on checks the CRC
                raise FreespaceInputError(f"{label} holds more bytes than its header claims", self.path)
        return array

    def verify(self, name: str) -> None:
        """Decompress member ``name`` in chunks and drop them: its length and CRC are checked, nothing is kept."""
        info = self._info(name)
        self._charge(info.file_size)
        label = self.label(name)
        with input_errors(self.path, f"{self.what} is corrupt ({label})"), self._zip.open(info) as member:
            total = 0
            while block := member.read(_CHUNK):
                total += len(block)
        if total != info.file_size:
            raise FreespaceInputError(
                f"{label} holds {total:,} bytes, its zip entry says {info.file_size:,}", self.path
            )

    def _charge(self, nbytes: int) -> None:
        self._expanded += nbytes
        check_inflation(self._expanded, self._size, self.path, self.what)


__all__ = [
    "FOREIGN_ERRORS",
    "NPY_MAGIC",
    "ZIP_MAGIC",
    "NpyHeader",
    "NpzArchive",
    "check_input_file",
    "check_npy_size",
    "input_errors",
    "one_line",
    "os_reason",
    "read_input_bytes",
    "read_npy_file",
    "read_npy_header",
    "read_npy_payload",
]
