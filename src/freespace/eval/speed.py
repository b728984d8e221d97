"""Frames per second of a segmenter on whole frames, as a user runs it: torch and ONNX Runtime, same run.

Each variant segments the same frame end to end: resize to the model's input size, the network, the logits
resized back to the frame (bilinear), argmax. ONNX Runtime runs the model exported by
:func:`~freespace.models.onnx_export.export_onnx` (verified against torch) with the same resizing in NumPy
(:class:`~freespace.predict.onnx_segmenter.OnnxSegmenter`). The figure is the median of the timed frames after a
warm-up, on ``threads`` intra-op threads. Nothing is asserted: :func:`segmentation_speed` returns figures.
"""

from __future__ import annotations

import os
import tempfile
import time
from typing import Any

import numpy as np
import torch

from freespace.core.errors import FreespaceInputError
from freespace.predict.segmentation import Segmenter


def _median_ms(fn, frames: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    ms = np.asarray(times) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "fps": 1e3 / float(np.median(ms)),
    }


def segmentation_speed(
    segmenter: Segmenter,
    frame_size: tuple[int, int] = (360, 640),
    *,
    threads: int = 2,
    frames: int = 30,
    warmup: int = 5,
    onnx: bool = True,
    seed: int = 0,
) -> dict[str, Any]:
    """Milliseconds and frames per second of ``segmenter`` on a (H, W) = ``frame_size`` RGB frame.

    Returns:
        ``{"frame_size": [H, W], "input_size": [h, w] or None, "threads": T, "variants": {"torch": {...},
        "onnxruntime": {...}}}``, each variant ``median_ms``, ``p90_ms``, ``fps``; ``onnxruntime`` is left out
        when ``onnx`` is False or onnxruntime is not installed.

    Raises:
        FreespaceInputError: a bad frame size or thread count.
    """
    h, w = (int(v) for v in frame_size)
    if h < 16 or w < 16 or threads < 1 or frames < 1:
        raise FreespaceInputError(
            f"frame size >= 16 x 16, threads and frames >= 1, got {frame_size}, {threads}, {frames}"
        )
    image = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        variants = {"torch": _median_ms(lambda: segmenter.segment(image), frames, warmup)}
    finally:
        torch.set_num_threads(before)
    if onnx and segmenter.input_size is not None:
        try:
            from freespace.models.onnx_export import export_onnx
            from freespace.predict.onnx_segmenter import load_onnx_segmenter
        except ImportError:  # the onnx extra is not installed
            export_onnx = None
        if export_onnx is not None:
            with tempfile.TemporaryDirectory() as tmp:
                path = os.path.join(tmp, "segmenter.onnx")
                export_onnx(segmenter.model, path, (1, 3, *segmenter.input_size))
                ort = load_onnx_segmenter(path, threads=threads)
                variants["onnxruntime"] = _median_ms(lambda: ort.segment(image), frames, warmup)
    return {
        "frame_size": [h, w],
        "input_size": None if segmenter.input_size is None else list(segmenter.input_size),
        "threads": threads,
        "variants": variants,
    }
