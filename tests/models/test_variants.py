"""Named model variants: each builds its architecture, recipes feed the training defaults, shipped weights match."""

import json

import pytest

from freespace.core.errors import FreespaceInputError
from freespace.models.registry import config_to_dict, create_model
from freespace.models.variants import VARIANTS, get_variant, list_variants, pretrained_path, variant_config
from freespace.train.collision import RECIPES
from freespace.train.segmentation import SegTrainConfig


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_every_variant_builds_its_architecture(name):
    v = get_variant(name)
    config = variant_config(name)
    for key, value in v.config.items():
        got = getattr(config, key)
        assert (list(got) if isinstance(got, tuple) else got) == (list(value) if isinstance(value, tuple) else value)
    if v.architecture != "deeplabv3plus" or config.backbone != "resnet":  # ResNet-50 at OS 8 is slow to build
        assert type(create_model(v.architecture, config)).__name__.lower() == v.architecture


def test_the_training_defaults_come_from_the_variants():
    assert SegTrainConfig().model == variant_config("deeplabv3plus_light")
    assert RECIPES["cgmnet"] == dict(get_variant("cgmnet").recipe) and RECIPES["voxnet"]["epochs"] == 12
    assert list_variants("cgmnet") == ["cgmnet", "cgmnet_pool", "cgmnet_small"]


def test_the_shipped_collision_model_is_its_variants_config():
    info = json.loads((pretrained_path("collision/default") / "model.json").read_text())
    assert info["architecture"] == "cgmnet" and info["config"]["hidden"] == variant_config("cgmnet_pool").hidden == 32
    shipped = variant_config("cgmnet_pool")
    assert info["config"]["count_transform"] == shipped.count_transform == "occupancy"
    assert info["config"]["head"] == shipped.head == "pool"
    from freespace.cli import demo  # the demo's reduced run trains the same recipe

    assert (demo.SHIPPED_HIDDEN, demo.SHIPPED_COUNT_TRANSFORM) == (shipped.hidden, shipped.count_transform)
    assert demo.SHIPPED_HEAD == shipped.head
    assert info["config"]["plane_candidates"] == shipped.plane_candidates == demo.SHIPPED_PLANE_CANDIDATES == 8
    recipe = get_variant("cgmnet_pool").recipe
    assert info["metadata"]["train_plane_candidates"] == recipe["train_plane_candidates"] == 2
    assert demo.SHIPPED_TRAIN_PLANE_CANDIDATES == 2


def test_the_shipped_weights_are_their_variants_config():
    info = json.loads((pretrained_path("drive/default") / "model.json").read_text())
    config = json.loads(json.dumps(config_to_dict(variant_config("deeplabv3plus_efficientnet_lite0_road"))))
    keep = set(config) - {"classes", "num_classes"}
    assert {k: info["config"][k] for k in keep} == {k: config[k] for k in keep}


def test_unknown_names_list_the_choices():
    with pytest.raises(FreespaceInputError, match="deeplabv3plus_light"):
        get_variant("deeplab_tiny")
    with pytest.raises(FreespaceInputError, match="drive/default"):
        pretrained_path("deeplabv3plus_light.real_roads")
    with pytest.raises(FreespaceInputError, match="unknown config field"):
        variant_config("deeplabv3plus_light", widht=0.5)


def test_the_real_road_recipes_stages_are_shipped_configs():
    from pathlib import Path

    from freespace.cli.drive import load_train_config

    root = Path(__file__).resolve().parents[2]
    stages = get_variant("deeplabv3plus_efficientnet_lite0_road").recipe["stages"]
    for stage in stages:
        config = load_train_config(root / stage)
        assert config.model == variant_config("deeplabv3plus_efficientnet_lite0_road", classes=config.model.classes)
