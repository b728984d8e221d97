"""The fence plane of a Collision Grid Map: the one large surface across the view, ``z = a + b x + c y``.

A feed fence is a vertical surface; seen by a sensor yawed by psi and pitched by theta it is, in the sensor frame,
a plane whose depth changes linearly across the map: ``z = a + b x + c y`` with ``b ~ tan(psi)`` and
``c ~ tan(theta)`` (x right, y down, z forward, metres). The floor is a plane too, but a steep one in this
parametrisation (``|c| = 1 / tan(theta)``, larger than 1.7 for pitches up to 30 degrees), so bounding the slopes
keeps it out.

:func:`fit_fence_plane` finds the plane by a Hough vote over the occupied cells of a CGM: for every (b, c) of a
slope grid, a histogram of ``z - b x - c y`` in ``bin_m`` bins; each cell is one vote (so that near surfaces, which
get more points per cell, do not outvote the fence). The strongest pair of adjacent bins over all slopes wins, and
a least-squares fit to its cells refines (a, b, c). :func:`plane_relative_depth` turns channel 1 into the depth
relative to that plane (negative: in front of the fence, towards the sensor).

The vote runs in the C++ kernel (``backend="native"``; the whole fit then took 12 ms against 50 ms per paper
test map on a loaded 2-core machine) or in NumPy (``"reference"``, the oracle); both bin the same residuals
with the same float64 operations, so they pick the same plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.grid.cgm import Backend, _check_backend, _native
from freespace.grid.spec import GridSpec

#: Slopes dz/dx searched: yaw up to about +-17 degrees.
SLOPES_X: np.ndarray = np.linspace(-0.3, 0.3, 13)
#: Slopes dz/dy searched: pitch from about -39 to +39 degrees (the floor's |dz/dy| is beyond 1.7).
SLOPES_Y: np.ndarray = np.linspace(-0.8, 0.8, 33)
#: Histogram bin of the vote, metres.
BIN_M: float = 0.02


@dataclass(frozen=True)
class FencePlane:
    """A plane ``z = a + b x + c y`` in the sensor frame (metres) and the cells that support it.

    Attributes:
        a: depth at x = y = 0, metres.
        b: dz/dx (dimensionless).
        c: dz/dy (dimensionless).
        support: occupied cells within one bin of the plane.
        cells: occupied cells of the map.
    """

    a: float
    b: float
    c: float
    support: int
    cells: int

    def depth(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Plane depth z (metres) at sensor-frame x, y (metres), broadcast."""
        return self.a + self.b * np.asarray(x, dtype=np.float64) + self.c * np.asarray(y, dtype=np.float64)

    def grid_depth(self, spec: GridSpec) -> np.ndarray:
        """(H, W) float64 plane depth at the cell centres of ``spec``, metres."""
        xs, ys = spec.cell_centers()
        return self.depth(xs[None, :], ys[:, None])


def _check_cgm(cgm: np.ndarray, spec: GridSpec) -> np.ndarray:
    if not isinstance(cgm, np.ndarray) or cgm.shape != spec.shape:
        got = cgm.shape if isinstance(cgm, np.ndarray) else type(cgm).__name__
        raise FreespaceInputError(f"expected a CGM of shape {spec.shape}, got {got}")
    return cgm


def fit_fence_plane(
    cgm: np.ndarray,
    spec: GridSpec = GridSpec(),
    *,
    slopes_x: np.ndarray = SLOPES_X,
    slopes_y: np.ndarray = SLOPES_Y,
    bin_m: float = BIN_M,
    max_votes: int = 2048,
    backend: Backend = "native",
) -> FencePlane | None:
    """The dominant plane of a CGM's occupied cells (module notes); None when no cell is occupied.

    Args:
        cgm: (2, H, W) CGM on ``spec``: channel 0 > 0 marks an occupied cell, channel 1 its mean depth, metres.
        spec: its grid.
        slopes_x, slopes_y: the (b, c) grid of the vote.
        bin_m: histogram bin, metres.
        max_votes: the vote uses at most this many cells (every k-th); the refinement uses them all.
        backend: "native" (the C++ vote) or "reference" (NumPy); the same plane either way.

    Returns:
        The refined plane with its support, or None for an empty map.
    """
    _check_cgm(cgm, spec)
    _check_backend(backend)
    occupied = cgm[0] > 0
    n = int(occupied.sum())
    if n == 0:
        return None
    xs, ys = spec.cell_centers()
    iy, ix = np.nonzero(occupied)
    x, y = xs[ix], ys[iy]
    z = cgm[1][occupied].astype(np.float64)
    b = np.asarray(slopes_x, dtype=np.float64)
    c = np.asarray(slopes_y, dtype=np.float64)
    bb, cc = (v.reshape(-1) for v in np.meshgrid(b, c, indexing="ij"))  # (S,)
    # The vote runs on at most max_votes cells (every k-th occupied cell, row-major: deterministic); the
    # refinement below uses every cell.
    step = max(1, -(-n // max_votes))
    xv, yv, zv = x[::step], y[::step], z[::step]
    lo = float(zv.min()) - np.abs(b).max() * np.abs(xv).max() - np.abs(c).max() * np.abs(yv).max()
    hi = float(zv.max()) + np.abs(b).max() * np.abs(xv).max() + np.abs(c).max() * np.abs(yv).max()
    n_bins = int((hi - lo) / bin_m) + 2
    if backend == "native":
        s, k, _ = _native().plane_vote(*(np.ascontiguousarray(v) for v in (xv, yv, zv, b, c)), lo, bin_m, n_bins)
    else:
        r = zv[None, :] - bb[:, None] * xv[None, :] - cc[:, None] * yv[None, :]  # (S, n) residual depth, metres
        idx = ((r - lo) / bin_m).astype(np.int64)  # >= 0 by construction of lo
        flat = idx + (np.arange(len(bb)) * n_bins)[:, None]
        hist = np.bincount(flat.reshape(-1), minlength=len(bb) * n_bins).reshape(len(bb), n_bins)
        pairs = hist[:, :-1] + hist[:, 1:]  # two adjacent bins: a plane on a bin edge still wins
        s, k = np.unravel_index(int(np.argmax(pairs)), pairs.shape)
    r_all = z - bb[s] * x - cc[s] * y
    idx_all = ((r_all - lo) / bin_m).astype(np.int64)
    inliers = (idx_all == k) | (idx_all == k + 1)
    a0 = float(np.median(r_all[inliers]))
    # Refine by least squares on the cells within one bin of the voted plane (at least 3, else keep the vote).
    near = np.abs(r_all - a0) <= bin_m
    a, b_fit, c_fit = a0, float(bb[s]), float(cc[s])
    if int(near.sum()) >= 3:
        design = np.stack([np.ones(int(near.sum())), x[near], y[near]], axis=1)
        sol, *_ = np.linalg.lstsq(design, z[near], rcond=None)
        bounded = abs(sol[1]) <= 2 * np.abs(b).max() + 1e-9 and abs(sol[2]) <= 2 * np.abs(c).max() + 1e-9
        if np.all(np.isfinite(sol)) and bounded:
            a, b_fit, c_fit = (float(v) for v in sol)
    support = int((np.abs(z - (a + b_fit * x + c_fit * y)) <= bin_m).sum())
    return FencePlane(a, b_fit, c_fit, support, n)


def plane_relative_depth(cgm: np.ndarray, spec: GridSpec = GridSpec(), plane: FencePlane | None = None) -> np.ndarray:
    """(H, W) float32 depth of each occupied cell relative to the fence plane, metres (0 where empty).

    Negative values lie in front of the plane (towards the sensor). ``plane`` defaults to
    :func:`fit_fence_plane` of ``cgm``; a map with no occupied cell gives all zeros.
    """
    _check_cgm(cgm, spec)
    if plane is None:
        plane = fit_fence_plane(cgm, spec)
    out = np.zeros(cgm.shape[1:], dtype=np.float32)
    if plane is None:
        return out
    occupied = cgm[0] > 0
    out[occupied] = (cgm[1].astype(np.float64) - plane.grid_depth(spec))[occupied]
    return out
