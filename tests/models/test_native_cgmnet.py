"""The C++ batch-1 CGMNet kernel against its oracle, the torch module."""

import numpy as np
import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.models import CGMNet, NativeCGMNet, create_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def torch_features(net: CGMNet, x: torch.Tensor, side: torch.Tensor | None = None) -> np.ndarray:
    with torch.no_grad():
        h = net.normalize(x, side)
        h = net.pool(torch.relu(net.conv2(net.pool(torch.relu(net.conv1(h))))))
        return torch.flatten(h, 1).numpy()


def torch_logits(net: CGMNet, x: torch.Tensor, side: torch.Tensor | None = None) -> np.ndarray:
    with torch.no_grad():
        return net.eval()(x, side).numpy()


CONFIGS = [
    {},  # the paper's network on counts, depth from the sensor
    {"mean": (0.7, 0.9), "std": (1.3, 0.4), "depth_reference": "frame_mean"},
    {"mean": (0.5, -0.02), "std": (0.8, 0.07), "depth_reference": "fence_plane", "depth_clip": (-0.3, 0.1)},
    {"depth_clip": (0.5, 1.5)},  # a clamp of the sensor's depth
    {"input_kind": "log_odds", "mean": (-0.2, 0.5), "std": (1.5, 0.6)},
    {"count_transform": "occupancy", "mean": (0.4, 0.0), "std": (0.5, 0.07), "depth_reference": "fence_plane"},
    {"input_kind": "log_odds", "count_transform": "occupancy", "mean": (0.3, 0.5), "std": (0.5, 0.6)},
    # channel and unit counts that are not multiples of the kernel's 16 lanes
    {"conv1_channels": 5, "conv2_channels": 7, "hidden": 23, "classes": ("a", "b", "c")},
]


def random_side(n: int, shape: tuple[int, int], seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (0.8 + 0.4 * torch.rand(n, 1, *shape, generator=g)).float()


@pytest.mark.parametrize("overrides", CONFIGS)
def test_features_and_logits_match_torch(make_cgmnet, make_cgms, overrides):
    net = make_cgmnet(**overrides).eval()
    x = make_cgms(6, seed=3)
    if net.config.input_kind == "log_odds":
        x[:, 0] = x[:, 0] / 10 - 2.0  # log-odds go negative
    side = random_side(6, x.shape[2:]) if net.config.depth_reference == "fence_plane" else None
    want_f = torch_features(net, x, side)
    want = torch_logits(net, x, side)
    for reference in ("empty", "zero"):
        fast = NativeCGMNet(net, reference=reference)
        for i in range(len(x)):
            s = None if side is None else side[i, 0].numpy()
            got_f = fast.features(x[i].numpy(), s)
            np.testing.assert_allclose(got_f, want_f[i], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(fast.logits(x[i].numpy(), s), want[i], rtol=1e-4, atol=1e-5)
            assert 0 <= fast.rows_read <= fast.feature_count
        # the batch call stands in for the module
        np.testing.assert_allclose(fast(x, side).numpy(), want, rtol=1e-4, atol=1e-5)


def test_int8_weights_stay_close(make_cgmnet, make_cgms):
    net = make_cgmnet().eval()
    x = make_cgms(16, seed=5)
    want = torch_logits(net, x)
    got = NativeCGMNet(net, weights="int8")(x).numpy()
    assert not np.array_equal(got, want)  # the weights were rounded
    # one int8 scale per hidden unit, activations in float32: logits within 1 % of their spread
    assert np.abs(got - want).max() < 0.01 * np.abs(want).max() + 1e-4


def test_skipped_rows_are_those_equal_to_the_reference(make_cgmnet, make_cgms):
    net = make_cgmnet().eval()
    fast_empty = NativeCGMNet(net, reference="empty")
    fast_zero = NativeCGMNet(net, reference="zero")
    empty = np.zeros(net.config.input_shape, dtype=np.float32)
    np.testing.assert_allclose(fast_empty.logits(empty), torch_logits(net, torch.from_numpy(empty)[None])[0], 1e-5)
    assert fast_empty.rows_read == 0  # nothing differs from the empty map
    f_empty = fast_empty.features(empty)
    x = make_cgms(1, seed=7)[0].numpy()
    f = fast_zero.features(x)
    fast_zero.logits(x)
    assert fast_zero.rows_read == int(np.count_nonzero(f))
    fast_empty.logits(x)
    assert fast_empty.rows_read == int(np.count_nonzero(f != f_empty))


def test_a_fence_plane_network_fits_its_plane_when_not_given_one(make_cgmnet, make_cgms):
    net = make_cgmnet(depth_reference="fence_plane", depth_clip=(-0.3, 0.1)).eval()
    x = make_cgms(3, seed=9)
    fast = NativeCGMNet(net)
    np.testing.assert_allclose(fast(x).numpy(), torch_logits(net, x), rtol=1e-4, atol=1e-5)
    assert fast.side_input(x[0].numpy()).shape == x.shape[2:]
    assert NativeCGMNet(make_cgmnet()).side_input(x[0].numpy()) is None


@pytest.mark.parametrize("candidates", [2, 8])
def test_a_floor_slope_network_refers_the_floor_as_torch_does(make_cgmnet, make_cgms, candidates):
    net = make_cgmnet(
        depth_reference="fence_plane", depth_clip=(-0.3, 0.1), floor_slope=1.3, plane_candidates=candidates
    ).eval()
    x = make_cgms(4, seed=10)
    fast = NativeCGMNet(net)
    np.testing.assert_allclose(fast(x).numpy(), torch_logits(net, x), rtol=1e-4, atol=1e-5)
    for cgm, side in zip(x, net.side_input(x), strict=True):
        np.testing.assert_array_equal(fast.side_input(cgm.numpy()), side[0].numpy())


def test_the_papers_grid(make_cgms):
    torch.manual_seed(0)
    net = create_model("cgmnet").eval()  # 150 x 100 cells, FC 1024 over 33,120 features
    g = torch.Generator().manual_seed(2)
    hit = torch.rand(1, 100, 150, generator=g) < 0.4
    x = torch.stack([torch.randint(1, 30, (1, 100, 150), generator=g).float() * hit, 1.2 * hit.float()], dim=1)
    fast = NativeCGMNet(net)
    np.testing.assert_allclose(fast.logits(x[0].numpy()), torch_logits(net, x)[0], rtol=1e-4, atol=1e-5)
    assert fast.feature_count == 33120 and 0 < fast.rows_read < 33120


def test_errors(make_cgmnet):
    net = make_cgmnet()
    with pytest.raises(FreespaceInputError, match="compiles a CGMNet"):
        NativeCGMNet(torch.nn.Linear(2, 2))  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="weights must be one of"):
        NativeCGMNet(net, weights="int4")  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="reference must be one of"):
        NativeCGMNet(net, reference="mean")  # type: ignore[arg-type]
    fast = NativeCGMNet(net)
    with pytest.raises(FreespaceInputError, match="reads one CGM"):
        fast.logits(np.zeros((2, 10, 10), np.float32))
    with pytest.raises(FreespaceInputError, match=r"\(B, 2, H, W\)"):
        fast(torch.zeros(2, 16, 20))
    plane = NativeCGMNet(make_cgmnet(depth_reference="fence_plane"))
    with pytest.raises(FreespaceInputError, match="fence-plane depth must be"):
        plane.logits(np.zeros((2, 16, 20), np.float32), np.zeros((3, 3), np.float32))
    bad = make_cgmnet()
    with torch.no_grad():
        bad.fc1.weight[0, 0] = float("nan")
    with pytest.raises(FreespaceInputError, match="non-finite"):
        NativeCGMNet(bad)


def test_native_kernel_checks_its_arrays():
    from freespace import _native

    z = np.zeros
    norm = (1, 0, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0)
    args = [z((4, 2, 3, 3), np.float32), z(4, np.float32), z((5, 4, 3, 3), np.float32), z(5, np.float32)]
    fc = [z((8, 5 * 2 * 3), np.float32), z(8, np.float32), z((2, 8), np.float32), z(2, np.float32)]
    e = _native.CGMNetEngine(16, 20, norm, *args, *fc, False)
    assert e.feature_count == 30
    with pytest.raises(ValueError, match="fc1 weight must have shape"):
        _native.CGMNetEngine(16, 20, norm, *args, z((8, 31), np.float32), *fc[1:], False)
    with pytest.raises(ValueError, match="count transform must be 0, 1 or 2"):
        _native.CGMNetEngine(16, 20, (3, *norm[1:]), *args, *fc, False)
    with pytest.raises(TypeError, match="conv1 weight must be float32"):
        _native.CGMNetEngine(16, 20, norm, z((4, 2, 3, 3)), *args[1:], *fc, False)
    with pytest.raises(ValueError, match="positive finite stds"):
        _native.CGMNetEngine(16, 20, (True, 0, False, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), *args, *fc, False)
    with pytest.raises(ValueError, match="10 to 20000 cells"):
        _native.CGMNetEngine(8, 20, norm, *args, *fc, False)
    with pytest.raises(ValueError, match="cgm must have shape"):
        e.forward(z((2, 16, 21), np.float32))
    head = [z((6, 5, 3, 3), np.float32), z(6, np.float32)] + [z((6, 6, 3, 3), np.float32), z(6, np.float32)] * 2
    pooled = [z((8, 12), np.float32), *fc[1:]]
    assert _native.CGMNetEngine(24, 24, norm, *args, *pooled, False, tuple(head)).feature_count == 12
    with pytest.raises(ValueError, match="conv4 weight must have shape"):
        _native.CGMNetEngine(24, 24, norm, *args, *pooled, False, (*head[:2], z((6, 5, 3, 3), np.float32), *head[3:]))
    with pytest.raises(ValueError, match="fc1 weight must have shape \\(8, 12\\)"):
        _native.CGMNetEngine(24, 24, norm, *args, *fc, False, tuple(head))
    with pytest.raises(ValueError, match="too small for the pool head"):
        _native.CGMNetEngine(16, 20, norm, *args, *pooled, False, tuple(head))
    with pytest.raises(ValueError, match="no reference vector"):
        _native.CGMNetEngine(24, 24, norm, *args, *pooled, False, tuple(head)).set_reference(z(12, np.float32))
    plane = _native.CGMNetEngine(16, 20, (True, 2, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0), *args, *fc, False)
    with pytest.raises(ValueError, match="needs the fence-plane reference"):
        plane.forward(z((2, 16, 20), np.float32))


def test_calibration_reads_no_more_rows_than_either_reference(make_cgmnet, make_cgms):
    net = make_cgmnet(mean=(0.8, 0.5), std=(1.1, 0.6)).eval()
    x = make_cgms(12, seed=11)
    x[:6, :, :8] = 0  # half the maps with an empty half, as a fence scene has
    want = torch_logits(net, x)
    totals = {}
    for reference in ("empty", "zero"):
        fast = NativeCGMNet(net, reference=reference)
        rows = []
        for i in range(len(x)):
            fast.logits(x[i].numpy())
            rows.append(fast.rows_read)
        totals[reference] = sum(rows)
    fast = NativeCGMNet(net)
    fraction = fast.calibrate(x.numpy())
    assert fast.reference == "calibrated"
    rows = []
    for i in range(len(x)):
        np.testing.assert_allclose(fast.logits(x[i].numpy()), want[i], rtol=1e-4, atol=1e-5)
        rows.append(fast.rows_read)
    assert sum(rows) <= min(totals.values())
    assert fraction == pytest.approx(sum(rows) / len(x) / fast.feature_count)
    with pytest.raises(FreespaceInputError, match="calibrate takes"):
        fast.calibrate(np.zeros((2, 16, 20), np.float32))


def torch_pool_features(net: CGMNet, x: torch.Tensor, side: torch.Tensor | None = None) -> np.ndarray:
    with torch.no_grad():
        h = net.normalize(x, side)
        h = net.pool(torch.relu(net.conv2(net.pool(torch.relu(net.conv1(h))))))
        h = net.pool(torch.relu(net.conv3(h)))
        h = torch.relu(net.conv5(net.pool(torch.relu(net.conv4(h)))))
        return torch.cat([torch.amax(h, dim=(2, 3)), torch.mean(h, dim=(2, 3))], dim=1).numpy()


def sparse_cgms(shape: tuple[int, int], seed: int) -> torch.Tensor:
    """(6, 2, H, W) maps from empty to full: nothing, one corner, one edge strip, a blob, 30 % of cells, all of
    them; the kernel writes an empty map's outputs where a window holds only empty cells, and near the border
    the head's zero padding makes those differ from cell to cell."""
    g = torch.Generator().manual_seed(seed)
    h, w = shape
    masks = torch.zeros(6, h, w, dtype=torch.bool)
    masks[1, :4, :5] = True
    masks[2, :, -3:] = True
    masks[3, h // 3 : h // 2, w // 4 : w // 2] = True
    masks[4] = torch.rand(h, w, generator=g) < 0.3
    masks[5] = True
    counts = torch.randint(1, 40, (6, h, w), generator=g).float() * masks
    depth = (0.2 + 1.8 * torch.rand(6, h, w, generator=g)) * masks
    return torch.stack([counts, depth], dim=1)


POOL_CASES = [
    ((-0.11, 0.11, -0.11, 0.11), {}),  # 22 x 22 cells: the smallest grid the head takes (a 1 x 1 last map)
    ((-0.24, 0.25, -0.18, 0.19), {"head_channels": 20, "conv2_channels": 7, "hidden": 23, "classes": ("a", "b", "c")}),
    ((-0.3, 0.3, -0.2, 0.2), {"count_transform": "occupancy", "depth_reference": "fence_plane",
                              "depth_clip": (-0.3, 0.1), "mean": (0.4, 0.0), "std": (0.5, 0.07)}),
    ((-0.75, 0.75, -0.5, 0.5), {"input_kind": "log_odds", "mean": (-0.2, 0.5), "std": (1.5, 0.6)}),  # the paper's
]  # fmt: skip


@pytest.mark.parametrize(("bounds", "overrides"), POOL_CASES, ids=["22x22", "odd", "plane", "paper"])
def test_the_pool_head_matches_torch(bounds, overrides):
    from freespace.grid import GridSpec

    grid = GridSpec(x_min=bounds[0], x_max=bounds[1], y_min=bounds[2], y_max=bounds[3])
    torch.manual_seed(1)
    net = create_model("cgmnet", **{"grid": grid, "hidden": 16, "head": "pool", **overrides}).eval()
    with torch.no_grad():  # biases that make an empty map's outputs differ from zero, and from cell to cell
        for conv in (net.conv3, net.conv4, net.conv5):
            conv.bias.uniform_(-0.2, 0.2)
    x = sparse_cgms(grid.shape[1:], seed=4)
    if net.config.input_kind == "log_odds":
        x[:, 0] = x[:, 0] / 10 - 2.0
    side = random_side(len(x), x.shape[2:]) if net.config.depth_reference == "fence_plane" else None
    want_f, want = torch_pool_features(net, x, side), torch_logits(net, x, side)
    fast = NativeCGMNet(net)
    assert fast.feature_count == 2 * net.config.head_channels
    for i in range(len(x)):
        s = None if side is None else side[i, 0].numpy()
        np.testing.assert_allclose(fast.features(x[i].numpy(), s), want_f[i], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(fast.logits(x[i].numpy(), s), want[i], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(fast(x, side).numpy(), want, rtol=1e-4, atol=1e-5)


def test_the_pool_head_refuses_what_it_has_not():
    """int8 (it quantises the paper head's large FC 1) and a reference vector's calibration: refused by name; the
    native engine of a collision model on a pool head runs it."""
    from freespace.predict.collision import CollisionModel

    net = create_model("cgmnet", hidden=8, head="pool").eval()
    with pytest.raises(FreespaceInputError, match="pool head's FC 1 is small"):
        NativeCGMNet(net, weights="int8")
    fast = NativeCGMNet(net)
    with pytest.raises(FreespaceInputError, match="the pool head has none"):
        fast.calibrate(np.zeros((1, *net.config.input_shape), np.float32))
    x = sparse_cgms(net.config.input_shape[1:], seed=5)
    native = CollisionModel("cgmnet", net.config.grid, net=net, engine="native").predict_proba(x.numpy())
    plain = CollisionModel("cgmnet", net.config.grid, net=net).predict_proba(x.numpy())
    np.testing.assert_allclose(native, plain, rtol=1e-5, atol=1e-6)
