"""DepthNet: shapes at any size, bounded metric output, gradients everywhere, config checks, checkpoints."""

from __future__ import annotations

import math

import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.models import create_model, list_models, load_checkpoint, save_checkpoint
from freespace.models.depthnet import OUTPUTS, DepthNet, DepthNetConfig, depth_from_logits, logit_of_depth

TINY = DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8))
TINY_RESNET = DepthNetConfig(backbone="resnet", resnet_depth=18, resnet_layers=(1, 1, 1, 1), decoder_channels=(8, 8, 8))


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(config: DepthNetConfig = TINY, seed: int = 0) -> DepthNet:
    torch.manual_seed(seed)
    return DepthNet(config)


def test_registered_for_the_depth_task():
    assert "depthnet" in list_models("depth")
    model = create_model("depthnet", width=0.25, decoder_channels=[8, 8, 8])
    assert isinstance(model, DepthNet)
    assert model.config.decoder_channels == (8, 8, 8)


@pytest.mark.parametrize(
    "config",
    [
        TINY,
        TINY_RESNET,
        DepthNetConfig(width=0.25, output_stride=8, decoder_channels=(8, 8, 8, 4), output="log"),
    ],
    ids=["mobilenetv2", "resnet", "os8-full-res-log"],
)
@pytest.mark.parametrize("size", [(48, 64), (33, 47), (17, 23)])
def test_output_shape_any_size(config, size):
    model = _model(config).eval()
    with torch.no_grad():
        y = model(torch.rand(2, 3, *size))
    assert y.shape == (2, 1, *size)
    assert y.dtype == torch.float32
    assert bool(torch.isfinite(y).all())


def test_starts_flat_at_the_geometric_mean():
    model = _model().eval()
    with torch.no_grad():
        y = model(torch.rand(1, 3, 32, 48))
    mid = math.sqrt(0.5 * 80.0)
    assert model.initial_depth_m == pytest.approx(mid)
    assert float(y.min()) > 0.9 * mid and float(y.max()) < 1.1 * mid


@pytest.mark.parametrize("output", OUTPUTS)
def test_bounded_activation(output):
    x = torch.tensor([-1e4, -30.0, -3.0, 0.0, 3.0, 30.0, 1e4])
    d = depth_from_logits(x, 0.5, 80.0, output)
    assert bool((d >= 0.5 - 1e-5).all()) and bool((d <= 80.0 + 1e-3).all())
    assert d[0] == pytest.approx(80.0 if output == "disparity" else 0.5, rel=1e-4)
    assert d[-1] == pytest.approx(0.5 if output == "disparity" else 80.0, rel=1e-4)
    diffs = d[1:] - d[:-1]
    assert bool((diffs <= 0).all()) if output == "disparity" else bool((diffs >= 0).all())  # monotonic
    for depth in (0.7, 6.0, 55.0):
        z = logit_of_depth(depth, 0.5, 80.0, output)
        assert float(depth_from_logits(torch.tensor(z, dtype=torch.float64), 0.5, 80.0, output)) == pytest.approx(depth)


def test_disparity_by_hand():
    # s = sigmoid(0) = 1/2: 1 / depth = 1/80 + (2 - 1/80) / 2 = 1.00625
    assert float(depth_from_logits(torch.tensor(0.0), 0.5, 80.0)) == pytest.approx(1.0 / 1.00625)


def test_model_output_within_range_even_for_extreme_weights():
    model = _model(DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8), min_depth_m=1.0, max_depth_m=20.0)).eval()
    with torch.no_grad():
        model.head.bias.fill_(50.0)
        model.head.weight.mul_(1e4)
        y = model(torch.rand(2, 3, 32, 40))
    assert float(y.min()) >= 1.0 - 1e-5 and float(y.max()) <= 20.0 + 1e-4


@pytest.mark.parametrize("config", [TINY, TINY_RESNET], ids=["mobilenetv2", "resnet"])
def test_gradient_reaches_every_parameter(config):
    model = _model(config).train()
    y = model(torch.rand(2, 3, 40, 48))
    torch.log(y).square().mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not bool(p.grad.abs().sum() > 0)]
    assert missing == []


def test_refuses_bad_inputs():
    model = _model()
    with pytest.raises(FreespaceInputError, match=r"\(B, 3, H, W\)"):
        model(torch.rand(2, 1, 32, 32))
    with pytest.raises(FreespaceInputError, match="float"):
        model(torch.zeros(1, 3, 32, 32, dtype=torch.uint8))
    with pytest.raises(FreespaceInputError, match="BatchNorm"):
        model.train()(torch.rand(1, 3, 8, 8))


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"min_depth_m": 10.0, "max_depth_m": 5.0}, "min_depth_m < max_depth_m"),
        ({"min_depth_m": 0.0}, "min_depth_m"),
        ({"max_depth_m": float("inf")}, "max_depth_m"),
        ({"output": "sigmoid"}, "output"),
        ({"decoder_channels": (8, 8)}, "decoder_channels"),
        ({"decoder_channels": (8, 0, 8)}, r"decoder_channels\[1\]"),
        ({"backbone": "vgg"}, "backbone"),
        ({"output_stride": 32}, "output_stride"),
        ({"std": (1.0, 0.0, 1.0)}, "std"),
    ],
)
def test_config_errors(fields, match):
    with pytest.raises(FreespaceInputError, match=match):
        DepthNetConfig(**fields)


def test_checkpoint_round_trip(tmp_path):
    model = _model(DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8), output="log", max_depth_m=60.0)).train()
    model(torch.rand(2, 3, 32, 48))  # move the BatchNorm statistics away from their initial values
    model.eval()
    x = torch.rand(1, 3, 33, 47)
    with torch.no_grad():
        want = model(x)
    card = save_checkpoint(tmp_path / "ckpt", model, metadata={"input_size": [33, 47]})
    loaded, info = load_checkpoint(card)
    assert info["architecture"] == "depthnet" and info["task"] == "depth"
    assert loaded.config == model.config
    assert info["metadata"]["input_size"] == [33, 47]
    with torch.no_grad():
        assert torch.equal(loaded(x), want)


def test_checkpoint_refuses_other_normalisation(tmp_path):
    model = _model()
    save_checkpoint(tmp_path / "ckpt", model)
    other = DepthNet(DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8), mean=(0.5, 0.5, 0.5)))
    with pytest.raises(FreespaceInputError, match="normalisation"):
        other.load_state_dict(model.state_dict())


def test_forward_and_backward_on_device(device):
    model = _model().to(device).train()
    y = model(torch.rand(2, 3, 32, 48, device=device))
    assert y.device.type == device.type and y.shape == (2, 1, 32, 48)
    torch.log(y).mean().backward()
    assert all(p.grad is not None for p in model.parameters())
