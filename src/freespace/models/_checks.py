"""Tensor checks shared by the models (settings are checked with :mod:`freespace.core.validate`), the limits on
a model's size that are checked before anything is allocated, and the base the networks and their configs share
(:class:`ConfiguredModel`, :class:`ClassifierConfig`)."""

from __future__ import annotations

from typing import Any, ClassVar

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


def check_batchnorm_batch(owner: str, module: torch.nn.Module, x: torch.Tensor, output_stride: int, what: str) -> None:
    """In training mode, refuse a batch of one image (B = 1, 3, H, W) whose ``what`` ("features", "deepest
    features") at ``output_stride`` are 1 x 1: BatchNorm cannot train on one value per channel."""
    if module.training and x.shape[0] == 1:
        if -(-x.shape[2] // output_stride) * -(-x.shape[3] // output_stride) == 1:
            raise FreespaceInputError(
                f"{owner} cannot train BatchNorm on one {x.shape[2]} x {x.shape[3]} image: its {what} are 1 x 1 at "
                f"output stride {output_stride}; use a larger image, a larger batch or eval mode"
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


def register_normalisation(module: torch.nn.Module, shape: tuple[int, ...]) -> None:
    """Give ``module`` its config's ``mean`` and ``std`` as float32 buffers of ``shape`` ((1, C, 1, 1) for C
    channels, () for one scalar), and the :func:`check_normalisation_buffers` pre-hook that keeps loaded buffers
    equal to the config."""
    config = module.config
    module.register_buffer("mean", torch.tensor(config.mean, dtype=torch.float32).view(shape))
    module.register_buffer("std", torch.tensor(config.std, dtype=torch.float32).view(shape))
    module.register_load_state_dict_pre_hook(check_normalisation_buffers)  # buffers stay equal to the config


class ConfiguredModel(torch.nn.Module):
    """A registered network built from its config (``Model(config)``, :mod:`freespace.models.registry`):
    ``config`` must be an instance of the class's ``Config`` and is kept as ``self.config``.

    With a ``normalisation`` shape, the config's ``mean`` and ``std`` become float32 buffers of that shape
    (:func:`register_normalisation`): they are in the state dict, so a checkpoint carries them with the weights as
    well as in its config, and ``load_state_dict`` refuses a state dict whose buffers differ from the config:
    change normalisation through the config, never by editing the buffers.
    """

    Config: ClassVar[type]

    def __init__(self, config: object, normalisation: tuple[int, ...] | None = None) -> None:
        super().__init__()
        self.config = checked_config(type(self).__name__, config, self.Config)
        if normalisation is not None:
            register_normalisation(self, normalisation)


class ClassifierConfig:
    """What the config of a network that gives one logit per class (CGMNet, VoxNet) adds to its fields: the class
    count of its ``classes`` (output class names, in logit order)."""

    classes: tuple[str, ...]

    @property
    def num_classes(self) -> int:
        """Logits per input: one per name in ``classes``."""
        return len(self.classes)
