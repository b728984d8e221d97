"""Small checks shared by the training configs and loops: number validation, seeds, parameter groups.

The loops' shared machinery (devices, processes, run folders, checkpoints, schedules): :mod:`freespace.train.engine`.
"""

from __future__ import annotations

import math
from os import PathLike
from typing import Any

import numpy as np
from torch import nn

from freespace.core.errors import FreespaceInputError


def _int(owner: str, name: str, value: object, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise FreespaceInputError(f"{owner}.{name} must be an integer >= {lo}, got {value!r}")
    return value


def _float(owner: str, name: str, value: object, lo: float, hi: float, *, lo_open: bool, hi_open: bool) -> float:
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if ok:
        ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        interval = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
        raise FreespaceInputError(f"{owner}.{name} must be a number in {interval}, got {value!r}")
    return float(value)


def _size(owner: str, name: str, value: object) -> tuple[int, int]:
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise FreespaceInputError(f"{owner}.{name} must be [height, width] in pixels, got {value!r}")
    return _int(owner, f"{name}[0]", value[0], 1), _int(owner, f"{name}[1]", value[1], 1)


def _seed(*words: int) -> int:
    """A 32-bit seed of a random stream named by ``words`` (seed, stream, ...)."""
    return int(np.random.SeedSequence([int(w) for w in words]).generate_state(1)[0])


def _is_local_path(path: PathLike) -> bool:
    return "://" not in str(path)


def _param_groups(model: nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """Convolution weights decay; BatchNorm scale / shift and biases (1-D tensors) do not."""
    decay = [p for p in model.parameters() if p.requires_grad and p.ndim > 1]
    rest = [p for p in model.parameters() if p.requires_grad and p.ndim <= 1]
    return [{"params": decay, "weight_decay": weight_decay}, {"params": rest, "weight_decay": 0.0}]
