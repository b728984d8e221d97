"""Validators shared by the model configs' ``__post_init__``; each raises FreespaceInputError naming the field."""

from __future__ import annotations

import math

import torch

from freespace.core.errors import FreespaceInputError


def positive_int(owner: str, name: str, value: object) -> int:
    """``value`` if it is an int >= 1 (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise FreespaceInputError(f"{owner}.{name} must be an integer >= 1, got {value!r}")
    return value


def finite_float(owner: str, name: str, value: object, *, positive: bool = False) -> float:
    """``value`` as a float if it is a finite number (and > 0 with ``positive``)."""
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if not ok or (positive and value <= 0):
        kind = "a positive finite number" if positive else "a finite number"
        raise FreespaceInputError(f"{owner}.{name} must be {kind}, got {value!r}")
    return float(value)


def probability(owner: str, name: str, value: object) -> float:
    """``value`` as a float if it is a dropout probability in [0, 1)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value < 1.0:
        raise FreespaceInputError(f"{owner}.{name} must be a probability in [0, 1), got {value!r}")
    return float(value)


def float_tuple(owner: str, name: str, value: object, n: int, *, positive: bool = False) -> tuple[float, ...]:
    """``value`` (a tuple or JSON list of ``n`` finite numbers) as a tuple of floats."""
    if not isinstance(value, tuple | list) or len(value) != n:
        raise FreespaceInputError(f"{owner}.{name} must be {n} numbers, got {value!r}")
    return tuple(finite_float(owner, f"{name}[{i}]", v, positive=positive) for i, v in enumerate(value))


def class_names(owner: str, value: object) -> tuple[str, ...]:
    """``value`` as a tuple of at least two distinct non-empty class names."""
    if (
        not isinstance(value, tuple | list)
        or len(value) < 2
        or not all(isinstance(c, str) and c for c in value)
        or len(set(value)) != len(value)
    ):
        raise FreespaceInputError(f"{owner}.classes must be at least two distinct non-empty names, got {value!r}")
    return tuple(value)


def check_input(owner: str, x: object, shape: tuple[int, ...]) -> None:
    """Raise unless ``x`` is a floating tensor (B, *shape)."""
    if isinstance(x, torch.Tensor) and tuple(x.shape[1:]) == shape and x.ndim == len(shape) + 1:
        if x.is_floating_point():
            return
    got = f"{tuple(x.shape)} {x.dtype}" if isinstance(x, torch.Tensor) else type(x).__name__
    raise FreespaceInputError(f"{owner} input must be a float tensor (B, {', '.join(map(str, shape))}), got {got}")


def check_normalisation_buffers(module: torch.nn.Module, state_dict: dict, prefix: str, *args: object) -> None:
    """``load_state_dict`` pre-hook: incoming ``mean``/``std`` buffers must be the module config's values.

    The config is what a checkpoint's JSON records; a state dict that brought other normalisation buffers would
    leave the model computing with values its config (and so its next checkpoint) does not show. Checked before
    anything is copied, so a refused state dict leaves the module as it was.
    """
    config = module.config
    for name in ("mean", "std"):
        incoming = state_dict.get(prefix + name)
        if not isinstance(incoming, torch.Tensor):
            continue  # missing or odd: load_state_dict reports it
        expected = torch.tensor(getattr(config, name), dtype=torch.float32)
        if incoming.numel() != expected.numel():
            continue  # a shape mismatch: load_state_dict reports it
        if not torch.allclose(incoming.detach().float().cpu().reshape(-1), expected.reshape(-1), rtol=1e-3, atol=1e-6):
            raise FreespaceInputError(
                f"{type(module).__name__} normalisation buffer {name!r} = {incoming.flatten().tolist()} differs from "
                f"the config's {name} = {getattr(config, name)}; build the model from the matching config"
            )
