import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, collision_grid_map
from freespace.grid.plane import fence_depth_f32, fit_fence_plane, local_slopes, plane_relative_depth

SPEC = GridSpec()


def plane_cloud(a, b, c, rng, n=40_000):
    """Points on z = a + b x + c y over the whole grid, plus a floor-like steep plane and clutter."""
    x = rng.uniform(-0.75, 0.75, n)
    y = rng.uniform(-0.5, 0.5, n)
    fence = np.stack([x, y, a + b * x + c * y], axis=1)
    yf = rng.uniform(0.3, 0.5, n // 4)  # floor: z changes fast with y
    xf = rng.uniform(-0.75, 0.75, n // 4)
    floor = np.stack([xf, yf, 0.3 + 3.0 * (0.5 - yf)], axis=1)
    clutter = rng.uniform([-0.75, -0.5, 0.3], [0.75, 0.5, 2.0], (n // 20, 3))
    return np.concatenate([fence, floor, clutter])


@pytest.mark.parametrize("a, b, c", [(1.0, 0.0, 0.0), (0.7, 0.2, 0.35), (1.4, -0.25, -0.1), (0.5, 0.1, 0.55)])
def test_recovers_a_tilted_fence_plane_beside_floor_and_clutter(a, b, c):
    cgm = collision_grid_map(plane_cloud(a, b, c, np.random.default_rng(0)), SPEC)
    plane = fit_fence_plane(cgm, SPEC)
    assert plane.a == pytest.approx(a, abs=0.005)
    assert plane.b == pytest.approx(b, abs=0.01) and plane.c == pytest.approx(c, abs=0.01)
    assert plane.support > 0.6 * plane.cells


def fence_before_a_cow(d, rng, n=60_000):
    """Three rails across the view and two posts at depth d, a cow's flank 0.6 m behind them with more cells
    than the fence (hidden where the fence is in front), and the alley floor at the bottom."""
    x = rng.uniform(-0.75, 0.75, n)
    y = rng.uniform(-0.5, 0.5, n)
    rail = np.zeros(n, bool)
    for yc in (-0.3, 0.0, 0.25):
        rail |= np.abs(y - yc) <= 0.035
    fence = (rail | (np.abs(np.abs(x) - 0.55) <= 0.05)) & (y < 0.35)
    flank = ~fence & (np.abs(x) <= 0.45) & (y < 0.35)
    floor = y >= 0.35
    z = np.where(fence, d, np.where(flank, d + 0.6 + 0.2 * x**2, d + 0.05 - 3.0 * (y - 0.35)))
    keep = fence | flank | floor
    return np.stack([x[keep], y[keep], z[keep]], axis=1), int(fence.sum()), int(flank.sum())


def test_picks_the_fence_over_a_larger_cow_behind_it():
    """The largest vote is the cow; the rows and columns the fence spans, with the cow behind it, win."""
    cloud, n_fence, n_flank = fence_before_a_cow(0.8, np.random.default_rng(3))
    assert n_flank > n_fence
    cgm = collision_grid_map(cloud, SPEC)
    largest_vote = fit_fence_plane(cgm, SPEC, candidates=1)
    assert largest_vote.a == pytest.approx(1.4, abs=0.02)
    for backend in ("native", "reference"):
        plane = fit_fence_plane(cgm, SPEC, backend=backend)
        assert plane.a == pytest.approx(0.8, abs=0.005)
        assert abs(plane.b) < 0.01 and abs(plane.c) < 0.01


def test_local_slopes_by_hand():
    cgm = np.zeros(SPEC.shape, np.float32)
    cgm[0, 10:13, 20:23] = 1
    cgm[1, 10:13, 20:23] = 1.0 + 0.02 * np.arange(3)[:, None] + 0.005 * np.arange(3)[None, :]
    cgm[0, 30, 40:60] = 1  # a rail one cell high
    cgm[1, 30, 40:60] = 0.8
    gx, gy = local_slopes(cgm, SPEC)
    assert gy[11, 21] == pytest.approx(2.0) and gx[11, 21] == pytest.approx(0.5)  # central
    assert gy[10, 21] == pytest.approx(2.0) and gx[11, 22] == pytest.approx(0.5)  # one-sided at the edges
    assert gx[30, 50] == 0 and np.isnan(gy[30, 50])  # no neighbour above or below: no dz/dy
    assert np.isnan(gx[50, 50]) and np.isnan(gy[50, 50])  # empty


def test_relative_depth_of_a_block_in_front():
    cgm = collision_grid_map(plane_cloud(1.0, 0.1, 0.2, np.random.default_rng(1)), SPEC)
    plane = fit_fence_plane(cgm, SPEC)
    cgm[0, 40:50, 70:80] = 12
    cgm[1, 40:50, 70:80] = plane.grid_depth(SPEC)[40:50, 70:80] - 0.12  # a head 12 cm out
    rel = plane_relative_depth(cgm, SPEC, plane)
    assert rel.dtype == np.float32 and rel.shape == SPEC.shape[1:]
    np.testing.assert_allclose(rel[40:50, 70:80], -0.12, atol=1e-5)
    assert np.all(rel[cgm[0] == 0] == 0)


def test_empty_and_wrong_shape():
    empty = np.zeros(SPEC.shape, np.float32)
    assert fit_fence_plane(empty, SPEC) is None
    assert not plane_relative_depth(empty, SPEC).any()
    with pytest.raises(FreespaceInputError, match="shape"):
        fit_fence_plane(np.zeros((2, 5, 5), np.float32), SPEC)


def test_deterministic():
    cgm = collision_grid_map(plane_cloud(0.9, 0.05, 0.3, np.random.default_rng(2)), SPEC)
    assert fit_fence_plane(cgm, SPEC) == fit_fence_plane(cgm.copy(), SPEC)


def assert_same_plane(native, reference, context):
    """The C++ fit and the NumPy oracle: the same candidate, the same support, the plane equal to rounding."""
    assert (native is None) == (reference is None), context
    if native is None:
        return
    assert (native.support, native.cells) == (reference.support, reference.cells), context
    for got, want in ((native.a, reference.a), (native.b, reference.b), (native.c, reference.c)):
        assert got == pytest.approx(want, abs=1e-10), context


def fence_between_a_column_and_a_cow(d, rng, n=80_000):
    """Three rails and a post at depth d, a building's column 40 cm wide 30 cm in front of them over the whole
    height, and a cow's flank 0.5 m behind: the column and the flank each get more votes than the fence."""
    x = rng.uniform(-0.75, 0.75, n)
    y = rng.uniform(-0.5, 0.5, n)
    column = np.abs(x + 0.35) <= 0.2
    rail = np.zeros(n, bool)
    for yc in (-0.35, -0.1, 0.15):
        rail |= np.abs(y - yc) <= 0.02
    fence = (rail | (np.abs(x - 0.6) <= 0.03)) & ~column
    flank = ~fence & ~column & (np.abs(x - 0.25) <= 0.3)
    z = np.where(column, d - 0.3, np.where(fence, d, d + 0.5))
    keep = column | fence | flank
    return np.stack([x[keep], y[keep], z[keep]], axis=1)


def test_more_candidates_find_the_fence_between_clutter_in_front_and_a_cow_behind():
    """With two candidates the vote offers the column and the flank, and the flank wins; eight reach the fence,
    which the selection picks (CGMNetConfig.plane_candidates)."""
    cgm = collision_grid_map(fence_between_a_column_and_a_cow(1.0, np.random.default_rng(4)), SPEC)
    for backend in ("native", "reference"):
        assert fit_fence_plane(cgm, SPEC, candidates=2, backend=backend).a == pytest.approx(1.5, abs=0.01)
        plane = fit_fence_plane(cgm, SPEC, candidates=8, backend=backend)
        assert plane.a == pytest.approx(1.0, abs=0.005) and abs(plane.b) < 0.01 and abs(plane.c) < 0.01
    np.testing.assert_allclose(fence_depth_f32(cgm, SPEC, None, 8), 1.0, atol=0.01)
    np.testing.assert_allclose(fence_depth_f32(cgm, SPEC, None, 2), 1.5, atol=0.02)
    with pytest.raises(FreespaceInputError, match="candidates must be an integer"):
        fence_depth_f32(cgm, SPEC, None, 2.5)


def test_native_fit_picks_the_reference_plane():
    """The C++ fit and the NumPy oracle vote on the same residuals and refine alike: the same plane."""
    rng = np.random.default_rng(5)
    for trial in range(12):
        if trial % 3 == 0:  # a sparse, cluttered map with no dominant plane: ties and near-ties
            cloud = rng.uniform([-0.75, -0.5, 0.3], [0.75, 0.5, 2.0], (int(rng.integers(5, 400)), 3))
        else:
            a, b, c = rng.uniform(0.45, 1.5), rng.uniform(-0.28, 0.28), rng.uniform(-0.7, 0.7)
            cloud = plane_cloud(a, b, c, rng, n=int(rng.integers(300, 30_000)))
        cgm = collision_grid_map(cloud, SPEC)
        native = fit_fence_plane(cgm, SPEC, backend="native")
        assert_same_plane(native, fit_fence_plane(cgm, SPEC, backend="reference"), trial)
        for options in ({"candidates": 1}, {"max_slope_x": np.inf, "max_slope_y": np.inf}, {"max_votes": 97}):
            native = fit_fence_plane(cgm, SPEC, backend="native", **options)
            assert_same_plane(native, fit_fence_plane(cgm, SPEC, backend="reference", **options), (trial, options))
    with pytest.raises(FreespaceInputError, match="backend"):
        fit_fence_plane(cgm, SPEC, backend="gpu")


@pytest.mark.parametrize("shape", ["row", "column", "diagonal", "few", "one cell"])
def test_native_fit_on_maps_with_no_plane_to_fit(shape):
    """Cells on one line (a rail one cell high, a lone post), fewer than 3 cells: no least squares is possible
    and the vote's plane stays, in C++ as in NumPy; a grid of another size and place too."""
    spec = GridSpec(x_min=-0.2, x_max=0.3, y_min=0.0, y_max=0.2, resolution=0.02)
    cgm = np.zeros(spec.shape, np.float32)
    h, w = spec.shape[1:]
    cells = {
        "row": [(4, j) for j in range(w)],
        "column": [(i, 7) for i in range(h)],
        "diagonal": [(i, i) for i in range(min(h, w))],
        "few": [(2, 3), (5, 9)],
        "one cell": [(0, 0)],
    }[shape]
    for i, j in cells:
        cgm[0, i, j] = 3.0
        cgm[1, i, j] = 0.9 + 0.01 * j
    native = fit_fence_plane(cgm, spec, backend="native")
    assert_same_plane(native, fit_fence_plane(cgm, spec, backend="reference"), shape)
    assert native.cells == len(cells) and native.support >= 1


@pytest.mark.parametrize("hw", [(1, 40), (40, 1), (2, 2), (3, 17), (17, 3)])
def test_native_fit_on_thin_grids(hw):
    """Grids one to three cells thick: the C++ slopes at the border (a NaN frame around the map) and its
    surface and neighbour masks give the NumPy oracle's plane, with steep cells that must be left out."""
    h, w = hw
    spec = GridSpec(x_min=0.0, x_max=w * 0.02, y_min=-0.1, y_max=-0.1 + h * 0.02, resolution=0.02)
    rng = np.random.default_rng(h * 100 + w)
    for trial in range(6):
        cgm = np.zeros(spec.shape, np.float32)
        occupied = rng.random((h, w)) < 0.8
        occupied.flat[:3] = True
        cgm[0][occupied] = rng.integers(1, 5, int(occupied.sum()))
        xs, ys = spec.cell_centers()
        depth = 0.9 + 0.1 * xs[None, :] - 0.2 * ys[:, None] + np.zeros((h, w))
        steep = rng.random((h, w)) < 0.2  # 5-15 cm steps: local slopes beyond the limits
        depth = depth + steep * rng.uniform(0.05, 0.15, (h, w))
        cgm[1][occupied] = depth[occupied]
        native = fit_fence_plane(cgm, spec, backend="native")
        assert_same_plane(native, fit_fence_plane(cgm, spec, backend="reference"), (hw, trial))
        assert native.cells == int(occupied.sum())


def test_fence_depth_f32_is_the_fit_s_plane_depth():
    """One C++ call gives float32 of fit_fence_plane's plane depth at the cell centres, bit for bit; zeros for an
    empty map; a clear error for a bad depth or shape."""
    from freespace.grid.plane import fence_depth_f32

    rng = np.random.default_rng(11)
    for trial in range(6):
        a, b, c = rng.uniform(0.45, 1.5), rng.uniform(-0.28, 0.28), rng.uniform(-0.7, 0.7)
        cgm = collision_grid_map(plane_cloud(a, b, c, rng, n=int(rng.integers(300, 20_000))), SPEC)
        want = fit_fence_plane(cgm, SPEC).grid_depth(SPEC).astype(np.float32)
        got = fence_depth_f32(cgm, SPEC)
        assert got.dtype == np.float32 and got.shape == SPEC.shape[1:]
        np.testing.assert_array_equal(got, want, err_msg=str(trial))
    assert not fence_depth_f32(np.zeros(SPEC.shape, np.float32), SPEC).any()
    cgm[1][cgm[0] > 0] = np.nan
    with pytest.raises(FreespaceInputError, match="not finite"):
        fence_depth_f32(cgm, SPEC)
    with pytest.raises(FreespaceInputError, match="shape"):
        fence_depth_f32(cgm[:, 1:], SPEC)


def test_floor_cells_by_hand():
    """A column of cells whose depth falls 2 cm a row (dz/dy = -2, a floor seen from above), one rising 2 cm a
    row (+2: not floor), one falling 1 cm a row (-1: steeper than a fence, not a floor), and a lone cell."""
    from freespace.grid.plane import FLOOR_BEHIND_M, floor_cells, reference_depth

    spec = GridSpec(x_min=0.0, x_max=0.05, y_min=0.0, y_max=0.06, resolution=0.01)  # 6 rows, 5 columns
    cgm = np.zeros(spec.shape, np.float32)
    rows = np.arange(6)
    cgm[0][:, 0] = cgm[0][:, 1] = cgm[0][:, 2] = 3
    cgm[1][:, 0] = 1.5 - 0.02 * rows
    cgm[1][:, 1] = 1.0 + 0.02 * rows
    cgm[1][:, 2] = 1.2 - 0.01 * rows
    cgm[0, 3, 4], cgm[1, 3, 4] = 2, 0.9  # no neighbour along y: no slope, not floor
    want = np.zeros(spec.shape[1:], bool)
    want[:, 0] = True  # every row, the first and last by their one-sided difference
    np.testing.assert_array_equal(floor_cells(cgm, spec), want)
    assert not floor_cells(cgm, spec, floor_slope=2.5).any()
    assert floor_cells(cgm, spec, floor_slope=0.5)[:, 2].all()
    plane = fit_fence_plane(cgm, spec)
    ref = reference_depth(cgm, spec, plane, 1.3)
    np.testing.assert_array_equal(ref[:, 0], cgm[1][:, 0].astype(np.float64) - FLOOR_BEHIND_M)
    np.testing.assert_array_equal(ref[:, 1:], plane.grid_depth(spec)[:, 1:])
    np.testing.assert_array_equal(reference_depth(cgm, spec, plane), plane.grid_depth(spec))
    assert not reference_depth(np.zeros(spec.shape, np.float32), spec, None, 1.3).any()


def test_fence_depth_f32_refers_the_floor_as_numpy_does():
    """The C++ call's floor-like cells are the NumPy ones, bit for bit, on maps with a floor and clutter."""
    from freespace.grid.plane import fence_depth_f32, reference_depth

    rng = np.random.default_rng(12)
    floors = 0
    for trial in range(6):
        a, b, c = rng.uniform(0.45, 1.5), rng.uniform(-0.28, 0.28), rng.uniform(-0.1, 0.6)
        cgm = collision_grid_map(plane_cloud(a, b, c, rng, n=int(rng.integers(2_000, 30_000))), SPEC)
        for slope in (1.3, 2.5):
            want = reference_depth(cgm, SPEC, fit_fence_plane(cgm, SPEC), slope).astype(np.float32)
            got = fence_depth_f32(cgm, SPEC, slope)
            np.testing.assert_array_equal(got, want, err_msg=f"{trial} {slope}")
            floors += int((got != fence_depth_f32(cgm, SPEC)).sum())
    assert floors > 1000  # the floor of plane_cloud (dz/dy = -3) is there to refer


def test_lsq_plane_by_hand():
    from freespace.grid.plane import lsq_plane

    x = np.array([0.0, 1.0, 0.0, 1.0, 0.5])
    y = np.array([0.0, 0.0, 1.0, 1.0, 0.5])
    a, b, c = lsq_plane(x, y, 2.0 + 0.5 * x - 0.25 * y)
    assert (a, b, c) == pytest.approx((2.0, 0.5, -0.25), abs=1e-12)
    # a saddle: corners 0.1 above and below z = 1 by turns; the best plane is z = 1, level
    a, b, c = lsq_plane(x[:4], y[:4], np.array([1.1, 0.9, 0.9, 1.1]))
    assert (a, b, c) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    # one corner 0.4 up: normal equations by hand give a = 0.9, b = c = 0.2 (residuals +0.1, -0.1, -0.1, +0.1)
    a, b, c = lsq_plane(x[:4], y[:4], np.array([1.0, 1.0, 1.0, 1.4]))
    assert (a, b, c) == pytest.approx((0.9, 0.2, 0.2), abs=1e-12)
    assert lsq_plane(x[:2], y[:2], x[:2]) is None  # two cells
    assert lsq_plane(np.arange(5.0), 2 * np.arange(5.0), np.ones(5)) is None  # on one line


def test_fit_refuses_bad_options_and_depths():
    cgm = collision_grid_map(plane_cloud(0.9, 0.05, 0.3, np.random.default_rng(2), n=5000), SPEC)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(FreespaceInputError, match="max_votes"):
            fit_fence_plane(cgm, SPEC, max_votes=bad)
    broken = cgm.copy()
    broken[1][broken[0] > 0] = np.where(np.arange(int((broken[0] > 0).sum())) == 7, np.nan, 1.0)
    for backend in ("native", "reference"):
        with pytest.raises(FreespaceInputError, match="not finite"):
            fit_fence_plane(broken, SPEC, backend=backend)


def test_native_fit_plane_checks_its_arrays():
    from freespace import _native

    depth = np.ones((3, 4))
    occupied = np.ones((3, 4), np.uint8)
    xs, ys = np.arange(4.0), np.arange(3.0)
    slopes = np.array([0.0])
    corners = np.zeros(8)
    args = (0.02, 16, 0.6, 0.8, 1.3, 0.03, 0.7, 8, 1.0)
    assert _native.fit_plane(depth, occupied, xs, ys, slopes, slopes, corners, *args)[4] == 12
    assert _native.fit_plane(depth, 0 * occupied, xs, ys, slopes, slopes, corners, *args) is None
    with pytest.raises(ValueError, match="one entry per column"):
        _native.fit_plane(depth, occupied, ys, xs, slopes, slopes, corners, *args)
    with pytest.raises(ValueError, match="shape of depth"):
        _native.fit_plane(depth, occupied[:2], xs, ys, slopes, slopes, corners, *args)
    with pytest.raises(TypeError):
        _native.fit_plane(depth.astype(np.float32), occupied, xs, ys, slopes, slopes, corners, *args)
    with pytest.raises(ValueError, match="corners"):
        _native.fit_plane(depth, occupied, xs, ys, slopes, slopes, corners[:6], *args)
    with pytest.raises(ValueError, match="max_votes"):
        _native.fit_plane(depth, occupied, xs, ys, slopes, slopes, corners, 0.02, 0, *args[2:])
    with pytest.raises(ValueError, match="C-contiguous"):
        _native.fit_plane(np.ones((4, 3)).T, np.ones((4, 3), np.uint8).T, xs, ys, slopes, slopes, corners, *args)


def test_native_vote_arrays_equal_the_reference():
    """Per pair of adjacent bins, the best votes and the slope that gives them: C++ and NumPy alike."""
    from freespace.grid.plane import _vote

    rng = np.random.default_rng(8)
    x, y = rng.uniform(-0.75, 0.75, 500), rng.uniform(-0.5, 0.5, 500)
    z = np.where(rng.random(500) < 0.6, 1.0 + 0.1 * x - 0.2 * y, rng.uniform(0.4, 2.0, 500))
    b, c = np.linspace(-0.3, 0.3, 7), np.linspace(-0.8, 0.8, 9)
    lo, n_bins = -1.0, 200
    native = _vote(x, y, z, b, c, lo, n_bins, 0.02, "native")
    reference = _vote(x, y, z, b, c, lo, n_bins, 0.02, "reference")
    np.testing.assert_array_equal(native[0], reference[0])
    np.testing.assert_array_equal(native[1], reference[1])
    k = int(np.argmax(native[0]))
    assert native[0][k] >= 300 and (native[1][k] // len(c), native[1][k] % len(c)) == (4, 3)  # b = 0.1, c = -0.2


def test_native_vote_refuses_what_it_cannot_bin():
    from freespace import _native

    v = np.array([0.1, 0.2, 0.3])
    slopes = np.array([0.0, 0.1])
    votes, slope = _native.plane_vote(v, v, 1.0 + 0.1 * v, slopes, slopes, 0.0, 0.02, 200)  # z = 1 + 0.1 x
    assert votes.shape == slope.shape == (199,) and votes.dtype == slope.dtype == np.int64
    assert votes.max() == 3 and slope.min() >= 0 and slope.max() <= 3  # all three cells on one plane
    with pytest.raises(ValueError, match="same length"):
        _native.plane_vote(v, v[:2], v, slopes, slopes, 0.0, 0.02, 200)
    with pytest.raises(ValueError, match="outside the bins"):
        _native.plane_vote(v, v, v + 10.0, slopes, slopes, 0.0, 0.02, 200)  # residual beyond the last bin
    with pytest.raises(ValueError, match="outside the bins"):
        _native.plane_vote(v, v, np.array([0.1, np.nan, 0.3]), slopes, slopes, 0.0, 0.02, 200)
    with pytest.raises(ValueError, match="bin_m"):
        _native.plane_vote(v, v, v, slopes, slopes, 0.0, 0.0, 200)
    with pytest.raises(ValueError, match="n_bins"):
        _native.plane_vote(v, v, v, slopes, slopes, 0.0, 0.02, 1)
    with pytest.raises(TypeError):
        _native.plane_vote(v.astype(np.float32), v, v, slopes, slopes, 0.0, 0.02, 200)
    with pytest.raises(ValueError, match="contiguous"):
        _native.plane_vote(np.zeros(6)[::2], v, v, slopes, slopes, 0.0, 0.02, 200)
