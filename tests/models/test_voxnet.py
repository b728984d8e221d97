import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.models import VoxNet, VoxNetConfig, create_model


def hit_grids(n: int, size: int, seed: int = 0) -> torch.Tensor:
    """(n, 1, size, size, size) float32 hit grids with about 10 % of voxels hit."""
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 1, size, size, size, generator=g) < 0.1).float()


def test_paper_sizes():
    torch.manual_seed(0)
    net = VoxNet().eval()
    assert net.config.input_shape == (1, 32, 32, 32)
    assert net.config.feature_size == 6  # 32 -conv5/2-> 14 -conv3-> 12 -pool-> 6
    assert net.conv1.stride == (2, 2, 2) and net.conv1.kernel_size == (5, 5, 5)
    assert net.fc1.in_features == 32 * 6**3 and net.fc1.out_features == 128
    out = net(hit_grids(2, 32))
    assert out.shape == (2, 2) and out.dtype == torch.float32


@pytest.mark.parametrize(("size", "feature"), [(11, 1), (12, 1), (16, 2), (24, 4)])
def test_size_is_configurable(size, feature):
    net = create_model("voxnet", grid_size=size, hidden=16).eval()
    assert net.config.feature_size == feature
    assert net.fc1.in_features == 32 * feature**3
    assert net(hit_grids(1, size)).shape == (1, 2)


def test_gradient_reaches_every_parameter(device):
    torch.manual_seed(0)
    net = create_model("voxnet", grid_size=12, hidden=16).to(device).train()
    y = torch.tensor([0, 1] * 3, device=device)
    torch.nn.functional.cross_entropy(net(hit_grids(6, 12).to(device)), y).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert bool(p.grad.abs().sum() > 0), name


def test_eval_is_deterministic():
    net = create_model("voxnet", grid_size=12, hidden=16).eval()
    x = hit_grids(3, 12)
    assert torch.equal(net(x), net(x))
    p = net.predict_proba(x)
    assert torch.allclose(p.sum(1), torch.ones(3))


def test_normalisation_buffers():
    net = create_model("voxnet", grid_size=12, mean=0.5, std=0.5)
    sd = net.state_dict()
    assert sd["mean"].item() == 0.5 and sd["std"].item() == 0.5
    same = create_model("voxnet", grid_size=12, mean=0.5, std=0.5)
    same.load_state_dict(sd)
    assert same.mean.item() == 0.5
    with pytest.raises(FreespaceInputError, match="normalisation buffer 'std'"):
        create_model("voxnet", grid_size=12, mean=0.5).load_state_dict(sd)


def test_config():
    c = VoxNetConfig(dropout=[0, 0.5, 0.1])
    assert c.dropout == (0.0, 0.5, 0.1)
    assert VoxNetConfig().dropout == (0.2, 0.3, 0.4)
    with pytest.raises(AttributeError):
        c.grid_size = 4  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"grid_size": 10},
        {"grid_size": 32.0},
        {"hidden": 0},
        {"dropout": (0.1, 0.2)},
        {"dropout": (0.1, 0.2, 1.0)},
        {"std": 0.0},
        {"mean": float("inf")},
        {"classes": ["x"]},
    ],
)
def test_config_errors(kwargs):
    with pytest.raises(FreespaceInputError, match="VoxNetConfig"):
        VoxNetConfig(**kwargs)


@pytest.mark.parametrize(
    "x", [torch.zeros(1, 12, 12, 12), torch.zeros(1, 1, 12, 12, 11), torch.zeros(1, 1, 12, 12, 12, dtype=torch.bool)]
)
def test_forward_input_errors(x):
    with pytest.raises(FreespaceInputError, match=r"VoxNet input must be a float tensor \(B, 1, 12, 12, 12\)"):
        create_model("voxnet", grid_size=12)(x)
