"""Named model variants: an architecture with its settings, the training recipe it is meant with, shipped weights.

A variant's name reads as timm's do, architecture first and then what sets it apart
(``deeplabv3plus_light``, ``deeplabv3plus_efficientnet_lite0_road``); ``<variant>.<tag>`` names a set of shipped
weights of it (the checkpoint folders inside the installed package, ``freespace/pretrained/<folder>``, so a
``pip install`` carries them; in the source tree ``weights/<name>`` links to the same folder; nothing is
downloaded). Each has a model card in ``docs/models/`` (index: ``weights/README.md``).

    config = variant_config("deeplabv3plus_light")            # a DeepLabV3PlusConfig
    path = pretrained_path("drive/default")                   # the shipped real-road segmenter's folder
    recipe = get_variant("cgmnet").recipe                      # collision train's defaults for CGMNet

The registry of architectures (``@register_model``) is :mod:`freespace.models.registry`; this module names
configurations of them and is read-only (MappingProxyType).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from freespace.core.errors import FreespaceInputError

_ROOT = Path(__file__).resolve().parents[1] / "pretrained"


@dataclass(frozen=True)
class Variant:
    """One named configuration of a registered architecture.

    Attributes:
        name: the variant's name.
        architecture: the registry name it builds (``freespace.models.registry``).
        config: its config fields that differ from the architecture's defaults (JSON forms).
        recipe: the training settings it is meant with (what a training command uses where none is given).
        pretrained: tag -> folder under ``freespace/pretrained`` of shipped weights.
        summary: one line on what it is for.
    """

    name: str
    architecture: str
    config: Mapping[str, Any] = field(default_factory=dict)
    recipe: Mapping[str, Any] = field(default_factory=dict)
    pretrained: Mapping[str, str] = field(default_factory=dict)
    summary: str = ""


def _frozen(v: Variant) -> Variant:
    return Variant(
        v.name,
        v.architecture,
        MappingProxyType(dict(v.config)),
        MappingProxyType(dict(v.recipe)),
        MappingProxyType(dict(v.pretrained)),
        v.summary,
    )


_LIGHT = {
    "backbone": "mobilenetv2",
    "width": 0.5,
    "output_stride": 16,
    "aspp_rates": (6, 12, 18),
    "aspp_channels": 128,
    "low_level_channels": 48,
    "decoder_channels": 128,
    "separable": True,
    "dropout": 0.1,
}

#: name -> variant.
#:
#: ``deeplabv3plus_light`` is picked for real time (10 frames/s) on a 2-core CPU. ``benchmarks/bench_drive.py``
#: (batch-1 eval forward, torch 2.13 eager, channels_last, untrained weights, 2 threads, 2 cores of an Intel Xeon
#: whose speed wandered by up to 2x between runs): 52 to 67 ms in five runs, 14.9 to 19.3 frames/s (1 thread: 73 to
#: 96 ms). In the same runs width 0.75 with the same head (2.18 G) ran at 9.2 to 16.9 frames/s, and 10.3 to 14.2 with
#: a 96-channel head; width 1.0 with the paper's 256-channel head (4.91 G) at 6.5 to 8.9; width 0.5 with it (3.23 G)
#: at 10.8 to 13.5. The 128-channel head is the cheap lever: the decoder's 256-channel convolutions at stride 4 are
#: two thirds of the width-0.5 network's multiply-accumulates. Deployment gains on top (one run): BatchNorm folded
#: into the convolutions 19.7 frames/s (1.3x), onnxruntime 43.5 frames/s (2.9x). ``deeplabv3plus_heavy`` runs 1.1 to
#: 1.2 s a frame on the same CPU (output stride 16: 33.6 G, 0.44 s); ``configs/drive/resnet101_os8.toml`` goes one
#: The scene-family recipe of the small collision models (``cgmnet_small``; ``cgmnet_pool`` for 48 epochs).
_FAMILIES_RECIPE: Mapping[str, Any] = MappingProxyType(
    {
        "epochs": 24,
        "weight_decay": 1e-4,
        "depth_reference": "fence_plane",
        "train_plane_candidates": 2,
        "data": "barn generate --families fence=post_and_rail,neck_rail,headlock,diagonal,cable "
        "camera=low,mid,high clutter=none,trough,post,legs,gripper feed=none,heaps,windrow,spread "
        "sensor=standard,noisy,holes,speckle,flying --through 0.10 0.45 --hard-through 0.10 0.14 "
        "--slight -0.05 0 --inside -0.40 -0.05 --setback 0.02 0.08, and the classic scenes",
    }
)

#: step further (ResNet-101, full-resolution crops).
VARIANTS: Mapping[str, Variant] = MappingProxyType(
    {
        v.name: _frozen(v)
        for v in (
            Variant(
                "deeplabv3plus_light",
                "deeplabv3plus",
                _LIGHT,
                summary="MobileNetV2 x0.5 at output stride 16 under a 128-channel ASPP and decoder, separable "
                "3x3s (0.72 M parameters, 1.38 G multiply-accumulates per 640 x 360 frame): real time on 2 CPU "
                "cores; the training default",
            ),
            Variant(
                "deeplabv3plus_heavy",
                "deeplabv3plus",
                {
                    **_LIGHT,
                    "backbone": "resnet",
                    "resnet_depth": 50,
                    "output_stride": 8,
                    "aspp_channels": 256,
                    "decoder_channels": 256,
                },
                summary="ResNet-50 at output stride 8 under the paper's 256-channel head (26.7 M parameters, "
                "98.9 G multiply-accumulates per 640 x 360 frame): for a GPU",
            ),
            Variant(
                "deeplabv3plus_efficientnet_lite0_road",
                "deeplabv3plus",
                {
                    **_LIGHT,
                    "backbone": "efficientnet_lite",
                    "efficientnet_variant": "lite0",
                    "width": 1.0,
                    "mean": (0.498, 0.498, 0.498),
                    "std": (0.502, 0.502, 0.502),
                    "road_head": True,
                    "road_factored": True,
                },
                recipe={
                    "backbone_weights": "imagenet",
                    "stages": (
                        "configs/drive/real_roads.toml",
                        "configs/drive/real_roads_finetune.toml",
                        "configs/drive/real_roads_dashboard.toml",
                        "configs/drive/real_roads_twosims.toml",
                        "configs/drive/real_roads_stretch.toml",
                        "configs/drive/real_roads_sixth.toml",
                    ),
                },
                pretrained={"real_roads": "drive_default"},
                summary="EfficientNet-Lite0 (ImageNet weights) under a 128-channel head whose classes are factored "
                "through a road-surface head: the real-road segmenter",
            ),
            Variant(
                "cgmnet",
                "cgmnet",
                recipe={"epochs": 16, "weight_decay": 1e-4, "depth_reference": "fence_plane"},
                summary="the paper's CGM classifier, depth channel from each map's fitted fence plane",
            ),
            Variant(
                "cgmnet_small",
                "cgmnet",
                config={"hidden": 32, "count_transform": "occupancy", "plane_candidates": 8},
                recipe=_FAMILIES_RECIPE,
                summary="CGMNet with a 32-unit fully connected layer (4 MB instead of 135 MB) reading channel 0 as "
                "occupancy, its fence plane chosen among 8 candidates (trained on references of 2), trained on the "
                "scene families",
            ),
            Variant(
                "cgmnet_pool",
                "cgmnet",
                config={"hidden": 32, "head": "pool", "count_transform": "occupancy", "plane_candidates": 8},
                recipe=MappingProxyType({**_FAMILIES_RECIPE, "epochs": 48}),  # still fitting the set at 24
                pretrained={"barn_families": "collision_default"},
                summary="CGMNet whose head pools over the map (three more convolutions, each channel's max and mean "
                "into a 32-unit layer: 0.11 M parameters, no weight per cell) instead of a fully connected layer "
                "over it, the small model's input and recipe otherwise: the shipped collision model",
            ),
            Variant("voxnet", "voxnet", recipe={"epochs": 12, "weight_decay": 5e-4}, summary="the VoxNet baseline"),
        )
    }
)
#: Short names of shipped weights -> ``<variant>.<tag>``.
ALIASES: Mapping[str, str] = MappingProxyType(
    {
        "drive/default": "deeplabv3plus_efficientnet_lite0_road.real_roads",
        "collision/default": "cgmnet_pool.barn_families",
    }
)
#: The segmenter ``drive segment``, ``drive measure``, ``bench segment`` and the demo use without ``--checkpoint``.
DEFAULT_SEGMENTER = "drive/default"
#: The collision model ``collision predict`` and ``collision eval`` use without ``--checkpoint``.
DEFAULT_COLLISION_MODEL = "collision/default"


def get_variant(name: str) -> Variant:
    """The variant called ``name``; FreespaceInputError listing the choices when there is none."""
    if not isinstance(name, str) or name not in VARIANTS:
        raise FreespaceInputError(f"unknown model variant {name!r}; variants: {sorted(VARIANTS)}")
    return VARIANTS[name]


def list_variants(architecture: str | None = None) -> list[str]:
    """Sorted variant names, optionally only those of one ``architecture``."""
    return sorted(n for n, v in VARIANTS.items() if architecture is None or v.architecture == architecture)


def variant_config(name: str, **overrides: Any) -> Any:
    """The config object of variant ``name``, with ``overrides`` applied (JSON forms accepted).

    Raises:
        FreespaceInputError: an unknown variant, or an unknown or invalid field.
    """
    from freespace.models.registry import build_config

    v = get_variant(name)
    return build_config(v.architecture, **{**v.config, **overrides})


def pretrained_weights() -> dict[str, str]:
    """Every shipped set of weights: ``<variant>.<tag>`` (and each alias) -> the variant's summary."""
    out = {f"{v.name}.{tag}": v.summary for v in VARIANTS.values() for tag in v.pretrained}
    out.update({alias: out[target] for alias, target in ALIASES.items()})
    return dict(sorted(out.items()))


def pretrained_path(name: str = DEFAULT_SEGMENTER) -> Path:
    """The checkpoint folder of shipped weights ``name`` (``<variant>.<tag>`` or an alias such as
    ``drive/default``).

    Raises:
        FreespaceInputError: an unknown name (the message lists the shipped ones), or a package installed
            without its weights.
    """
    full = ALIASES.get(name, name) if isinstance(name, str) else ""
    variant, _, tag = full.partition(".")
    folder = VARIANTS[variant].pretrained.get(tag) if variant in VARIANTS else None
    if folder is None:
        raise FreespaceInputError(f"no shipped model {name!r}; shipped: {', '.join(pretrained_weights())}")
    path = _ROOT / folder
    if not (path / "model.json").is_file() or not (path / "model.safetensors").is_file():
        raise FreespaceInputError(f"the shipped model {name!r} is missing from this installation", path)
    return path


__all__ = [
    "ALIASES",
    "DEFAULT_COLLISION_MODEL",
    "DEFAULT_SEGMENTER",
    "VARIANTS",
    "Variant",
    "get_variant",
    "list_variants",
    "pretrained_path",
    "pretrained_weights",
    "variant_config",
]
