"""Every config shipped in configs/ loads: training configs name a model that can be built (without training it),
simulator configs are valid RoadConfigs."""

from __future__ import annotations

from pathlib import Path

import pytest

from freespace.cli import depth as depth_cli
from freespace.cli import drive as drive_cli
from freespace.models.deeplabv3plus import DeepLabV3PlusConfig
from freespace.models.depthnet import DepthNetConfig

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.parametrize("path", sorted((CONFIGS / "drive").glob("*.toml")), ids=lambda p: p.name)
def test_drive_configs_load(path):
    config = drive_cli.load_train_config(path)
    assert isinstance(config.model, DeepLabV3PlusConfig)
    assert config.iterations is None or config.iterations >= 1


@pytest.mark.parametrize("path", sorted((CONFIGS / "depth").glob("*.toml")), ids=lambda p: p.name)
def test_depth_configs_load(path):
    config = depth_cli.load_train_config(path)
    assert isinstance(config.model, DepthNetConfig) and config.iterations >= 1


@pytest.mark.parametrize("path", sorted((CONFIGS / "road").glob("*.toml")), ids=lambda p: p.name)
def test_simulator_configs_load(path):
    from freespace.synth.road_scene import RoadConfig

    assert isinstance(drive_cli.load_road_config(path), RoadConfig)


def test_the_thesis_backbone_config():
    config = drive_cli.load_train_config(CONFIGS / "drive" / "xception65_os16.toml")
    m = config.model
    assert (m.backbone, m.xception_depth, m.xception_middle_blocks, m.output_stride) == ("xception", 65, 16, 16)
    assert m.atrous_rates == (6, 12, 18) and m.aspp_channels == 256 and m.decoder_channels == 256
    assert config.weight_decay == pytest.approx(4e-5)
