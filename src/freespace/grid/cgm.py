"""The Collision Grid Map: a 2-channel grid over the sensor's x-y plane.

Channel 0 holds the number of points per cell, channel 1 their mean depth z, or their nearest (smallest) z where
the spec's ``cell_depth`` is ``"nearest"`` (metres, 0 where empty); see ``spec.py`` for the frame, the layout and
the exact binning rule. ``backend="native"`` runs the C++ kernel
(filter, bin and accumulate in one pass); ``backend="reference"`` the NumPy oracle of the same contract.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.grid import reference
from freespace.grid.spec import GridSpec

Backend = Literal["native", "reference"]
BACKENDS: tuple[str, ...] = ("native", "reference")
#: Largest |(u - cx) / fx|, |(v - cy) / fy| and 65535 * depth_scale of a depth image the kernel bins (its rule):
#: beyond, x = z * slope may overflow to inf.
MAX_RAY_SLOPE = 1e12


def _native():
    try:
        from freespace import _native
    except ImportError as exc:  # pragma: no cover - only when the package was not built
        raise FreespaceInputError(
            "the native kernel freespace._native is not built; reinstall freespace or use backend='reference'"
        ) from exc
    return _native


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise FreespaceInputError(f"backend must be one of {BACKENDS}, got {backend!r}")


def _grid_tuple(spec: GridSpec) -> tuple[float, float, float, float, float, float, float, int, int, int]:
    return (
        spec.x_min,
        spec.x_max,
        spec.y_min,
        spec.y_max,
        spec.z_min,
        spec.z_max,
        spec.resolution,
        spec.width,
        spec.height,
        int(spec.nearest),
    )


def _native_array(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernel reads it: C-contiguous, aligned, native byte order (a copy only where it is not)."""
    return np.require(a, dtype=a.dtype.newbyteorder("="), requirements=["C", "A"])


def _depth_args(
    depth: np.ndarray, intrinsics: PinholeIntrinsics, depth_scale: float, stride: int
) -> tuple[np.ndarray, float, float, float, float, float, int]:
    """The kernel's leading depth arguments: image, scale, fx, fy, cx, cy, stride (a stride beyond the image
    picks its first row and column alone, as any larger one does: clamped so that it fits int64)."""
    i = intrinsics
    return (
        _native_array(depth),
        float(depth_scale),
        float(i.fx),
        float(i.fy),
        float(i.cx),
        float(i.cy),
        min(int(stride), max(*depth.shape, 1)),
    )


def check_points(points: object, name: str = "points") -> np.ndarray:
    """Return ``points`` as an (N, 3) float32/float64 array (either byte order, any strides), or raise
    FreespaceInputError saying what came."""
    if not isinstance(points, np.ndarray):
        raise FreespaceInputError(f"{name} must be a NumPy array (N, 3), got {type(points).__name__}")
    if points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind != "f" or points.dtype.itemsize not in (4, 8):
        raise FreespaceInputError(f"{name} must be (N, 3) float32 or float64, got {points.shape} {points.dtype}")
    return points


class Accumulator:
    """Per-cell point count (H, W) uint32, z sum (H, W) float64 and smallest z (H, W) float64 (+inf where no
    point fell) of one grid, filled by the kernel.

    Args:
        spec: the grid.
        backend: "native" (C++ kernel) or "reference" (NumPy).
    """

    def __init__(self, spec: GridSpec = GridSpec(), backend: Backend = "native") -> None:
        _check_backend(backend)
        self.spec = spec
        self.backend = backend
        self.count = np.zeros((spec.height, spec.width), dtype=np.uint32)
        self.sum_z = np.zeros((spec.height, spec.width), dtype=np.float64)
        self.min_z = np.full((spec.height, spec.width), np.inf, dtype=np.float64)

    def add_points(self, points: np.ndarray) -> int:
        """Bin (N, 3) points (metres, sensor frame) into the grid; returns how many counted."""
        points = check_points(points)
        if self.backend == "reference":
            count, sum_z, min_z = reference.reference_accumulate(points, self.spec)
            self.count += count.astype(np.uint32)
            self.sum_z += sum_z
            np.minimum(self.min_z, min_z, out=self.min_z)
            return int(count.sum())
        pts = _native_array(points)
        return int(_native().accumulate_points(pts, _grid_tuple(self.spec), self.count, self.sum_z, self.min_z))

    def add_depth(
        self, depth: np.ndarray, intrinsics: PinholeIntrinsics, depth_scale: float = 0.001, stride: int = 1
    ) -> int:
        """Bin a z16 depth image (H, W) uint16 (metres = value * depth_scale, 0 = no depth) without a cloud."""
        depth = check_depth_z16(depth, intrinsics, depth_scale, stride)
        if self.backend == "reference":
            pts = reference.reference_depth_points(depth, intrinsics, depth_scale, stride)
            return self.add_points(pts)
        args = _depth_args(depth, intrinsics, depth_scale, stride)
        grid = _grid_tuple(self.spec)
        return int(_native().accumulate_depth(*args, grid, self.count, self.sum_z, self.min_z))

    def finalize(self, out: np.ndarray | None = None) -> np.ndarray:
        """(2, H, W) float32 CGM: count and mean z (nearest z by the spec's ``cell_depth``); written into ``out``
        when given (a writable (2, H, W) float32 array, any strides)."""
        if out is not None:
            _check_out(out, self.spec)
        nearest = self.spec.nearest
        if self.backend == "reference":
            cgm = reference.reference_finalize(self.count, self.sum_z, self.min_z, nearest)
        else:
            dense = out is not None and out.dtype == np.float32 and out.flags.c_contiguous and out.flags.aligned
            cgm = out if dense else np.empty(self.spec.shape, dtype=np.float32)
            _native().finalize(self.count, self.sum_z, self.min_z, cgm, nearest)
        if out is None:
            return cgm
        if cgm is not out:
            out[...] = cgm
        return out


def _check_out(out: object, spec: GridSpec) -> None:
    if not isinstance(out, np.ndarray) or out.shape != spec.shape or out.dtype.kind != "f" or out.dtype.itemsize != 4:
        got = f"{out.shape} {out.dtype}" if isinstance(out, np.ndarray) else type(out).__name__
        raise FreespaceInputError(f"out must be a {spec.shape} float32 array, got {got}")
    if not out.flags.writeable:
        raise FreespaceInputError("out must be writable, got a read-only array")


def check_depth_z16(depth: object, intrinsics: PinholeIntrinsics, depth_scale: float, stride: int) -> np.ndarray:
    """Validate a z16 depth image (either byte order, any strides) and its parameters; returns the array."""
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype.kind != "u" or depth.dtype.itemsize != 2:
        got = f"{depth.shape} {depth.dtype}" if isinstance(depth, np.ndarray) else type(depth).__name__
        raise FreespaceInputError(f"depth must be a (H, W) uint16 z16 image, got {got}")
    if not isinstance(intrinsics, PinholeIntrinsics):
        raise FreespaceInputError(f"intrinsics must be PinholeIntrinsics, got {type(intrinsics).__name__}")
    if intrinsics.width and intrinsics.height and depth.shape != (intrinsics.height, intrinsics.width):
        raise FreespaceInputError(
            f"depth image is {depth.shape[1]}x{depth.shape[0]} but the intrinsics are for "
            f"{intrinsics.width}x{intrinsics.height}"
        )
    number = isinstance(depth_scale, int | float | np.integer | np.floating) and not isinstance(depth_scale, bool)
    if not (number and np.isfinite(depth_scale) and depth_scale > 0):
        raise FreespaceInputError(f"depth_scale must be a finite number > 0 (metres per unit), got {depth_scale}")
    if isinstance(stride, bool) or not isinstance(stride, int | np.integer) or stride < 1:
        raise FreespaceInputError(f"stride must be an integer >= 1, got {stride!r}")
    # x = z * (u - cx) / fx must stay finite for every pixel and depth (the kernel's rule, for both backends)
    i, (rows, cols) = intrinsics, depth.shape
    extremes = (-i.cx / i.fx, (cols - i.cx) / i.fx, -i.cy / i.fy, (rows - i.cy) / i.fy, 65535.0 * float(depth_scale))
    if not all(abs(v) <= MAX_RAY_SLOPE for v in extremes):  # (NaN and inf fail the compare)
        raise FreespaceInputError(
            f"depth_scale {depth_scale} and intrinsics fx={i.fx}, fy={i.fy}, cx={i.cx}, cy={i.cy} give ray slopes "
            f"or depths beyond {MAX_RAY_SLOPE:g} on a {cols}x{rows} image"
        )
    return depth


def collision_grid_map(points: np.ndarray, spec: GridSpec = GridSpec(), backend: Backend = "native") -> np.ndarray:
    """Collision Grid Map of one point cloud.

    Args:
        points: (N, 3) float32 or float64, metres, sensor frame (x right, y down, z forward); rows with NaN or
            inf and points outside the spec's region are dropped; any strides.
        spec: region and resolution; default the paper's 150 x 100 cells of 0.01 m.
        backend: "native" (C++ kernel) or "reference" (NumPy).

    Returns:
        (2, H, W) float32: channel 0 the number of points per cell, channel 1 their mean z in metres, or their
        smallest z where ``spec.cell_depth`` is ``"nearest"`` (0 where the cell is empty). H runs along y, W
        along x.
    """
    _check_backend(backend)
    points = check_points(points)
    if backend == "reference":
        return reference.reference_cgm(points, spec)
    out = np.empty(spec.shape, dtype=np.float32)
    _native().cgm_points(_native_array(points), _grid_tuple(spec), out)
    return out


def depth_to_cgm(
    depth: np.ndarray,
    intrinsics: PinholeIntrinsics,
    spec: GridSpec = GridSpec(),
    depth_scale: float = 0.001,
    stride: int = 1,
    backend: Backend = "native",
) -> np.ndarray:
    """Collision Grid Map straight from an organized z16 depth image, in one pass, without the (N, 3) cloud.

    Args:
        depth: (H, W) uint16; metres = value * depth_scale; 0 = no depth.
        intrinsics: pinhole intrinsics of the depth image, pixels.
        spec: grid region and resolution.
        depth_scale: metres per depth unit (RealSense D435 default 0.001).
        stride: use every stride-th pixel along rows and columns (1 = all).
        backend: "native" or "reference".

    Returns:
        (2, H, W) float32 CGM, as :func:`collision_grid_map` of the back-projected cloud.
    """
    _check_backend(backend)
    depth = check_depth_z16(depth, intrinsics, depth_scale, stride)
    if backend == "reference":
        return reference.reference_depth_cgm(depth, intrinsics, depth_scale, spec, stride)
    out = np.empty(spec.shape, dtype=np.float32)
    _native().cgm_depth(*_depth_args(depth, intrinsics, depth_scale, stride), _grid_tuple(spec), out)
    return out


def collision_grid_maps(
    clouds: Iterable[np.ndarray],
    spec: GridSpec = GridSpec(),
    backend: Backend = "native",
) -> np.ndarray:
    """Batch of CGMs for a data set: (B, 2, H, W) float32, one map per (N_i, 3) cloud (metres)."""
    _check_backend(backend)
    items = list(clouds)
    out = np.empty((len(items), *spec.shape), dtype=np.float32)
    for i, cloud in enumerate(items):
        points = check_points(cloud, f"cloud {i}")
        if backend == "reference":
            out[i] = reference.reference_cgm(points, spec)
        else:
            _native().cgm_points(_native_array(points), _grid_tuple(spec), out[i])
    return out
