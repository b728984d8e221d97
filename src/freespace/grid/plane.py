"""The fence plane of a Collision Grid Map: the one large surface across the view, ``z = a + b x + c y``.

A feed fence is a vertical surface; seen by a sensor yawed by psi and pitched by theta it is, in the sensor frame,
a plane whose depth changes linearly across the map: ``z = a + b x + c y`` with ``b ~ tan(psi)`` and
``c ~ tan(theta)`` (x right, y down, z forward, metres).

:func:`fit_fence_plane` finds it in three steps:

1. **Surface cells.** The alley floor (and the steep fronts of feed heaps, and silhouette edges) change depth
   fast from row to row: the floor's ``dz/dy`` is ``-1 / tan(theta)``, beyond -1.7 for pitches up to 30 degrees,
   while a fence's is ``tan(theta)``. Cells whose local slope (:func:`local_slopes`, from their occupied
   neighbours) is steeper than ``max_slope_x`` along x or ``max_slope_y`` along y do not vote; cells with no
   neighbour to judge by (a thin rail) do. Left in, the floor crosses every candidate plane in a line of cells
   across the whole map, which looks like a rail.
2. **Hough vote.** For every (b, c) of a slope grid, a histogram of ``z - b x - c y`` in ``bin_m`` bins; each cell
   is one vote (so that near surfaces, which get more points per cell, do not outvote the fence); at most
   ``max_votes`` cells vote (every k-th in row-major order), the refinement below uses them all. For every pair
   of adjacent bins the best slope pair is kept; the ``candidates`` strongest local maxima over the offset are the
   candidate planes, each refined by least squares on its cells; one that ends within two bins of a stronger
   one over the whole map is the same plane and is dropped.
3. **Selection.** A fence's cells are rails across the whole width and posts or bars down the whole height,
   with the cows, the barn and the floor behind them; a cow's body is a blob, partly hidden behind the rails.
   Each candidate scores ``rows * cols * (1 - 0.7 * front / (front + behind + 10))``: the rows and columns its cells
   span, times how rarely the cells two steps outside its outline lie more than 3 cm in front of it rather than
   behind. The best score wins.

On the paper-sized simulated test split of nearest depths this puts the plane more than 2 cm off the true face
on the optical axis in 6.8 % of frames (27 of 400), against 10.5 % for the largest vote over all cells
(``benchmarks/collision_plane_errors.py``); 26 of the 27 are neck rails, 11 of them frames that show fewer than
300 cells of the fence's face (a neck rail mostly above the view).
:func:`plane_relative_depth` turns channel 1 into the depth relative to the plane (negative: in front of the
fence, towards the sensor).

The fit runs in the C++ kernel (``backend="native"``, all three steps: 0.9 ms a frame on that test split, against
6.9 ms in NumPy, ``benchmarks/collision_plane_errors.py``; 2.5 ms with 2048 voting cells and 8 candidates,
8.6 ms with only the vote in C++) or in NumPy (``"reference"``, the oracle). Both vote on the same residuals with
the same float64 operations, so they find the same candidates; the least squares of the refinement sums in another
order, so the planes agree to rounding (about 1e-13 m), not to the bit.
"""

from __future__ import annotations

import functools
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
#: Largest local |dz/dx| and |dz/dy| of a cell that votes (step 1 of the module notes).
MAX_SLOPE_X: float = 0.6
MAX_SLOPE_Y: float = 0.8
#: Candidate planes scored (step 2). 2 rather than 8: on the paper-sized nearest-depth data set's 3600
#: training frames, planes more than 2 cm off the true face (or none) for 1, 2, 3, 4, 8 candidates: 324, 327,
#: 337, 352, 366 (test split: 36, 27, 26, 28, 31 of 400; ``benchmarks/collision_plane_errors.py --candidates``).
#: 2 is a quarter of the refinement's work. On scenes with clutter in front of the fence (a column, a trough,
#: a person's legs) the clutter and the cows behind often outvote the fence, and more candidates find it: on the
#: 300 test frames of the scene families (``barn_v2b``, docs/collision-families-2026-12-24.md) 112 bad planes
#: with 2, 92 with 4, 84 with 8, 86 with 16. A fence-plane CGMNet says how many it uses
#: (:attr:`freespace.models.cgmnet.CGMNetConfig.plane_candidates`).
CANDIDATES: int = 2
#: Most cells that vote (step 2; every k-th surface cell). 512 rather than 2048: 512 finds as many good planes
#: on that data set (327 bad of 3600 training planes against 331, 27 of 400 test ones against 28;
#: ``--max-votes``) at a quarter of the vote's cost; the refinement uses every surface cell.
MAX_VOTES: int = 512
#: A neighbour this much nearer than a candidate plane counts as in front of it, metres (step 3).
FRONT_M: float = 0.03
#: Weight of the share of neighbours in front in a candidate's score (step 3).
FRONT_WEIGHT: float = 0.7
#: Local |dz/dy| beyond which a neighbour is floor-like and not counted in step 3.
FLOOR_SLOPE_Y: float = 1.3
#: A fence-plane CGMNet's floor-like cells (:func:`floor_cells`): local dz/dy below minus this. The alley floor
#: seen from a sensor pitched down by at most 30 degrees has dz/dy = -1 / tan(pitch), below -1.7; a fence's is
#: tan(pitch), a head's front faces the sensor. The value the fit's score uses for floor-like neighbours.
FLOOR_CELLS_SLOPE: float = 1.3
#: How far behind the fence face a floor-like cell reads in a fence-plane CGMNet's depth channel, metres (its
#: reference depth is its own depth minus this; after the clamp of channel 1 that is the clamp's far end).
FLOOR_BEHIND_M: float = 1.0
#: The error for a map whose occupied cell has a depth that is not finite.
NOT_FINITE = "cannot fit a fence plane: an occupied cell's depth (channel 1) is not finite"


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
    if cgm.dtype.kind not in "biuf":
        raise FreespaceInputError(f"expected a CGM of real numbers, got dtype {cgm.dtype}")
    return cgm


def _dense(a: np.ndarray, dtype: type) -> np.ndarray:
    """``a`` as ``dtype``, C-contiguous and aligned, as the kernel reads it (a copy only where it is not)."""
    return np.require(a, dtype=dtype, requirements=["C", "A"])


#: Most histogram bins of the vote (the kernel's limit): finer bins over the map's depths are refused.
MAX_BINS = 1 << 24
#: Histogram cells (slopes x bins) the NumPy vote holds at once, 32 MiB: it runs over blocks of slopes.
_VOTE_HIST_CELLS = 1 << 22
#: ``candidates`` and ``max_votes`` above these mean "all" (so that they fit the kernel's integers).
_MAX_CANDIDATES = 1 << 31
_MAX_VOTES = 1 << 62


def _fit_options(
    slopes_x: object, slopes_y: object, bin_m: object, max_slope_x: object, max_slope_y: object, candidates: object
) -> tuple[np.ndarray, np.ndarray, float, float, float, int]:
    """The fit's options checked for both backends: slopes (n,) float64 finite and non-empty, ``bin_m`` finite
    and > 0, slope limits not NaN (inf: no limit), ``candidates`` an integer (clamped to [1, 2^31])."""
    slopes = []
    for name, value in (("slopes_x", slopes_x), ("slopes_y", slopes_y)):
        v = np.asarray(value)
        if v.dtype.kind not in "biuf" or v.size == 0:
            raise FreespaceInputError(f"{name} must be a non-empty array of real numbers, got {v.shape} {v.dtype}")
        v = v.astype(np.float64).reshape(-1)
        if not np.isfinite(v).all():
            raise FreespaceInputError(f"{name} must be finite")
        slopes.append(v)
    real = (int, float, np.integer, np.floating)
    if isinstance(bin_m, bool) or not isinstance(bin_m, real) or not (np.isfinite(bin_m) and bin_m > 0):
        raise FreespaceInputError(f"bin_m must be a finite number > 0 (metres), got {bin_m!r}")
    for name, value in (("max_slope_x", max_slope_x), ("max_slope_y", max_slope_y)):
        if isinstance(value, bool) or not isinstance(value, real) or np.isnan(value):
            raise FreespaceInputError(f"{name} must be a number (inf: no limit), got {value!r}")
    if isinstance(candidates, bool) or not isinstance(candidates, int | np.integer):
        raise FreespaceInputError(f"candidates must be an integer, got {candidates!r}")
    return (
        slopes[0],
        slopes[1],
        float(bin_m),
        float(max_slope_x),
        float(max_slope_y),
        min(max(1, int(candidates)), _MAX_CANDIDATES),
    )


def local_slopes(cgm: np.ndarray, spec: GridSpec = GridSpec()) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) float64 slopes ``dz/dx`` and ``dz/dy`` of channel 1 (dimensionless): central differences, or
    the one-sided difference where only one neighbour along that axis is occupied (the previous one first).

    NaN where the cell has no occupied neighbour along that axis (a rail one cell high has no ``dz/dy``), or is
    empty with at most one; an empty cell between two occupied ones gets their central difference (callers
    mask with the occupancy, as the C++ fit does).
    """
    _check_cgm(cgm, spec)
    z = np.where(cgm[0] > 0, cgm[1].astype(np.float64), np.nan)
    gx = np.full(z.shape, np.nan)
    gy = np.full(z.shape, np.nan)
    for g in (gx, gy.T):  # gy.T is a view: x and y by the same code
        zz = z if g is gx else z.T
        step = (zz[:, 1:] - zz[:, :-1]) / spec.resolution  # slope between neighbours j and j + 1
        g[:, 1:-1] = (zz[:, 2:] - zz[:, :-2]) / (2 * spec.resolution)
        before = np.full(zz.shape, np.nan)
        before[:, 1:] = step
        after = np.full(zz.shape, np.nan)
        after[:, :-1] = step
        missing = np.isnan(g)  # no central difference: the one-sided one, where there is a neighbour
        g[missing] = np.where(np.isnan(before[missing]), after[missing], before[missing])
    return gx, gy


def _dilate(mask: np.ndarray) -> np.ndarray:
    """One step of 4-neighbour dilation of a boolean (H, W) mask."""
    grown = mask.copy()
    grown[1:] |= mask[:-1]
    grown[:-1] |= mask[1:]
    grown[:, 1:] |= mask[:, :-1]
    grown[:, :-1] |= mask[:, 1:]
    return grown


def _refine(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    a0: float,
    b0: float,
    c0: float,
    bin_m: float,
    max_b: float,
    max_c: float,
) -> tuple[float, float, float]:
    """Least squares on the cells within one bin of ``z = a0 + b0 x + c0 y``, then once more on those within half
    a bin of that fit (cells that mix the fence with what is in front of or behind it drop out). Each step needs
    3 cells not on one line (:func:`lsq_plane`), slopes within (max_b, max_c); else the previous estimate stays."""
    a, b, c = a0, b0, c0
    near = np.abs(z - b * x - c * y - a) <= bin_m
    for _ in range(2):
        sol = lsq_plane(x[near], y[near], z[near])
        if sol is None or not (abs(sol[1]) <= max_b and abs(sol[2]) <= max_c):
            break
        a, b, c = sol
        near = np.abs(z - (a + b * x + c * y)) <= bin_m / 2
    return a, b, c


#: :func:`lsq_plane` calls cells on one line when ``sxx syy - sxy^2 <= LSQ_DEGENERATE (sxx + syy)^2`` (centred
#: sums; the C++ kernel's ``kLsqDegenerate``).
LSQ_DEGENERATE: float = 1e-10


def lsq_plane(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[float, float, float] | None:
    """Least-squares ``(a, b, c)`` of ``z = a + b x + c y`` over cells x, y, z (N,) metres, from the centred
    normal equations; None with fewer than 3 cells, cells on one line (b and c are not fixed), or a non-finite
    result. The C++ kernel solves the same equations (its sums run in another order: equal to rounding)."""
    if len(z) < 3:
        return None
    xm, ym, zm = float(np.mean(x)), float(np.mean(y)), float(np.mean(z))
    dx, dy, dz = x - xm, y - ym, z - zm
    sxx, sxy, syy = float(dx @ dx), float(dx @ dy), float(dy @ dy)
    sxz, syz = float(dx @ dz), float(dy @ dz)
    det = sxx * syy - sxy * sxy
    if not det > LSQ_DEGENERATE * (sxx + syy) ** 2:
        return None
    b = (syy * sxz - sxy * syz) / det
    c = (sxx * syz - sxy * sxz) / det
    a = zm - b * xm - c * ym
    return (a, b, c) if np.isfinite([a, b, c]).all() else None


def _score(rel: np.ndarray, surface: np.ndarray, neighbours: np.ndarray, bin_m: float) -> float:
    """Step 3 of the module notes for a candidate whose (H, W) relative depth is ``rel``, metres."""
    on_plane = surface & (np.abs(rel) <= bin_m)
    rows = int(on_plane.any(axis=1).sum())
    cols = int(on_plane.any(axis=0).sum())
    inner = _dilate(on_plane)
    ring = _dilate(inner) & ~inner & neighbours  # cells two steps outside the plane's outline
    front = int((rel[ring] < -FRONT_M).sum())
    behind = int((rel[ring] > FRONT_M).sum())
    return rows * cols * (1.0 - FRONT_WEIGHT * front / (front + behind + 10.0))


def _vote(
    xv: np.ndarray,
    yv: np.ndarray,
    zv: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    lo: float,
    n_bins: int,
    bin_m: float,
    backend: Backend,
) -> tuple[np.ndarray, np.ndarray]:
    """(n_bins - 1,) int64 best votes per pair of adjacent bins and the slope index that gives them."""
    if backend == "native":
        votes, slope = _native().plane_vote(*(_dense(v, np.float64) for v in (xv, yv, zv, b, c)), lo, bin_m, n_bins)
        return np.asarray(votes), np.asarray(slope)
    bb, cc = (v.reshape(-1) for v in np.meshgrid(b, c, indexing="ij"))  # (S,)
    best = np.full(n_bins - 1, -1, dtype=np.int64)
    arg = np.zeros(n_bins - 1, dtype=np.int64)
    block = max(1, _VOTE_HIST_CELLS // n_bins)  # slopes per histogram block: memory bounded for fine bins
    for s0 in range(0, len(bb), block):
        sb, sc = bb[s0 : s0 + block], cc[s0 : s0 + block]
        r = zv[None, :] - sb[:, None] * xv[None, :] - sc[:, None] * yv[None, :]  # (S', n) residual depth, metres
        idx = ((r - lo) / bin_m).astype(np.int64)  # >= 0 by construction of lo
        flat = idx + (np.arange(len(sb)) * n_bins)[:, None]
        hist = np.bincount(flat.reshape(-1), minlength=len(sb) * n_bins).reshape(len(sb), n_bins)
        pairs = hist[:, :-1] + hist[:, 1:]  # two adjacent bins: a plane on a bin edge still wins
        top = pairs.max(axis=0)
        better = top > best  # strictly: the first slope wins a tie, as one argmax over all of them
        best[better] = top[better]
        arg[better] = pairs.argmax(axis=0)[better] + s0
    return best, arg


def fit_fence_plane(
    cgm: np.ndarray,
    spec: GridSpec = GridSpec(),
    *,
    slopes_x: np.ndarray = SLOPES_X,
    slopes_y: np.ndarray = SLOPES_Y,
    bin_m: float = BIN_M,
    max_votes: int = MAX_VOTES,
    max_slope_x: float = MAX_SLOPE_X,
    max_slope_y: float = MAX_SLOPE_Y,
    candidates: int = CANDIDATES,
    backend: Backend = "native",
) -> FencePlane | None:
    """The fence plane of a CGM's occupied cells (module notes); None when no cell is occupied.

    Args:
        cgm: (2, H, W) CGM on ``spec``: channel 0 > 0 marks an occupied cell, channel 1 its mean depth, metres.
        spec: its grid.
        slopes_x, slopes_y: the (b, c) grid of the vote.
        bin_m: histogram bin, metres.
        max_votes: the vote uses at most this many cells (every k-th); the refinement uses them all.
        max_slope_x, max_slope_y: largest local |dz/dx|, |dz/dy| of a voting cell. Both infinite, or fewer
            than 3 cells passing: every occupied cell votes.
        candidates: local maxima of the vote that are refined and scored.
        backend: "native" (all in C++) or "reference" (NumPy); the same plane either way, to rounding.

    Returns:
        The chosen plane with its support, or None for an empty map.
    """
    _check_cgm(cgm, spec)
    _check_backend(backend)
    if isinstance(max_votes, bool) or not isinstance(max_votes, int | np.integer) or max_votes < 1:
        raise FreespaceInputError(f"max_votes must be an integer >= 1, got {max_votes!r}")
    max_votes = min(int(max_votes), _MAX_VOTES)
    slopes_x, slopes_y, bin_m, max_slope_x, max_slope_y, candidates = _fit_options(
        slopes_x, slopes_y, bin_m, max_slope_x, max_slope_y, candidates
    )
    occupied = cgm[0] > 0
    if backend == "native":  # the kernel tests for no occupied cell and for depths that are not finite itself
        return _fit_native(
            cgm, spec, occupied, slopes_x, slopes_y, bin_m, max_votes, max_slope_x, max_slope_y, candidates
        )
    n = int(occupied.sum())
    if n == 0:
        return None
    if not np.isfinite(cgm[1][occupied]).all():
        raise FreespaceInputError(NOT_FINITE)
    surface, neighbours = _voting_cells(cgm, spec, occupied, max_slope_x, max_slope_y)
    xs, ys = spec.cell_centers()
    iy, ix = np.nonzero(surface)
    x, y = xs[ix], ys[iy]
    z = cgm[1][surface].astype(np.float64)
    b = np.asarray(slopes_x, dtype=np.float64)
    c = np.asarray(slopes_y, dtype=np.float64)
    lo, peaks = _vote_peaks(x, y, z, b, c, bin_m, max_votes, candidates)
    depth = cgm[1].astype(np.float64)
    max_b, max_c = 2 * np.abs(b).max() + 1e-9, 2 * np.abs(c).max() + 1e-9  # bounds of a refined slope
    corners = _corners(spec)
    seen: list[np.ndarray] = []  # corner depths of the candidates refined so far
    best: tuple[float, FencePlane] | None = None  # score, plane
    for k, b0, c0 in peaks:
        r = z - b0 * x - c0 * y
        idx = ((r - lo) / bin_m).astype(np.int64)
        inliers = (idx == k) | (idx == k + 1)
        a0 = float(np.median(r[inliers])) if inliers.any() else float(lo + (k + 1) * bin_m)
        a_k, b_k, c_k = _refine(x, y, z, a0, float(b0), float(c0), bin_m, max_b, max_c)
        at_corners = a_k + b_k * corners[:, 0] + c_k * corners[:, 1]
        if any(np.abs(at_corners - other).max() <= 2 * bin_m for other in seen):
            continue  # the same plane as a stronger candidate, refined to slightly other slopes
        seen.append(at_corners)
        plane = FencePlane(a_k, b_k, c_k, 0, n)
        score = _score(depth - plane.grid_depth(spec), surface, neighbours, bin_m)
        if best is None or score > best[0]:
            best = (score, plane)
    assert best is not None  # the vote has at least one cell, so at least one peak
    plane = best[1]
    support = int((np.abs(depth - plane.grid_depth(spec))[occupied] <= bin_m).sum())
    return FencePlane(plane.a, plane.b, plane.c, support, n)


def _voting_cells(
    cgm: np.ndarray, spec: GridSpec, occupied: np.ndarray, max_slope_x: float, max_slope_y: float
) -> tuple[np.ndarray, np.ndarray]:
    """Step 1 of the module notes: the (H, W) bool surface cells that vote (every occupied cell when fewer than
    3 pass, or both bounds are infinite), and the occupied cells that are not floor-like (step 3's neighbours)."""
    gx, gy = local_slopes(cgm, spec)
    with np.errstate(invalid="ignore"):
        surface = occupied & ~(np.abs(gx) > max_slope_x) & ~(np.abs(gy) > max_slope_y)  # NaN: unknown, votes
        neighbours = occupied & ~(np.abs(gy) > FLOOR_SLOPE_Y)  # every occupied cell but floor-like ones
    if int(surface.sum()) < 3 or (np.isinf(max_slope_x) and np.isinf(max_slope_y)):
        surface = occupied
    return surface, neighbours


def _vote_peaks(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    bin_m: float,
    max_votes: int,
    candidates: int,
) -> tuple[float, list[tuple[int, np.float64, np.float64]]]:
    """Step 2's vote of the surface cells x, y, z (N,) metres over the slope grid ``b`` x ``c``: the offset of
    bin 0, metres, and the candidates, strongest first (ties: nearest first), each as (its first bin, the
    (b, c) of its best slope pair): local maxima of the best vote over the offset."""
    bb, cc = (v.reshape(-1) for v in np.meshgrid(b, c, indexing="ij"))  # (S,)
    # The vote runs on at most max_votes cells (every k-th, row-major: deterministic); the refinement uses all.
    step = max(1, -(-len(z) // max_votes))
    xv, yv, zv = x[::step], y[::step], z[::step]
    lo = float(zv.min()) - np.abs(b).max() * np.abs(xv).max() - np.abs(c).max() * np.abs(yv).max()
    hi = float(zv.max()) + np.abs(b).max() * np.abs(xv).max() + np.abs(c).max() * np.abs(yv).max()
    span = (hi - lo) / bin_m
    if not span <= MAX_BINS:  # (NaN and inf fail the compare, as in the kernel)
        raise FreespaceInputError(
            f"cannot fit a fence plane: the vote would need {span:.3g} bins of {bin_m} m; at most {MAX_BINS}"
        )
    n_bins = int(span) + 2
    votes, slope = _vote(xv, yv, zv, b, c, lo, n_bins, bin_m, "reference")
    left = np.concatenate([[-1], votes[:-1]])
    right = np.concatenate([votes[1:], [-1]])
    peaks = np.nonzero((votes > 0) & (votes >= left) & (votes >= right))[0]
    peaks = peaks[np.argsort(-votes[peaks], kind="stable")][: max(1, int(candidates))]
    return lo, [(int(k), bb[int(slope[k])], cc[int(slope[k])]) for k in peaks]


def _corners(spec: GridSpec) -> np.ndarray:
    """(4, 2) float64 corners (x, y) of the map, metres."""
    return np.array(
        [[spec.x_min, spec.y_min], [spec.x_min, spec.y_max], [spec.x_max, spec.y_min], [spec.x_max, spec.y_max]],
        dtype=np.float64,
    )


def _fit_error(exc: ValueError) -> FreespaceInputError:
    """The user-facing error of the C++ fit's ValueError."""
    if "not finite" in str(exc) and "depth" in str(exc):
        return FreespaceInputError(NOT_FINITE)
    return FreespaceInputError(f"cannot fit a fence plane: {exc}")


def _fit_native(
    cgm: np.ndarray,
    spec: GridSpec,
    occupied: np.ndarray,
    slopes_x: np.ndarray,
    slopes_y: np.ndarray,
    bin_m: float,
    max_votes: int,
    max_slope_x: float,
    max_slope_y: float,
    candidates: int,
) -> FencePlane | None:
    """:func:`fit_fence_plane`'s three steps in the C++ kernel; None for a map with no occupied cell."""
    xs, ys = spec.cell_centers()
    try:
        fit = _native().fit_plane(
            _dense(cgm[1], np.float64),
            _dense(occupied, np.uint8),
            _dense(xs, np.float64),
            _dense(ys, np.float64),
            _dense(slopes_x, np.float64),
            _dense(slopes_y, np.float64),
            _corners(spec).reshape(-1),
            float(bin_m),
            max_votes,
            float(max_slope_x),
            float(max_slope_y),
            float(FLOOR_SLOPE_Y),
            float(FRONT_M),
            float(FRONT_WEIGHT),
            int(candidates),
            float(spec.resolution),
        )
    except ValueError as exc:
        raise _fit_error(exc) from None
    if fit is None:  # no occupied cell
        return None
    a, b, c, support, cells = fit
    return FencePlane(float(a), float(b), float(c), int(support), int(cells))


@functools.lru_cache(maxsize=8)
def _fit_vectors(spec: GridSpec) -> tuple[np.ndarray, ...]:
    """(xs, ys, slopes_x, slopes_y, corners) of the default fit on ``spec``, float64, read-only."""
    xs, ys = spec.cell_centers()
    out = tuple(
        np.ascontiguousarray(v, dtype=np.float64).reshape(-1) for v in (xs, ys, SLOPES_X, SLOPES_Y, _corners(spec))
    )
    for v in out:
        v.setflags(write=False)
    return out


def floor_cells(cgm: np.ndarray, spec: GridSpec = GridSpec(), floor_slope: float = FLOOR_CELLS_SLOPE) -> np.ndarray:
    """(H, W) bool: the occupied cells whose local ``dz/dy`` (:func:`local_slopes`) is below ``-floor_slope``.

    Depth falls fast down the map where the sensor looks down on a horizontal surface: the alley floor in front
    of the fence and feed heaped on it. Those cells are never a cow's head; in a fence-plane CGMNet's depth
    channel they would read as "in front of the fence" by anything from 0 to the clamp, the band where a
    collision is decided (:func:`reference_depth` refers them behind the fence instead).
    """
    _, gy = local_slopes(cgm, spec)
    with np.errstate(invalid="ignore"):
        return (cgm[0] > 0) & (gy < -float(floor_slope))  # NaN (no neighbour along y): False


def reference_depth(
    cgm: np.ndarray, spec: GridSpec, plane: FencePlane | None, floor_slope: float | None = None
) -> np.ndarray:
    """(H, W) float64 reference depth of a fence-plane CGMNet's channel 1, metres: the plane's depth at the cell
    centres (zeros without a plane), and, with ``floor_slope``, the floor-like cells (:func:`floor_cells`) at
    their own depth minus :data:`FLOOR_BEHIND_M`, so that they read as behind the fence."""
    out = plane.grid_depth(spec) if plane is not None else np.zeros(spec.shape[1:])
    if floor_slope is not None and plane is not None:
        floor = floor_cells(cgm, spec, floor_slope)
        out[floor] = np.asarray(cgm[1], dtype=np.float64)[floor] - FLOOR_BEHIND_M
    return out


def fence_depth_f32(
    cgm: np.ndarray, spec: GridSpec = GridSpec(), floor_slope: float | None = None, candidates: int = CANDIDATES
) -> np.ndarray:
    """(H, W) float32 depth of a CGM's fence plane at the cell centres, metres; zeros for an empty map.

    The same values as ``reference_depth(cgm, spec, fit_fence_plane(cgm, spec, candidates=candidates),
    floor_slope).astype(np.float32)``, in one C++ call (the fit, the plane's depth and the floor-like cells, no
    arrays between them in Python): what a fence-plane CGMNet reads beside its map
    (:meth:`freespace.models.NativeCGMNet.side_input`).

    Args:
        cgm: (2, H, W) CGM on ``spec`` (float32 is read as it is, anything else is converted).
        floor_slope: None, or refer the floor-like cells behind the fence (:func:`reference_depth`).
        candidates: the fit's candidate planes (:func:`fit_fence_plane`).

    Raises:
        FreespaceInputError: a map of the wrong shape, an occupied cell whose depth is not finite, or
            ``candidates`` not an integer.
    """
    _check_cgm(cgm, spec)
    if isinstance(candidates, bool) or not isinstance(candidates, int | np.integer):
        raise FreespaceInputError(f"candidates must be an integer, got {candidates!r}")
    real = (int, float, np.integer, np.floating)
    if floor_slope is not None and (isinstance(floor_slope, bool) or not isinstance(floor_slope, real)):
        raise FreespaceInputError(f"floor_slope must be None or a number, got {floor_slope!r}")
    out = np.empty(spec.shape[1:], dtype=np.float32)
    xs, ys, sx, sy, corners = _fit_vectors(spec)
    try:
        _native().fence_depth(
            _dense(cgm, np.float32),
            xs,
            ys,
            sx,
            sy,
            corners,
            float(BIN_M),
            MAX_VOTES,
            float(MAX_SLOPE_X),
            float(MAX_SLOPE_Y),
            float(FLOOR_SLOPE_Y),
            float(FRONT_M),
            float(FRONT_WEIGHT),
            min(max(1, int(candidates)), _MAX_CANDIDATES),
            float(spec.resolution),
            float("nan") if floor_slope is None else float(floor_slope),
            float(FLOOR_BEHIND_M),
            out,
        )
    except ValueError as exc:
        raise _fit_error(exc) from None
    return out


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
