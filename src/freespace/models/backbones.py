"""Atrous image backbones for segmentation heads: MobileNetV2 (light), ResNet and Xception (heavy), in plain torch.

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
``fc``). Xception has no torchvision counterpart; its names are its own (``entry_flow.N``, ``middle_flow.N``,
``exit_flow.N``, see :class:`XceptionBackbone`). Every op is a standard ONNX op: no in-place activations or
additions.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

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
#: Most blocks in one stage of a config's backbone (ResNet-152 has 36, Xception-65's middle flow 16).
MAX_BLOCKS = 64
#: Largest width multiplier of a MobileNetV2 backbone (the paper's network is 1.0).
MAX_WIDTH = 8.0
#: Xception depth -> middle-flow blocks (DeepLab's xception_41 and xception_65; the entry and exit flows are shared).
XCEPTION_PRESETS: dict[int, int] = {41: 8, 65: 16}


def check_width(owner: str, value: object) -> float:
    """``owner``'s MobileNetV2 width multiplier as a float in (0, :data:`MAX_WIDTH`].

    Raises:
        FreespaceInputError: naming ``owner``: not a positive finite number, or above MAX_WIDTH.
    """
    from freespace.core import validate

    width = validate.finite(owner, "width", value, positive=True)
    if width > MAX_WIDTH:
        raise FreespaceInputError(f"{owner}.width must be at most {MAX_WIDTH} (MAX_WIDTH), got {width}")
    return width


def check_resnet(owner: str, depth: object, layers: object) -> tuple[int, ...]:
    """The blocks per stage of a config's ResNet: ``layers`` (4 integers >= 1), or ``depth``'s preset when None.

    Raises:
        FreespaceInputError: naming ``owner``: a depth not in :data:`RESNET_PRESETS`, or bad layers.
    """
    from freespace.core import validate

    if isinstance(depth, bool) or depth not in RESNET_PRESETS:
        raise FreespaceInputError(f"{owner}.resnet_depth must be one of {sorted(RESNET_PRESETS)}, got {depth!r}")
    layers = RESNET_PRESETS[depth][1] if layers is None else layers
    if not isinstance(layers, tuple | list) or len(layers) != 4:
        raise FreespaceInputError(f"{owner}.resnet_layers must be 4 integers >= 1 or None, got {validate.show(layers)}")
    return tuple(
        validate.integer(owner, f"resnet_layers[{i}]", n, 1, MAX_BLOCKS, limit="MAX_BLOCKS")
        for i, n in enumerate(layers)
    )


def low_and_high(
    layers: Iterable[nn.Module], x: torch.Tensor, low_level_index: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """(the output of layer ``low_level_index``: DeepLab's low-level features, the last layer's) of ``x`` run
    through ``layers`` in turn (``x`` itself as the low-level features when the index is below 0)."""
    low = x
    for i, layer in enumerate(layers):
        x = layer(x)
        if i == low_level_index:
            low = x
    return low, x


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
        return low_and_high(self.features, x, self.low_level_index)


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


# --------------------------------------------------------------------------------------------------- Xception


class SeparableConv(nn.Module):
    """Depthwise 3x3 (strided or dilated) + BN + ReLU, then pointwise 1x1 + BN: one Xception separable convolution.

    The BN and ReLU after the depthwise convolution are DeepLabV3+'s change to Xception (Chen et al. 2018, Sec. 3.2,
    "similar to MobileNet design"). ``pre_activation``: a ReLU before the depthwise convolution (Xception's order:
    each module's input, the sum of the previous residual, is activated here); otherwise a ReLU after the pointwise
    BN (the exit flow's last block).
    """

    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1, pre_activation: bool = True) -> None:
        super().__init__()
        self.pre_activation = pre_activation
        self.relu = nn.ReLU()
        self.depthwise = nn.Conv2d(cin, cin, 3, stride, padding=dilation, dilation=dilation, groups=cin, bias=False)
        self.bn_depth = nn.BatchNorm2d(cin)
        self.pointwise = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn_point = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.pre_activation:
            x = self.relu(x)
        x = self.relu(self.bn_depth(self.depthwise(x)))
        x = self.bn_point(self.pointwise(x))
        return x if self.pre_activation else self.relu(x)


class XceptionBlock(nn.Module):
    """Three separable convolutions (the last one strided) and a shortcut: 1x1 conv + BN ("conv"), the input
    itself ("sum") or none ("none"), as in DeepLab's ``xception_module``."""

    def __init__(
        self,
        cin: int,
        channels: tuple[int, int, int],
        stride: int,
        dilation: int,
        skip: str,
        pre_activation: bool = True,
    ) -> None:
        super().__init__()
        if skip not in ("conv", "sum", "none"):
            raise FreespaceInputError(f"XceptionBlock skip must be 'conv', 'sum' or 'none', got {skip!r}")
        if skip == "sum" and (stride != 1 or cin != channels[2]):
            raise FreespaceInputError("an XceptionBlock with a 'sum' shortcut keeps its resolution and channels")
        ins = (cin, channels[0], channels[1])
        self.convs = nn.ModuleList(
            SeparableConv(a, b, stride if i == 2 else 1, dilation, pre_activation)
            for i, (a, b) in enumerate(zip(ins, channels, strict=True))
        )
        self.skip = skip
        self.shortcut = (
            nn.Sequential(nn.Conv2d(cin, channels[2], 1, stride, bias=False), nn.BatchNorm2d(channels[2]))
            if skip == "conv"
            else None
        )

    def forward_mid(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(the block's output, the output of its second separable convolution, before the strided third)."""
        mid = self.convs[1](self.convs[0](x))
        out = self.convs[2](mid)
        if self.shortcut is not None:
            out = out + self.shortcut(x)
        elif self.skip == "sum":
            out = out + x
        return out, mid

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_mid(x)[0]


class XceptionBackbone(nn.Module):
    """Aligned Xception (DeepLab's ``xception_41`` / ``xception_65``, Chen et al. 2018), atrous at output stride 16
    or 8: the thesis's backbone.

    ::

        entry_flow.0   conv 3x3 32, stride 2, BN, ReLU                           (B, 32, H/2, W/2)
        entry_flow.1   conv 3x3 64, BN, ReLU
        entry_flow.2   block 128, 128, 128, stride 2, conv shortcut              (B, 128, H/4, W/4)
        entry_flow.3   block 256, 256, 256, stride 2, conv shortcut              low: its 2nd conv (B, 256, H/4, W/4)
        entry_flow.4   block 728 x 3, stride 2, conv shortcut                    (B, 728, H/16, W/16)
        middle_flow.N  N blocks 728 x 3, sum shortcut (16 for Xception-65, 8 for -41)
        exit_flow.0    block 728, 1024, 1024, stride 2, conv shortcut
        exit_flow.1    block 1536, 1536, 2048, no shortcut, ReLU after each      high (B, 2048, H/os, W/os)

    Every 3x3 of the blocks is a :class:`SeparableConv`. Past the output stride a block keeps stride 1 and the
    blocks after it dilate by the stride it skipped (TF-slim's rule, which DeepLab uses): at output stride 16 the
    exit flow's first block runs at rate 1 and its last at 2; at 8 the entry flow's last block is not strided, the
    middle flow and the exit flow's first block run at rate 2 and the last one at 4.

    Args:
        depth: 65 (the thesis's and DeepLabV3+'s) or 41; sets ``middle_blocks``.
        middle_blocks: middle-flow blocks, overriding the depth's (e.g. 1 for a tiny test network).
        output_stride: 16 or 8.

    Attributes:
        low_level_channels: 256 (the stride-4 map).
        out_channels: 2048.
    """

    def __init__(self, depth: int = 65, middle_blocks: int | None = None, output_stride: int = 16) -> None:
        super().__init__()
        if isinstance(depth, bool) or depth not in XCEPTION_PRESETS:
            raise FreespaceInputError(
                f"XceptionBackbone depth must be one of {sorted(XCEPTION_PRESETS)}, got {depth!r}"
            )
        middle_blocks = XCEPTION_PRESETS[depth] if middle_blocks is None else middle_blocks
        if isinstance(middle_blocks, bool) or not isinstance(middle_blocks, int) or middle_blocks < 1:
            raise FreespaceInputError(f"XceptionBackbone middle_blocks must be an integer >= 1, got {middle_blocks!r}")
        _check_output_stride("XceptionBackbone", output_stride)
        self._stride, self._dilation, self._output_stride = 2, 1, output_stride

        def block(cin: int, channels: tuple[int, int, int], stride: int, skip: str, **kw: bool) -> XceptionBlock:
            dilation = self._dilation
            if stride > 1 and self._stride >= output_stride:  # atrous: keep the resolution, dilate what follows
                self._dilation *= stride
                stride = 1
            else:
                self._stride *= stride
            return XceptionBlock(cin, channels, stride, dilation, skip, **kw)

        stem = [
            nn.Sequential(nn.Conv2d(3, 32, 3, 2, padding=1, bias=False), nn.BatchNorm2d(32), nn.ReLU()),
            nn.Sequential(nn.Conv2d(32, 64, 3, padding=1, bias=False), nn.BatchNorm2d(64), nn.ReLU()),
        ]
        self.entry_flow = nn.Sequential(
            *stem,
            block(64, (128, 128, 128), 2, "conv"),
            block(128, (256, 256, 256), 2, "conv"),
            block(256, (728, 728, 728), 2, "conv"),
        )
        self.middle_flow = nn.Sequential(*(block(728, (728, 728, 728), 1, "sum") for _ in range(middle_blocks)))
        exit_first = block(728, (728, 1024, 1024), 2, "conv")
        self.exit_flow = nn.Sequential(exit_first, block(1024, (1536, 1536, 2048), 1, "none", pre_activation=False))
        self.low_level_channels, self.out_channels = 256, 2048
        self.depth, self.middle_blocks, self.output_stride = depth, middle_blocks, output_stride
        init_weights(self)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(low (B, 256, H/4, W/4), high (B, 2048, H/os, W/os)) of a normalised image ``x`` (B, 3, H, W)."""
        for layer in self.entry_flow[:3]:
            x = layer(x)
        x, low = self.entry_flow[3].forward_mid(x)  # low: the 2nd block's stride-4 map, before its strided conv
        x = self.entry_flow[4](x)
        return low, self.exit_flow(self.middle_flow(x))


def mobilenet_or_resnet(config: Any) -> MobileNetV2Backbone | ResNetBackbone:
    """The backbone a model config names when its ``backbone`` is "mobilenetv2" (of ``width``) or "resnet" (of
    ``resnet_depth`` and ``resnet_layers``), at the config's ``output_stride``; DeepLabV3+ and DepthNet take it so.
    """
    if config.backbone == "mobilenetv2":
        return MobileNetV2Backbone(config.width, config.output_stride)
    return ResNetBackbone(config.resnet_depth, config.resnet_layers, config.output_stride)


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
