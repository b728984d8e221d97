import math

import numpy as np
import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, collision_grid_map
from freespace.models import CGMNet, CGMNetConfig, channel_statistics
from freespace.models.cgmnet import cgm_features


@pytest.fixture(scope="module")
def paper_net() -> CGMNet:
    torch.manual_seed(0)
    return CGMNet(CGMNetConfig()).eval()


def test_paper_network_sizes(paper_net):
    c = paper_net.config
    assert c.input_shape == (2, 100, 150)
    assert c.feature_shape == (23, 36)
    # By hand: 100x150 -conv3-> 98x148 -pool-> 49x74 -conv3-> 47x72 -pool-> 23x36, 40 channels.
    assert paper_net.fc1.weight.numel() == 40 * 23 * 36 * 1024 == 33_914_880
    assert paper_net.fc1.bias.numel() == 1024
    assert (paper_net.conv1.out_channels, paper_net.conv2.out_channels) == (20, 40)
    assert paper_net.conv1.padding == (0, 0) and paper_net.conv2.padding == (0, 0)
    assert paper_net.fc2.out_features == 2
    total = (2 * 9 * 20 + 20) + (20 * 9 * 40 + 40) + (33_914_880 + 1024) + (1024 * 2 + 2)
    assert sum(p.numel() for p in paper_net.parameters()) == total


def test_paper_network_takes_a_raw_cgm(paper_net):
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-0.7, 0.7, 5000), rng.uniform(-0.5, 0.5, 5000), rng.uniform(0.3, 1.9, 5000)])
    cgm = collision_grid_map(points, GridSpec(), backend="reference")
    assert cgm[0].max() > 1  # counts, not occupancy
    with torch.no_grad():
        logits = paper_net(torch.from_numpy(cgm)[None])
    assert logits.shape == (1, 2) and logits.dtype == torch.float32
    assert bool(torch.isfinite(logits).all())


def test_smoke_shape_dtype(make_cgmnet, make_cgms):
    net = make_cgmnet().eval()
    x = make_cgms(3)
    out = net(x)
    assert out.shape == (3, 2) and out.dtype == torch.float32
    p = net.predict_proba(x)
    assert torch.allclose(p.sum(1), torch.ones(3)) and bool((p >= 0).all())
    assert net(x.double()).dtype == torch.float32  # cast to the model's dtype
    assert net.double()(x).dtype == torch.float64


def test_gradient_reaches_every_parameter(make_cgmnet, make_cgms, device):
    net = make_cgmnet().to(device).train()
    x, y = make_cgms(8).to(device), torch.tensor([0, 1] * 4, device=device)
    torch.nn.functional.cross_entropy(net(x), y).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert bool(p.grad.abs().sum() > 0), name
    assert {n for n, _ in net.named_parameters()} >= {"conv1.weight", "conv2.bias", "fc1.weight", "fc2.bias"}
    assert "mean" not in dict(net.named_parameters())  # a buffer, not learnt


def test_eval_is_deterministic_train_is_not(make_cgmnet, make_cgms):
    net = make_cgmnet(dropout=0.5)
    x = make_cgms(4)
    net.eval()
    assert torch.equal(net(x), net(x))
    net.train()
    torch.manual_seed(1)
    a = net(x)
    assert not torch.equal(a, net(x))  # dropout


def test_normalisation_by_hand(make_cgmnet, small_grid):
    net = make_cgmnet(mean=(1.0, 0.5), std=(2.0, 0.25))
    x = torch.zeros(1, 2, *small_grid.shape[1:])
    x[0, 0, 3, 4], x[0, 1, 3, 4] = 3.0, 1.5
    n = net.normalize(x)
    assert n[0, 0, 3, 4].item() == pytest.approx((math.log(4.0) - 1.0) / 2.0)
    assert n[0, 1, 3, 4].item() == pytest.approx((1.5 - 0.5) / 0.25)
    assert n[0, 0, 0, 0].item() == pytest.approx(-0.5) and n[0, 1, 0, 0].item() == pytest.approx(-2.0)
    raw = make_cgmnet(input_kind="log_odds", mean=(1.0, 0.5), std=(2.0, 0.25))
    x[0, 0, 3, 4] = -1.5  # log-odds go negative: no log1p
    assert raw.config.count_transform == "none"
    assert raw.normalize(x)[0, 0, 3, 4].item() == pytest.approx((-1.5 - 1.0) / 2.0)


def test_normalisation_buffers_are_state(make_cgmnet):
    net = make_cgmnet(mean=(0.25, 1.0), std=(0.5, 0.75))
    sd = net.state_dict()
    assert torch.equal(sd["mean"], torch.tensor([0.25, 1.0]).view(1, 2, 1, 1))
    assert torch.equal(sd["std"], torch.tensor([0.5, 0.75]).view(1, 2, 1, 1))
    same = make_cgmnet(mean=(0.25, 1.0), std=(0.5, 0.75))
    same.load_state_dict(sd)
    assert torch.equal(same.mean, sd["mean"]) and torch.equal(same.std, sd["std"])


def test_state_dict_cannot_change_the_normalisation(make_cgmnet):
    # The buffers always equal the config, so a checkpoint's JSON never misstates what the model computes.
    other = make_cgmnet()
    before = {k: v.clone() for k, v in other.state_dict().items()}
    with pytest.raises(FreespaceInputError, match=r"normalisation buffer 'mean' = \[0\.25, 1\.0\] differs"):
        other.load_state_dict(make_cgmnet(mean=(0.25, 1.0)).state_dict())
    for key, value in other.state_dict().items():
        assert torch.equal(value, before[key]), key  # refused before anything was copied


def test_config_resolves_and_is_frozen(small_grid):
    c = CGMNetConfig()
    assert c.count_transform == "log1p" and c.input_kind == "counts"
    assert c == CGMNetConfig(count_transform="log1p")
    assert CGMNetConfig(input_kind="log_odds").count_transform == "none"
    assert CGMNetConfig(grid=small_grid.to_dict()).grid == small_grid
    assert CGMNetConfig(grid=small_grid).feature_shape == (2, 3)
    with pytest.raises(AttributeError):
        c.hidden = 3  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"input_kind": "occupancy"},
        {"count_transform": "sqrt"},
        {"input_kind": "log_odds", "count_transform": "log1p"},
        {"mean": (0.0,)},
        {"mean": (0.0, float("nan"))},
        {"std": (1.0, 0.0)},
        {"std": "one"},
        {"dropout": -0.1},
        {"dropout": True},
        {"conv1_channels": 0},
        {"classes": ("collision",)},
        {"classes": ("a", "a")},
        {"grid": GridSpec(x_min=0.0, x_max=0.09, y_min=0.0, y_max=0.5)},  # 9 cells wide: too small
        {"depth_reference": "plane"},
        {"depth_clip": (0.1, -0.3)},
        {"depth_clip": (0.0,)},
        {"depth_clip": (-0.3, float("inf"))},
        {"depth_clip": "narrow"},
        {"floor_slope": 1.3},  # needs the fence plane
        {"depth_reference": "fence_plane", "floor_slope": 0.0},
        {"depth_reference": "fence_plane", "floor_slope": float("nan")},
        {"depth_reference": "fence_plane", "floor_slope": True},
    ],
)
def test_config_errors(kwargs):
    with pytest.raises(FreespaceInputError, match=r"CGMNetConfig|GridSpec"):
        CGMNetConfig(**kwargs)


def test_ten_cells_is_the_smallest_grid():
    net = CGMNet(CGMNetConfig(grid=GridSpec(x_min=0.0, x_max=0.1, y_min=0.0, y_max=0.1), hidden=4))
    assert net.config.feature_shape == (1, 1)
    assert net(torch.zeros(1, 2, 10, 10)).shape == (1, 2)


@pytest.mark.parametrize(
    "x",
    [
        torch.zeros(2, 100, 150),
        torch.zeros(1, 3, 16, 20),
        torch.zeros(1, 2, 20, 16),
        torch.zeros(1, 2, 16, 20, dtype=torch.int64),
        np.zeros((1, 2, 16, 20), np.float32),
    ],
)
def test_forward_input_errors(x, make_cgmnet):
    with pytest.raises(FreespaceInputError, match=r"CGMNet input must be a float tensor \(B, 2, 16, 20\)"):
        make_cgmnet()(x)


def test_channel_statistics_by_hand():
    x = torch.zeros(2, 2, 1, 2)
    x[0, 0, 0, 0], x[0, 1, 0, 0] = math.e - 1.0, 1.0  # log1p -> 1
    x[1, 0, 0, 1], x[1, 1, 0, 1] = math.e**3 - 1.0, 3.0  # log1p -> 3
    (m0, m1), (s0, s1) = channel_statistics(x)
    assert m0 == pytest.approx(1.0) and m1 == pytest.approx(1.0)
    assert s0 == pytest.approx(math.sqrt((0 + 4 + 1 + 1) / 4)) and s1 == pytest.approx(s0)
    (m0, _), (s0, _) = channel_statistics(x, "none")
    assert m0 == pytest.approx((math.e - 1 + math.e**3 - 1) / 4)
    assert channel_statistics(torch.zeros(1, 2, 3, 3))[1] == (1.0, 1.0)  # a constant channel keeps std 1
    with pytest.raises(FreespaceInputError, match=r"\(N, 2, H, W\)"):
        channel_statistics(torch.zeros(2, 3, 4, 4))
    with pytest.raises(FreespaceInputError, match="count_transform"):
        channel_statistics(x, "log")
    with pytest.raises(FreespaceInputError, match="NaN"):
        channel_statistics(torch.full((1, 2, 2, 2), float("nan")))


def test_frame_mean_depth_reference_by_hand(make_cgmnet, small_grid):
    """Depth from the map's mean depth over cells with depth, empty cells at 0; 'sensor' is the paper's CGM."""
    x = torch.zeros(2, 2, *small_grid.shape[1:])
    x[0, :, 1, 1] = torch.tensor([4.0, 1.0])
    x[0, :, 2, 5] = torch.tensor([1.0, 1.3])
    x[0, :, 3, 7] = torch.tensor([9.0, 1.6])  # mean depth 1.3 m, each cell one vote
    x[1] = x[0]
    x[1, 1] = torch.where(x[1, 1] > 0, x[1, 1] + 0.7, x[1, 1])  # the same scene 0.7 m further away
    f = cgm_features(x, "log1p", "frame_mean")
    assert f[0, 1, 1, 1].item() == pytest.approx(-0.3) and f[0, 1, 2, 5].item() == pytest.approx(0.0, abs=1e-6)
    assert f[0, 1, 3, 7].item() == pytest.approx(0.3) and f[0, 1, 0, 0].item() == 0.0
    torch.testing.assert_close(f[0], f[1])  # the distance is gone
    assert f[0, 0, 1, 1].item() == pytest.approx(math.log(5.0))
    torch.testing.assert_close(cgm_features(x, "none", "sensor"), x)
    assert cgm_features(torch.zeros(1, 2, 3, 3), "log1p", "frame_mean").abs().sum() == 0  # empty map: no NaN
    net = make_cgmnet(depth_reference="frame_mean", mean=(0.0, 0.1), std=(1.0, 0.5))
    assert net.normalize(x)[0, 1, 1, 1].item() == pytest.approx((-0.3 - 0.1) / 0.5)
    (_, m1), (_, s1) = channel_statistics(x, depth_reference="frame_mean")
    cells = x.shape[0] * x.shape[2] * x.shape[3]
    assert m1 == pytest.approx(0.0, abs=1e-9) and s1 == pytest.approx(math.sqrt(4 * 0.09 / cells))
    with pytest.raises(FreespaceInputError, match="depth_reference"):
        channel_statistics(x, depth_reference="plane")


def test_fence_plane_depth_reference_by_hand(make_cgmnet):
    """Depth from each map's fitted fence plane: a yawed, pitched fence reads 0, a head 8 cm in front -0.08."""
    from freespace.grid.spec import GridSpec

    grid = GridSpec()
    xs, ys = grid.cell_centers()
    x = torch.zeros(2, 2, *grid.shape[1:], dtype=torch.float64)
    fence = torch.from_numpy(0.9 + 0.2 * xs[None, :] + 0.1 * ys[:, None])  # z = 0.9 + 0.2 x + 0.1 y, metres
    rows = slice(None, None, 3)  # rails on every third row
    x[0, 0, rows] = 3.0
    x[0, 1, rows] = fence[rows]
    x[0, :, 50:56, 70:78] = torch.stack([torch.full((6, 8), 5.0), fence[50:56, 70:78] - 0.08])  # a head
    x[1, :, ::3] = x[0, :, ::3]
    x[1, 1] = torch.where(x[1, 0] > 0, x[1, 1] + 0.5, x[1, 1])  # the same scene 0.5 m further away
    f = cgm_features(x, "none", "fence_plane", grid)
    on_rail = x[0, 0] > 0
    on_rail[50:56, 70:78] = False
    assert f[0, 1][on_rail].abs().max().item() < 1e-6
    torch.testing.assert_close(f[0, 1, 50:56, 70:78], torch.full((6, 8), -0.08, dtype=torch.float64))
    assert (f[:, 1][x[:, 0] == 0] == 0).all()  # empty cells at 0
    np.testing.assert_allclose(f[1, 1][x[1, 0] > 0].numpy(), f[0, 1][x[1, 0] > 0].numpy(), atol=1e-6)
    assert cgm_features(torch.zeros(1, 2, *grid.shape[1:]), "none", "fence_plane", grid).abs().sum() == 0
    with pytest.raises(FreespaceInputError, match="grid"):
        cgm_features(x, "none", "fence_plane")
    net = make_cgmnet(depth_reference="fence_plane")
    with torch.no_grad():
        assert torch.isfinite(net(torch.zeros(1, 2, *net.config.input_shape[1:]))).all()


def test_depth_clip_by_hand(make_cgmnet, small_grid):
    """The clamp acts on channel 1 after the reference, on cells with depth only; the config carries it."""
    x = torch.zeros(1, 2, *small_grid.shape[1:])
    x[0, :, 1, 1] = torch.tensor([4.0, 0.5])
    x[0, :, 2, 5] = torch.tensor([1.0, 1.0])
    x[0, :, 3, 7] = torch.tensor([9.0, 2.5])  # mean depth 4 / 3 m: -0.83, -0.33 and +1.17 m from it
    f = cgm_features(x, "none", "frame_mean", depth_clip=(-0.3, 0.1))
    assert f[0, 1, 1, 1].item() == pytest.approx(-0.3) and f[0, 1, 2, 5].item() == pytest.approx(-0.3)
    assert f[0, 1, 3, 7].item() == pytest.approx(0.1) and f[0, 1, 0, 0].item() == 0.0  # empty cells stay 0
    torch.testing.assert_close(f[:, 0], x[:, 0])  # channel 0 untouched
    s = cgm_features(x, "none", "sensor", depth_clip=(0.0, 1.2))
    assert s[0, 1, 3, 7].item() == pytest.approx(1.2) and s[0, 1, 1, 1].item() == pytest.approx(0.5)
    net = make_cgmnet(depth_reference="frame_mean", depth_clip=[-0.3, 0.1])  # a JSON list is accepted
    assert net.config.depth_clip == (-0.3, 0.1)
    assert net.normalize(x)[0, 1, 3, 7].item() == pytest.approx(0.1)
    (_, m1), _ = channel_statistics(x, "none", "frame_mean", depth_clip=(-0.3, 0.1))
    (_, m0), _ = channel_statistics(x, "none", "frame_mean")
    assert m1 == pytest.approx((-0.3 - 0.3 + 0.1) / x[0, 0].numel()) and m0 == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(FreespaceInputError, match="depth_clip"):
        channel_statistics(x, depth_clip=(1.0, 1.0))


def test_fence_plane_side_input_is_what_forward_fits(make_cgmnet):
    """forward(x, side_input(x)) == forward(x); the side input moves with a mirrored map; other references: None."""
    net = make_cgmnet(depth_reference="fence_plane", depth_clip=(-0.3, 0.1)).eval()
    grid = net.config.grid
    xs, ys = grid.cell_centers()
    x = torch.zeros(2, 2, *grid.shape[1:])
    x[:, 0, ::3] = 3.0
    x[0, 1, ::3] = torch.from_numpy(0.9 + 0.2 * xs[None, :] + 0.0 * ys[::3, None]).float()
    x[1, 1, ::3] = torch.from_numpy(1.2 - 0.1 * xs[None, :] + 0.0 * ys[::3, None]).float()
    side = net.side_input(x)
    assert side.shape == (2, 1, *grid.shape[1:])
    with torch.no_grad():
        torch.testing.assert_close(net(x, side), net(x))
        torch.testing.assert_close(net(x.flip(-1), side.flip(-1)), net(x.flip(-1)), atol=1e-5, rtol=1e-5)
    with pytest.raises(FreespaceInputError, match="reference must be"):
        net(x, side[:, :, :-1])
    assert make_cgmnet().side_input(x) is None and make_cgmnet(depth_reference="frame_mean").side_input(x) is None


def test_floor_cells_read_as_behind_the_fence(make_cgmnet):
    """With a floor slope, the floor in front of the fence (depth falling 2.5 cm a row) reads as the clamp's far
    end, not as anything from 0 to 30 cm out; the fence and a head in front of it read as before."""
    from freespace.grid.spec import GridSpec

    grid = GridSpec()
    xs, ys = grid.cell_centers()
    x = torch.zeros(1, 2, *grid.shape[1:])
    fence = torch.from_numpy(0.9 + 0.1 * ys[:, None] + 0 * xs[None, :]).float()
    x[0, 0, 10:70:3], x[0, 1, 10:70:3] = 3.0, fence[10:70:3]  # rails
    x[0, :, 30:36, 60:68] = torch.stack([torch.full((6, 8), 5.0), fence[30:36, 60:68] - 0.06])  # a head
    floor_rows = torch.arange(75, 100)
    x[0, 0, 75:] = 4.0
    x[0, 1, 75:] = (0.9 - 0.025 * (floor_rows - 74)).float()[:, None]  # the floor, nearer row by row
    clip = (-0.3, 0.1)
    plain = make_cgmnet(grid=grid, depth_reference="fence_plane", depth_clip=clip).eval()
    floored = make_cgmnet(grid=grid, depth_reference="fence_plane", depth_clip=clip, floor_slope=1.3).eval()
    a, b = plain.normalize(x), floored.normalize(x)
    a1 = a[0, 1] * plain.std[0, 1] + plain.mean[0, 1]  # back to metres
    b1 = b[0, 1] * floored.std[0, 1] + floored.mean[0, 1]
    assert a1[75:].min() < -0.25  # without: the floor crosses the band where a collision is decided
    torch.testing.assert_close(b1[75:], torch.full((25, 150), 0.1), atol=1e-6, rtol=0)
    torch.testing.assert_close(b1[:75], a1[:75], atol=1e-6, rtol=0)  # fence and head as before
    assert b1[30:36, 60:68].max().item() == pytest.approx(-0.06, abs=1e-5)
    side = floored.side_input(x)
    with torch.no_grad():
        torch.testing.assert_close(floored(x, side), floored(x))


#: 24 x 24 cells: the smallest kind of grid the pool head takes (a 4 x 4 map after the second pool).
POOL_GRID = GridSpec(x_min=-0.12, x_max=0.12, y_min=-0.12, y_max=0.12)


def test_pool_head_sizes_by_hand():
    """The pool head on the default grid: three 3x3 convolutions of 64 (padding 1) after the second pool, two
    further pools, each channel's max and mean into FC hidden; a few hundred thousand weights, none per cell."""
    torch.manual_seed(0)
    net = CGMNet(CGMNetConfig(hidden=32, head="pool")).eval()
    assert net.config.feature_shape == (23, 36)
    assert net.conv3.in_channels == 40 and net.conv3.padding == (1, 1)
    assert (net.conv3.out_channels, net.conv4.out_channels, net.conv5.out_channels) == (64, 64, 64)
    assert net.fc1.in_features == 2 * 64
    total = (2 * 9 * 20 + 20) + (20 * 9 * 40 + 40) + (40 * 9 * 64 + 64) + 2 * (64 * 9 * 64 + 64) + (128 * 32 + 32)
    total += 32 * 2 + 2
    assert sum(p.numel() for p in net.parameters()) == total == 108_774
    x = torch.zeros(2, 2, 100, 150)
    assert net(x).shape == (2, 2)
    with pytest.raises(FreespaceInputError, match="head must be one of"):
        CGMNetConfig(head="gap")
    with pytest.raises(FreespaceInputError, match="at least 22 x 22 cells"):
        CGMNetConfig(grid=GridSpec(x_min=-0.1, x_max=0.1, y_min=-0.08, y_max=0.08), head="pool")
    assert CGMNetConfig(grid=POOL_GRID, head="pool").feature_shape == (4, 4)


def test_pool_head_reads_where_not_only_what():
    """The pool head's answer does not depend on where in the grid a pattern lies (up to the edges), where the
    paper's head, a weight per cell, does: a small blob moved by 16 and 32 cells (multiples of the network's stride,
    16) gives the pool head the same logits but for the zero padding's reach (well under a thousandth), the paper's head
    others; every parameter gets a gradient."""
    torch.manual_seed(0)
    net = CGMNet(CGMNetConfig(grid=GridSpec(), hidden=16, head="pool", dropout=0.0)).eval()
    x = torch.zeros(2, 2, 100, 150)
    x[0, 0, 40:52, 40:52], x[0, 1, 40:52, 40:52] = 5.0, 1.0
    x[1, 0, 56:68, 72:84], x[1, 1, 56:68, 72:84] = 5.0, 1.0
    with torch.no_grad():
        a, b = net(x)
        fa, fb = CGMNet(CGMNetConfig(hidden=16, dropout=0.0)).eval()(x)
    np.testing.assert_allclose(a.numpy(), b.numpy(), atol=2e-4)
    assert float((fa - fb).abs().max()) > 1e-2
    net.train()
    torch.nn.functional.cross_entropy(net(x), torch.tensor([0, 1])).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and bool(torch.isfinite(p.grad).all()), name
