"""Tensor checks shared by the models (settings are checked with :mod:`freespace.core.validate`), and the limits on
a model's size that are checked before anything is allocated."""

from __future__ import annotations

from typing import Any

import torch

from freespace.core.errors import FreespaceInputError

#: Most parameters and buffers a model may hold: 2**28, 1 GiB of float32 (the paper's CGMNet has 34 M, the
#: Xception-65 DeepLabV3+ 41 M).
MAX_PARAMETERS = 2**28
#: Most elements of one layer's output for one input frame: 2**28, 1 GiB of float32 (the paper's CGMNet: 0.29 M).
MAX_ACTIVATIONS = 2**28


def check_model_size(owner: str, parameters: int, activations: int = 0, detail: str = "") -> None:
    """Refuse a model of more than :data:`MAX_PARAMETERS` parameters, or whose largest layer output for one frame
    exceeds :data:`MAX_ACTIVATIONS` elements, before it is built.

    Args:
        owner: the config that asks for it ("CGMNetConfig").
        parameters: parameters (and buffers) the config implies.
        activations: elements of its largest activation for one input (0: not known from the config alone).
        detail: the fields the counts come from, for the message ("hidden 20000 on a 100 x 150 grid").

    Raises:
        FreespaceInputError: naming the limit and ``detail``.
    """
    why = f" ({detail})" if detail else ""
    if parameters > MAX_PARAMETERS:
        raise FreespaceInputError(
            f"{owner}: {parameters:,} parameters{why}, more than MAX_PARAMETERS = {MAX_PARAMETERS:,}"
        )
    if activations > MAX_ACTIVATIONS:
        raise FreespaceInputError(
            f"{owner}: {activations:,} activations per frame{why}, more than MAX_ACTIVATIONS = {MAX_ACTIVATIONS:,}"
        )


def check_input(owner: str, x: object, shape: tuple[int, ...]) -> None:
    """Raise unless ``x`` is a floating tensor (B, *shape)."""
    if isinstance(x, torch.Tensor) and tuple(x.shape[1:]) == shape and x.ndim == len(shape) + 1:
        if x.is_floating_point():
            return
    got = f"{tuple(x.shape)} {x.dtype}" if isinstance(x, torch.Tensor) else type(x).__name__
    raise FreespaceInputError(f"{owner} input must be a float tensor (B, {', '.join(map(str, shape))}), got {got}")


def check_rgb_batch(owner: str, x: object) -> None:
    """Raise unless ``x`` is a non-empty float tensor (B, 3, H, W): an RGB batch in [0, 1] for ``owner``."""
    if isinstance(x, torch.Tensor) and x.ndim == 4 and x.shape[1] == 3 and x.numel() > 0 and x.is_floating_point():
        return
    got = f"{tuple(x.shape)} {x.dtype}" if isinstance(x, torch.Tensor) else type(x).__name__
    raise FreespaceInputError(
        f"{owner} input must be a non-empty float tensor (B, 3, H, W) of RGB in [0, 1] (uint8 images: "
        f"x.float() / 255), got {got}"
    )


def checked_config(owner: str, config: object, expected: type) -> Any:
    """``config`` if it is an ``expected`` instance (a model's config dataclass), else raise naming ``owner``."""
    if not isinstance(config, expected):
        raise FreespaceInputError(f"{owner} needs a {expected.__name__}, got {type(config).__name__}")
    return config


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


def register_normalisation(module: torch.nn.Module, channels: int) -> None:
    """Give ``module`` its config's ``mean`` and ``std`` as (1, channels, 1, 1) float32 buffers, and the
    :func:`check_normalisation_buffers` pre-hook that keeps loaded buffers equal to the config."""
    config = module.config
    module.register_buffer("mean", torch.tensor(config.mean, dtype=torch.float32).view(1, channels, 1, 1))
    module.register_buffer("std", torch.tensor(config.std, dtype=torch.float32).view(1, channels, 1, 1))
    module.register_load_state_dict_pre_hook(check_normalisation_buffers)  # buffers stay equal to the config
