"""Small helpers shared by the iteration-based training loops: random streams, the starting weights, starting
checkpoints, config tables (settings are checked with :mod:`freespace.core.validate`).

The loops' shared machinery (devices, processes, run folders, checkpoints, schedules): :mod:`freespace.train.engine`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from os import PathLike
from typing import Any, TypeVar

import numpy as np
import torch
from torch import nn

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.models.registry import build_config

_Model = TypeVar("_Model", bound=nn.Module)
_Config = TypeVar("_Config")


def _seed(*words: int) -> int:
    """A 32-bit seed of a random stream named by ``words`` (seed, stream, ...)."""
    return int(np.random.SeedSequence([int(w) for w in words]).generate_state(1)[0])


def _is_local_path(path: PathLike) -> bool:
    return "://" not in str(path)


def _seeded_model(build: Callable[[], _Model], *words: int) -> _Model:
    """``build()`` with torch's generator seeded from the stream ``words`` (seed, stream), in a forked generator:
    the caller's random state is left alone."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(_seed(*words))
        return build()


def _load_backbone_file(model: nn.Module, path: str) -> None:
    """The backbone weights of a local ``.safetensors`` file into ``model`` (keys it lacks stay as they are), or
    with ``"imagenet"`` the model's packaged ones (DeepLabV3+'s EfficientNet-Lite backbone).

    Raises:
        FreespaceInputError: a URL, a file that is missing, malformed or does not fit, packaged weights the model
            has not.
    """
    if path == "imagenet":
        model.load_backbone_weights("imagenet")
        return
    if not _is_local_path(path):
        raise FreespaceInputError("backbone_weights must be a local .safetensors file", path)
    model.load_backbone_weights(path, strict=False)


def _check_same_config(saved: Any, want: Any, names: Iterable[str], what: str, path: PathLike) -> None:
    """Refuse a checkpoint whose model config ``saved`` differs from ``want`` in one of the fields ``names``.

    Raises:
        FreespaceInputError: naming ``path``: ``what`` (the first words of the message), then ``"name saved
            (config: wanted)"`` for each field that differs.
    """
    differ = [
        f"{name} {getattr(saved, name)!r} (config: {getattr(want, name)!r})"
        for name in names
        if getattr(saved, name) != getattr(want, name)
    ]
    if differ:
        raise FreespaceInputError(f"{what}: " + ", ".join(differ), path)


def _prepare_table(kwargs: dict[str, Any], empty_is_none: Iterable[str], model: str) -> Mapping[str, Any] | None:
    """Turn a training config table's ``[]`` values of ``empty_is_none`` into None (TOML has no null) in place;
    returns its ``model`` table (None when it has none).

    Raises:
        FreespaceInputError: ``model`` is not a table (of ``model``'s fields: "DepthNet", "DeepLabV3+").
    """
    for key in empty_is_none:
        if kwargs.get(key) == []:
            kwargs[key] = None
    table = kwargs.get("model")
    if "model" in kwargs and not isinstance(table, Mapping):
        raise FreespaceInputError(f"'model' must be a table of {model} fields, got {table!r}")
    return table


def _config_from_table(
    cls: type[_Config],
    data: Mapping[str, Any],
    path: PathLike | None,
    empty_is_none: Iterable[str],
    model: tuple[str, str],
    check_table: Callable[[Mapping[str, Any]], None] | None = None,
) -> _Config:
    """A training config ``cls`` from a table (:func:`freespace.core.validate.from_table`): ``[]`` values of
    ``empty_is_none`` read as None, and a ``model`` table (checked by ``check_table`` when given) built as the
    registered architecture ``model[1]`` (``model[0]`` names its fields in errors: "DepthNet", "DeepLabV3+").
    """

    def prepare(kwargs: dict[str, Any]) -> dict[str, Any]:
        table = _prepare_table(kwargs, empty_is_none, model[0])
        if table is not None:
            if check_table is not None:
                check_table(table)
            kwargs["model"] = build_config(model[1], **table)
        return kwargs

    return validate.from_table(cls, data, path, prepare=prepare)


def _initial_model(
    build: Callable[[], _Model],
    config: Any,
    stream: int,
    init: PathLike | None,
    load_init: Callable[[_Model, PathLike], object],
) -> _Model:
    """The network a run starts from: ``build()`` seeded from the random stream (``config.seed``, ``stream``),
    then the config's ``backbone_weights`` (:func:`_load_backbone_file`, when not None), then the checkpoint
    ``init`` (``load_init(model, init)``, when not None)."""
    model = _seeded_model(build, config.seed, stream)
    if config.backbone_weights is not None:
        _load_backbone_file(model, config.backbone_weights)
    if init is not None:
        load_init(model, init)
    return model


def _read_init(path: PathLike, flag: str) -> tuple[nn.Module, dict[str, Any]]:
    """The model and metadata of the starting checkpoint ``path`` (given as ``flag``: "init", "--init").

    Raises:
        FreespaceInputError: ``path`` is a URL, or not a readable checkpoint.
    """
    from freespace.models.checkpoint import load_checkpoint

    if not _is_local_path(path):
        raise FreespaceInputError(f"{flag} takes a local checkpoint (folder, .json or .safetensors), not a URL", path)
    return load_checkpoint(path)
