"""The C++ core fed random and hostile input through every entry point of ``freespace._native`` and its Python
wrappers: a correct result (equal to the NumPy reference, or to torch, where there is one) or a clean Python
exception (FreespaceInputError from the wrappers; TypeError or ValueError from the extension), never a crash.

Inputs: shapes from 0 to huge (refused: broadcast views of 10^12 rows), every memory layout (transposed, negative
strides, slices, misaligned, read-only, big-endian, zero strides), dtypes the kernel reads and the ones it refuses
(float16, ints, bool, complex, object), NaN, inf, values on the grid's edges, grids and parameters at their limits.

Two profiles of the same properties: the fast one (``test_<name>``, 25 derandomised examples each, a few seconds
in all) runs in every test run; the long one (``test_<name>_long``, marker ``fuzz``, 1500 random examples each,
or ``FREESPACE_FUZZ_EXAMPLES``) runs with ``-m fuzz`` or ``FREESPACE_FUZZ=long``. ``scripts/sanitize.sh`` runs
the fast one under ASan and UBSan, ``scripts/sanitize.sh --fuzz-long`` both.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from freespace import _native
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.grid import Accumulator, GridSpec, collision_grid_map, collision_grid_maps, depth_to_cgm, reference
from freespace.grid.cgm import MAX_RAY_SLOPE, _grid_tuple
from freespace.grid.plane import _vote, fence_depth_f32, fit_fence_plane, reference_depth
from freespace.io.lzf import _python_decompress, lzf_compress, lzf_decompress
from freespace.models import NativeCGMNet, create_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")

LONG = os.environ.get("FREESPACE_FUZZ") == "long"
_COMMON = {"deadline": None, "database": None, "suppress_health_check": list(HealthCheck), "print_blob": True}
FAST = settings(max_examples=25, derandomize=True, **_COMMON)
LONG_PROFILE = settings(max_examples=int(os.environ.get("FREESPACE_FUZZ_EXAMPLES", "1500")), **_COMMON)


def fuzz(fast_examples: int | None = None, **strategies) -> Callable[[Callable], tuple[Callable, Callable]]:
    """The fast test of a property (``fast_examples``: more than the fast profile's, for a cheap property) and
    its long test (marker ``fuzz``, skipped unless selected)."""

    def make(prop: Callable) -> tuple[Callable, Callable]:
        profile = FAST if fast_examples is None else settings(FAST, max_examples=fast_examples)
        fast = profile(given(**strategies)(prop))
        long_run = LONG_PROFILE(given(**strategies)(prop))

        @pytest.mark.fuzz
        def long(request) -> None:
            if not (LONG or "fuzz" in (request.config.getoption("markexpr") or "")):
                pytest.skip("the long fuzz profile: run with -m fuzz or FREESPACE_FUZZ=long")
            long_run()

        return fast, long

    return make


# --- hostile arrays ---------------------------------------------------------------------------------------------

LAYOUTS = ("plain", "plain", "transposed", "reversed", "strided", "misaligned", "read-only", "big-endian", "broadcast")
#: dtypes the kernel never reads: the wrappers refuse them (or convert, where documented)
OTHER_DTYPES = (np.float16, np.int32, np.int64, np.uint16, np.uint8, np.bool_, np.complex128, np.longdouble, object)


def relayout(a: np.ndarray, layout: str) -> np.ndarray:
    """The same values as ``a`` in another memory layout ("broadcast": its first row repeated, zero strides)."""
    if a.ndim == 0:
        return a
    if layout == "transposed":
        return np.ascontiguousarray(a.T).T
    if layout == "reversed":
        flip = (slice(None, None, -1),) * a.ndim
        return np.ascontiguousarray(a[flip])[flip]
    if layout == "strided":
        wide = np.zeros((2 * a.shape[0], *a.shape[1:]), dtype=a.dtype)
        wide[::2] = a
        return wide[::2]
    if layout == "misaligned" and a.dtype.itemsize > 1 and a.dtype != object:
        raw = np.zeros(a.nbytes + a.dtype.itemsize, dtype=np.uint8)
        out = np.ndarray(a.shape, dtype=a.dtype, buffer=raw, offset=1)
        out[...] = a
        return out
    if layout == "read-only":
        b = a.copy()
        b.flags.writeable = False
        return b
    if layout == "big-endian" and a.dtype.itemsize > 1 and a.dtype.kind in "fiuc":
        return a.astype(a.dtype.newbyteorder(">"))
    if layout == "broadcast" and a.shape[0] > 0:
        return np.broadcast_to(a[:1], a.shape)
    return a


def cast(a: np.ndarray, dtype) -> np.ndarray:
    with np.errstate(all="ignore"):
        return a.astype(dtype)


def dense(a: np.ndarray, dtype) -> bool:
    """Whether the extension reads ``a`` as it is: exactly ``dtype`` in native byte order, C-contiguous, aligned."""
    return a.dtype == np.dtype(dtype) and a.dtype.isnative and a.flags.c_contiguous and a.flags.aligned


def outcome(fn: Callable[[], object], errors: tuple[type[BaseException], ...]) -> tuple[str, object]:
    """("ok", result) or ("error", exception) for one of ``errors``; anything else propagates and fails."""
    try:
        return "ok", fn()
    except errors as exc:
        return "error", exc


USER_ERRORS = (FreespaceInputError,)
NATIVE_ERRORS = (TypeError, ValueError)

# --- grids and clouds -------------------------------------------------------------------------------------------


@st.composite
def specs(draw) -> GridSpec:
    res = draw(st.sampled_from([0.01, 0.05, 0.25, 1e-4, 7.0]))
    shape = draw(
        st.sampled_from([(1, 1), (1, 20000), (20000, 1), (3, 17), (64, 65), (100, 150)])
        | st.tuples(st.integers(1, 40), st.integers(1, 40))
    )
    h, w = shape
    x_min = draw(st.sampled_from([-0.75, 0.0, -1e3, 3.3]))
    y_min = draw(st.sampled_from([-0.5, 0.0, 1e4]))
    z_min, z_max = draw(st.sampled_from([(0.0, 2.0), (-1.0, 1.0), (0.3, 0.30001), (0.0, 65.535), (-1e9, 1e9)]))
    return GridSpec(
        x_min=x_min,
        x_max=x_min + w * res,
        y_min=y_min,
        y_max=y_min + h * res,
        z_min=z_min,
        z_max=z_max,
        resolution=res,
        cell_depth=draw(st.sampled_from(["mean", "nearest"])),
    )


FLOATS = st.floats(allow_nan=True, allow_infinity=True)


def _specials(spec: GridSpec) -> np.ndarray:
    bounds = np.array([spec.x_min, spec.x_max, spec.y_min, spec.y_max, spec.z_min, spec.z_max])
    near = np.concatenate([bounds, np.nextafter(bounds, np.inf), np.nextafter(bounds, -np.inf)])
    wild = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, -1e300, 3.4e38, -3.4e38, 1e-310, 5e-324]
    return np.concatenate([near, wild])


@st.composite
def raw_clouds(draw, spec: GridSpec) -> np.ndarray:
    """(N, 3) float64 points around ``spec``'s region: inside, outside, on cell edges, and special values."""
    n = draw(st.sampled_from([0, 1, 2, 3, 63, 64, 65, 1023, 1024, 1025, 3000]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lo = np.array([spec.x_min, spec.y_min, spec.z_min])
    hi = np.array([spec.x_max, spec.y_max, spec.z_max])
    span = hi - lo
    pts = rng.uniform(lo - 0.2 * span, hi + 0.2 * span, (n, 3))
    on_edge = rng.random((n, 3)) < draw(st.sampled_from([0.0, 0.05, 0.5]))
    step = np.array([spec.resolution, spec.resolution, span[2] / 4])
    edges = lo + rng.integers(0, max(spec.width, spec.height, 4) + 1, (n, 3)) * step
    pts[on_edge] = edges[on_edge]
    special = rng.random((n, 3)) < draw(st.sampled_from([0.0, 0.01, 0.2]))
    pts[special] = rng.choice(_specials(spec), int(special.sum()))
    rows = draw(st.lists(st.tuples(FLOATS, FLOATS, FLOATS), max_size=3))
    if rows:
        pts = np.concatenate([pts, np.array(rows, dtype=np.float64)])
    return pts


@st.composite
def clouds(draw, spec: GridSpec) -> object:
    """What a user may pass as a cloud: mostly float32/float64 in any layout; other dtypes, shapes and types."""
    pts = draw(raw_clouds(spec))
    kind = draw(st.sampled_from(["f32", "f64", "f64", "other dtype", "shape", "list", "huge"]))
    if kind == "list":
        return pts.tolist()
    if kind == "shape":
        return draw(st.sampled_from([pts[:, :2], pts.reshape(-1), pts[None], np.zeros((4, 4))]))
    if kind == "huge":  # 10^12 points that are never there: zero strides, refused or not allocatable
        return np.broadcast_to(np.zeros(3, dtype=draw(st.sampled_from([np.float32, np.float64]))), (10**12, 3))
    dtype = {"f32": np.float32, "f64": np.float64}.get(kind) or draw(st.sampled_from(OTHER_DTYPES))
    return relayout(cast(pts, dtype), draw(st.sampled_from(LAYOUTS)))


def is_cloud(points: object) -> bool:
    return (
        isinstance(points, np.ndarray)
        and points.ndim == 2
        and points.shape[1] == 3
        and points.dtype.kind == "f"
        and points.dtype.itemsize in (4, 8)
    )


# --- CGMs of clouds ---------------------------------------------------------------------------------------------


@fuzz(data=st.data())
def _cgm_of_a_cloud(data):
    spec = data.draw(specs())
    points = data.draw(clouds(spec))
    if not is_cloud(points):
        with pytest.raises(FreespaceInputError):
            collision_grid_map(points, spec)
        return
    status, got = outcome(lambda: collision_grid_map(points, spec), (MemoryError,))
    if status == "error":  # only the 10^12-point view, which no one can copy
        assert points.shape[0] == 10**12
        return
    np.testing.assert_array_equal(got, reference.reference_cgm(points, spec))
    assert got.dtype == np.float32 and got.shape == spec.shape


test_cgm_of_a_cloud, test_cgm_of_a_cloud_long = _cgm_of_a_cloud


@fuzz(data=st.data())
def _accumulator_and_batch(data):
    spec = data.draw(specs().filter(lambda s: s.width * s.height <= 20000))
    frames = data.draw(st.lists(raw_clouds(spec), min_size=0, max_size=4))
    layouts = [data.draw(st.sampled_from(LAYOUTS)) for _ in frames]
    frames = [
        relayout(cast(f, data.draw(st.sampled_from([np.float32, np.float64]))), lay)
        for f, lay in zip(frames, layouts, strict=True)
    ]
    native, oracle = Accumulator(spec, "native"), Accumulator(spec, "reference")
    for f in frames:
        assert native.add_points(f) == oracle.add_points(f)
    np.testing.assert_array_equal(native.count, oracle.count)
    np.testing.assert_array_equal(native.sum_z, oracle.sum_z)
    np.testing.assert_array_equal(native.min_z, oracle.min_z)
    out = data.draw(
        st.sampled_from(["none", "plain", "transposed", "misaligned", "big-endian", "float64", "read-only", "shape"])
    )
    if out == "none":
        np.testing.assert_array_equal(native.finalize(), oracle.finalize())
    elif out in ("float64", "read-only", "shape"):
        bad = {"float64": np.zeros(spec.shape), "shape": np.zeros((2, spec.height + 1, spec.width), np.float32)}.get(
            out
        )
        if bad is None:
            bad = relayout(np.zeros(spec.shape, np.float32), "read-only")
        for acc in (native, oracle):
            with pytest.raises(FreespaceInputError, match="out must be"):
                acc.finalize(bad)
    else:
        given_out = [relayout(np.zeros(spec.shape, np.float32), out) for _ in range(2)]
        assert native.finalize(given_out[0]) is given_out[0]
        oracle.finalize(given_out[1])
        np.testing.assert_array_equal(given_out[0], given_out[1])
        np.testing.assert_array_equal(
            given_out[0], reference.reference_finalize(oracle.count, oracle.sum_z, oracle.min_z, spec.nearest)
        )
    batch = collision_grid_maps(frames, spec)
    assert batch.shape == (len(frames), *spec.shape)
    for f, cgm in zip(frames, batch, strict=True):
        np.testing.assert_array_equal(cgm, reference.reference_cgm(f, spec))


test_accumulator_and_batch, test_accumulator_and_batch_long = _accumulator_and_batch


# --- CGMs of depth images ---------------------------------------------------------------------------------------


@st.composite
def depth_images(draw, plain: bool = False) -> np.ndarray:
    """z16 images from empty to 240 x 320: random depths, holes, runs of no depth, narrow ranges; in other dtypes
    and layouts (not with ``plain``: uint16 values as int64)."""
    h, w = draw(st.sampled_from([(0, 0), (0, 5), (5, 0), (1, 1), (1, 70), (3, 4), (17, 65), (48, 64), (240, 320)]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    img = rng.integers(0, 65536, (h, w), dtype=np.int64)
    img[rng.random((h, w)) < draw(st.sampled_from([0.0, 0.3, 0.95]))] = 0  # no depth
    if draw(st.booleans()):  # narrow ranges of raw values, near the grid's depth limits
        img = np.where(img > 0, rng.integers(0, 2100, (h, w)), 0)
    if w >= 64 and draw(st.booleans()):
        img[:, : w // 2] = 0  # long runs the prefilter skips
    if plain:
        return img
    dtype = draw(st.sampled_from([np.uint16] * 4 + [np.int16, np.uint32, np.float32, np.int64]))
    return relayout(cast(img, dtype), draw(st.sampled_from(LAYOUTS)))


INTRINSIC_VALUES = {
    "fx": [0.5, 300.0, 1e6, 1e-9],
    "cx": [0.0, 2.0, 160.0, -1e6, 1e12],
}


@fuzz(data=st.data())
def _cgm_of_a_depth_image(data):
    spec = data.draw(specs().filter(lambda s: s.width * s.height <= 20000))
    depth = data.draw(depth_images())
    fx, fy = (data.draw(st.sampled_from(INTRINSIC_VALUES["fx"])) for _ in range(2))
    cx, cy = (data.draw(st.sampled_from(INTRINSIC_VALUES["cx"])) for _ in range(2))
    intrinsics = PinholeIntrinsics(fx=fx, fy=fy, cx=cx, cy=cy)
    scale = data.draw(st.sampled_from([0.001, 1e-4, 1.0, 1e-12, 1e7, 2e7, 0.0, -1.0, math.nan, math.inf]))
    stride = data.draw(st.sampled_from([1, 1, 2, 3, 64, 641, 2**31, 2**63 - 1, 2**64, 2**100, 0, -2]))
    rows, cols = depth.shape
    slopes = (-cx / fx, (cols - cx) / fx, -cy / fy, (rows - cy) / fy, 65535.0 * scale)
    valid = (
        depth.dtype.kind == "u"
        and depth.dtype.itemsize == 2
        and scale > 0
        and stride >= 1
        and all(abs(v) <= MAX_RAY_SLOPE for v in slopes)
    )
    native = outcome(lambda: depth_to_cgm(depth, intrinsics, spec, scale, stride), USER_ERRORS)
    oracle = outcome(lambda: depth_to_cgm(depth, intrinsics, spec, scale, stride, backend="reference"), USER_ERRORS)
    assert native[0] == oracle[0] == ("ok" if valid else "error"), (native, oracle)
    if valid:
        np.testing.assert_array_equal(native[1], oracle[1])
        acc = Accumulator(spec)
        acc.add_depth(depth, intrinsics, scale, stride)
        np.testing.assert_array_equal(acc.finalize(), oracle[1])


test_cgm_of_a_depth_image, test_cgm_of_a_depth_image_long = _cgm_of_a_depth_image


# --- the extension's entry points, called directly --------------------------------------------------------------
#
# Each example builds arguments the extension accepts, then spoils at most one of them (one array's layout, dtype
# or shape, or one number): the extension must refuse exactly the spoilt calls, with TypeError or ValueError, and
# give the reference's result for the others.

#: How an array argument is spoilt; the extension reads what ``dense`` (and the right shape) says it can.
SPOILERS = ("misaligned", "transposed", "reversed", "strided", "big-endian", "broadcast", "read-only", "dtype", "shape")
SPOIL_DTYPES = (np.float32, np.float64, np.float16, np.int32, np.uint32, np.uint16, np.uint8, np.bool_, np.int64)


def spoil(data, a: np.ndarray) -> np.ndarray:
    how = data.draw(st.sampled_from(SPOILERS))
    if how == "dtype":
        return cast(a, data.draw(st.sampled_from(SPOIL_DTYPES)))
    if how == "shape":
        return np.zeros((*a.shape[:-1], a.shape[-1] + 1), dtype=a.dtype) if a.ndim else a
    return relayout(a, how)


def readable(a: np.ndarray, shape: tuple[int, ...], dtype, writable: bool = False) -> bool:
    """Whether the extension reads (and, with ``writable``, writes) ``a`` as an array of ``shape`` and ``dtype``."""
    return (
        a.shape == shape
        and (a.size == 0 or dense(a, dtype))
        and a.dtype == np.dtype(dtype)
        and a.dtype.isnative
        and (a.flags.writeable or not writable)
    )


@st.composite
def grid_tuples(draw) -> tuple:
    """A grid tuple the kernel accepts: from a GridSpec, or extents that are not whole numbers of cells, bounds
    near the float64 limits, resolutions from subnormal to 1e300 (cells clamp to the grid)."""
    if draw(st.booleans()):
        return _grid_tuple(draw(specs().filter(lambda s: s.width * s.height <= 20000)))
    lo = [draw(st.sampled_from([-1.0, 0.0, 0.3, -1e300])) for _ in range(3)]
    span = [draw(st.sampled_from([0.5, 2.0, 1e300, 1e-9])) for _ in range(3)]
    res = draw(st.sampled_from([0.1, 0.37, 1e-300, 1e300, 5e-324]))
    w, h = draw(
        st.sampled_from([(1, 1), (7, 3), (1, 20000), (20000, 1)]) | st.tuples(st.integers(1, 40), st.integers(1, 40))
    )
    bounds = [v for pair in zip(lo, (a + b for a, b in zip(lo, span, strict=True)), strict=True) for v in pair]
    return (*bounds, res, w, h, draw(st.sampled_from([0, 1])))


def spoil_grid(data, g: tuple) -> tuple:
    i = data.draw(st.integers(0, 9))
    bad = {6: [0.0, -0.1, math.nan, math.inf], 7: [0, -1, 20001], 8: [0, -1, 20001], 9: [2, -1]}.get(i)
    g = list(g)
    if bad is None:  # a bound: not finite, or the pair's two ends equal
        g[i] = data.draw(st.sampled_from([math.nan, math.inf, -math.inf, g[i ^ 1]]))
    else:
        g[i] = data.draw(st.sampled_from(bad))
    return tuple(g)


def grid_ok(g: tuple) -> bool:
    x0, x1, y0, y1, z0, z1, res, w, h, nearest = g
    finite = all(math.isfinite(v) for v in (x0, x1, y0, y1, z0, z1, res))
    ordered = x0 < x1 and y0 < y1 and z0 < z1
    return finite and ordered and res > 0 and 1 <= w <= 20000 and 1 <= h <= 20000 and nearest in (0, 1)


def region(g: tuple):
    """A GridSpec-like view of a grid tuple, for the cloud strategies."""
    from types import SimpleNamespace

    x0, x1, y0, y1, z0, z1, res, w, h, _ = g
    return SimpleNamespace(
        x_min=x0, x_max=x1, y_min=y0, y_max=y1, z_min=z0, z_max=z1, resolution=res, width=w, height=h
    )


def tuple_reference(points: np.ndarray, g: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """count, sum_z, min_z of the kernel's contract for any valid grid tuple (the extents need not be whole
    numbers of cells: indices are clamped)."""
    x0, x1, y0, y1, z0, z1, res, w, h, _ = g
    p = np.asarray(points, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        keep = (p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1) & (p[:, 2] > z0) & (p[:, 2] <= z1)
    p = p[keep]
    with np.errstate(all="ignore"):
        ix = np.clip(np.floor((p[:, 0] - x0) / res), 0, w - 1).astype(np.int64)
        iy = np.clip(np.floor((p[:, 1] - y0) / res), 0, h - 1).astype(np.int64)
    flat = iy * w + ix
    count = np.bincount(flat, minlength=h * w).reshape(h, w)
    sum_z = np.bincount(flat, weights=p[:, 2], minlength=h * w).reshape(h, w)
    min_z = np.full(h * w, np.inf)
    np.minimum.at(min_z, flat, p[:, 2])
    return count, sum_z, min_z.reshape(h, w)


def _accumulators(h: int, w: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """count, sum_z, min_z as a caller leaves them after some frames (or fresh)."""
    count = rng.integers(0, 5, (h, w)).astype(np.uint32)
    return {"count": count, "sum_z": count * 0.75, "min_z": np.where(count > 0, 0.5, np.inf)}


def _check_binned(
    got: object,
    args: dict[str, np.ndarray],
    before: dict[str, np.ndarray],
    points: np.ndarray,
    g: tuple,
    finalized: bool,
) -> None:
    """An accepted binning call against the tuple reference: ``got`` the points binned; the CGM in ``out`` where the
    call ``finalized``, else the accumulators grown from their ``before`` copies by the points' count, z sum, z min."""
    count, sum_z, min_z = tuple_reference(points, g)
    assert got == count.sum()
    if finalized:
        np.testing.assert_array_equal(args["out"], reference.reference_finalize(count, sum_z, min_z, bool(g[9])))
    else:
        np.testing.assert_array_equal(args["count"], before["count"] + count)
        np.testing.assert_array_equal(args["sum_z"], before["sum_z"] + sum_z)
        np.testing.assert_array_equal(args["min_z"], np.minimum(before["min_z"], min_z))


@fuzz(fast_examples=100, data=st.data())
def _native_cgm_entry_points(data):
    which = data.draw(st.sampled_from(["cgm_points", "accumulate_points", "finalize"]))
    grid = data.draw(grid_tuples())
    w, h = grid[7], grid[8]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    args = {"points": cast(data.draw(raw_clouds(region(grid))), data.draw(st.sampled_from([np.float32, np.float64])))}
    args |= _accumulators(h, w, rng) | {"out": np.zeros((2, h, w), np.float32)}
    names = {"cgm_points": ["points", "out"], "accumulate_points": ["points", "count", "sum_z", "min_z"]}.get(
        which, ["count", "sum_z", "min_z", "out"]
    )
    spoilt = data.draw(st.sampled_from(["none", "none", "grid", *names]))
    if spoilt == "grid":
        grid = spoil_grid(data, grid)
    elif spoilt != "none":
        args[spoilt] = spoil(data, args[spoilt])
    before = {k: np.array(v) for k, v in args.items()}
    p = args["points"]
    ok = {
        "points": p.ndim == 2
        and p.shape[1:] == (3,)
        and p.dtype in (np.float32, np.float64)
        and readable(p, p.shape, p.dtype),
        "count": readable(args["count"], (h, w), np.uint32, writable=True),
        "sum_z": readable(args["sum_z"], (h, w), np.float64, writable=True),
        "min_z": readable(args["min_z"], (h, w), np.float64, writable=True),
        "out": readable(args["out"], (2, h, w), np.float32, writable=True),
    }
    expected = all(ok[n] for n in names) and (which == "finalize" or grid_ok(grid))
    if which == "finalize":
        nearest = data.draw(st.booleans())
        status, got = outcome(lambda: _native.finalize(*(args[n] for n in names), nearest), NATIVE_ERRORS)
    else:
        fn = getattr(_native, which)
        status, got = outcome(lambda: fn(args["points"], grid, *(args[n] for n in names[1:])), NATIVE_ERRORS)
    assert status == ("ok" if expected else "error"), (spoilt, status, got)
    if status == "error":
        for k, v in args.items():  # a refused call writes nothing
            np.testing.assert_array_equal(v, before[k])
        return
    if which == "finalize":
        want = reference.reference_finalize(before["count"], before["sum_z"], before["min_z"], nearest)
        np.testing.assert_array_equal(args["out"], want)
        return
    _check_binned(got, args, before, p, grid, finalized=which == "cgm_points")


test_native_cgm_entry_points, test_native_cgm_entry_points_long = _native_cgm_entry_points


def depth_args_ok(shape: tuple[int, int], scale, fx, fy, cx, cy, stride) -> bool:
    """The kernel's rule for a depth image's numbers: finite, scale, fx, fy > 0, stride >= 1, and every ray slope
    and depth finite and at most 1e12 in magnitude."""
    if not all(math.isfinite(v) for v in (scale, fx, fy, cx, cy)) or min(scale, fx, fy) <= 0 or stride < 1:
        return False
    rows, cols = shape
    slopes = (-cx / fx, (cols - cx) / fx, -cy / fy, (rows - cy) / fy, 65535.0 * scale)
    return all(abs(v) <= MAX_RAY_SLOPE for v in slopes)


DEPTH_NUMBERS = {  # accepted values, then spoilt ones
    "scale": ([0.001, 1e-4, 1.0], [0.0, -1.0, math.nan, math.inf, 1e8]),
    "fx": ([0.5, 50.0, 300.0], [0.0, -1.0, math.nan, 1e-13]),
    "fy": ([50.0, 300.0], [0.0, math.inf, 1e-300]),
    "cx": ([0.0, 2.0, 160.0], [math.nan, 1e13, -math.inf]),
    "cy": ([0.0, 24.0], [math.inf, -1e13]),
    "stride": ([1, 1, 2, 3, 7, 64, 2**31, 2**63 - 1], [0, -1, -(2**63)]),
}


@fuzz(fast_examples=100, data=st.data())
def _native_depth_entry_points(data):
    which = data.draw(st.sampled_from(["cgm_depth", "accumulate_depth"]))
    grid = data.draw(grid_tuples())
    w, h = grid[7], grid[8]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    depth = cast(np.array(data.draw(depth_images(plain=True))), np.uint16)
    numbers = {k: data.draw(st.sampled_from(good)) for k, (good, _) in DEPTH_NUMBERS.items()}
    args = {"depth": depth} | _accumulators(h, w, rng) | {"out": np.zeros((2, h, w), np.float32)}
    names = ["out"] if which == "cgm_depth" else ["count", "sum_z", "min_z"]
    spoilt = data.draw(st.sampled_from(["none", "none", "grid", "number", "depth", *names]))
    if spoilt == "grid":
        grid = spoil_grid(data, grid)
    elif spoilt == "number":
        name = data.draw(st.sampled_from(list(DEPTH_NUMBERS)))
        numbers[name] = data.draw(st.sampled_from(DEPTH_NUMBERS[name][1]))
    elif spoilt != "none":
        args[spoilt] = spoil(data, args[spoilt])
    before = {k: np.array(v) for k, v in args.items()}
    d = args["depth"]
    ok = d.ndim == 2 and readable(d, d.shape, np.uint16) and grid_ok(grid)
    ok = ok and depth_args_ok(d.shape, *numbers.values()) if d.ndim == 2 else False
    shapes = {"out": (2, h, w), "count": (h, w), "sum_z": (h, w), "min_z": (h, w)}
    dtypes = {"out": np.float32, "count": np.uint32, "sum_z": np.float64, "min_z": np.float64}
    ok = ok and all(readable(args[n], shapes[n], dtypes[n], writable=True) for n in names)
    fn = getattr(_native, which)
    status, got = outcome(lambda: fn(d, *numbers.values(), grid, *(args[n] for n in names)), NATIVE_ERRORS)
    assert status == ("ok" if ok else "error"), (spoilt, numbers, status, got)
    if status == "error":
        for k, v in args.items():
            np.testing.assert_array_equal(v, before[k])
        return
    intr = PinholeIntrinsics(fx=numbers["fx"], fy=numbers["fy"], cx=numbers["cx"], cy=numbers["cy"])
    pts = reference.reference_depth_points(np.array(d), intr, numbers["scale"], numbers["stride"])
    _check_binned(got, args, before, pts, grid, finalized=which == "cgm_depth")


test_native_depth_entry_points, test_native_depth_entry_points_long = _native_depth_entry_points


# --- the fence plane --------------------------------------------------------------------------------------------


@st.composite
def plane_maps(draw) -> tuple[GridSpec, np.ndarray]:
    """A small CGM: a tilted plane with clutter and steps on some of its cells, float64, with special values."""
    h, w = draw(
        st.sampled_from([(1, 1), (1, 40), (40, 1), (2, 2), (3, 17)]) | st.tuples(st.integers(1, 30), st.integers(1, 30))
    )
    res = draw(st.sampled_from([0.01, 0.02, 0.05]))
    spec = GridSpec(x_min=-w * res / 2, x_max=w * res / 2, y_min=-h * res / 2, y_max=h * res / 2, resolution=res)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    occupied = rng.random((h, w)) < draw(st.sampled_from([0.0, 0.1, 0.6, 1.0]))
    xs, ys = spec.cell_centers()
    a, b, c = rng.uniform(0.4, 1.8), rng.uniform(-0.3, 0.3), rng.uniform(-0.8, 0.8)
    depth = a + b * xs[None, :] + c * ys[:, None] + rng.normal(0, 0.003, (h, w))
    clutter = rng.random((h, w)) < draw(st.sampled_from([0.0, 0.3]))
    depth[clutter] = rng.uniform(0.2, 2.0, int(clutter.sum()))
    cgm = np.zeros((2, h, w))
    cgm[0][occupied] = rng.integers(1, 30, int(occupied.sum()))
    cgm[1][occupied] = depth[occupied]
    where = draw(st.sampled_from(["none", "none", "empty cells", "occupied", "counts"]))
    special = draw(st.sampled_from([math.nan, math.inf, -math.inf, 1e30]))
    cell = (int(rng.integers(h)), int(rng.integers(w)))
    if where == "empty cells":
        cgm[1][~occupied] = special
    elif where == "occupied" and occupied.any():
        cgm[1][tuple(np.argwhere(occupied)[0])] = special
    elif where == "counts":
        cgm[0][cell] = special
    return spec, cgm


PLANE_OPTIONS = {
    "slopes_x": [
        None,
        None,
        np.array([0.0]),
        np.linspace(-0.3, 0.3, 5),
        np.zeros(0),
        np.array([0.0, np.nan]),
        np.linspace(-1, 1, 4).reshape(2, 2),
        np.array([1e300]),
        np.array(["a"]),
    ],
    "bin_m": [None, None, 0.05, 1e-9, 1e3, 0.0, -0.02, math.nan, math.inf, "0.02"],
    "max_votes": [None, None, 1, 3, 97, 2**63 - 1, 2**70, 0, 2.5, True],
    "max_slope_x": [None, None, math.inf, 0.0, math.nan, -1.0],
    "candidates": [None, None, 1, 8, 0, -5, 2**40, 2**70, 2.0],
}


@fuzz(data=st.data())
def _fence_plane_fit(data):
    spec, cgm = data.draw(plane_maps())
    options = {}
    for name, values in PLANE_OPTIONS.items():
        value = data.draw(st.sampled_from(values))
        if value is not None:
            options[name] = value
    cgm = relayout(
        cast(cgm, data.draw(st.sampled_from([np.float32, np.float64, np.float16, np.int32, np.complex64]))),
        data.draw(st.sampled_from(LAYOUTS)),
    )
    native = outcome(lambda: fit_fence_plane(cgm, spec, backend="native", **options), USER_ERRORS)
    oracle = outcome(lambda: fit_fence_plane(cgm, spec, backend="reference", **options), USER_ERRORS)
    assert native[0] == oracle[0], (native, oracle)
    if native[0] == "error":
        return
    got, want = native[1], oracle[1]
    assert (got is None) == (want is None)
    if got is not None:
        assert (got.support, got.cells) == (want.support, want.cells)
        for g, v in ((got.a, want.a), (got.b, want.b), (got.c, want.c)):
            assert g == pytest.approx(v, abs=1e-9)


test_fence_plane_fit, test_fence_plane_fit_long = _fence_plane_fit


@fuzz(data=st.data())
def _fence_depth_of_a_map(data):
    spec, cgm = data.draw(plane_maps())
    floor_slope = data.draw(st.sampled_from([None, 1.3, 0.0, -1.0, math.inf, math.nan, "1.3"]))
    given_map = relayout(cast(cgm, np.float32), data.draw(st.sampled_from(LAYOUTS)))
    cgm32 = np.array(given_map)  # its values ("broadcast" repeats channel 0)
    got = outcome(lambda: fence_depth_f32(given_map, spec, floor_slope), USER_ERRORS)
    if isinstance(floor_slope, str):
        assert got[0] == "error"
        return
    plane = outcome(lambda: fit_fence_plane(cgm32, spec), USER_ERRORS)
    assert got[0] == plane[0], (got, plane)
    if got[0] == "ok":
        want = reference_depth(cgm32, spec, plane[1], floor_slope).astype(np.float32)
        np.testing.assert_array_equal(got[1], want)


test_fence_depth_of_a_map, test_fence_depth_of_a_map_long = _fence_depth_of_a_map


@fuzz(fast_examples=100, data=st.data())
def _native_plane_vote(data):
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n = data.draw(st.sampled_from([1, 3, 4, 5, 64, 500]))
    x, y = rng.uniform(-0.75, 0.75, n), rng.uniform(-0.5, 0.5, n)
    z = np.where(rng.random(n) < 0.6, 1.0 + 0.1 * x - 0.2 * y, rng.uniform(0.4, 2.0, n))
    b = np.linspace(-0.3, 0.3, data.draw(st.sampled_from([1, 7, 13])))
    c = np.linspace(-0.8, 0.8, data.draw(st.sampled_from([1, 9, 33])))
    bin_m = data.draw(st.sampled_from([0.02, 0.5, 0.3]))
    lo = z.min() - 0.3 * 0.75 - 0.8 * 0.5 - data.draw(st.sampled_from([0.0, 0.01, 1.0]))
    n_bins = int((z.max() + 0.7 - lo) / bin_m) + data.draw(st.sampled_from([2, 3, 50]))
    arrays = {"x": x, "y": y, "z": z, "slopes_x": b, "slopes_y": c}
    spoilt = data.draw(st.sampled_from(["none", "none", "array", "length", "nan", "lo", "bin_m", "n_bins"]))
    if spoilt == "array":
        name = data.draw(st.sampled_from(list(arrays)))
        arrays[name] = spoil(data, arrays[name])
    elif spoilt == "length":
        arrays["y"] = arrays["y"][:-1].copy()
    elif spoilt == "nan":
        arrays["z"] = z.copy()
        arrays["z"][rng.integers(n)] = data.draw(st.sampled_from([math.nan, math.inf, 1e300]))
    elif spoilt == "lo":
        lo = data.draw(st.sampled_from([lo + 5.0, math.nan, math.inf, lo - 1e9]))
    elif spoilt == "bin_m":
        bin_m = data.draw(st.sampled_from([0.0, -0.02, math.nan, math.inf, 1e-300]))
    elif spoilt == "n_bins":
        n_bins = data.draw(st.sampled_from([1, 0, -5, 2, 2**24 + 1, 2**40]))
    a = arrays
    ok = all(v.ndim == 1 and v.size >= 1 and readable(v, v.shape, np.float64) for v in a.values())
    ok = ok and a["x"].shape == a["y"].shape == a["z"].shape and math.isfinite(lo) and math.isfinite(bin_m)
    ok = ok and bin_m > 0 and 2 <= n_bins <= 2**24
    if ok:  # every residual in the bins, computed as the kernel does: (z - b x) - c y - lo, over bin_m
        bb, cc = np.meshgrid(a["slopes_x"], a["slopes_y"], indexing="ij")
        with np.errstate(all="ignore"):
            q = (((a["z"][None] - bb.reshape(-1, 1) * a["x"][None]) - cc.reshape(-1, 1) * a["y"][None]) - lo) / bin_m
        ok = bool(((q > -1.0) & (q < n_bins)).all())
    status, got = outcome(lambda: _native.plane_vote(*a.values(), lo, bin_m, n_bins), NATIVE_ERRORS)
    assert status == ("ok" if ok else "error"), (spoilt, status, got)
    if status == "ok":
        want = _vote(*(np.asarray(v) for v in a.values()), lo, n_bins, bin_m, "reference")
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


test_native_plane_vote, test_native_plane_vote_long = _native_plane_vote


PLANE_NUMBERS = {  # fit_plane's scalars: accepted values, then spoilt ones
    "bin_m": ([0.02, 0.05, 1e-300], [0.0, -0.02, math.nan, math.inf]),
    "max_votes": ([16, 1, 3, 512, 2**63 - 1], [0, -1, -(2**63)]),
    "max_slope_x": ([0.6, math.inf, 0.0], [math.nan]),
    "max_slope_y": ([0.8, math.inf, -1.0], [math.nan]),
    "floor_slope_y": ([1.3, math.inf], [math.nan]),
    "front_m": ([0.03, 0.0], [math.nan, math.inf]),
    "front_weight": ([0.7, 0.0], [math.nan, -math.inf]),
    "candidates": ([2, 0, -3, 8, 2**62], []),
    "resolution": ([0.01, 0.05], [0.0, -0.01, math.nan, math.inf]),
}


@fuzz(fast_examples=100, data=st.data())
def _native_plane_fit_entry_points(data):
    """fit_plane and fence_depth (its plane's depth and the floor-like cells written into an array)."""
    which = data.draw(st.sampled_from(["fit_plane", "fence_depth"]))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    h, w = data.draw(st.sampled_from([(0, 0), (0, 3), (1, 1), (1, 40), (3, 4), (20, 30)]))
    xs, ys = (np.arange(k) * 0.02 - 0.01 * k for k in (w, h))
    depth = 1.0 + 0.1 * xs[None, :] - 0.3 * ys[:, None] + rng.normal(0, 0.005, (h, w))
    occupied = (rng.random((h, w)) < data.draw(st.sampled_from([0.0, 0.3, 1.0]))).astype(np.uint8)
    depth[occupied == 0] = data.draw(st.sampled_from([0.0, math.nan, math.inf]))  # never read
    numbers = {k: data.draw(st.sampled_from(good)) for k, (good, _) in PLANE_NUMBERS.items()}
    floor = [data.draw(st.sampled_from([math.nan, 1.3, -math.inf])), 1.0]  # fence_depth: floor slope, behind_m
    corners = np.array([xs[:1].sum(), ys[:1].sum()] * 4)
    if which == "fit_plane":
        arrays = {"depth": depth, "occupied": occupied}
    else:
        arrays = {"cgm": np.stack([occupied, depth]).astype(np.float32).reshape(2, h, w)}
    arrays |= {"xs": xs, "ys": ys, "slopes_x": np.linspace(-0.3, 0.3, 5), "slopes_y": np.linspace(-0.8, 0.8, 9)}
    arrays |= {"corners": corners} | ({"out": np.zeros((h, w), np.float32)} if which == "fence_depth" else {})
    choices = ["none", "none", "array", "number", "not finite", "occupied depth"] + (
        ["behind"] * (which == "fence_depth")
    )
    spoilt = data.draw(st.sampled_from(choices))
    if spoilt == "array":
        name = data.draw(st.sampled_from(list(arrays)))
        arrays[name] = spoil(data, arrays[name])
    elif spoilt == "number":
        name = data.draw(st.sampled_from([k for k, (_, bad) in PLANE_NUMBERS.items() if bad]))
        numbers[name] = data.draw(st.sampled_from(PLANE_NUMBERS[name][1]))
    elif spoilt == "not finite":
        name = data.draw(st.sampled_from(["xs", "ys", "slopes_x", "slopes_y", "corners"]))
        if arrays[name].size:
            arrays[name] = arrays[name].copy()
            arrays[name][0] = data.draw(st.sampled_from([math.nan, math.inf]))
    elif spoilt == "occupied depth" and occupied.any():
        key, i = ("depth", 0) if which == "fit_plane" else ("cgm", 1)
        arrays[key] = arrays[key].copy()
        arrays[key][(i, *np.argwhere(occupied)[0])[1 - (key == "cgm") :]] = math.nan
    elif spoilt == "behind":
        floor[1] = data.draw(st.sampled_from([math.nan, math.inf]))
    a = arrays
    if which == "fit_plane":
        ok = readable(a["depth"], a["depth"].shape, np.float64) and a["depth"].ndim == 2
        ok = ok and readable(a["occupied"], a["depth"].shape, np.uint8)
        hw = a["depth"].shape if ok else (h, w)
        map_depth, occ = (np.asarray(a["depth"]), np.asarray(a["occupied"]) != 0) if ok else (None, None)
    else:
        ok = a["cgm"].ndim == 3 and a["cgm"].shape[0] == 2 and readable(a["cgm"], a["cgm"].shape, np.float32)
        hw = a["cgm"].shape[1:] if ok else (h, w)
        ok = ok and math.isfinite(floor[1]) and readable(a["out"], hw, np.float32, writable=True)
        map_depth, occ = (a["cgm"][1].astype(np.float64), a["cgm"][0] > 0) if ok else (None, None)
    vectors = {"xs": (hw[1],), "ys": (hw[0],), "slopes_x": None, "slopes_y": None, "corners": (8,)}
    for name, shape in vectors.items():
        v = a[name]
        ok = ok and v.ndim == 1 and readable(v, shape or v.shape, np.float64) and v.size >= 1 and np.isfinite(v).all()
    good_numbers = all(
        numbers[k] in good or (isinstance(numbers[k], float) and math.isinf(numbers[k]) and math.inf in good)
        for k, (good, _) in PLANE_NUMBERS.items()
    )
    ok = ok and good_numbers and (occ is None or np.isfinite(map_depth[occ]).all())
    if numbers["bin_m"] == 1e-300:  # a valid bin, but 2^24 of them span nothing: refused once a cell votes
        ok = ok and not occ.any()
    if which == "fit_plane":
        call = lambda: _native.fit_plane(*a.values(), *numbers.values())  # noqa: E731
    else:
        call = lambda: _native.fence_depth(*list(a.values())[:-1], *numbers.values(), *floor, a["out"])  # noqa: E731
    status, got = outcome(call, NATIVE_ERRORS)
    assert status == ("ok" if ok else "error"), (spoilt, numbers, status, got)
    if status == "ok" and got is not None:
        assert got[4] == int(np.count_nonzero(occ)) and 0 <= got[3] <= got[4]
        assert all(math.isfinite(v) for v in got[:3])
    if status == "ok" and which == "fence_depth" and got is None:
        assert not a["out"].any()


test_native_plane_fit_entry_points, test_native_plane_fit_entry_points_long = _native_plane_fit_entry_points


# --- LZF --------------------------------------------------------------------------------------------------------


@fuzz(data=st.data())
def _lzf_streams(data):
    payload = data.draw(
        st.binary(max_size=400) | st.builds(lambda s, n: s * n, st.binary(min_size=1, max_size=8), st.integers(1, 200))
    )
    stream = bytearray(lzf_compress(payload))
    kind = data.draw(st.sampled_from(["valid", "flip", "truncate", "append", "random"]))
    if kind == "flip" and stream:
        for _ in range(data.draw(st.integers(1, 4))):
            stream[data.draw(st.integers(0, len(stream) - 1))] ^= data.draw(st.integers(1, 255))
    elif kind == "truncate":
        stream = stream[: data.draw(st.integers(0, len(stream)))]
    elif kind == "append":
        stream += data.draw(st.binary(min_size=1, max_size=8))
    elif kind == "random":
        stream = bytearray(data.draw(st.binary(max_size=200)))
    stream = bytes(stream)
    size = data.draw(
        st.sampled_from(
            [len(payload)] * 3
            + [
                0,
                len(payload) + 1,
                max(len(payload) - 1, 0),
                88 * len(stream),
                88 * len(stream) + 1,
                2**34,
                2**34 + 1,
                -1,
                2**70,
            ]
        )
    )
    native = outcome(lambda: _native.lzf_decompress(stream, size), (*NATIVE_ERRORS, OverflowError))
    python = outcome(
        lambda: _python_decompress(stream, size) if 0 <= size <= 88 * len(stream) else _raise(), USER_ERRORS
    )
    assert native[0] == python[0], (native, python)
    if native[0] == "ok":
        assert native[1] == python[1]
        assert lzf_decompress(stream, size) == native[1]
    if kind == "valid" and size == len(payload):
        assert native == ("ok", payload)


def _raise():
    raise FreespaceInputError("size no stream of this length reaches")


test_lzf_streams, test_lzf_streams_long = _lzf_streams


# --- CGMNet in C++ ----------------------------------------------------------------------------------------------


def _torch_features(net, x: torch.Tensor, side: torch.Tensor | None) -> np.ndarray:
    with torch.no_grad():
        h = net.normalize(x, side)
        h = net.pool(torch.relu(net.conv2(net.pool(torch.relu(net.conv1(h))))))
        return torch.flatten(h, 1).numpy().astype(np.float64)


def _int8_weights(w: np.ndarray) -> np.ndarray:
    """FC 1's weights as the kernel stores them: one symmetric int8 scale per row (float32 arithmetic)."""
    m = np.abs(w).max(axis=1)
    scale = np.where(m > 0, m / np.float32(127), np.float32(1)).astype(np.float32)
    q = np.clip(np.rint(w * (np.float32(1) / scale)[:, None]), -127, 127)
    return q.astype(np.float64) * scale[:, None].astype(np.float64)


@st.composite
def cgmnets(draw):
    h, w = draw(
        st.sampled_from([(10, 10), (11, 13), (16, 20), (10, 37)]) | st.tuples(st.integers(10, 24), st.integers(10, 24))
    )
    grid = GridSpec(x_min=0.0, x_max=w * 0.01, y_min=0.0, y_max=h * 0.01, resolution=0.01)
    reference_kind = draw(st.sampled_from(["sensor", "frame_mean", "fence_plane"]))
    overrides = {
        "grid": grid,
        "conv1_channels": draw(st.sampled_from([1, 3, 8, 16, 17, 20])),
        "conv2_channels": draw(st.sampled_from([1, 7, 8, 16, 24, 40])),
        "hidden": draw(st.sampled_from([1, 5, 16, 23, 32])),
        "classes": draw(st.sampled_from([("a", "b"), ("a", "b", "c"), tuple("abcdefghijklmnopq")])),
        "depth_reference": reference_kind,
        "depth_clip": draw(st.sampled_from([None, (-0.3, 0.1), (0.5, 1.5)])),
        "mean": draw(st.sampled_from([(0.0, 0.0), (0.7, -0.02)])),
        "std": draw(st.sampled_from([(1.0, 1.0), (1.3, 0.07)])),
        "input_kind": draw(st.sampled_from(["counts", "log_odds"])),
    }
    transforms = ["log1p", "occupancy", "none"] if overrides["input_kind"] == "counts" else ["none", "occupancy"]
    overrides["count_transform"] = draw(st.sampled_from(transforms))
    if reference_kind == "fence_plane":
        overrides["floor_slope"] = draw(st.sampled_from([None, 1.3]))
    torch.manual_seed(draw(st.integers(0, 1000)))
    return create_model("cgmnet", **overrides).eval()


@fuzz(data=st.data())
def _native_cgmnet(data):
    net = data.draw(cgmnets())
    c = net.config
    weights = data.draw(st.sampled_from(["float32", "int8"]))
    fast = NativeCGMNet(net, weights=weights, reference=data.draw(st.sampled_from(["empty", "zero"])))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    _, h, w = c.input_shape
    hit = rng.random((h, w)) < data.draw(st.sampled_from([0.0, 0.05, 0.3, 1.0]))
    counts = data.draw(st.sampled_from(["whole", "fractional", "large"]))
    values = {
        "whole": rng.integers(1, 300, (h, w)),
        "fractional": rng.uniform(0, 5, (h, w)),
        "large": rng.uniform(0, 1e6, (h, w)),
    }[counts]
    if c.input_kind == "log_odds":
        values = values / 10 - 2.0
    cgm = np.stack([values * hit, rng.uniform(0.2, 2.0, (h, w)) * hit])
    side = None
    if c.depth_reference == "fence_plane" and data.draw(st.booleans()):
        side = rng.uniform(0.2, 2.0, (h, w)).astype(np.float32)
    bad = data.draw(st.sampled_from(["none"] * 6 + ["nan", "inf", "shape", "complex", "object", "side nan"]))
    dtypes = [np.float32, np.float64] + ([np.float16] if counts != "large" else [])  # (float16 ends at 65504)
    given = cast(cgm, data.draw(st.sampled_from(dtypes))) if bad != "complex" else cgm.astype(np.complex64)
    if bad in ("nan", "inf"):  # (in the first cell of channel 0, which the "broadcast" layout keeps)
        given[0, 0, 0] = np.nan if bad == "nan" else np.inf
    elif bad == "shape":
        given = given[:, :-1]
    elif bad == "object":
        given = given.astype(object)
    if bad == "side nan" and side is not None:
        side[0, 0] = np.nan
    elif bad == "side nan":
        bad = "none"
    given = relayout(given, data.draw(st.sampled_from(LAYOUTS)))
    if bad != "none":
        with pytest.raises(FreespaceInputError):
            fast.logits(given, side)
        return
    x = torch.from_numpy(np.asarray(given, dtype=np.float32).copy())[None]
    side_t = None if side is None else torch.from_numpy(side)[None, None]
    if c.depth_reference == "fence_plane" and side is None:
        fitted = outcome(lambda: net.side_input(x), USER_ERRORS)  # refused for depths over 300 km (2^24 bins)
        if fitted[0] == "error":
            with pytest.raises(FreespaceInputError, match="fence plane"):
                fast.logits(given, side)
            return
        side_t = fitted[1]
    f = _torch_features(net, x, side_t)[0]
    got_f = fast.features(given, side)
    np.testing.assert_allclose(got_f, f, rtol=1e-4, atol=1e-4 * (1 + np.abs(f).max()))
    sd = {k: v.detach().numpy().astype(np.float64) for k, v in net.state_dict().items()}
    w1 = _int8_weights(net.fc1.weight.detach().numpy()) if weights == "int8" else sd["fc1.weight"]
    hidden = np.maximum(w1 @ f + sd["fc1.bias"], 0)
    want = sd["fc2.weight"] @ hidden + sd["fc2.bias"]
    bound = np.abs(sd["fc2.weight"]) @ (np.abs(w1) @ (np.abs(f) + 1e-3) + np.abs(sd["fc1.bias"])) + np.abs(
        sd["fc2.bias"]
    )
    got = fast.logits(given, side)
    assert np.all(np.abs(got - want) <= 2e-4 * bound + 1e-6), (got, want, bound)
    assert 0 <= fast.rows_read <= fast.feature_count


test_native_cgmnet, test_native_cgmnet_long = _native_cgmnet


#: (count transform 0 none / 1 log1p / 2 occupancy, depth_reference, clip, lo, hi, mean0, mean1, std0, std1):
#: accepted, then refused
ENGINE_NORMS = [
    [
        (1, 0, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0),
        (0, 1, True, -0.3, 0.1, 0.5, -0.02, 0.8, 0.07),
        (2, 2, True, -0.3, 0.1, 0.4, 0.0, 0.5, 0.07),
        (1, 2, True, -0.3, 0.1, 0.0, 0.0, 1.0, 1.0),
    ],
    [
        (1, 2, True, 0.1, -0.3, 0.0, 0.0, 1.0, 1.0),
        (1, 3, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0),
        (3, 0, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0),
        (-1, 0, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0),
        (1, -1, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0),
        (1, 0, False, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        (1, 0, False, 0.0, 0.0, math.nan, 0.0, 1.0, 1.0),
        (1, 0, False, 0.0, 0.0, 0.0, 0.0, 1.0, math.inf),
    ],
]


@fuzz(fast_examples=100, data=st.data())
def _native_cgmnet_engine(data):
    """The engine built from spoilt weights, norms and grids, and fed spoilt maps, references and vectors."""
    h, w = data.draw(st.sampled_from([(16, 20), (10, 10), (11, 13), (20000, 10), (10, 1000)]))
    c1, c2, hidden, classes = (data.draw(st.sampled_from(v)) for v in ([4, 1, 17], [5, 16, 1], [8, 1, 33], [2, 3]))
    norm = data.draw(st.sampled_from(ENGINE_NORMS[0]))
    int8 = data.draw(st.booleans())
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    spoilt = data.draw(st.sampled_from(["none"] * 4 + ["grid", "counts", "weight", "norm"]))
    if spoilt == "grid":
        h, w = data.draw(st.sampled_from([(9, 20), (16, 9), (20001, 10), (0, 10), (-3, 10)]))
    elif spoilt == "counts":
        c1, c2, hidden, classes = data.draw(st.sampled_from([(0, 5, 8, 2), (4, 0, 8, 2), (4, 5, 0, 2), (4, 5, 8, 0)]))
    elif spoilt == "norm":
        norm = data.draw(st.sampled_from(ENGINE_NORMS[1]))
    h2, w2 = max(((h - 2) // 2 - 2) // 2, 0), max(((w - 2) // 2 - 2) // 2, 0)
    shapes = [
        (c1, 2, 3, 3),
        (c1,),
        (c2, c1, 3, 3),
        (c2,),
        (hidden, c2 * h2 * w2),
        (hidden,),
        (classes, hidden),
        (classes,),
    ]
    weights = [rng.normal(size=s).astype(np.float32) for s in shapes]
    if spoilt == "weight":
        i = data.draw(st.integers(0, 7))
        weights[i] = spoil(data, weights[i])
        if weights[i].size == 0 and weights[i].shape == shapes[i]:
            spoilt = "none"  # an empty array in another layout is the same empty array
    weights_ok = all(readable(a, s, np.float32) for a, s in zip(weights, shapes, strict=True))
    expected = spoilt == "none" or (spoilt == "weight" and weights_ok)
    status, engine = outcome(lambda: _native.CGMNetEngine(h, w, norm, *weights, int8), NATIVE_ERRORS)
    assert status == ("ok" if expected else "error"), (spoilt, h, w, norm, status, engine)
    if status == "error":
        return
    assert engine.feature_count == c2 * h2 * w2 and engine.int8 == int8
    x = np.abs(rng.normal(size=(2, h, w))).astype(np.float32)
    x[:, rng.random((h, w)) < 0.5] = 0
    ref = rng.uniform(0.5, 1.5, (h, w)).astype(np.float32) if norm[1] == 2 else None
    logits, rows = engine.forward(x, ref)
    assert len(logits) == classes and 0 <= rows <= engine.feature_count
    # one call with one spoilt argument: refused, and the engine as it was
    call = data.draw(st.sampled_from(["forward", "features", "set_reference"]))
    args = {"cgm": x, "reference": ref, "out": np.zeros(engine.feature_count, np.float32)}
    vector = rng.normal(size=engine.feature_count).astype(np.float32)
    target = data.draw(st.sampled_from(["none", "cgm", "reference", "out", "vector", "not finite"]))
    if target in ("cgm", "reference", "out") and args[target] is not None:
        args[target] = spoil(data, args[target])
    elif target == "reference" and ref is None:
        args["reference"] = rng.uniform(size=(h, w)).astype(np.float32)  # given to a network that ignores it
    elif target == "vector":
        vector = spoil(data, vector)
    elif target == "not finite":
        args["cgm"] = x.copy()
        args["cgm"][1, 0, 0] = np.nan  # read as it is (the wrapper refuses it): no crash, logits returned
        vector = vector.copy()
        vector[-1] = np.nan
    cgm_ok = readable(args["cgm"], (2, h, w), np.float32)
    given = args["reference"]  # a given reference is checked whether or not the network reads it
    ref_ok = readable(given, (h, w), np.float32) if given is not None else norm[1] != 2
    if call == "forward":
        ok = cgm_ok and ref_ok
        status, got = outcome(lambda: engine.forward(args["cgm"], args["reference"]), NATIVE_ERRORS)
    elif call == "features":
        ok = cgm_ok and ref_ok and readable(args["out"], (engine.feature_count,), np.float32, writable=True)
        status, got = outcome(lambda: engine.features(args["cgm"], args["reference"], args["out"]), NATIVE_ERRORS)
    else:
        ok = readable(vector, (engine.feature_count,), np.float32) and bool(np.isfinite(vector).all())
        status, got = outcome(lambda: engine.set_reference(vector), NATIVE_ERRORS)
    assert status == ("ok" if ok else "error"), (call, target, status, got)
    if status == "error" or call != "set_reference":
        assert engine.forward(x, ref) == (logits, rows)  # nothing a call refused (or a pure call) changed


test_native_cgmnet_engine, test_native_cgmnet_engine_long = _native_cgmnet_engine


# --- regressions: what the fuzzing and the sanitizer build found ------------------------------------------------


def misaligned(a: np.ndarray) -> np.ndarray:
    out = relayout(a, "misaligned")
    assert not out.flags.aligned
    return out


def test_misaligned_arrays_are_refused_by_the_kernel_and_copied_by_the_wrappers():
    """UBSan: a float64 cloud at an odd byte offset was read through a misaligned pointer (cgm.cpp)."""
    rng = np.random.default_rng(1)
    spec = GridSpec()
    pts = rng.uniform([-0.8, -0.6, 0.0], [0.8, 0.6, 2.1], (3000, 3))
    out = np.zeros(spec.shape, np.float32)
    for dtype in (np.float32, np.float64):
        with pytest.raises(ValueError, match="aligned"):
            _native.cgm_points(misaligned(pts.astype(dtype)), _grid_tuple(spec), out)
        np.testing.assert_array_equal(
            collision_grid_map(misaligned(pts.astype(dtype)), spec), reference.reference_cgm(pts.astype(dtype), spec)
        )
    with pytest.raises(ValueError, match="aligned"):
        _native.finalize(
            *(misaligned(np.zeros((100, 150), dt)) for dt in (np.uint32, np.float64, np.float64)), out, False
        )
    with pytest.raises(ValueError, match="aligned"):
        _native.plane_vote(misaligned(np.zeros(4)), np.zeros(4), np.zeros(4), np.zeros(1), np.zeros(1), 0.0, 1.0, 3)
    depth = rng.integers(0, 3000, (48, 64)).astype(np.uint16)
    intr = PinholeIntrinsics(fx=50.0, fy=50.0, cx=32.0, cy=24.0)
    np.testing.assert_array_equal(depth_to_cgm(misaligned(depth), intr), depth_to_cgm(depth, intr))
    cgm = collision_grid_map(pts, spec)
    assert fit_fence_plane(misaligned(cgm), spec) == fit_fence_plane(cgm, spec)
    np.testing.assert_array_equal(fence_depth_f32(misaligned(cgm), spec), fence_depth_f32(cgm, spec))


def test_zero_size_arrays_with_any_strides_are_read_as_empty():
    """A (0, 5) view of a transposed array is C-contiguous to NumPy (nothing to read) and now to the kernel."""
    spec = GridSpec()
    empty = np.zeros((5, 0), np.uint16).T
    intr = PinholeIntrinsics(fx=50.0, fy=50.0, cx=2.0, cy=0.0)
    np.testing.assert_array_equal(depth_to_cgm(empty, intr, spec), np.zeros(spec.shape, np.float32))
    out = np.ones(spec.shape, np.float32)
    assert _native.cgm_depth(empty, 0.001, 50.0, 50.0, 2.0, 0.0, 1, _grid_tuple(spec), out) == 0
    assert not out.any()


def test_a_stride_beyond_int64_or_near_its_end_bins_the_first_pixel():
    """UBSan: cols + stride - 1 overflowed int64 for stride 2^63 - 1 (cgm.cpp); 2^64 did not fit the kernel's
    int64 at all (a TypeError out of depth_to_cgm)."""
    spec = GridSpec(z_max=70.0)
    depth = np.full((4, 5), 1000, np.uint16)
    intr = PinholeIntrinsics(fx=50.0, fy=50.0, cx=0.0, cy=0.0)
    want = depth_to_cgm(depth[:1, :1], intr, spec)
    assert want[0].sum() == 1
    for stride in (2**63 - 1, 2**64, 2**100):
        np.testing.assert_array_equal(depth_to_cgm(depth, intr, spec, stride=stride), want)
        np.testing.assert_array_equal(depth_to_cgm(depth, intr, spec, stride=stride, backend="reference"), want)
    out = np.zeros(spec.shape, np.float32)
    assert _native.cgm_depth(depth, 0.001, 50.0, 50.0, 0.0, 0.0, 2**63 - 1, _grid_tuple(spec), out) == 1


def test_max_votes_and_candidates_up_to_any_integer():
    """UBSan: n + max_votes - 1 overflowed int64 for max_votes 2^63 - 1 (plane.cpp); beyond 2^63 the kernel's
    int64 refused them with a TypeError. Any count above the cells means every cell votes."""
    spec = GridSpec()
    cgm = np.zeros(spec.shape, np.float32)
    cgm[0, 40:60, 50:100] = 1.0
    cgm[1, 40:60, 50:100] = 1.0 + 0.05 * np.arange(50) / 50
    want = fit_fence_plane(cgm, spec, max_votes=1000)
    for backend in ("native", "reference"):
        for big in (2**63 - 1, 2**70):
            got = fit_fence_plane(cgm, spec, max_votes=big, candidates=big, backend=backend)
            assert (got.support, got.cells) == (want.support, want.cells)
            assert [got.a, got.b, got.c] == pytest.approx([want.a, want.b, want.c], abs=1e-12)
    xs, ys = spec.cell_centers()
    args = (0.02, 2**63 - 1, 0.6, 0.8, 1.3, 0.03, 0.7, 2, 0.01)
    c = np.zeros(1)
    fit = _native.fit_plane(cgm[1].astype(np.float64), (cgm[0] > 0).astype(np.uint8), xs, ys, c, c, np.zeros(8), *args)
    assert fit[4] == 1000


def test_a_refused_reference_vector_leaves_the_engine_as_it_was():
    """Fuzzing: set_reference stored the vector up to its first NaN before refusing it, and every later forward
    pass used that half-set reference with the old bias: wrong logits, silently (cgmnet.cpp)."""
    rng = np.random.default_rng(0)
    norm = (1, 0, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0)
    shapes = [(4, 2, 3, 3), (4,), (5, 4, 3, 3), (5,), (8, 30), (8,), (2, 8), (2,)]
    engine = _native.CGMNetEngine(16, 20, norm, *(rng.normal(size=s).astype(np.float32) for s in shapes), False)
    x = np.abs(rng.normal(size=(2, 16, 20))).astype(np.float32)
    before = engine.forward(x)
    vector = np.ones(30, np.float32)
    vector[-1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        engine.set_reference(vector)
    assert engine.forward(x) == before


def test_the_kernel_refuses_lzf_sizes_no_stream_reaches_before_allocating():
    """The native decoder allocated and zeroed expected_size bytes (up to 16 GiB) before reading a 2-byte stream."""
    with pytest.raises(ValueError, match="cannot expand"):
        _native.lzf_decompress(b"\x00a", 2**34)
    assert _native.lzf_decompress(b"\x00a", 1) == b"a"
    assert _native.lzf_decompress(b"", 0) == b""
    with pytest.raises(FreespaceInputError, match="must be bytes"):
        lzf_decompress("\x00a", 1)  # type: ignore[arg-type]


def test_big_endian_clouds_and_depth_images_are_read_as_their_values():
    """A big-endian float64 cloud (a PLY's binary_big_endian) was refused as "not float64"; it is converted."""
    rng = np.random.default_rng(2)
    spec = GridSpec()
    pts = rng.uniform([-0.8, -0.6, 0.0], [0.8, 0.6, 2.1], (500, 3))
    for dtype in (">f4", ">f8"):
        big = pts.astype(dtype)
        np.testing.assert_array_equal(collision_grid_map(big, spec), reference.reference_cgm(big, spec))
    depth = rng.integers(0, 3000, (48, 64)).astype(np.uint16)
    intr = PinholeIntrinsics(fx=50.0, fy=50.0, cx=32.0, cy=24.0)
    np.testing.assert_array_equal(depth_to_cgm(depth.astype(">u2"), intr), depth_to_cgm(depth, intr))


def test_accumulator_finalize_checks_its_out_array():
    """finalize(out) raised a TypeError from the kernel for a float64 ``out`` (and the reference backend cast
    into it); both backends refuse it alike and write any float32 layout."""
    spec = GridSpec(x_min=0, x_max=0.05, y_min=0, y_max=0.03)
    for backend in ("native", "reference"):
        acc = Accumulator(spec, backend)
        acc.add_points(np.array([[0.01, 0.01, 1.0]]))
        for bad in (np.zeros(spec.shape), np.zeros((2, 4, 5), np.float32), [[0.0]]):
            with pytest.raises(FreespaceInputError, match="out must be"):
                acc.finalize(bad)  # type: ignore[arg-type]
        with pytest.raises(FreespaceInputError, match="writable"):
            acc.finalize(relayout(np.zeros(spec.shape, np.float32), "read-only"))
        out = relayout(np.zeros(spec.shape, np.float32), "transposed")
        assert acc.finalize(out) is out and out[0, 1, 1] == 1.0 and out[1, 1, 1] == 1.0


def test_depth_parameters_beyond_the_kernel_s_ray_limit_are_refused_by_both_backends():
    """The kernel refuses ray slopes or depths beyond 1e12 with a ValueError that reached the user unwrapped; the
    wrappers check the same rule first, for both backends."""
    depth = np.ones((4, 5), np.uint16)
    for intr, scale in (
        (PinholeIntrinsics(fx=1e-13, fy=1.0, cx=0.0, cy=0.0), 0.001),
        (PinholeIntrinsics(fx=1.0, fy=1.0, cx=2e12, cy=0.0), 0.001),
        (PinholeIntrinsics(fx=1.0, fy=1.0, cx=0.0, cy=0.0), 1e8),
    ):
        for backend in ("native", "reference"):
            with pytest.raises(FreespaceInputError, match="ray slopes"):
                depth_to_cgm(depth, intr, depth_scale=scale, backend=backend)


@pytest.mark.parametrize(
    "options",
    [
        {"slopes_x": np.zeros(0)},
        {"slopes_y": np.array([0.0, np.nan])},
        {"slopes_x": np.array(["a"])},
        {"bin_m": 0.0},
        {"bin_m": math.nan},
        {"bin_m": "0.02"},
        {"bin_m": 1e-9},  # 2^24 bins and more
        {"max_slope_x": math.nan},
        {"candidates": 2.5},
    ],
)
def test_fit_options_are_refused_alike_by_both_backends(options):
    """The NumPy fit raised ValueError, OverflowError or ran out of memory on these where the kernel refused
    them; now both say FreespaceInputError."""
    spec = GridSpec()
    cgm = np.zeros(spec.shape, np.float32)
    cgm[0, 40:60, 50:100] = 1.0
    cgm[1, 40:60, 50:100] = 1.0
    for backend in ("native", "reference"):
        with pytest.raises(FreespaceInputError):
            fit_fence_plane(cgm, spec, backend=backend, **options)


def test_the_numpy_vote_over_fine_bins_runs_in_blocks_of_slopes():
    """With 2^21 bins the NumPy vote held a (slopes, bins) int64 histogram at once (3.6 GB for the default 429
    slopes); it runs over blocks of slopes now, with the kernel's result."""
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-0.75, 0.75, 300), rng.uniform(-0.5, 0.5, 300)
    z = np.where(rng.random(300) < 0.6, 1.0 + 0.1 * x - 0.2 * y, rng.uniform(0.4, 2.0, 300))
    b, c = np.linspace(-0.3, 0.3, 3), np.linspace(-0.8, 0.8, 5)
    lo, n_bins, bin_m = -1.0, 1 << 21, 2e-6
    native = _vote(x, y, z, b, c, lo, n_bins, bin_m, "native")
    numpy_vote = _vote(x, y, z, b, c, lo, n_bins, bin_m, "reference")
    np.testing.assert_array_equal(native[0], numpy_vote[0])
    np.testing.assert_array_equal(native[1], numpy_vote[1])


def test_native_cgmnet_refuses_maps_that_are_not_finite():
    """A NaN passed the kernel's ReLU and max-pool as 0 (torch propagates it): finite logits for a broken map."""
    torch.manual_seed(0)
    grid = GridSpec(x_min=-0.1, x_max=0.1, y_min=-0.08, y_max=0.08)
    fast = NativeCGMNet(create_model("cgmnet", grid=grid, hidden=8).eval())
    cgm = np.zeros(grid.shape, np.float32)
    cgm[1, 3, 4] = np.nan
    with pytest.raises(FreespaceInputError, match="finite"):
        fast.logits(cgm)
    with pytest.raises(FreespaceInputError, match="real numbers"):
        fast.logits(cgm.astype(np.complex64))
    plane = NativeCGMNet(create_model("cgmnet", grid=grid, hidden=8, depth_reference="fence_plane").eval())
    side = np.full(grid.shape[1:], np.inf, np.float32)
    with pytest.raises(FreespaceInputError, match="fence-plane depth"):
        plane.logits(np.zeros(grid.shape, np.float32), side)
