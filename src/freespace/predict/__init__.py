"""What a user runs on new data: trained models loaded from their checkpoints, one input in, one answer out.

* :mod:`~freespace.predict.collision`: :class:`CollisionModel` (CGMNet, VoxNet, the fence rule) on point clouds;
* :mod:`~freespace.predict.segmentation`: :class:`Segmenter` (DeepLabV3+ checkpoints) on road images;
* :mod:`~freespace.predict.onnx_segmenter`: :class:`OnnxSegmenter`, any exported segmenter through ONNX Runtime;
* :mod:`~freespace.predict.depth`: :class:`DepthPredictor`, metric monocular depth;
* :mod:`~freespace.predict.measure`: :func:`measure_free_space`, metres to the edge of free space.

Scores on data sets (and every metric) live in :mod:`freespace.eval`; this package imports nothing from it.
Submodules load lazily, so ``import freespace.predict`` does not import torch or onnxruntime.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY: dict[str, str] = {
    "CollisionModel": "collision",
    "load_collision_model": "collision",
    "Segmenter": "segmentation",
    "load_segmenter": "segmentation",
    "segment_image": "segmentation",
    "OnnxSegmenter": "onnx_segmenter",
    "DepthPredictor": "depth",
    "load_depth_model": "depth",
    "predict_depth": "depth",
    "FreeSpaceMeasurement": "measure",
    "measure_free_space": "measure",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"freespace.predict.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'freespace.predict' has no attribute {name!r}")
