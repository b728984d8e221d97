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
from freespace.grid.spec import GridSpec

#: Zip member timestamp: fixed, so that the same arrays always give the same bytes (np.savez stamps the clock).
ZIP_TIME = (1980, 1, 1, 0, 0, 0)

FORMAT = "freespace-cgm"
VERSION = 1
SUFFIX = ".cgm.npz"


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
    """Read a file written by :func:`save_cgm`; anything else is refused with a FreespaceInputError."""
    path = Path(path)
    if not path.is_file():
        raise FreespaceInputError("no such file" if not path.exists() else "not a file", path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise FreespaceInputError("not a CGM file (a bare .npy array, no header)", path)
            if "cgm" not in z.files or "header" not in z.files:
                raise FreespaceInputError(f"not a CGM file: arrays {z.files}, expected 'cgm' and 'header'", path)
            header_raw = z["header"]
            cgm = z["cgm"]
    except FreespaceInputError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise FreespaceInputError(f"unreadable CGM file ({exc})", path) from exc
    try:
        header = json.loads(header_raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FreespaceInputError(f"CGM header is not JSON ({exc})", path) from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise FreespaceInputError(f"not a CGM file (header format is not {FORMAT!r})", path)
    if header.get("version") != VERSION:
        raise FreespaceInputError(f"CGM file version {header.get('version')!r}; this freespace reads {VERSION}", path)
    try:
        spec = GridSpec.from_dict(header.get("spec"))
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"bad grid spec in header: {exc}", path) from exc
    if cgm.dtype not in (np.float16, np.float32):
        raise FreespaceInputError(f"CGM array must be float16 or float32, got {cgm.dtype}", path)
    if cgm.ndim not in (3, 4) or cgm.shape[-3:] != spec.shape:
        raise FreespaceInputError(f"CGM array shape {cgm.shape} does not match its spec {spec.shape}", path)
    meta = header.get("meta") or {}
    if not isinstance(meta, dict):
        raise FreespaceInputError("CGM header meta must be a JSON object", path)
    return CGMFile(cgm=cgm.astype(np.float32), spec=spec, meta=meta, stored_dtype=str(cgm.dtype))
