from dataclasses import dataclass

import pytest
import torch
from torch import nn

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec
from freespace.models import MODELS, CGMNet, CGMNetConfig, VoxNet, create_model, list_models, register_model, registry
from freespace.models.registry import config_to_dict, entry_of, get_entry


@pytest.fixture
def scratch_registry():
    """Let a test register throw-away models; the registry is restored afterwards."""
    saved = dict(registry._REGISTRY)
    yield
    registry._REGISTRY.clear()
    registry._REGISTRY.update(saved)


def test_builtin_models_are_registered():
    assert {"cgmnet", "voxnet"} <= set(list_models())
    assert list_models() == sorted(list_models())
    assert MODELS["cgmnet"].model_cls is CGMNet and MODELS["voxnet"].model_cls is VoxNet
    assert MODELS["cgmnet"].config_cls is CGMNetConfig
    assert MODELS["cgmnet"].task == "collision"
    assert set(list_models(task="collision")) >= {"cgmnet", "voxnet"}
    assert list_models(task="depth") == [name for name in list_models() if MODELS[name].task == "depth"]
    assert MODELS["cgmnet"].summary.startswith("CGMNet")


def test_registry_view_is_read_only():
    with pytest.raises(TypeError):
        MODELS["mine"] = MODELS["cgmnet"]  # type: ignore[index]
    with pytest.raises(TypeError):
        del MODELS["cgmnet"]  # type: ignore[attr-defined]


def test_create_model_builds_the_config():
    model = create_model("cgmnet", grid=GridSpec(x_max=0.25), dropout=0.0)
    assert isinstance(model, CGMNet)
    assert model.config == CGMNetConfig(grid=GridSpec(x_max=0.25), dropout=0.0)
    assert model.training
    config = CGMNetConfig(hidden=8)
    assert create_model("cgmnet", config).config is config


def test_json_forms_are_accepted():
    spec = GridSpec(x_max=0.25)
    model = create_model("cgmnet", grid=spec.to_dict(), mean=[1, 2], std=[3, 4], hidden=8)
    assert model.config.grid == spec
    assert model.config.mean == (1.0, 2.0) and model.config.std == (3.0, 4.0)
    assert create_model("cgmnet", **config_to_dict(model.config)).config == model.config


def test_unknown_model_lists_choices():
    with pytest.raises(FreespaceInputError, match=r"unknown model 'resnet'.*cgmnet.*voxnet"):
        create_model("resnet")
    with pytest.raises(FreespaceInputError, match="unknown model"):
        get_entry(3)  # type: ignore[arg-type]


def test_unknown_field_lists_fields():
    with pytest.raises(FreespaceInputError, match=r"unknown config field\(s\) \['filters'\].*'hidden'"):
        create_model("cgmnet", filters=3)


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("cgmnet", {"hidden": 0}),
        ("cgmnet", {"hidden": 2.5}),
        ("cgmnet", {"dropout": 1.0}),
        ("cgmnet", {"grid": "paper"}),
        ("cgmnet", {"grid": {"x_max": 5, "colour": 1}}),
        ("voxnet", {"grid_size": 8}),
        ("voxnet", {"dropout": 0.2}),
    ],
)
def test_invalid_value(name, overrides):
    with pytest.raises(FreespaceInputError):
        create_model(name, **overrides)


def test_config_object_errors():
    with pytest.raises(FreespaceInputError, match="not both"):
        create_model("cgmnet", CGMNetConfig(), hidden=3)
    with pytest.raises(FreespaceInputError, match="needs a CGMNetConfig"):
        create_model("cgmnet", VoxNet.Config())


def test_entry_of():
    assert entry_of(create_model("voxnet", grid_size=12)).name == "voxnet"
    with pytest.raises(FreespaceInputError, match="not a registered"):
        entry_of(nn.Linear(2, 2))


def test_register_and_create_a_new_model(scratch_registry):
    @dataclass(frozen=True)
    class TinyConfig:
        width: int = 3

    @register_model("tiny", task="depth")
    class Tiny(nn.Module):
        """Tiny: a linear layer."""

        Config = TinyConfig

        def __init__(self, config: TinyConfig = TinyConfig()) -> None:
            super().__init__()
            self.config = config
            self.fc = nn.Linear(config.width, 1)

    assert "tiny" in list_models() and MODELS["tiny"].task == "depth"
    assert "tiny" in list_models(task="depth") and "cgmnet" not in list_models(task="depth")
    model = create_model("tiny", width=5)
    assert isinstance(model, Tiny) and model.fc.in_features == 5
    with pytest.raises(ValueError, match="already registered"):
        register_model("tiny")(CGMNet)


def test_register_model_refuses_bad_classes(scratch_registry):
    class NoConfig(nn.Module):
        pass

    @dataclass
    class Mutable:
        a: int = 1

    class MutableConfig(nn.Module):
        Config = Mutable

    with pytest.raises(TypeError, match="frozen dataclass"):
        register_model("noconfig")(NoConfig)
    with pytest.raises(TypeError, match="frozen dataclass"):
        register_model("mutable")(MutableConfig)
    with pytest.raises(TypeError, match=r"nn\.Module"):
        register_model("func")(torch.relu)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="task"):
        register_model("x", task="dance")
    with pytest.raises(ValueError, match="lower-case"):
        register_model("CGM")
    assert "noconfig" not in MODELS
