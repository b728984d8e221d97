"""Save and load CGMs: compressed NPZ with the grid spec inside, float32 or float16, never pickled.

File layout (``<name>.cgm.npz``): array ``cgm`` of shape (2, H, W) or (B, 2, H, W), float32 or float16, and array
``header``, the UTF-8 bytes of a JSON object ``{"format": "freespace-cgm", "version": 1, "spec": {...},
"meta": {...}}``. float16 keeps counts exact up to 2048 and mean depths to about 1 mm at 2 m.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import NPY_MAGIC, ZIP_MAGIC, NpyHeader, NpzArchive, check_input_file, input_errors, one_line
from freespace.core.limits import MAX_CGM_CELLS
from freespace.grid.spec import GridSpec

#: Zip member timestamp: fixed, so that the same arrays always give the same bytes (np.savez stamps the clock).
ZIP_TIME = (1980, 1, 1, 0, 0, 0)

FORMAT = "freespace-cgm"
VERSION = 1
SUFFIX = ".cgm.npz"
#: Bytes of header JSON allowed per frame, beyond 1 MiB (freespace writes about 750 per frame of a data set).
MAX_HEADER_PER_FRAME = 64 << 10


@dataclass(frozen=True)
class CGMFile:
    """A loaded CGM file.

    Attributes:
        cgm: (2, H, W) or (B, 2, H, W) float32 (float16 files are widened on load).
        spec: the grid the maps were built on.
        meta: free-form JSON metadata saved with the maps (source file, labels...).
        stored_dtype: "float32" or "float16", as on disk.
    """

    cgm: np.ndarray
    spec: GridSpec
    meta: dict[str, Any] = field(default_factory=dict)
    stored_dtype: str = "float32"

    @property
    def frames(self) -> int:
        return 1 if self.cgm.ndim == 3 else int(self.cgm.shape[0])


def encode_cgm(cgm: np.ndarray, spec: GridSpec, *, float16: bool = False, meta: dict[str, Any] | None = None) -> bytes:
    """The bytes of a CGM file holding one CGM (2, H, W) or a batch (B, 2, H, W) with its spec."""
    if not isinstance(cgm, np.ndarray) or cgm.ndim not in (3, 4) or cgm.shape[-3:] != spec.shape:
        got = cgm.shape if isinstance(cgm, np.ndarray) else type(cgm).__name__
        raise FreespaceInputError(f"cgm must be {spec.shape} or (B, *{spec.shape}) for this spec, got {got}")
    data = cgm.astype(np.float16 if float16 else np.float32)
    header = {"format": FORMAT, "version": VERSION, "spec": spec.to_dict(), "meta": meta or {}}
    try:
        header_bytes = json.dumps(header, sort_keys=True).encode("utf-8")
    except TypeError as exc:
        raise FreespaceInputError(f"meta must be JSON-serialisable: {exc}") from exc
    return npz_bytes({"cgm": data, "header": np.frombuffer(header_bytes, dtype=np.uint8)})


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A compressed NPZ, as ``np.savez_compressed`` writes it (never pickled), but deterministic: every zip member
    has the fixed timestamp :data:`ZIP_TIME`, so the same arrays give the same bytes at any time."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def save_cgm(
    path: str | PathLike[str],
    cgm: np.ndarray,
    spec: GridSpec,
    *,
    float16: bool = False,
    meta: dict[str, Any] | None = None,
) -> Path:
    """Write one CGM (2, H, W) or a batch (B, 2, H, W) with its spec, atomically; returns the path."""
    data = encode_cgm(cgm, spec, float16=float16, meta=meta)
    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)
    return path


def load_cgm(path: str | PathLike[str]) -> CGMFile:
    """Read a file written by :func:`save_cgm`; anything else is refused with a FreespaceInputError.

    Nothing is decompressed before the arrays' headers are checked: the grid cells against
    :data:`~freespace.core.limits.MAX_CGM_CELLS`, the archive's expansion against
    :data:`~freespace.core.limits.MAX_NPZ_BYTES` and :data:`~freespace.core.limits.MAX_INFLATE_RATIO`.
    """
    with _open(path) as archive:
        info = _read_header(archive)
        cgm = archive.read("cgm", info.npy)
    return CGMFile(
        cgm=cgm.astype(np.float32, copy=False), spec=info.spec, meta=info.meta, stored_dtype=info.stored_dtype
    )


@dataclass(frozen=True)
class CGMHeader:
    """What a CGM file holds, read without keeping its maps (:func:`read_cgm_header`).

    Attributes:
        spec: the grid the maps were built on.
        meta: the JSON metadata saved with the maps.
        stored_dtype: "float32" or "float16", as on disk.
        shape: the maps' shape, (2, H, W) or (B, 2, H, W).
        npy: the maps' npy header, as :meth:`~freespace.core.inputs.NpzArchive.read` takes it.
    """

    spec: GridSpec
    meta: dict[str, Any]
    stored_dtype: str
    shape: tuple[int, ...]
    npy: NpyHeader = field(repr=False, compare=False)

    @property
    def frames(self) -> int:
        return 1 if len(self.shape) == 3 else int(self.shape[0])


def read_cgm_header(path: str | PathLike[str]) -> CGMHeader:
    """What :func:`load_cgm` would return, less the maps: the file is checked whole (the maps are decompressed in
    chunks and dropped, so their length and checksum are verified) in constant memory."""
    with _open(path) as archive:
        info = _read_header(archive)
        archive.verify("cgm")
    return info


def _open(path: str | PathLike[str]) -> NpzArchive:
    p = check_input_file(path)
    with input_errors(p), open(p, "rb") as f:
        magic = f.read(8)
    if magic.startswith(NPY_MAGIC):
        raise FreespaceInputError("not a CGM file (a bare .npy array, no header)", p)
    if not magic.startswith(ZIP_MAGIC):
        raise FreespaceInputError("not a CGM file (not an .npz archive)", p)
    return NpzArchive(p, "CGM file")


def _read_header(archive: NpzArchive) -> CGMHeader:
    """The checked header of an open CGM file; only the maps' npy header is read from the ``cgm`` member."""
    path = archive.path
    names = sorted(archive.members)
    if "cgm" not in archive.members or "header" not in archive.members:
        raise FreespaceInputError(f"not a CGM file: arrays {names[:8]}, expected 'cgm' and 'header'", path)
    npy = archive.header("cgm")
    if npy.dtype not in (np.float16, np.float32):
        raise FreespaceInputError(f"CGM array must be float16 or float32, got {npy.dtype}", path)
    if len(npy.shape) not in (3, 4) or npy.shape[-3] != 2:
        raise FreespaceInputError(f"CGM array must be (2, H, W) or (B, 2, H, W), got {npy.shape}", path)
    MAX_CGM_CELLS.check(npy.count // 2, path, "CGM maps")
    frames = 1 if len(npy.shape) == 3 else npy.shape[0]
    header_npy = archive.header("header")
    if header_npy.dtype != np.uint8 or len(header_npy.shape) != 1:
        raise FreespaceInputError(
            f"CGM header must be (n,) uint8 JSON bytes, got {header_npy.shape} {header_npy.dtype}", path
        )
    most = (1 << 20) + MAX_HEADER_PER_FRAME * frames
    if header_npy.nbytes > most:
        raise FreespaceInputError(
            f"CGM header of {header_npy.nbytes:,} bytes is too large for {frames} frames (at most {most:,})", path
        )
    raw = archive.read("header", header_npy)
    try:
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise FreespaceInputError(f"CGM header is not JSON ({one_line(exc)})", path) from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise FreespaceInputError(f"not a CGM file (header format is not {FORMAT!r})", path)
    if header.get("version") != VERSION:
        version = one_line(repr(header.get("version")), 40)
        raise FreespaceInputError(f"CGM file version {version}; this freespace reads {VERSION}", path)
    try:
        spec = GridSpec.from_dict(header.get("spec"))
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"bad grid spec in header: {one_line(exc)}", path) from exc
    if npy.shape[-3:] != spec.shape:
        raise FreespaceInputError(f"CGM array shape {npy.shape} does not match its spec {spec.shape}", path)
    meta = header.get("meta") or {}
    if not isinstance(meta, dict):
        raise FreespaceInputError("CGM header meta must be a JSON object", path)
    return CGMHeader(spec=spec, meta=meta, stored_dtype=str(npy.dtype), shape=npy.shape, npy=npy)
