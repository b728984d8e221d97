"""The model registry and factory: ``@register_model`` on a model class, ``create_model(name, **overrides)``.

A registered class has a nested ``Config`` (a frozen dataclass) and is built as ``Model(config)``; its ``config``
attribute holds that object. The config's ``__init__`` must accept the JSON form of its own fields (lists for
tuples, dicts for nested dataclasses such as a GridSpec) and validate them in ``__post_init__``, raising
FreespaceInputError: that is how a checkpoint's JSON rebuilds the model.

The registry dict is filled only by the decorator, when a model module is imported (``freespace.models`` imports
them all), and is exposed read-only through ``MODELS`` (a MappingProxyType): nothing at run time edits it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, TypeVar

from torch import nn

from freespace.core.errors import FreespaceInputError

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
    except (TypeError, ValueError) as exc:
        raise FreespaceInputError(f"invalid config for model {name!r}: {exc}") from exc


def create_model(name: str, config: Any = None, **overrides: Any) -> nn.Module:
    """Build a registered model, in training mode with fresh (seeded by torch's global RNG) weights.

    Args:
        name: registry name (see ``list_models()``).
        config: a complete config object of that model; mutually exclusive with ``overrides``.
        **overrides: config fields to change from the defaults, e.g. ``create_model("cgmnet", dropout=0.0)``.

    Raises:
        FreespaceInputError: unknown name, unknown config field or invalid value (messages list the choices).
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
