"""Small checks and helpers shared by the training loops (segmentation, depth): config validation, seeds, groups."""

from __future__ import annotations

import math
from os import PathLike
from pathlib import Path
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


def load_resume_state(
    run_dir: PathLike,
    state_path: PathLike,
    config: Any,
    resumable: tuple[str, ...],
) -> tuple[nn.Module, dict[str, Any], dict[str, Any], dict[str, Any]]:
    """What a resumed run continues from: (saved model, its card's metadata, optimizer tensors, optimizer meta).

    Args:
        run_dir: the run folder (``model.json`` + ``model.safetensors``).
        state_path: its ``optimizer.safetensors``.
        config: the training config of the resuming run (a config class with ``to_dict`` and ``from_dict``).
            The saved config is read back through the same class, so that fields added to it since the run
            was saved take their defaults instead of differing.
        resumable: config keys that may differ from the saved run's.

    Raises:
        FreespaceInputError: the optimizer state is missing, the model and optimizer were saved at different
            iterations (a save cut short), or the config differs in a key outside ``resumable``.
    """
    from freespace.models.checkpoint import load_checkpoint, load_tensors

    if not Path(state_path).is_file():
        raise FreespaceInputError("nothing to resume: the optimizer state is missing", state_path)
    saved, info = load_checkpoint(run_dir)
    tensors, meta = load_tensors(state_path)
    saved_meta = info.get("metadata") or {}
    if meta.get("iteration") != saved_meta.get("iteration"):
        raise FreespaceInputError(
            f"model.json is at iteration {saved_meta.get('iteration')}, the optimizer state at "
            f"{meta.get('iteration')}: the last save was cut short; restart the run",
            state_path,
        )
    try:
        then = type(config).from_dict(dict(meta.get("train_config") or {})).to_dict()
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"the saved training config no longer loads: {exc}", state_path) from exc
    now = config.to_dict()
    keys = sorted(k for k in set(now) | set(then) if k not in resumable and now.get(k) != then.get(k))
    if keys:
        raise FreespaceInputError(
            f"resume needs the training config of the run it continues; these differ: {keys} (only "
            f"{list(resumable)} may change)",
            state_path,
        )
    return saved, saved_meta, tensors, meta
