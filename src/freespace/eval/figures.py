"""Pictures of Collision Grid Maps and depth images, as PNG files.

Drawn on :class:`matplotlib.figure.Figure` with the Agg canvas directly: no pyplot, no global state, safe to
call from threads and from a CLI without a display. Files are written through
:func:`~freespace.core.atomic.atomic_write`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.grid.spec import GridSpec

_DPI = 110


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    FigureCanvasAgg(fig)
    final = Path(path)
    with atomic_write(final, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)
    return final


def _check_path(path: object) -> None:
    if not isinstance(path, str | os.PathLike) or str(path) == "":
        raise FreespaceInputError(f"path must be a file name (str or PathLike), got {path!r}")


def plot_cgm(
    cgm: np.ndarray,
    spec: GridSpec,
    path: str | os.PathLike[str],
    title: str = "",
    count_scale: Literal["linear", "log"] = "linear",
) -> Path:
    """Draw a CGM's two channels side by side and write them as a PNG.

    Left: points per cell; right: mean depth z per cell in metres. Empty cells (count 0) are left white in
    both. Axes are the grid's x (right) and y (down, so the y axis runs downward like an image), in metres.

    Args:
        cgm: (2, H, W) float array, ``spec.shape``: channel 0 count, channel 1 mean z (metres, 0 where empty).
        spec: the grid the map was made with (its extent labels the axes).
        path: PNG file to write (folders are created).
        title: figure title (optional).
        count_scale: "linear" or "log" colour scale for the counts (near objects give far more points per
            cell than far ones, so "log" shows both).

    Returns:
        The path written.
    """
    if not isinstance(spec, GridSpec):
        raise FreespaceInputError(f"spec must be a GridSpec, got {type(spec).__name__}")
    if not isinstance(cgm, np.ndarray) or cgm.shape != spec.shape or cgm.dtype.kind not in "fiu":
        got = f"{cgm.shape} {cgm.dtype}" if isinstance(cgm, np.ndarray) else type(cgm).__name__
        raise FreespaceInputError(f"cgm must be a (2, H, W) = {spec.shape} float array for this GridSpec, got {got}")
    if not np.all(np.isfinite(cgm)):
        raise FreespaceInputError("cgm must be finite; it holds NaN or inf")
    if count_scale not in ("linear", "log"):
        raise FreespaceInputError(f"count_scale must be 'linear' or 'log', got {count_scale!r}")
    _check_path(path)

    count = cgm[0].astype(np.float64)
    empty = count <= 0
    counts = np.ma.masked_where(empty, count)
    depth = np.ma.masked_where(empty, cgm[1].astype(np.float64))
    extent = (spec.x_min, spec.x_max, spec.y_max, spec.y_min)  # y grows downward, image-like

    fig = Figure(figsize=(12.0, 4.6), layout="constrained")
    ax_n, ax_z = fig.subplots(1, 2)
    c_max = float(count.max()) if not empty.all() else 1.0
    norm_n: Normalize = (
        LogNorm(vmin=1.0, vmax=max(c_max, 10.0)) if count_scale == "log" else Normalize(0.0, max(c_max, 1.0))
    )
    z_lo, z_hi = (float(depth.min()), float(depth.max())) if not empty.all() else (spec.z_min, spec.z_max)
    if z_hi - z_lo < 1e-3:
        z_lo, z_hi = z_lo - 0.01, z_hi + 0.01
    panels = (
        (ax_n, counts, "viridis", norm_n, "points per cell", "hit count"),
        (ax_z, depth, "turbo_r", Normalize(z_lo, z_hi), "mean depth z [m]", "mean depth z"),
    )
    for ax, data, cmap, norm, label, name in panels:
        image = ax.imshow(data, cmap=cmap, norm=norm, extent=extent, interpolation="nearest", origin="upper")
        ax.set_facecolor("white")
        ax.set_xlabel("x [m] (right)")
        ax.set_ylabel("y [m] (down)")
        ax.set_title(f"{name} ({spec.width} x {spec.height} cells of {spec.resolution:g} m)")
        ax.set_aspect("equal")
        fig.colorbar(image, ax=ax, label=label, shrink=0.9)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_depth(
    depth_m: np.ndarray,
    path: str | os.PathLike[str],
    title: str = "",
    *,
    depth_scale: float = 0.001,
    vmin: float | None = None,
    vmax: float | None = None,
) -> Path:
    """Draw a depth image and write it as a PNG; pixels without depth are left white.

    Args:
        depth_m: (H, W) depth z: a float array in metres (``inf``, NaN or <= 0 = no depth), or an integer z16
            array (0 = no depth) converted with ``depth_scale``.
        path: PNG file to write (folders are created).
        title: figure title (optional).
        depth_scale: metres per unit for integer input (D435: 0.001); ignored for floats.
        vmin, vmax: colour range in metres (default: the range of the valid pixels).

    Returns:
        The path written.
    """
    if not isinstance(depth_m, np.ndarray) or depth_m.ndim != 2 or depth_m.dtype.kind not in "fiu":
        got = f"{depth_m.shape} {depth_m.dtype}" if isinstance(depth_m, np.ndarray) else type(depth_m).__name__
        raise FreespaceInputError(f"depth_m must be an (H, W) float (metres) or z16 integer array, got {got}")
    if depth_m.size == 0:
        raise FreespaceInputError(f"depth_m must not be empty, got shape {depth_m.shape}")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise FreespaceInputError(f"depth_scale must be a finite number > 0 (metres per unit), got {depth_scale}")
    _check_path(path)

    z = depth_m.astype(np.float64) * (depth_scale if depth_m.dtype.kind in "iu" else 1.0)
    valid = np.isfinite(z) & (z > 0)
    data = np.ma.masked_where(~valid, np.where(valid, z, 0.0))
    lo = float(z[valid].min()) if valid.any() else 0.0
    hi = float(z[valid].max()) if valid.any() else 1.0
    lo, hi = lo if vmin is None else float(vmin), hi if vmax is None else float(vmax)
    if hi - lo < 1e-3:
        lo, hi = lo - 0.01, hi + 0.01

    h, w = z.shape
    side = 7.5 / max(h, w)  # inches per pixel of the longer side
    fig = Figure(figsize=(max(4.0, side * w + 1.5), max(3.0, side * h)), layout="constrained")
    ax = fig.subplots()
    image = ax.imshow(data, cmap="turbo_r", norm=Normalize(lo, hi), interpolation="nearest")
    ax.set_facecolor("white")
    ax.set_xlabel("u [px] (right)")
    ax.set_ylabel("v [px] (down)")
    fig.colorbar(image, ax=ax, label="depth z [m]", shrink=0.9)
    ax.set_title(title or f"depth {w} x {h}, {100.0 * valid.mean():.1f}% valid")
    return _save(fig, path)


def plot_layouts(sets: dict[str, object], path: str | os.PathLike[str], title: str = "") -> Path:
    """Where each set of drivable maps puts the road: one row per set, the share of its maps holding the ego lane
    and other lanes at each cell (0-1), and its layout prior (each cell's most frequent class).

    Args:
        sets: name -> :class:`~freespace.drive.layouts.LayoutStats` (all on one grid), e.g. real and simulated.
        path: PNG file to write (folders are created).
        title: figure title (optional).

    Returns:
        The path written.
    """
    from freespace.drive.layouts import LayoutStats, layout_prior

    if not isinstance(sets, dict) or not sets or not all(isinstance(s, LayoutStats) for s in sets.values()):
        raise FreespaceInputError("sets must be a non-empty dict of name -> LayoutStats")
    grids = {s.frequency.shape for s in sets.values()}
    if len(grids) != 1:
        raise FreespaceInputError(f"the sets' grids differ: {sorted(g[1:] for g in grids)}")
    _check_path(path)
    fig = Figure(figsize=(12.0, 2.6 * len(sets) + (0.4 if title else 0.0)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(sets), 3))
    palette = np.array([(40, 40, 40), (220, 50, 50), (50, 90, 220)], np.uint8)  # background, ego, other lanes
    for row, (name, stats) in zip(axes, sets.items(), strict=True):
        for ax, (what, layer) in zip(row[:2], (("ego lane", 1), ("other lanes", 2)), strict=True):
            im = ax.imshow(stats.frequency[layer], cmap="magma", norm=Normalize(0.0, 1.0), interpolation="nearest")
            ax.set_title(f"{name} ({stats.frames} maps): share of maps with {what}", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.85)
        row[2].imshow(palette[layout_prior(stats)], interpolation="nearest")
        row[2].set_title(f"{name}: layout prior (red ego lane, blue other lanes)", fontsize=9)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    if title:
        fig.suptitle(title)
    return _save(fig, path)
