import dataclasses
import json
import math

import pytest
import torch
from safetensors.torch import save_file

from freespace.core.errors import FreespaceInputError
from freespace.models import (
    MODELS,
    DeepLabV3Plus,
    DeepLabV3PlusConfig,
    create_model,
    list_models,
    load_checkpoint,
    save_checkpoint,
)
from freespace.models.backbones import MobileNetV2Backbone, ResNetBackbone, XceptionBackbone, make_divisible

#: Tiny networks: MobileNetV2 0.5, a one-block-per-stage ResNet-18 and an Xception with one middle-flow block, with
#: 32-channel heads.
TINY = {
    "mobilenetv2": {"backbone": "mobilenetv2", "width": 0.5},
    "resnet": {"backbone": "resnet", "resnet_depth": 18, "resnet_layers": (1, 1, 1, 1)},
    "xception": {"backbone": "xception", "xception_middle_blocks": 1},
    "efficientnet_lite": {"backbone": "efficientnet_lite"},
}
BACKBONE_NAMES = list(TINY)
HEAD = {"aspp_channels": 32, "decoder_channels": 32, "low_level_channels": 16}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(backbone: str, seed: int = 0, **overrides) -> DeepLabV3Plus:
    torch.manual_seed(seed)
    return create_model("deeplabv3plus", **{**TINY[backbone], **HEAD, **overrides})


def images(b: int, h: int = 64, w: int = 96, seed: int = 0) -> torch.Tensor:
    """(b, 3, h, w) float32 RGB in [0, 1]."""
    return torch.rand(b, 3, h, w, generator=torch.Generator().manual_seed(seed))


def test_defaults():
    c = DeepLabV3PlusConfig()
    assert c.backbone == "mobilenetv2" and c.width == 1.0 and c.output_stride == 16
    assert c.classes == ("background", "ego_lane", "other_lanes", "obstacle") and c.num_classes == 4
    assert c.resnet_layers == (3, 4, 6, 3)  # resolved from resnet_depth 50
    assert c.atrous_rates == (6, 12, 18)
    assert c.mean == (0.485, 0.456, 0.406) and c.std == (0.229, 0.224, 0.225)
    net = DeepLabV3Plus(c)
    assert net.backbone.low_level_channels == 24 and net.backbone.out_channels == 320
    assert net.decoder.project_low[0].out_channels == 48
    assert net.aspp.project[0].in_channels == 5 * 256 and net.aspp.project[0].out_channels == 256
    assert net.decoder.fuse[0][0].in_channels == 256 + 48
    assert net.decoder.classifier.in_channels == 256 and net.decoder.classifier.out_channels == 4
    assert 2.6e6 < sum(p.numel() for p in net.parameters()) < 2.8e6


@pytest.mark.parametrize("backbone", BACKBONE_NAMES)
@pytest.mark.parametrize("output_stride", [16, 8])
@pytest.mark.parametrize(("h", "w"), [(64, 96), (65, 97)])
def test_output_shape(backbone, output_stride, h, w):
    net = tiny(backbone, output_stride=output_stride).eval()
    x = images(2, h, w)
    with torch.no_grad():
        low, high = net.backbone(net.normalize(x))
        out = net(x)
    assert low.shape[-2:] == (math.ceil(h / 4), math.ceil(w / 4))
    assert high.shape[-2:] == (math.ceil(h / output_stride), math.ceil(w / output_stride))
    assert high.shape[1] == net.backbone.out_channels
    assert out.shape == (2, 4, h, w) and out.dtype == torch.float32
    assert bool(torch.isfinite(out).all())


def test_default_model_forward_and_proba():
    torch.manual_seed(0)
    net = create_model("deeplabv3plus").eval()
    with torch.no_grad():
        p = net.predict_proba(images(1, 33, 50))
    assert p.shape == (1, 4, 33, 50)
    assert torch.allclose(p.sum(1), torch.ones(1, 33, 50))


def _dilations(module: torch.nn.Module) -> list[int]:
    return [m.dilation[0] for m in module.modules() if isinstance(m, torch.nn.Conv2d) and m.kernel_size == (3, 3)]


@pytest.mark.parametrize("separable", [True, False])
def test_aspp_rates_double_at_output_stride_8(separable):
    for output_stride, rates in ((16, [6, 12, 18]), (8, [12, 24, 36])):
        net = tiny("mobilenetv2", output_stride=output_stride, separable=separable)
        assert net.config.atrous_rates == tuple(rates)
        assert [_dilations(b) for b in net.aspp.branches] == [[], *([r] for r in rates)]
        first = net.aspp.branches[1][0]
        assert first.groups == (first.in_channels if separable else 1)
    assert tiny("mobilenetv2", output_stride=8, aspp_rates=[3, 5]).config.atrous_rates == (6, 10)


def test_backbones_trade_stride_for_dilation():
    mb16, mb8 = MobileNetV2Backbone(0.5, 16), MobileNetV2Backbone(0.5, 8)
    # Depthwise dilations block by block: the first block of a de-strided stage keeps the previous rate.
    assert _dilations(mb16.features) == [1] * 14 + [1, 2, 2, 2]
    assert _dilations(mb8.features) == [1] * 7 + [1, 2, 2, 2, 2, 2, 2, 2, 4, 4, 4]
    assert [_dilations(m.features).count(1) for m in (mb16, mb8)] == [15, 8]
    r16 = ResNetBackbone(18, (2, 2, 2, 2), 16)
    r8 = ResNetBackbone(18, (2, 2, 2, 2), 8)
    assert _dilations(r16.layer3) == [1] * 4 and _dilations(r16.layer4) == [1, 1, 2, 2]
    assert _dilations(r8.layer3) == [1, 1, 2, 2] and _dilations(r8.layer4) == [2, 2, 4, 4]
    assert r8.layer4[0].conv1.stride == (1, 1) and r16.layer3[0].conv1.stride == (2, 2)
    r50 = ResNetBackbone(50, (1, 1, 1, 1), 16)
    assert (r50.low_level_channels, r50.out_channels) == (256, 2048)
    assert [make_divisible(c * 0.75) for c in (32, 24, 320)] == [24, 24, 240]


def test_xception65_is_the_papers_network():
    """Xception-65 as DeepLabV3+ uses it: 16 middle-flow blocks, 65 weight layers counted as the name does (the
    stem's 2 convolutions, 3 separable convolutions in each of the 3 + 16 + 2 blocks; 2 + 63 = 65), 256-channel
    stride-4 low-level features, 2048 channels at the output stride, and the published size of about 41 M
    parameters for the whole DeepLabV3+ (37.9 M of them in the backbone)."""
    c = DeepLabV3PlusConfig(backbone="xception")
    assert (c.xception_depth, c.xception_middle_blocks) == (65, 16)
    assert DeepLabV3PlusConfig(backbone="xception", xception_depth=41).xception_middle_blocks == 8
    b = XceptionBackbone(65, output_stride=16)
    depthwise = [m for m in b.modules() if isinstance(m, torch.nn.Conv2d) and m.groups > 1]
    assert len(b.middle_flow) == 16 and len(depthwise) == 3 * (3 + 16 + 2)
    assert 2 + len(depthwise) == 65
    assert (b.low_level_channels, b.out_channels) == (256, 2048)
    assert 37.8e6 < sum(p.numel() for p in b.parameters()) < 37.95e6
    net = DeepLabV3Plus(c)
    assert 40.9e6 < sum(p.numel() for p in net.parameters()) < 41.2e6
    x = torch.zeros(1, 3, 64, 96)
    with torch.no_grad():
        low, high = b.eval()(x)
    assert low.shape == (1, 256, 16, 24) and high.shape == (1, 2048, 4, 6)


def test_xception_trades_stride_for_dilation():
    # Depthwise dilations and strides of the entry, middle and exit flows' separable convolutions.
    def plan(b: XceptionBackbone) -> tuple[list[int], list[int]]:
        convs = [m for m in b.modules() if isinstance(m, torch.nn.Conv2d) and m.groups > 1]
        return [m.dilation[0] for m in convs], [m.stride[0] for m in convs]

    d16, s16 = plan(XceptionBackbone(65, 2, 16))
    d8, s8 = plan(XceptionBackbone(65, 2, 8))
    # entry (3 blocks), middle (2), exit (2): 21 separable convolutions
    assert d16 == [1] * 9 + [1] * 6 + [1, 1, 1] + [2, 2, 2]
    assert s16 == [1, 1, 2, 1, 1, 2, 1, 1, 2] + [1] * 12
    assert d8 == [1] * 9 + [2] * 6 + [2, 2, 2] + [4, 4, 4]
    assert s8 == [1, 1, 2, 1, 1, 2] + [1] * 15
    # the strided blocks' 1x1 shortcuts stride with them
    b8 = XceptionBackbone(65, 2, 8)
    assert [blk.shortcut[0].stride[0] for blk in b8.entry_flow[2:]] == [2, 2, 1]
    assert b8.exit_flow[0].shortcut[0].stride[0] == 1 and b8.exit_flow[1].shortcut is None
    with pytest.raises(FreespaceInputError, match="depth must be one of"):
        XceptionBackbone(71)
    with pytest.raises(FreespaceInputError, match="middle_blocks"):
        XceptionBackbone(65, 0)


@pytest.mark.parametrize("backbone", BACKBONE_NAMES)
def test_gradient_reaches_every_parameter(backbone, device):
    net = tiny(backbone, dropout=0.0).to(device).train()
    x = images(2, 48, 64).to(device)
    y = torch.randint(0, 4, (2, 48, 64), generator=torch.Generator().manual_seed(1)).to(device)
    torch.nn.functional.cross_entropy(net(x), y).backward()
    zero = []
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert bool(torch.isfinite(p.grad).all()), name
        if not bool(p.grad.abs().sum() > 0):
            zero.append(name)
    assert len(zero) <= 0.05 * len(list(net.parameters())), zero
    assert bool(net.aspp.pooling.conv.weight.grad.abs().sum() > 0)  # batch 2: the image-level branch learns too


def test_batch_of_one_trains():
    net = tiny("mobilenetv2").train()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    x, y = images(1), torch.randint(0, 4, (1, 64, 96))
    loss = torch.nn.functional.cross_entropy(net(x), y)
    loss.backward()
    opt.step()
    assert math.isfinite(loss.item())
    after = net.state_dict()
    assert not torch.equal(before["decoder.classifier.weight"], after["decoder.classifier.weight"])
    assert not torch.equal(before["aspp.project.1.running_mean"], after["aspp.project.1.running_mean"])
    # 16 x 16 at output stride 16: one feature per channel, which train-mode BN cannot normalise.
    with pytest.raises(FreespaceInputError, match="cannot train BatchNorm"):
        net(images(1, 16, 16))
    net.eval()
    with torch.no_grad():
        assert net(images(1, 16, 16)).shape == (1, 4, 16, 16)
        assert net(images(1, 1, 1)).shape == (1, 4, 1, 1)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"backbone": "xception71"}, "backbone must be one of"),
        ({"xception_depth": 71}, "xception_depth must be one of"),
        ({"xception_middle_blocks": 0}, "xception_middle_blocks"),
        ({"width": 0}, "width must be a positive"),
        ({"width": float("nan")}, "width must be a positive"),
        ({"resnet_depth": 42}, "resnet_depth must be one of"),
        ({"resnet_layers": (1, 1, 1)}, "resnet_layers must be 4"),
        ({"resnet_layers": (1, 0, 1, 1)}, r"resnet_layers\[1\]"),
        ({"output_stride": 32}, "output_stride must be one of"),
        ({"output_stride": True}, "output_stride must be one of"),
        ({"aspp_rates": ()}, "aspp_rates must be one or more"),
        ({"aspp_rates": (6, -1)}, r"aspp_rates\[1\]"),
        ({"aspp_channels": 0}, "aspp_channels"),
        ({"low_level_channels": 2.5}, "low_level_channels"),
        ({"decoder_channels": None}, "decoder_channels"),
        ({"separable": 1}, "separable must be true or false"),
        ({"dropout": 1.0}, "dropout must be a probability"),
        ({"num_classes": 1}, "num_classes must be at least 2"),
        ({"num_classes": 3, "classes": ("a", "b")}, "num_classes is 3 but classes names 2"),
        ({"classes": ("road", "road")}, "distinct"),
        ({"mean": (0.5, 0.5)}, "mean must be 3 numbers"),
        ({"std": (0.2, 0.0, 0.2)}, r"std\[1\] must be a positive"),
    ],
)
def test_config_validation(overrides, match):
    with pytest.raises(FreespaceInputError, match=match):
        DeepLabV3PlusConfig(**overrides)


def test_classes_and_num_classes_resolve():
    assert DeepLabV3PlusConfig(num_classes=4).classes[1] == "ego_lane"
    assert DeepLabV3PlusConfig(num_classes=3).classes == ("class_0", "class_1", "class_2")
    c = DeepLabV3PlusConfig(classes=["free", "occupied"])
    assert c.classes == ("free", "occupied") and c.num_classes == 2
    net = tiny("mobilenetv2", num_classes=2).eval()
    with torch.no_grad():
        assert net(images(1)).shape == (1, 2, 64, 96)


def test_config_json_round_trip():
    c = DeepLabV3PlusConfig(backbone="resnet", resnet_depth=18, output_stride=8, aspp_rates=(4, 8), num_classes=3)
    doc = json.loads(json.dumps(dataclasses.asdict(c)))
    assert doc["resnet_layers"] == [2, 2, 2, 2] and doc["classes"] == ["class_0", "class_1", "class_2"]
    assert DeepLabV3PlusConfig(**doc) == c


@pytest.mark.parametrize("backbone", BACKBONE_NAMES)
def test_checkpoint_round_trip(tmp_path, backbone):
    net = tiny(backbone, output_stride=8, classes=("free", "lane", "car")).eval()
    json_path = save_checkpoint(tmp_path, net, metadata={"miou": 0.5})
    loaded, doc = load_checkpoint(json_path)
    assert type(loaded) is DeepLabV3Plus and not loaded.training
    assert loaded.config == net.config
    assert doc["architecture"] == "deeplabv3plus" and doc["task"] == "segmentation"
    assert doc["classes"] == ["free", "lane", "car"] and doc["metadata"] == {"miou": 0.5}
    x = images(1, 65, 97)
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), net(x), rtol=0, atol=0)


def test_registry():
    assert "deeplabv3plus" in list_models(task="segmentation")
    entry = MODELS["deeplabv3plus"]
    assert entry.model_cls is DeepLabV3Plus and entry.config_cls is DeepLabV3PlusConfig
    assert entry.summary.startswith("DeepLabV3+")
    net = create_model("deeplabv3plus", backbone="resnet", resnet_depth=18, resnet_layers=[1, 1, 1, 1], **HEAD)
    assert isinstance(net.backbone, ResNetBackbone) and net.config.resnet_layers == (1, 1, 1, 1)
    assert net.training
    with pytest.raises(FreespaceInputError, match="unknown config field"):
        create_model("deeplabv3plus", depth=18)


def test_input_contract():
    net = tiny("mobilenetv2").eval()
    with pytest.raises(FreespaceInputError, match=r"\(B, 3, H, W\).*got \(1, 3, 8, 8\) torch.uint8"):
        net(torch.zeros(1, 3, 8, 8, dtype=torch.uint8))
    with pytest.raises(FreespaceInputError, match=r"got \(1, 4, 8, 8\)"):
        net(torch.zeros(1, 4, 8, 8))
    with pytest.raises(FreespaceInputError, match=r"got \(3, 8, 8\)"):
        net(torch.zeros(3, 8, 8))
    with torch.no_grad():
        assert net(images(1, 8, 8).double()).dtype == torch.float32


def test_normalisation():
    net = tiny("mobilenetv2", mean=(0.5, 0.4, 0.3), std=(0.1, 0.2, 0.25))
    x = torch.tensor([0.5, 0.4, 0.3]).view(1, 3, 1, 1).expand(1, 3, 2, 2)
    assert torch.equal(net.normalize(x), torch.zeros(1, 3, 2, 2))
    assert torch.allclose(net.normalize(torch.ones(1, 3, 1, 1)).flatten(), torch.tensor([5.0, 3.0, 2.8]))
    sd = net.state_dict()
    assert sd["mean"].flatten().tolist() == pytest.approx([0.5, 0.4, 0.3])
    with pytest.raises(FreespaceInputError, match="normalisation buffer 'mean'"):
        tiny("mobilenetv2", std=(0.1, 0.2, 0.25)).load_state_dict(sd)


def test_load_backbone_weights(tmp_path):
    source, target = tiny("resnet"), tiny("resnet", seed=1)
    own = tmp_path / "resnet.safetensors"
    save_file({k: v.contiguous() for k, v in source.backbone.state_dict().items()}, own)
    assert target.load_backbone_weights(own) == []
    for k, v in source.backbone.state_dict().items():
        assert torch.equal(target.backbone.state_dict()[k], v), k
    assert not torch.equal(target.decoder.classifier.weight, source.decoder.classifier.weight)

    # A whole model's state dict: "backbone." is stripped; the head's tensors are unexpected.
    whole = tmp_path / "whole.safetensors"
    save_file({k: v.contiguous() for k, v in source.state_dict().items()}, whole)
    with pytest.raises(FreespaceInputError, match=r"not part of ResNetBackbone.*strict=False"):
        target.load_backbone_weights(whole)
    skipped = target.load_backbone_weights(whole, strict=False)
    assert "aspp.project.0.weight" in skipped and "mean" in skipped and not any("layer1" in k for k in skipped)

    half = tmp_path / "half.safetensors"  # float16, no BN counters (e.g. a converted ImageNet checkpoint)
    sd = {k: v.half() if v.is_floating_point() else v for k, v in source.backbone.state_dict().items()}
    save_file({k: v for k, v in sd.items() if not k.endswith("num_batches_tracked")}, half)
    target.load_backbone_weights(half)
    assert target.backbone.conv1.weight.dtype == torch.float32

    with pytest.raises(FreespaceInputError, match=r"missing from the file.*another backbone"):
        tiny("mobilenetv2").load_backbone_weights(own)
    wide = tmp_path / "wide.safetensors"
    save_file({k: v.contiguous() for k, v in tiny("mobilenetv2", width=0.75).backbone.state_dict().items()}, wide)
    with pytest.raises(FreespaceInputError, match=r"has shape .* needs"):
        tiny("mobilenetv2").load_backbone_weights(wide)
    bad = {k: v.clone() for k, v in source.backbone.state_dict().items()}
    bad["conv1.weight"][0, 0, 0, 0] = float("nan")
    save_file(bad, tmp_path / "nan.safetensors")
    before = target.backbone.conv1.weight.clone()
    with pytest.raises(FreespaceInputError, match="NaN"):
        target.load_backbone_weights(tmp_path / "nan.safetensors")
    assert torch.equal(target.backbone.conv1.weight, before)  # refused before anything was copied
    with pytest.raises(FreespaceInputError, match="not found"):
        target.load_backbone_weights(tmp_path / "absent.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(FreespaceInputError, match="not a readable safetensors"):
        target.load_backbone_weights(tmp_path / "junk.safetensors")
    with pytest.raises(FreespaceInputError, match=r"\.safetensors file only"):
        target.load_backbone_weights(tmp_path / "weights.pt")


def test_weights_layout_does_not_change_the_output(tmp_path):
    """Channels-last weights (as training and load_segmenter keep them) give the plain layout's logits and save
    the same checkpoint bytes."""
    net = tiny("mobilenetv2").eval()
    x = images(2, 65, 97)
    with torch.no_grad():
        plain = net(x)
        cl = net.to(memory_format=torch.channels_last)
        assert cl.backbone.features[0][0].weight.is_contiguous(memory_format=torch.channels_last)
        torch.testing.assert_close(cl(x), plain, rtol=1e-5, atol=1e-5)
    a = save_checkpoint(tmp_path / "cl", cl)
    b = save_checkpoint(tmp_path / "plain", cl.to(memory_format=torch.contiguous_format))
    assert a.with_suffix(".safetensors").read_bytes() == b.with_suffix(".safetensors").read_bytes()


def test_road_factored_composition_by_hand():
    from freespace.models.deeplabv3plus import compose_road_factored

    # P(road) = 0.8; on road: background 0.25, ego 0.5, other 0.25; off road: background 0.75, obstacle 0.25
    on = torch.log(torch.tensor([0.25, 0.5, 0.25]))
    off = torch.log(torch.tensor([0.75, 0.25]))
    conditional = torch.cat([on, off]).view(1, 5, 1, 1)
    road = torch.logit(torch.tensor(0.8)).view(1, 1, 1, 1)
    p = compose_road_factored(conditional, road, ("background", "ego_lane", "other_lanes", "obstacle")).exp().view(4)
    expected = torch.tensor([0.8 * 0.25 + 0.2 * 0.75, 0.8 * 0.5, 0.8 * 0.25, 0.2 * 0.25])
    assert torch.allclose(p, expected, atol=1e-6)
    # another class order: the output follows it
    q = compose_road_factored(conditional, road, ("obstacle", "background", "ego_lane", "other_lanes")).exp().view(4)
    assert torch.allclose(q, expected[[3, 0, 1, 2]], atol=1e-6)


def test_road_factored_needs_its_classes_and_the_road_head():
    with pytest.raises(FreespaceInputError, match="road_head"):
        DeepLabV3PlusConfig(road_factored=True)
    with pytest.raises(FreespaceInputError, match="background, obstacle"):
        DeepLabV3PlusConfig(road_head=True, road_factored=True, classes=("background", "drivable"))
    model = tiny("mobilenetv2", road_head=True, road_factored=True).eval()
    with torch.no_grad():
        logits, road = model.forward_with_road(images(1))
    assert torch.allclose(logits.exp().sum(1), torch.ones(1), atol=1e-5)
    # P(ego) + P(other) <= P(road): drivable lies on road surface
    assert bool(((logits[:, 1].exp() + logits[:, 2].exp()) <= torch.sigmoid(road[:, 0]) + 1e-6).all())
