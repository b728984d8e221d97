"""The model registry and factory: ``@register_model`` on a model class, ``create_model(name, **overrides)``.

A registered class has a nested ``Config`` (a frozen dataclass) and is built as ``Model(config)``; its ``config``
attribute holds that object. The config's ``__init__`` must accept the JSON form of its own fields (lists for
tuples, dicts for nested dataclasses such as a GridSpec) and validate them in ``__post_init__``, raising
FreespaceInputError: that is how a checkpoint's JSON rebuilds the model.

The registry dict is filled only by the decorator, when a model module is imported (``freespace.models`` imports
them all), and is exposed read-only through ``MODELS`` (a MappingProxyType): nothing at run time edits it.

Before a model is built for real it is built on torch's meta device (shapes, no memory: :func:`state_shapes`), so
that a config asking for more than :data:`~freespace.models._checks.MAX_PARAMETERS` is refused before anything is
allocated, and a checkpoint's weights can be compared with the config's shapes before either is believed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, TypeVar

import torch
from torch import nn
from torch.overrides import TorchFunctionMode

from freespace.core.errors import FreespaceInputError
from freespace.models._checks import check_model_size

#: Tasks a registered model may declare; the checkpoint records it, so a loader can tell what the outputs mean.
TASKS: tuple[str, ...] = ("collision", "segmentation", "depth")


@dataclass(frozen=True)
class ModelEntry:
    """One registered architecture.

    Attributes:
        name: the registry name (``create_model(name)``, the checkpoint's "architecture").
        model_cls: the ``nn.Module`` subclass.
        config_cls: its frozen config dataclass (``model_cls.Config``).
        task: what it predicts, one of ``TASKS``.
        summary: first line of the class docstring.
    """

    name: str
    model_cls: type[nn.Module]
    config_cls: type
    task: str
    summary: str


_REGISTRY: dict[str, ModelEntry] = {}
#: Read-only view of the registry: name -> ModelEntry.
MODELS: Mapping[str, ModelEntry] = MappingProxyType(_REGISTRY)

M = TypeVar("M", bound=type[nn.Module])


def register_model(name: str, *, task: str = "collision") -> Callable[[M], M]:
    """Class decorator: register a model under ``name``.

    Args:
        name: registry name, lower case (e.g. "cgmnet").
        task: what the model predicts, one of ``TASKS`` ("collision": per-frame class logits).

    Raises:
        TypeError: the class is not an nn.Module with a frozen dataclass ``Config``.
        ValueError: ``name`` is taken by another class, or ``task`` is unknown (both are programming errors).
    """
    if not isinstance(name, str) or not name or name != name.lower():
        raise ValueError(f"model names are non-empty lower-case strings, got {name!r}")
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")

    def decorate(cls: M) -> M:
        if not (isinstance(cls, type) and issubclass(cls, nn.Module)):
            raise TypeError(f"@register_model({name!r}) needs an nn.Module subclass, got {cls!r}")
        config_cls = getattr(cls, "Config", None)
        if not (dataclasses.is_dataclass(config_cls) and config_cls.__dataclass_params__.frozen):
            raise TypeError(f"{cls.__qualname__} must have a frozen dataclass attribute Config")
        old = _REGISTRY.get(name)
        # Same module and qualified name: the module was reloaded (importlib.reload); anything else is a clash.
        if old is not None and (old.model_cls.__module__, old.model_cls.__qualname__) != (
            cls.__module__,
            cls.__qualname__,
        ):
            raise ValueError(f"model name {name!r} is already registered by {old.model_cls.__qualname__}")
        summary = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        _REGISTRY[name] = ModelEntry(name=name, model_cls=cls, config_cls=config_cls, task=task, summary=summary)
        return cls

    return decorate


def list_models(task: str | None = None) -> list[str]:
    """Sorted registry names, optionally only those of one ``task``."""
    return sorted(n for n, e in _REGISTRY.items() if task is None or e.task == task)


def get_entry(name: str) -> ModelEntry:
    """The entry of ``name``; FreespaceInputError listing the choices when there is none."""
    entry = _REGISTRY.get(name) if isinstance(name, str) else None
    if entry is None:
        raise FreespaceInputError(f"unknown model {name!r}; choices: {list_models()}")
    return entry


def entry_of(model: nn.Module) -> ModelEntry:
    """The entry whose class is exactly ``type(model)``; FreespaceInputError for an unregistered model."""
    for entry in _REGISTRY.values():
        if type(model) is entry.model_cls:
            return entry
    raise FreespaceInputError(
        f"{type(model).__qualname__} is not a registered freespace model; registered: {list_models()}"
    )


def build_config(name: str, **overrides: Any) -> Any:
    """The config of model ``name``: its defaults with ``overrides`` applied (JSON forms accepted).

    Raises:
        FreespaceInputError: unknown model, unknown field (the message lists the fields) or invalid value.
    """
    entry = get_entry(name)
    known = [f.name for f in dataclasses.fields(entry.config_cls) if f.init]
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise FreespaceInputError(f"unknown config field(s) {unknown} for model {name!r}; fields: {known}")
    try:
        return entry.config_cls(**overrides)
    except FreespaceInputError:
        raise
    except (TypeError, ValueError, OverflowError, RecursionError) as exc:
        raise FreespaceInputError(f"invalid config for model {name!r}: {str(exc)[:200]}") from None


class _ShapesOnly(TorchFunctionMode):
    """Inside ``torch.device("meta")``: in-place operations on meta tensors (the weight initialisers' ``normal_``,
    ``uniform_``, ``zero_``...) return their tensor untouched. Only the shapes are wanted, and ``normal_`` has no
    meta kernel: torch would run a Python decomposition that first imports its compiler (seconds)."""

    def __torch_function__(self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        kwargs = kwargs or {}
        name = getattr(func, "__name__", "")
        if name.endswith("_") and not name.startswith("__"):
            target = args[0] if args else kwargs.get("tensor")
            if isinstance(target, torch.Tensor) and target.is_meta:
                return target
        return func(*args, **kwargs)


def state_shapes(name: str, config: Any) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
    """Shape and dtype of every tensor in the state dict of model ``name`` built with ``config`` (a config object),
    from a build on the meta device: nothing is allocated.

    Raises:
        FreespaceInputError: the model would hold more than MAX_PARAMETERS parameters and buffers, or its
            constructor refuses the config.
    """
    entry = get_entry(name)
    try:
        with torch.device("meta"), _ShapesOnly():
            model = entry.model_cls(config)
    except FreespaceInputError:
        raise
    except (RuntimeError, TypeError, ValueError, OverflowError, IndexError, MemoryError) as exc:
        first = (str(exc).splitlines() or [""])[0][:200]
        raise FreespaceInputError(
            f"model {name!r} cannot be built with this config ({type(exc).__name__}: {first})"
        ) from None
    shapes = {key: (tuple(t.shape), t.dtype) for key, t in model.state_dict().items()}
    check_model_size(entry.config_cls.__qualname__, sum(t.numel() for t in model.state_dict().values()))
    return shapes


def create_model(name: str, config: Any = None, **overrides: Any) -> nn.Module:
    """Build a registered model, in training mode with fresh (seeded by torch's global RNG) weights.

    Args:
        name: registry name (see ``list_models()``).
        config: a complete config object of that model; mutually exclusive with ``overrides``.
        **overrides: config fields to change from the defaults, e.g. ``create_model("cgmnet", dropout=0.0)``.

    Raises:
        FreespaceInputError: unknown name, unknown config field or invalid value (messages list the choices), or a
            model larger than MAX_PARAMETERS (checked on the meta device before anything is allocated).
    """
    entry = get_entry(name)
    if config is not None:
        if overrides:
            raise FreespaceInputError("pass either a config object or field overrides to create_model, not both")
        if type(config) is not entry.config_cls:
            raise FreespaceInputError(
                f"model {name!r} needs a {entry.config_cls.__qualname__}, got {type(config).__qualname__}"
            )
    else:
        config = build_config(name, **overrides)
    state_shapes(name, config)
    return entry.model_cls(config)


def config_to_dict(config: Any) -> dict[str, Any]:
    """A config as a JSON-ready dict (nested dataclasses become dicts, a GridSpec by its own ``to_dict``, tuples
    stay sequences)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise FreespaceInputError(f"a model config is a dataclass instance, got {type(config).__qualname__}")
    from freespace.grid.spec import GridSpec

    out = dataclasses.asdict(config)
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, GridSpec):
            out[f.name] = value.to_dict()
    return out
