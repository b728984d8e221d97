"""Small helpers shared by the training loops: random streams, local paths, parameter groups (settings are
checked with :mod:`freespace.core.validate`).

The loops' shared machinery (devices, processes, run folders, checkpoints, schedules): :mod:`freespace.train.engine`.
"""

from __future__ import annotations

from os import PathLike
from typing import Any

import numpy as np
from torch import nn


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
