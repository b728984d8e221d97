"""The native kernel against the NumPy reference, and both against maps written down by hand."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.grid import Accumulator, GridSpec, collision_grid_map, collision_grid_maps, depth_to_cgm
from freespace.grid.reference import reference_depth_points

BACKENDS = ("native", "reference")


def assert_same(a: np.ndarray, b: np.ndarray) -> None:
    """Counts exactly equal, mean depths to 1e-6 relative (in practice they are bit-identical)."""
    assert a.shape == b.shape and a.dtype == b.dtype == np.float32
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_allclose(a[1], b[1], rtol=1e-6, atol=0)


# --- hand-worked cases ------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_hand_worked_small_cloud(backend):
    spec = GridSpec(x_min=0, x_max=0.04, y_min=0, y_max=0.03, z_min=0, z_max=2, resolution=0.01)
    pts = np.array(
        [
            [0.005, 0.005, 1.0],  # cell (iy 0, ix 0)
            [0.009, 0.001, 2.0],  # same cell: mean 1.5
            [0.035, 0.025, 0.5],  # last cell (2, 3)
            [0.010, 0.000, 0.7],  # exactly on the x edge: ix = 1
            [0.040, 0.010, 1.0],  # x == x_max: out
            [0.010, 0.030, 1.0],  # y == y_max: out
            [0.010, 0.010, 0.0],  # z == z_min: out
            [0.010, 0.010, 2.0],  # z == z_max: in, cell (1, 1)
            [np.nan, 0.01, 1.0],  # NaN: dropped
            [0.01, 0.01, np.inf],  # inf: dropped
            [-1e-12, 0.01, 1.0],  # just below x_min: out
        ]
    )
    cgm = collision_grid_map(pts, spec, backend=backend)
    count = np.zeros((3, 4))
    mean = np.zeros((3, 4))
    count[0, 0], mean[0, 0] = 2, 1.5
    count[2, 3], mean[2, 3] = 1, 0.5
    count[0, 1], mean[0, 1] = 1, 0.7
    count[1, 1], mean[1, 1] = 1, 2.0
    np.testing.assert_array_equal(cgm[0], count)
    np.testing.assert_allclose(cgm[1], mean, rtol=1e-7)
    # the nearest point of each cell: (0, 0) holds z = 1.0 and 2.0, the others one point each
    nearest = collision_grid_map(pts, GridSpec(**spec.to_dict(), cell_depth="nearest"), backend=backend)
    np.testing.assert_array_equal(nearest[0], count)
    want = mean.copy()
    want[0, 0] = 1.0
    np.testing.assert_allclose(nearest[1], want, rtol=1e-7)


@pytest.mark.parametrize("backend", BACKENDS)
def test_accumulator_nearest_over_two_clouds_is_the_cgm_of_both(backend):
    spec = GridSpec(cell_depth="nearest")
    rng = np.random.default_rng(3)
    a = rng.uniform([-0.8, -0.6, 0.0], [0.8, 0.6, 2.2], (5000, 3))
    b = rng.uniform([-0.8, -0.6, 0.0], [0.8, 0.6, 2.2], (5000, 3)).astype(np.float32)
    acc = Accumulator(spec, backend)
    acc.add_points(a)
    acc.add_points(b)
    both = collision_grid_map(np.concatenate([a, b.astype(np.float64)]), spec, backend)
    np.testing.assert_array_equal(acc.finalize(), both)
    assert np.isinf(acc.min_z[acc.count == 0]).all() and (both[1][both[0] == 0] == 0).all()
    # the same accumulator read as a mean map
    mean = Accumulator(GridSpec(), backend)
    mean.add_points(a)
    mean.add_points(b)
    np.testing.assert_array_equal(mean.min_z, acc.min_z)
    assert_same(mean.finalize(), collision_grid_map(np.concatenate([a, b.astype(np.float64)]), backend=backend))


@pytest.mark.parametrize("backend", BACKENDS)
def test_shape_dtype_and_empty(backend):
    cgm = collision_grid_map(np.zeros((0, 3)), backend=backend)
    assert cgm.shape == (2, 100, 150) and cgm.dtype == np.float32
    assert not cgm.any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_channel_layout_h_along_y(backend):
    # A point at x = +0.705 (right), y = -0.445 (up) lands near the top-right corner: row 5, column 145.
    cgm = collision_grid_map(np.array([[0.705, -0.445, 1.0]]), backend=backend)
    assert cgm[0, 5, 145] == 1 and cgm[0].sum() == 1
    assert cgm[1, 5, 145] == pytest.approx(1.0)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((5, 4)),
        np.zeros((5, 3), dtype=np.int32),
        np.zeros((5, 3), dtype=np.float16),
        np.zeros(3),
        [[0.0, 0.0, 1.0]],
    ],
)
def test_rejects_bad_points(bad):
    with pytest.raises(FreespaceInputError, match="points"):
        collision_grid_map(bad)


def test_rejects_unknown_backend():
    with pytest.raises(FreespaceInputError, match="backend"):
        collision_grid_map(np.zeros((1, 3)), backend="cuda")


# --- property tests: native == reference ------------------------------------------------------------------

finite = st.floats(allow_nan=True, allow_infinity=True, width=64)
SPECS = st.sampled_from(
    [
        GridSpec(),
        GridSpec(x_min=-1, x_max=1, y_min=-0.5, y_max=0.5, z_min=0.2, z_max=3, resolution=0.05),
        GridSpec(x_min=0, x_max=0.03, y_min=-0.02, y_max=0, z_min=-1, z_max=1, resolution=0.01),
        GridSpec(x_min=-3.0, x_max=3.0, y_min=-2.0, y_max=2.0, z_min=0, z_max=10, resolution=0.1),
        GridSpec(cell_depth="nearest"),
        GridSpec(x_min=0, x_max=0.03, y_min=-0.02, y_max=0, z_min=-1, z_max=1, resolution=0.01, cell_depth="nearest"),
    ]
)


def _cloud(draw, n, dtype, spec):
    """Points near and on cell edges and limits, plus NaN, inf and huge values."""
    res = spec.resolution
    kinds = draw(hnp.arrays(np.int8, (n, 3), elements=st.integers(0, 5)))
    u = draw(hnp.arrays(np.float64, (n, 3), elements=st.floats(-1.2, 1.2)))
    lo = np.array([spec.x_min, spec.y_min, spec.z_min])
    hi = np.array([spec.x_max, spec.y_max, spec.z_max])
    inside = lo + (u * 0.5 + 0.5) * (hi - lo)
    edges = lo + np.round((u * 0.5 + 0.5) * (hi - lo) / res) * res  # exactly on cell edges
    specials = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0])
    pts = np.where(kinds < 3, inside, edges)
    pts = np.where(kinds == 4, lo, pts)
    pts = np.where(kinds == 5, hi, pts)
    spec_mask = draw(hnp.arrays(np.int8, (n, 3), elements=st.integers(0, 9))) == 0
    pick = draw(hnp.arrays(np.int8, (n, 3), elements=st.integers(0, len(specials) - 1)))
    pts = np.where(spec_mask, specials[pick], pts)
    with np.errstate(over="ignore"):  # 1e300 becomes inf in float32, on purpose
        return pts.astype(dtype)


@st.composite
def clouds(draw):
    spec = draw(SPECS)
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    n = draw(st.integers(0, 400))
    return _cloud(draw, n, dtype, spec), spec


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(clouds())
def test_native_matches_reference_on_edges_and_specials(case):
    pts, spec = case
    assert_same(collision_grid_map(pts, spec, "native"), collision_grid_map(pts, spec, "reference"))


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float64, st.tuples(st.integers(0, 200), st.just(3)), elements=finite), SPECS)
def test_native_matches_reference_on_arbitrary_floats(pts, spec):
    assert_same(collision_grid_map(pts, spec, "native"), collision_grid_map(pts, spec, "reference"))


@settings(max_examples=40, deadline=None)
@given(clouds(), st.integers(1, 3))
def test_non_contiguous_input(case, step):
    pts, spec = case
    wide = np.zeros((len(pts) * step, 5), dtype=pts.dtype)
    wide[::step, 1:4] = pts
    view = wide[::step, 1:4]
    assert not view.flags.c_contiguous or len(pts) <= 1
    assert_same(collision_grid_map(view, spec, "native"), collision_grid_map(pts, spec, "reference"))
    fortran = np.asfortranarray(pts)
    assert_same(collision_grid_map(fortran, spec, "native"), collision_grid_map(pts, spec, "reference"))


def test_bit_identical_on_a_big_random_cloud():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-1, -0.7, -0.5], [1, 0.7, 2.5], size=(200_000, 3))
    for dtype in (np.float32, np.float64):
        a = collision_grid_map(pts.astype(dtype), backend="native")
        b = collision_grid_map(pts.astype(dtype), backend="reference")
        np.testing.assert_array_equal(a, b)
        assert a[0].sum() > 0


def test_huge_coordinates_never_count_and_never_crash():
    pts = np.array([[1e308, 1e308, 1.0], [-1e308, 0, 1.0], [0, 0, 1e308], [0.0, 0.0, 1.0]])
    for backend in BACKENDS:
        cgm = collision_grid_map(pts, backend=backend)
        assert cgm[0].sum() == 1 and cgm[0, 50, 75] == 1


# --- depth images -----------------------------------------------------------------------------------------


def _scene_depth(h=120, w=160, seed=0):
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:h, 0:w]
    d = (900 + 300 * np.sin(u / 20) + 200 * np.cos(v / 15)).astype(np.uint16)
    d[rng.random((h, w)) < 0.1] = 0
    return d


@pytest.mark.parametrize("stride", [1, 2, 3])
@pytest.mark.parametrize("cell_depth", ["mean", "nearest"])
def test_depth_native_matches_reference(stride, cell_depth):
    intr = PinholeIntrinsics(140.0, 140.0, 79.5, 59.5, 160, 120)
    spec = GridSpec(cell_depth=cell_depth)
    for depth in (_scene_depth(), np.random.default_rng(1).integers(0, 4000, (120, 160)).astype(np.uint16)):
        a = depth_to_cgm(depth, intr, spec, stride=stride)
        b = depth_to_cgm(depth, intr, spec, stride=stride, backend="reference")
        assert_same(a, b)
        np.testing.assert_array_equal(a, b)
        assert a[0].sum() > 0


def test_depth_equals_cloud_path():
    intr = PinholeIntrinsics(140.0, 140.0, 79.5, 59.5, 160, 120)
    depth = _scene_depth()
    pts = reference_depth_points(depth, intr, 0.001)
    np.testing.assert_array_equal(depth_to_cgm(depth, intr), collision_grid_map(pts))


def test_depth_hand_worked():
    # 2x2 image, principal point at pixel (0, 0), fx = fy = 100: pixel (u=1, v=1) at 1 m -> x = y = 0.01 m.
    intr = PinholeIntrinsics(100.0, 100.0, 0.0, 0.0)
    depth = np.array([[1000, 0], [2500, 1000]], dtype=np.uint16)  # 2.5 m is beyond z_max
    spec = GridSpec(x_min=0, x_max=0.02, y_min=0, y_max=0.02, resolution=0.01)
    for backend in BACKENDS:
        cgm = depth_to_cgm(depth, intr, spec, backend=backend)
        np.testing.assert_array_equal(cgm[0], [[1, 0], [0, 1]])
        np.testing.assert_allclose(cgm[1], [[1, 0], [0, 1]])


def test_depth_errors():
    intr = PRESETS["d435-848x480"]
    with pytest.raises(FreespaceInputError, match="uint16"):
        depth_to_cgm(np.zeros((480, 848), dtype=np.float32), intr)
    with pytest.raises(FreespaceInputError, match="848x480"):
        depth_to_cgm(np.zeros((10, 10), dtype=np.uint16), intr)
    with pytest.raises(FreespaceInputError, match="depth_scale"):
        depth_to_cgm(np.zeros((480, 848), dtype=np.uint16), intr, depth_scale=0)
    with pytest.raises(FreespaceInputError, match="stride"):
        depth_to_cgm(np.zeros((480, 848), dtype=np.uint16), intr, stride=0)


def test_batch():
    rng = np.random.default_rng(2)
    clouds = [rng.uniform(-1, 2, (n, 3)) for n in (0, 10, 1000)]
    batch = collision_grid_maps(clouds)
    assert batch.shape == (3, 2, 100, 150) and batch.dtype == np.float32
    for cloud, cgm in zip(clouds, batch, strict=True):
        np.testing.assert_array_equal(cgm, collision_grid_map(cloud, backend="reference"))
    assert collision_grid_maps([]).shape == (0, 2, 100, 150)
    with pytest.raises(FreespaceInputError, match="cloud 1"):
        collision_grid_maps([clouds[1], np.zeros((3, 2))])


@pytest.mark.parametrize("scale", [0.001, 1 / 5000, 0.000123457, 1 / 256])
@pytest.mark.parametrize("z_range", [(0.0, 2.0), (0.5, 1.25), (-1.0, 0.3)])
def test_depth_every_raw_value_at_the_range_limits(scale, z_range):
    # Every raw value 0..65535 once, so that the native prefilter's integer interval is checked at its ends.
    depth = np.arange(65536, dtype=np.uint16).reshape(256, 256)
    intr = PinholeIntrinsics(1e6, 1e6, 127.5, 127.5)  # rays nearly parallel: x, y stay inside the grid
    spec = GridSpec(z_min=z_range[0], z_max=z_range[1])
    a = depth_to_cgm(depth, intr, spec, depth_scale=scale)
    b = depth_to_cgm(depth, intr, spec, depth_scale=scale, backend="reference")
    np.testing.assert_array_equal(a, b)
    z = np.arange(1, 65536) * scale
    assert a[0].sum() == np.count_nonzero((z > z_range[0]) & (z <= z_range[1]))
