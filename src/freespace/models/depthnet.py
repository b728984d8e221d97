"""DepthNet: a small U-Net-like encoder-decoder for metric monocular depth of road images.

For a 320 x 180 image, the MobileNetV2 encoder at width 0.5 and output stride 16 and the default decoder
channels (64, 32, 16) (the defaults)::

    image (B, 3, 180, 320)       RGB float in [0, 1]
    normalise                    (x - mean) / std per channel (buffers; ImageNet statistics by default)
    encoder (MobileNetV2)        skips: s2 (B, 8, 90, 160), s4 (B, 16, 45, 80), s8 (B, 16, 23, 40);
                                 deepest s16 (B, 160, 12, 20) (the last stage dilated, as in DeepLab)
    reduce                       1x1 conv on s16 -> (B, 64, 12, 20)
    up to s8                     bilinear to (23, 40), concat s8, two 3x3 convs -> (B, 64, 23, 40)
    up to s4                     bilinear to (45, 80), concat s4, two 3x3 convs -> (B, 32, 45, 80)
    up to s2                     bilinear to (90, 160), concat s2, two 3x3 convs -> (B, 16, 90, 160)
    [up to s1]                   only with a fourth decoder channel count: bilinear to (180, 320), two 3x3 convs
    head                         3x3 conv -> logits (B, 1, 90, 160), bilinear to the input: (B, 1, 180, 320)
    bounded activation           depth (B, 1, 180, 320) metres in [min_depth_m, max_depth_m]

Every convolution of the decoder is a plain 3x3 (or 1x1) + BatchNorm + ReLU; upsampling is bilinear with
``align_corners=False`` to the exact size of the skip it joins, so any H and W work (stride-2 layers round up).
The ResNet encoder gives its skips from the stem (s2, 64 channels), layer1 (s4), layer2 (s8) and layer3 / layer4
(s16). The encoder is the segmentation network's module (``backbone``, same parameter names), so a DeepLabV3+
checkpoint's backbone can start a DepthNet (``freespace.train.depth``) and ImageNet weights load the same way.

**Output parametrisation** (``output``), x the head's logit and s = sigmoid(x):

* ``"disparity"`` (the default, monodepth2's ``disp_to_depth``): inverse depth is linear in s,
  ``1 / depth = 1 / max + (1 / min - 1 / max) * s``. Inverse depth is what the image measures (disparity, the
  ground plane's row offset below the horizon, an object's size all scale as 1 / depth), so a logit step moves
  near pixels by centimetres and far ones by metres, as their errors do;
* ``"log"``: ``ln depth = ln min + (ln max - ln min) * s``: equal relative resolution over the whole range,
  the natural match of a log-depth loss;
* ``"linear"``: ``depth = min + (max - min) * s``: even metric resolution (coarse near the car: at the default
  range a logit step of 0.01 near s = 0 is 0.2 m).

All three are bounded: the depth never leaves [min_depth_m, max_depth_m] and is never 0 or infinite, so
``log(depth)`` in the loss is always finite. The head's bias starts at the logit of the range's geometric mean
(sqrt(0.5 * 80) = 6.3 m by default) and its weights near zero, so training starts from a flat, mid-range guess
whatever the parametrisation, where the log loss is symmetric.

**Ground prior** (``ground_prior = True``; off by default): a calibrated road camera knows the depth of the flat
road at every pixel, ``1 / z = max(0, -d_Z) / h`` (:func:`freespace.geometry.ground_inverse_depth`, affine in the
pixel coordinates, 0 at and above the horizon). Such a DepthNet takes that map as a second input ``ground``
(B, 1, H, W), 1 / metres, and uses it twice, after GEDepth (Yang et al., "Gated Ground Embedding", ICCV 2023):

* as a feature: ``q = clamp(min_depth_m * ground, 0, 1)`` (1 at the range's near end, 0 at the horizon),
  resized to and concatenated with the input of ``reduce``, of every decoder stage and of the head; an object's
  depth is the road's depth where it stands, so the decoder can read it off the row of its base;
* as an answer: the head gives two maps, the free depth logit ``x`` and a gate logit ``g``, and
  ``ln depth = sigmoid(g) ln d_ground + (1 - sigmoid(g)) ln depth_from_logits(x)``, with
  ``d_ground = clamp(1 / ground, min_depth_m, max_depth_m)`` (max where there is no ground). Road pixels can
  copy the geometry exactly (gate near 1); anything else, or a road that is not the calibrated plane (a hill, a
  pitch error the training taught), takes the free branch. Still bounded: both terms lie in the range.

The prior comes from the calibration (camera height, pitch, roll, intrinsics): this model needs one for every
image at training and inference (``freespace depth train`` reads ``calib/<split>/<name>.json``; ``predict`` and
``drive measure`` take ``--calib``). Its depth is then no independent check of the flat-ground geometry where
the calibration is wrong, unless trained with calibration noise (``prior_pitch_jitter_deg`` in
:mod:`freespace.train.depth`).

BatchNorm and batch size 1: as in DeepLabV3+, every BN sees at least ceil(H / 16) * ceil(W / 16) values per image;
``forward`` refuses to train on one image whose deepest map is 1 x 1.

ONNX: only standard ops (convolutions, BN, ReLU, ReLU6, bilinear resize, concat, sigmoid, reciprocal, exp).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.models import backbones
from freespace.models._checks import ConfiguredModel, check_batchnorm_batch, check_rgb_batch
from freespace.models.backbones import (
    OUTPUT_STRIDES,
    MobileNetV2Backbone,
    ResNetBackbone,
    check_resnet,
    check_width,
    mobilenet_or_resnet,
)
from freespace.models.registry import register_model

BackboneName = Literal["mobilenetv2", "resnet"]
OutputName = Literal["disparity", "log", "linear"]
BACKBONES: tuple[str, ...] = ("mobilenetv2", "resnet")
OUTPUTS: tuple[str, ...] = ("disparity", "log", "linear")
IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)
#: Strides of the skips the decoder joins, from the deepest up (the encoder's map is at the output stride).
SKIP_STRIDES: tuple[int, ...] = (8, 4, 2)


@dataclass(frozen=True)
class DepthNetConfig:
    """What a DepthNet is and what it expects to be fed.

    Attributes:
        backbone: "mobilenetv2" (light, the default) or "resnet" (heavy).
        width: MobileNetV2 width multiplier (0.5 the default; 1.0 the paper's network).
        resnet_depth: 18 or 34 (basic blocks), 50 or 101 (bottlenecks).
        resnet_layers: ResNet blocks per stage; None resolves to the depth's.
        output_stride: 16 or 8: the encoder's deepest map (the stages past it are dilated, as in DeepLab).
        decoder_channels: output channels of the decoder stages at strides 8, 4, 2 (three numbers), and
            optionally a fourth stage at full resolution (four numbers; about doubles the decoder's cost).
        min_depth_m, max_depth_m: the range of the bounded output, metres (0 < min < max).
        output: the output parametrisation, "disparity" (default), "log" or "linear" (module docstring).
        mean, std: per-RGB-channel normalisation of input in [0, 1], applied in ``forward`` (ImageNet's).
        ground_prior: take the flat-ground inverse depth of a calibrated camera as a second input, as a feature
            and as a gated answer (module docstring, "Ground prior").
    """

    backbone: BackboneName = "mobilenetv2"
    width: float = 0.5
    resnet_depth: int = 18
    resnet_layers: tuple[int, int, int, int] | None = None
    output_stride: int = 16
    decoder_channels: tuple[int, ...] = (64, 32, 16)
    min_depth_m: float = 0.5
    max_depth_m: float = 80.0
    output: OutputName = "disparity"
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    ground_prior: bool = False

    def __post_init__(self) -> None:
        owner = "DepthNetConfig"
        validate.boolean(owner, "ground_prior", self.ground_prior)
        if self.backbone not in BACKBONES:
            raise FreespaceInputError(f"{owner}.backbone must be one of {BACKBONES}, got {self.backbone!r}")
        object.__setattr__(self, "width", check_width(owner, self.width))
        object.__setattr__(self, "resnet_layers", check_resnet(owner, self.resnet_depth, self.resnet_layers))
        if isinstance(self.output_stride, bool) or self.output_stride not in OUTPUT_STRIDES:
            raise FreespaceInputError(
                f"{owner}.output_stride must be one of {OUTPUT_STRIDES}, got {self.output_stride!r}"
            )
        ch = self.decoder_channels
        if not isinstance(ch, tuple | list) or len(ch) not in (3, 4):
            raise FreespaceInputError(
                f"{owner}.decoder_channels must be 3 integers (strides 8, 4, 2) or 4 (and full resolution), got {ch!r}"
            )
        object.__setattr__(
            self,
            "decoder_channels",
            tuple(
                validate.integer(owner, f"decoder_channels[{i}]", c, 1, validate.MAX_CHANNELS, limit="MAX_CHANNELS")
                for i, c in enumerate(ch)
            ),
        )
        lo = validate.finite(owner, "min_depth_m", self.min_depth_m, positive=True)
        hi = validate.finite(owner, "max_depth_m", self.max_depth_m, positive=True)
        if not lo < hi:
            raise FreespaceInputError(f"{owner} needs min_depth_m < max_depth_m, got {lo} and {hi}")
        object.__setattr__(self, "min_depth_m", lo)
        object.__setattr__(self, "max_depth_m", hi)
        if self.output not in OUTPUTS:
            raise FreespaceInputError(f"{owner}.output must be one of {OUTPUTS}, got {self.output!r}")
        object.__setattr__(self, "mean", validate.numbers(owner, "mean", self.mean, 3))
        object.__setattr__(self, "std", validate.numbers(owner, "std", self.std, 3, positive=True))


# --------------------------------------------------------------------------------------------------- activation


def depth_from_logits(x: torch.Tensor, min_depth: float, max_depth: float, output: str = "disparity") -> torch.Tensor:
    """Bounded metric depth of logits: metres in [min_depth, max_depth] (module docstring, "parametrisation").

    Args:
        x: logits, any shape.
        min_depth, max_depth: the range, metres (0 < min < max).
        output: "disparity", "log" or "linear".

    Returns:
        Depth in metres, ``x``'s shape and dtype.
    """
    s = torch.sigmoid(x)
    if output == "disparity":
        lo, hi = 1.0 / max_depth, 1.0 / min_depth
        return 1.0 / (lo + (hi - lo) * s)  # monodepth2's disp_to_depth
    if output == "log":
        return torch.exp(math.log(min_depth) + (math.log(max_depth) - math.log(min_depth)) * s)
    if output == "linear":
        return min_depth + (max_depth - min_depth) * s
    raise FreespaceInputError(f"output must be one of {OUTPUTS}, got {output!r}")


def road_depth(ground: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """Depth of the flat road (metres, clipped to [min_depth, max_depth]) of its inverse depth ``ground``
    (1 / metres, any shape); ``max_depth`` where there is no ground (``ground <= 0``)."""
    road = torch.where(ground > 0, 1.0 / torch.clamp(ground, min=1e-12), torch.full_like(ground, max_depth))
    return torch.clamp(road, min_depth, max_depth)


def logit_of_depth(depth: float, min_depth: float, max_depth: float, output: str = "disparity") -> float:
    """The logit whose :func:`depth_from_logits` is ``depth`` (metres, strictly inside the range)."""
    if not min_depth < depth < max_depth:
        raise FreespaceInputError(f"depth {depth} m is not inside ({min_depth}, {max_depth}) m")
    if output == "disparity":
        s = (1.0 / depth - 1.0 / max_depth) / (1.0 / min_depth - 1.0 / max_depth)
    elif output == "log":
        s = (math.log(depth) - math.log(min_depth)) / (math.log(max_depth) - math.log(min_depth))
    elif output == "linear":
        s = (depth - min_depth) / (max_depth - min_depth)
    else:
        raise FreespaceInputError(f"output must be one of {OUTPUTS}, got {output!r}")
    return math.log(s / (1.0 - s))


# --------------------------------------------------------------------------------------------------- blocks


def _conv_bn_relu(cin: int, cout: int, kernel_size: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel_size, padding=kernel_size // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU()
    )


def _resize(x: torch.Tensor, size: torch.Size | tuple[int, int]) -> torch.Tensor:
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def _conv_stride(module: nn.Module) -> int:
    """The product of the strides of ``module``'s convolutions (a MobileNetV2 layer's total down-sampling)."""
    s = 1
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            s *= m.stride[0]
    return s


class Encoder(nn.Module):
    """The backbone with its skips: (s2, s4, s8, deepest at the output stride) feature maps of a normalised image.

    ``backbone`` is a :class:`MobileNetV2Backbone` or :class:`ResNetBackbone`, run layer by layer to take the skips.

    Attributes:
        channels: channels of (s2, s4, s8, deepest).
    """

    def __init__(self, backbone: MobileNetV2Backbone | ResNetBackbone) -> None:
        super().__init__()
        self.backbone = backbone
        if isinstance(backbone, MobileNetV2Backbone):
            # The last layer at each stride gives that stride's skip; stride 8 is the deepest one at output stride 8.
            stride, last, chans = 1, {}, {}
            for i, layer in enumerate(backbone.features):
                stride *= _conv_stride(layer)
                last[stride] = i
                chans[stride] = _out_channels(layer)
            self._taps = (last[2], last[4], last[8])
            self.channels = (chans[2], chans[4], chans[8], backbone.out_channels)
        else:
            self._taps = ()
            expansion = backbone.layer2[-1].expansion
            self.channels = (64, backbone.low_level_channels, 128 * expansion, backbone.out_channels)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(s2 (B, C2, H/2, W/2), s4 (B, C4, H/4, W/4), s8 (B, C8, H/8, W/8), deep (B, C, H/os, W/os))."""
        b = self.backbone
        if isinstance(b, MobileNetV2Backbone):
            skips = []
            for i, layer in enumerate(b.features):
                x = layer(x)
                if i in self._taps:
                    skips.append(x)
            return skips[0], skips[1], skips[2], x
        s2 = b.relu(b.bn1(b.conv1(x)))  # (B, 64, H/2, W/2)
        s4 = b.layer1(b.maxpool(s2))
        s8 = b.layer2(s4)
        return s2, s4, s8, b.layer4(b.layer3(s8))


def _out_channels(layer: nn.Module) -> int:
    convs = [m for m in layer.modules() if isinstance(m, nn.Conv2d)]
    return convs[-1].out_channels


class UpStage(nn.Module):
    """One decoder stage: bilinear up to the skip's size, concat the skip (if any), two 3x3 conv + BN + ReLU."""

    def __init__(self, cin: int, skip: int, cout: int) -> None:
        super().__init__()
        self.fuse = nn.Sequential(_conv_bn_relu(cin + skip, cout), _conv_bn_relu(cout, cout))

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None, size: torch.Size | tuple[int, int]) -> torch.Tensor:
        """x (B, cin, h, w), skip (B, skip, *size) or None -> (B, cout, *size)."""
        x = _resize(x, size)
        return self.fuse(x if skip is None else torch.cat([x, skip], dim=1))


@register_model("depthnet", task="depth")
class DepthNet(ConfiguredModel):
    """DepthNet: a MobileNetV2 / ResNet encoder and a U-Net decoder (skips at strides 8, 4, 2); metric depth.

    Args:
        config: the architecture, the depth range and the input contract; ``DepthNetConfig()`` is MobileNetV2 0.5
            at output stride 16 with a (64, 32, 16) decoder, disparity output over 0.5..80 m.

    Buffers ``mean`` and ``std`` (1, 3, 1, 1) hold the normalisation (in the state dict, checked against the config
    on load, as in DeepLabV3+).
    """

    Config = DepthNetConfig

    def __init__(self, config: DepthNetConfig = DepthNetConfig()) -> None:
        super().__init__(config, normalisation=(1, 3, 1, 1))
        c = self.config
        self.encoder = Encoder(mobilenet_or_resnet(c))
        c2, c4, c8, deep = self.encoder.channels
        ch = c.decoder_channels
        e = 1 if c.ground_prior else 0  # the prior feature joins every stage
        self.reduce = _conv_bn_relu(deep + e, ch[0], kernel_size=1)
        self.up8 = UpStage(ch[0], c8 + e, ch[0])
        self.up4 = UpStage(ch[0], c4 + e, ch[1])
        self.up2 = UpStage(ch[1], c2 + e, ch[2])
        self.up1 = UpStage(ch[2], e, ch[3]) if len(ch) == 4 else None
        self.head = nn.Conv2d(ch[-1] + e, 1 + e, 3, padding=1)  # (free depth logit[, gate logit])
        for m in (self.reduce, self.up8, self.up4, self.up2, self.up1):
            if m is not None:
                backbones.init_weights(m)
        nn.init.normal_(self.head.weight, std=1e-3)  # a flat start at the geometric middle of the range
        nn.init.constant_(
            self.head.bias[:1], logit_of_depth(self.initial_depth_m, c.min_depth_m, c.max_depth_m, c.output)
        )
        if e:
            nn.init.constant_(self.head.bias[1:], 0.0)  # the gate starts half open

    @property
    def backbone(self) -> MobileNetV2Backbone | ResNetBackbone:
        """The encoder's backbone (the module DeepLabV3+ calls ``backbone``; here under ``encoder.backbone``)."""
        return self.encoder.backbone

    @property
    def initial_depth_m(self) -> float:
        """Depth of a zero head input: the geometric mean of the range, metres."""
        return math.sqrt(self.config.min_depth_m * self.config.max_depth_m)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """(x - mean) / std per RGB channel of ``x`` (B, 3, H, W) in [0, 1], cast to the model's float dtype."""
        return (x.to(self.mean.dtype) - self.mean) / self.std

    def logits(self, x: torch.Tensor, ground: torch.Tensor | None = None) -> torch.Tensor:
        """Pre-activation output of RGB images ``x`` (B, 3, H, W), float in [0, 1]: (B, 1, H, W) free depth
        logits, or with the ground prior ``ground`` (B, 1, H, W) 1 / metres, (B, 2, H, W): free depth and gate."""
        check_rgb_batch("DepthNet", x)
        q = self._prior_feature(x, ground)
        check_batchnorm_batch("DepthNet", self, x, self.config.output_stride, "deepest features")
        size = x.shape[-2:]
        # channels-last, as in DeepLabV3+ (same backbone; measured there: a third off a CPU training step)
        s2, s4, s8, deep = self.encoder(self.normalize(x).contiguous(memory_format=torch.channels_last))

        def join(t: torch.Tensor | None, at: torch.Size | tuple[int, int]) -> torch.Tensor | None:
            if q is None:
                return t
            qa = q if q.shape[-2:] == at else _resize(q, at)  # affine in (u, v): resizing keeps it exact
            return qa if t is None else torch.cat([t, qa], dim=1)

        y = self.reduce(join(deep, deep.shape[-2:]))  # (B, ch0, H/os, W/os)
        y = self.up8(y, join(s8, s8.shape[-2:]), s8.shape[-2:])  # (B, ch0, H/8, W/8)
        y = self.up4(y, join(s4, s4.shape[-2:]), s4.shape[-2:])  # (B, ch1, H/4, W/4)
        y = self.up2(y, join(s2, s2.shape[-2:]), s2.shape[-2:])  # (B, ch2, H/2, W/2)
        if self.up1 is not None:
            y = self.up1(y, join(None, size), size)  # (B, ch3, H, W)
        y = join(y, y.shape[-2:])
        return _resize(self.head(y), size)  # (B, 1 or 2, H, W)

    def _prior_feature(self, x: torch.Tensor, ground: torch.Tensor | None) -> torch.Tensor | None:
        """The prior feature q (B, 1, H, W) in [0, 1] (module docstring), or None for a model without a prior."""
        c = self.config
        if not c.ground_prior:
            if ground is not None:
                raise FreespaceInputError(
                    "this DepthNet has no ground prior (ground_prior = false); pass no ground map"
                )
            return None
        b, _, h, w = x.shape
        if (
            not isinstance(ground, torch.Tensor)
            or ground.ndim != 4
            or tuple(ground.shape) != (b, 1, h, w)
            or not ground.is_floating_point()
        ):
            got = f"{tuple(ground.shape)} {ground.dtype}" if isinstance(ground, torch.Tensor) else type(ground).__name__
            raise FreespaceInputError(
                f"this DepthNet takes a ground prior: a float (B, 1, H, W) = {(b, 1, h, w)} map of the flat road's "
                f"inverse depth, 1 / metres (freespace.geometry.ground_inverse_depth of the camera), got {got}"
            )
        return torch.clamp(ground.to(self.mean.dtype) * c.min_depth_m, 0.0, 1.0)

    def forward(self, x: torch.Tensor, ground: torch.Tensor | None = None) -> torch.Tensor:
        """Depth (B, 1, H, W), metres in [min_depth_m, max_depth_m], of RGB images ``x`` (B, 3, H, W) in [0, 1].

        ``ground`` (B, 1, H, W), 1 / metres: the flat road's inverse depth, required by a ``ground_prior`` model
        and refused by any other."""
        return self.decode(self.logits(x, ground), ground)

    def decode(self, out: torch.Tensor, ground: torch.Tensor | None = None) -> torch.Tensor:
        """Depth (B, 1, H, W) metres of the head's output ``out`` (:meth:`logits`: (B, 1, H, W), or (B, 2, H, W)
        with the ground prior ``ground`` (B, 1, H, W) 1 / metres): the activation of ``forward``, apart so that
        training can also read the gate logit ``out[:, 1]`` without a second pass."""
        c = self.config
        free = depth_from_logits(out[:, :1], c.min_depth_m, c.max_depth_m, c.output)
        if not c.ground_prior:
            return free
        if ground is None:
            raise FreespaceInputError("decoding a ground-prior DepthNet's output needs its ground map")
        road = road_depth(ground.to(free.dtype), c.min_depth_m, c.max_depth_m)  # (B, 1, H, W) metres
        gate = torch.sigmoid(out[:, 1:2])
        return torch.exp(gate * torch.log(road) + (1.0 - gate) * torch.log(free))

    @property
    def needs_ground_prior(self) -> bool:
        """Whether ``forward`` takes the flat-ground inverse depth of a calibrated camera (``ground``)."""
        return self.config.ground_prior

    def load_backbone_weights(self, path: str | os.PathLike[str], *, strict: bool = True) -> list[str]:
        """Fill the encoder from a local ``.safetensors`` file (ImageNet or a DeepLabV3+ model's ``backbone.*``);
        see ``freespace.models.backbones.load_backbone_weights``. Returns the names it skipped."""
        return backbones.load_backbone_weights(self.backbone, path, strict=strict)


__all__ = [
    "OUTPUTS",
    "DepthNet",
    "DepthNetConfig",
    "depth_from_logits",
    "logit_of_depth",
    "road_depth",
]
