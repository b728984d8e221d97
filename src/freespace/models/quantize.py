"""Int8 inference: dynamic quantization of a model's fully connected layers.

CGMNet's FC 1024 holds 33.9 M float32 weights (135 MB); a batch-1 forward on one CPU core is bound by reading
them (about 11 ms). Dynamic int8 quantization stores those weights as int8 (34 MB) and quantizes the activations
on the fly, about halving the latency (``benchmarks/bench_cgmnet.py``). Convolutions and the input normalisation
stay float32. The result is for inference only: not trainable, and not savable with ``save_checkpoint`` (save
the float model; quantize after ``load_checkpoint``).
"""

from __future__ import annotations

import copy
import warnings

import torch
from torch import nn

from freespace.core.errors import FreespaceError, FreespaceInputError


def quantize_dynamic_int8(model: nn.Module) -> nn.Module:
    """An eval-mode copy of ``model`` whose ``nn.Linear`` layers run in int8 (weights per tensor, dynamic activations).

    Args:
        model: a float model (left unchanged); the copy keeps its class, ``config`` and buffers.

    Returns:
        The quantized copy, on the CPU (quantized kernels are CPU-only: fbgemm/x86 on x86, qnnpack on ARM).

    Raises:
        FreespaceError: this torch build has no ``torch.ao.quantization.quantize_dynamic``.
    """
    if not isinstance(model, nn.Module):
        raise FreespaceInputError(f"expected an nn.Module, got {type(model).__name__}")
    try:
        from torch.ao.quantization import quantize_dynamic
    except ImportError as exc:  # pragma: no cover - removed in some future torch; torchao replaces it
        raise FreespaceError("this torch has no torch.ao.quantization.quantize_dynamic; install torchao") from exc
    float_copy = copy.deepcopy(model).to("cpu").eval()
    with warnings.catch_warnings():
        # torch >= 2.10 marks torch.ao.quantization deprecated in favour of torchao; the eager API still works.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", UserWarning)
        quantized = quantize_dynamic(float_copy, {nn.Linear}, dtype=torch.qint8, inplace=True)
    return quantized.eval()
