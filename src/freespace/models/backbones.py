"""Atrous image backbones for segmentation heads: MobileNetV2 (light) and ResNet (heavy), in plain torch.

Each backbone maps a normalised image (B, 3, H, W) to two feature maps::

    low  (B, low_level_channels, ceil(H / 4), ceil(W / 4))                       edges and thin structures
    high (B, out_channels, ceil(H / output_stride), ceil(W / output_stride))     semantics

``output_stride`` is 16 or 8: the stage(s) that would go past it keep stride 1 and dilate their 3x3 convolutions
instead (DeepLab's atrous convolution), so the receptive field grows as in the classification network while the
map stays 16 (or 8) times smaller than the input. As in DeepLab (and torchvision), the first block of such a stage
keeps the previous dilation and the following blocks use the multiplied one.

Module and parameter names follow torchvision's ``mobilenet_v2`` (``features.N...``) and ``resnet`` (``conv1``,
``layer1``...), so ImageNet weights converted to safetensors load with ``load_backbone_weights(..., strict=False)``
(``strict=False`` skips the classifier head they carry: MobileNetV2's last 1x1 conv and ``classifier``, ResNet's
``fc``). Every op is a standard ONNX op: no in-place activations or additions.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import nn

from freespace.core.errors import FreespaceInputError

#: ResNet depth -> (block kind, blocks per stage), as in He et al. 2016, Table 1.
RESNET_PRESETS: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    18: ("basic", (2, 2, 2, 2)),
    34: ("basic", (3, 4, 6, 3)),
    50: ("bottleneck", (3, 4, 6, 3)),
    101: ("bottleneck", (3, 4, 23, 3)),
}
OUTPUT_STRIDES: tuple[int, ...] = (8, 16)

#: MobileNetV2's inverted-residual stages (Sandler et al. 2018, Table 2): expansion t, channels c, blocks n, stride s.
MOBILENETV2_STAGES: tuple[tuple[int, int, int, int], ...] = (
    (1, 16, 1, 1),
    (6, 24, 2, 2),  # its output, at stride 4, is the low-level feature map
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
)


def _check_output_stride(owner: str, output_stride: object) -> int:
    if isinstance(output_stride, bool) or output_stride not in OUTPUT_STRIDES:
        raise FreespaceInputError(f"{owner} output_stride must be one of {OUTPUT_STRIDES}, got {output_stride!r}")
    return output_stride  # type: ignore[return-value]


def init_weights(module: nn.Module) -> None:
    """He initialisation of convolutions (fan-out, ReLU gain), BatchNorm as the identity."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


# --------------------------------------------------------------------------------------------------- MobileNetV2


def make_divisible(value: float, divisor: int = 8) -> int:
    """``value`` rounded to the nearest multiple of ``divisor`` (at least ``divisor``), never 10 % below it.

    MobileNetV2's rule for scaling channel counts by the width multiplier (8 keeps vector units busy).
    """
    rounded = max(divisor, int(value + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * value else rounded


def _conv_bn_relu6(cin: int, cout: int, kernel_size: int = 3, stride: int = 1, dilation: int = 1, groups: int = 1):
    padding = dilation * (kernel_size - 1) // 2
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel_size, stride, padding, dilation=dilation, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU6(),
    )


class InvertedResidual(nn.Module):
    """MobileNetV2 block: 1x1 expansion (ReLU6), 3x3 depthwise (ReLU6, strided or dilated), linear 1x1 projection.

    The input is added back when the block keeps both the resolution and the channel count.
    """

    def __init__(self, cin: int, cout: int, stride: int, expand_ratio: int, dilation: int = 1) -> None:
        super().__init__()
        hidden = round(cin * expand_ratio)
        self.use_residual = stride == 1 and cin == cout
        layers: list[nn.Module] = []
        if expand_ratio != 1:
            layers.append(_conv_bn_relu6(cin, hidden, kernel_size=1))
        layers += [
            _conv_bn_relu6(hidden, hidden, stride=stride, dilation=dilation, groups=hidden),
            nn.Conv2d(hidden, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
        ]
        self.conv = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv(x) if self.use_residual else self.conv(x)


class MobileNetV2Backbone(nn.Module):
    """MobileNetV2 feature extractor (no final 1x1 conv, no classifier), atrous at output stride 16 or 8.

    Args:
        width: width multiplier of every layer's channels (1.0 is the paper's network; 0.5, 0.75 lighter).
        output_stride: 16 or 8, the stride of the high-level map.

    Attributes:
        low_level_channels: channels of the stride-4 map (24 at width 1.0).
        out_channels: channels of the high-level map (320 at width 1.0).
    """

    def __init__(self, width: float = 1.0, output_stride: int = 16) -> None:
        super().__init__()
        if isinstance(width, bool) or not isinstance(width, int | float) or not (math.isfinite(width) and width > 0):
            raise FreespaceInputError(f"MobileNetV2Backbone width must be a positive number, got {width!r}")
        _check_output_stride("MobileNetV2Backbone", output_stride)
        cin = make_divisible(32 * width)
        layers: list[nn.Module] = [_conv_bn_relu6(3, cin, stride=2)]
        stride, dilation = 2, 1
        self.low_level_index = -1
        for t, c, n, s in MOBILENETV2_STAGES:
            cout = make_divisible(c * width)
            if s > 1 and stride >= output_stride:  # atrous: keep the resolution, widen the 3x3 instead
                first_stride, next_dilation = 1, dilation * s
            else:
                first_stride, next_dilation = s, dilation
                stride *= s
            for i in range(n):
                layers.append(InvertedResidual(cin, cout, first_stride if i == 0 else 1, t, dilation))
                dilation = next_dilation
                cin = cout
            if stride == 4:
                self.low_level_index, self.low_level_channels = len(layers) - 1, cout
        self.features = nn.Sequential(*layers)
        self.out_channels = cin
        self.width, self.output_stride = float(width), output_stride
        init_weights(self)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(low (B, C_low, H/4, W/4), high (B, C_out, H/os, W/os)) of a normalised image ``x`` (B, 3, H, W)."""
        low = x
        for i, layer in enumerate(self.features):
            x = layer(x)
            if i == self.low_level_index:
                low = x
        return low, x


# --------------------------------------------------------------------------------------------------- ResNet


class BasicBlock(nn.Module):
    """ResNet-18/34 block: two 3x3 convolutions (the first strided, both dilated), identity or 1x1 shortcut."""

    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1, dilation: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 3, stride, padding=dilation, dilation=dilation, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU()
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """ResNet-50/101 block: 1x1 reduce, 3x3 (strided or dilated, as in torchvision's v1.5), 1x1 expand x4."""

    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1, dilation: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU()
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class ResNetBackbone(nn.Module):
    """ResNet feature extractor (stem, four stages, no pooling head), atrous at output stride 16 or 8.

    Args:
        depth: 18 or 34 (basic blocks), 50 or 101 (bottlenecks); sets the block kind and default stage sizes.
        layers: blocks per stage, overriding the depth's (e.g. (1, 1, 1, 1) for a tiny test network).
        output_stride: 16 (stage 4 dilated by 2) or 8 (stage 3 by 2, stage 4 by 4).

    Attributes:
        low_level_channels: channels of stage 1's stride-4 map (64 basic, 256 bottleneck).
        out_channels: channels of stage 4's map (512 basic, 2048 bottleneck).
    """

    def __init__(self, depth: int = 50, layers: tuple[int, ...] | None = None, output_stride: int = 16) -> None:
        super().__init__()
        if isinstance(depth, bool) or depth not in RESNET_PRESETS:
            raise FreespaceInputError(f"ResNetBackbone depth must be one of {sorted(RESNET_PRESETS)}, got {depth!r}")
        kind, preset = RESNET_PRESETS[depth]
        layers = preset if layers is None else layers
        ok = isinstance(layers, tuple | list) and len(layers) == 4
        if not ok or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in layers):
            raise FreespaceInputError(f"ResNetBackbone layers must be 4 integers >= 1, got {layers!r}")
        _check_output_stride("ResNetBackbone", output_stride)
        block = BasicBlock if kind == "basic" else Bottleneck
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU()
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self._cin, self._dilation = 64, 1
        # Stage strides 1, 2, 2, 2 bring the map from stride 4 to 32; stages past output_stride dilate instead.
        self.layer1 = self._make_stage(block, 64, layers[0], 1, dilate=False)
        self.layer2 = self._make_stage(block, 128, layers[1], 2, dilate=False)
        self.layer3 = self._make_stage(block, 256, layers[2], 2, dilate=output_stride == 8)
        self.layer4 = self._make_stage(block, 512, layers[3], 2, dilate=True)
        self.low_level_channels = 64 * block.expansion
        self.out_channels = 512 * block.expansion
        self.depth, self.layers, self.output_stride = depth, tuple(layers), output_stride
        init_weights(self)

    def _make_stage(self, block: type[nn.Module], planes: int, blocks: int, stride: int, dilate: bool):
        first_dilation = self._dilation
        if dilate:
            self._dilation *= stride
            stride = 1
        downsample = None
        if stride != 1 or self._cin != planes * block.expansion:
            downsample = nn.Sequential(
                nn.Conv2d(self._cin, planes * block.expansion, 1, stride=stride, bias=False),
                nn.BatchNorm2d(planes * block.expansion),
            )
        stage = [block(self._cin, planes, stride, first_dilation, downsample)]
        self._cin = planes * block.expansion
        stage += [block(self._cin, planes, 1, self._dilation) for _ in range(1, blocks)]
        return nn.Sequential(*stage)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(low (B, C_low, H/4, W/4), high (B, C_out, H/os, W/os)) of a normalised image ``x`` (B, 3, H, W)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))  # (B, 64, H/4, W/4)
        low = self.layer1(x)
        return low, self.layer4(self.layer3(self.layer2(low)))


# --------------------------------------------------------------------------------------------------- weights


def load_backbone_weights(
    backbone: nn.Module, path: str | os.PathLike[str], *, strict: bool = True, prefix: str = "backbone."
) -> list[str]:
    """Load a backbone's parameters and BatchNorm statistics from a LOCAL ``.safetensors`` file (never a pickle).

    Names are the backbone's own (``features.0.0.weight``, ``layer1.0.conv1.weight``...); names starting with
    ``prefix`` have it removed first, so a whole segmentation model's state dict gives its backbone part. Tensors
    are cast to the backbone's dtype. BatchNorm ``num_batches_tracked`` counters may be absent (they are left as
    they are); every other backbone tensor must be in the file.

    Args:
        backbone: the module to fill (e.g. ``DeepLabV3Plus.backbone``).
        path: the local safetensors file.
        strict: refuse names the backbone does not have; with False they are skipped (e.g. an ImageNet
            classifier's ``fc.weight``) and returned.

    Returns:
        The file's names (after prefix removal) that were not used; empty when ``strict``.

    Raises:
        FreespaceInputError, naming the file: missing or unreadable file, missing tensors, unexpected tensors
        (``strict``), wrong shapes, integer tensors where floats belong, NaN or infinity. The backbone is left
        unchanged when it is raised.
    """
    p = Path(path)
    if p.suffix != ".safetensors":
        raise FreespaceInputError(f"backbone weights are read from a .safetensors file only, got {p.name!r}", p)
    if not p.is_file():
        raise FreespaceInputError("backbone weights file not found", p)
    try:
        raw = load_file(str(p))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise FreespaceInputError(f"not a readable safetensors file: {exc}", p) from exc
    tensors = {k.removeprefix(prefix) if prefix else k: v for k, v in raw.items()}
    expected = backbone.state_dict()
    optional = {k for k in expected if k.endswith("num_batches_tracked")}
    missing = sorted(set(expected) - set(tensors) - optional)
    unexpected = sorted(set(tensors) - set(expected))
    what = type(backbone).__name__
    if missing:
        raise FreespaceInputError(
            f"{len(missing)} of {what}'s tensors are missing from the file, e.g. {missing[:5]} (the file has "
            f"{sorted(tensors)[:5]}...): it was saved from another backbone, width or depth",
            p,
        )
    if unexpected and strict:
        raise FreespaceInputError(
            f"{len(unexpected)} tensors in the file are not part of {what}, e.g. {unexpected[:5]}; pass "
            "strict=False to skip them (e.g. a classifier head)",
            p,
        )
    state = {}
    for key, want in expected.items():
        if key not in tensors:
            continue
        got = tensors[key]
        if got.shape != want.shape:
            raise FreespaceInputError(
                f"{key!r} has shape {tuple(got.shape)}, {what} needs {tuple(want.shape)} (another width or depth?)", p
            )
        if want.is_floating_point() and not got.is_floating_point():
            raise FreespaceInputError(f"{key!r} is {got.dtype}, {what} needs floating point ({want.dtype})", p)
        if got.is_floating_point() and not bool(torch.isfinite(got).all()):
            raise FreespaceInputError(f"{key!r} holds NaN or infinity", p)
        state[key] = got
    backbone.load_state_dict(state, strict=False)  # completeness was checked above; copy_ casts the dtype
    return unexpected
