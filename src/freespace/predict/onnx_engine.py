"""A freespace segmentation checkpoint run by ONNX Runtime: the torch path's class maps, faster on a CPU.

:class:`~freespace.predict.segmentation.Segmenter` runs the network in torch. :func:`onnxruntime_segmenter` runs
the same checkpoint's graph in ONNX Runtime instead, fed and read exactly as the torch path is
(:func:`~freespace.predict.segmentation.segment_image`)::

    image (H, W, 3) uint8 RGB
    resize to the model's input size (h, w)      the same Pillow resize as the torch path
    (1, 3, h, w) float32 in [0, 1]
    logits (1, C, h, w)                          ONNX Runtime, CPU; torch's to float rounding (< 1e-4)
    resize logits to (H, W), argmax              torch's bilinear resize, as the torch path

so the class maps are the torch path's except where two classes' logits tie to within float rounding. (An
``--onnx`` model, :mod:`freespace.predict.onnx_segmenter`, is read differently: its classes are taken at the
model's resolution and resized nearest.) On 2 cores of an AMD EPYC the shipped road model (EfficientNet-Lite0,
216 x 384) takes about 40 ms a frame in ONNX Runtime on one thread and about 230 ms in torch.

The graph is exported once per checkpoint and input size (:func:`~freespace.models.onnx_export.export_onnx`,
verified against torch) into a cache folder, :func:`cache_dir`, and read from there afterwards.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

import freespace
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.drive.labels import LabelScheme
from freespace.io.images import check_rgb, resize_image
from freespace.predict.segmentation import Segmenter

#: What runs a segmentation checkpoint: its torch module, or its graph in ONNX Runtime.
ENGINES: tuple[str, ...] = ("torch", "onnxruntime")
#: Environment variable naming the cache folder (default: ``$XDG_CACHE_HOME/freespace``, else ``~/.cache/freespace``).
CACHE_ENV = "FREESPACE_CACHE"


def cache_dir() -> Path:
    """The folder exported graphs are kept in: ``$FREESPACE_CACHE``, else ``$XDG_CACHE_HOME/freespace``, else
    ``~/.cache/freespace``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "freespace"


def _checkpoint_key(json_path: Path, input_size: tuple[int, int]) -> str:
    """A name for the graph of a checkpoint (its two files' bytes) at an input size, with the versions that
    export it."""
    digest = hashlib.sha256()
    for p in (json_path, json_path.with_suffix(".safetensors")):
        digest.update(p.read_bytes() if p.is_file() else b"")
    digest.update(f"{input_size}|{freespace.__version__}|{torch.__version__}".encode())
    return f"{digest.hexdigest()[:20]}-{input_size[0]}x{input_size[1]}.onnx"


@dataclass
class OnnxRuntimeSegmenter:
    """A segmentation checkpoint's graph on ONNX Runtime's CPU provider (module docstring).

    Attributes:
        segmenter: the torch segmenter it was exported from (its model, scheme and input size).
        threads: ONNX Runtime intra-op threads, or None (its choice: one per core).
        onnx_path: the exported graph of the last input size used (None before the first image).
    """

    segmenter: Segmenter
    threads: int | None = None
    onnx_path: Path | None = None
    _sessions: dict[tuple[int, int], Any] = field(default_factory=dict, repr=False)

    @property
    def scheme(self) -> LabelScheme:
        return self.segmenter.scheme

    @property
    def input_size(self) -> tuple[int, int] | None:
        return self.segmenter.input_size

    def _session(self, size: tuple[int, int]) -> Any:
        if size not in self._sessions:
            from freespace.predict.onnx_segmenter import _open_session

            path = _exported(self.segmenter, size)
            self._sessions[size] = _open_session(path, self.threads)
            self.onnx_path = path
        return self._sessions[size]

    def logits(self, image: np.ndarray) -> np.ndarray:
        """(1, C, h, w) float32 logits of an (H, W, 3) uint8 RGB image at the model's input size (h, w)."""
        check_rgb(image)
        size = self.input_size or (int(image.shape[0]), int(image.shape[1]))
        x = resize_image(image, size).astype(np.float32) / np.float32(255.0)  # as the torch path: float, / 255
        x = np.ascontiguousarray(x.transpose(2, 0, 1)[None])  # (1, 3, h, w)
        session = self._session(size)
        try:
            (out,) = session.run(None, {session.get_inputs()[0].name: x})
        except Exception as exc:  # onnxruntime's InvalidArgument, RuntimeException, Fail
            raise FreespaceInputError(f"onnxruntime failed on an input of shape {list(x.shape)}: {exc}") from exc
        return np.asarray(out, dtype=np.float32)

    def segment(self, image: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class ids of an (H, W, 3) uint8 RGB image, at the image's size (module docstring)."""
        h, w = image.shape[:2]
        logits = torch.from_numpy(self.logits(image))
        if logits.shape[-2:] != (h, w):  # bilinear on the logits, as segment_image
            logits = F.interpolate(logits, size=(h, w), mode="bilinear", align_corners=False)
        # NumPy's argmax over the class axis: the same first-maximum ids as torch's, several times faster on a CPU
        return np.argmax(logits[0].numpy(), axis=0).astype(np.uint8)


def _exported(segmenter: Segmenter, size: tuple[int, int]) -> Path:
    """The cached ONNX graph of ``segmenter`` at input ``size`` (h, w), exported (and verified) when missing."""
    from freespace.models.onnx_export import export_onnx

    if segmenter.path is None:
        raise FreespaceInputError("the onnxruntime engine runs checkpoints loaded from a file")
    name = _checkpoint_key(Path(segmenter.path), size)
    target = cache_dir() / "onnx" / name
    if target.is_file():
        return target
    try:
        export_onnx(segmenter.model, target, (1, 3, *size), dynamic_batch=False)
    except OSError:  # no writable cache: a graph for this run only
        target = Path(tempfile.mkdtemp(prefix="freespace-onnx-")) / name
        export_onnx(segmenter.model, target, (1, 3, *size), dynamic_batch=False)
    return target


def onnxruntime_segmenter(segmenter: Segmenter, threads: int | None = None) -> OnnxRuntimeSegmenter:
    """``segmenter``'s checkpoint on ONNX Runtime (module docstring); the graph is exported on first use.

    Args:
        segmenter: a checkpoint's segmenter (:func:`~freespace.predict.segmentation.load_segmenter`), one pass
            per image: no flip averaging, one scale.
        threads: ONNX Runtime intra-op threads (>= 1), or None: its choice.

    Raises:
        FreespaceInputError: flip averaging or several scales asked for, bad ``threads``.
        FreespaceError: onnx or onnxruntime is not installed.
    """
    if segmenter.flip_average or segmenter.scales != (1.0,):
        raise FreespaceInputError("the onnxruntime engine runs one pass per image: no flip averaging or scales")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise FreespaceInputError(f"threads must be an integer >= 1, got {threads!r}")
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise FreespaceError(
            f"the onnxruntime engine needs onnx and onnxruntime (pip install 'freespace[onnx]'): {exc}"
        ) from exc
    return OnnxRuntimeSegmenter(segmenter, threads)


__all__ = ["CACHE_ENV", "ENGINES", "OnnxRuntimeSegmenter", "cache_dir", "onnxruntime_segmenter"]
