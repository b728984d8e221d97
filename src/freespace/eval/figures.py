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
from matplotlib.patches import Patch

from freespace.core.annotate import choose_scale
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.grid.spec import GridSpec

_DPI = 110
#: Colours of the layout prior's classes (RGB): background, ego lane, other lanes.
LAYOUT_COLOURS: tuple[tuple[int, int, int], ...] = ((40, 40, 40), (220, 50, 50), (50, 90, 220))


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    FigureCanvasAgg(fig)
    final = Path(path)
    with atomic_write(final, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)
    return final


def _check_path(path: object) -> None:
    if not isinstance(path, str | os.PathLike) or str(path) == "":
        raise FreespaceInputError(f"path must be a file name (str or PathLike), got {path!r}")


#: What channel 0 of a CGM holds: hit counts (a single frame's map) or clamped log-odds (a fused map,
#: :class:`~freespace.grid.fusion.FusedCGM`); data set cards and CGMNet configs call it ``input_kind``.
INPUT_KINDS: tuple[str, ...] = ("counts", "log_odds")
InputKind = Literal["counts", "log_odds"]
CountScale = Literal["auto", "linear", "log"]


def cgm_input_kind(cgm: np.ndarray, meta: dict | None = None) -> InputKind:
    """What channel 0 of ``cgm`` holds: ``meta["input_kind"]`` where the map's metadata (a data set card, a CGM
    file's meta) says, else read off the values: hit counts are whole numbers >= 0, so a map with a negative or
    a fractional value in channel 0 holds log-odds.

    Args:
        cgm: (2, H, W) or (B, 2, H, W) CGM.
        meta: the map's metadata, or None.

    Raises:
        FreespaceInputError: ``meta["input_kind"]`` is neither ``"counts"`` nor ``"log_odds"``.
    """
    kind = (meta or {}).get("input_kind")
    if kind is not None:
        if kind not in INPUT_KINDS:
            raise FreespaceInputError(f"input_kind must be one of {INPUT_KINDS}, got {kind!r}")
        return kind
    c0 = np.asarray(cgm)[..., 0, :, :]
    whole = bool(np.all(c0 >= 0)) and bool(np.all(c0 == np.round(c0)))
    return "counts" if whole else "log_odds"


def count_scale_for(counts: np.ndarray) -> Literal["linear", "log"]:
    """``"log"`` when the non-zero hit counts span more than 2 decades (max > 100 x min: near surfaces give far
    more points per cell than far ones), else ``"linear"``
    (:func:`~freespace.core.annotate.choose_scale`)."""
    return choose_scale(counts, decades=2.0)


def channel_labels(spec: GridSpec, input_kind: InputKind, scale: str = "linear") -> dict[str, str]:
    """The titles, colour bar labels and blank-cell notes of a CGM's two channels, from what the map holds.

    Returns:
        ``{"title0", "bar0", "blank0", "title1", "bar1", "blank1"}``: e.g. "channel 0: hit count" / "hit count
        [points/cell], log scale" / "white: empty" and "channel 1: nearest depth z (smallest z per cell)" /
        "nearest depth z [m], linear scale" / "white: empty".
    """
    if input_kind == "counts":
        title0, bar0, blank0 = "channel 0: hit count", f"hit count [points/cell], {scale} scale", "white: empty"
    else:
        title0 = "channel 0: fused log-odds of occupancy"
        bar0, blank0 = "log-odds (> 0 occupied, < 0 free), linear scale", "white: 0, no evidence"
    which = "nearest" if spec.nearest else "mean"
    if input_kind == "counts":
        title1 = "channel 1: nearest depth z (smallest z per cell)" if spec.nearest else "channel 1: mean depth z"
    else:
        title1 = f"channel 1: {which} depth z, averaged over the frames"
    return {
        "title0": title0,
        "bar0": bar0,
        "blank0": blank0,
        "title1": title1,
        "bar1": f"{which} depth z [m], linear scale",
        "blank1": "white: no point",
    }


def cgm_figure(
    cgm: np.ndarray,
    spec: GridSpec,
    title: str = "",
    count_scale: CountScale = "auto",
    input_kind: InputKind | None = None,
) -> Figure:
    """The figure :func:`plot_cgm` writes (for a caller that adds to it or looks at its labels)."""
    if not isinstance(spec, GridSpec):
        raise FreespaceInputError(f"spec must be a GridSpec, got {type(spec).__name__}")
    if not isinstance(cgm, np.ndarray) or cgm.shape != spec.shape or cgm.dtype.kind not in "fiu":
        got = f"{cgm.shape} {cgm.dtype}" if isinstance(cgm, np.ndarray) else type(cgm).__name__
        raise FreespaceInputError(f"cgm must be a (2, H, W) = {spec.shape} float array for this GridSpec, got {got}")
    if not np.all(np.isfinite(cgm)):
        raise FreespaceInputError("cgm must be finite; it holds NaN or inf")
    if count_scale not in ("auto", "linear", "log"):
        raise FreespaceInputError(f"count_scale must be 'auto', 'linear' or 'log', got {count_scale!r}")
    if input_kind is not None and input_kind not in INPUT_KINDS:
        raise FreespaceInputError(f"input_kind must be one of {INPUT_KINDS} or None, got {input_kind!r}")
    kind = input_kind or cgm_input_kind(cgm)

    c0 = cgm[0].astype(np.float64)
    z = cgm[1].astype(np.float64)
    if kind == "counts":
        empty = c0 <= 0
        scale = count_scale_for(c0) if count_scale == "auto" else count_scale
        c_max = float(c0.max()) if not empty.all() else 1.0
        norm0: Normalize = (
            LogNorm(vmin=1.0, vmax=max(c_max, 10.0)) if scale == "log" else Normalize(0.0, max(c_max, 1.0))
        )
        cmap0 = "viridis"
        shown0 = np.ma.masked_where(empty, c0)
        no_depth = empty
    else:
        scale = "linear"
        lo, hi = float(c0.min()), float(c0.max())
        if lo < 0:  # evidence of free space (a miss update): blue below 0, red above
            bound = max(-lo, hi, 1e-6)
            norm0, cmap0 = Normalize(-bound, bound), "RdBu_r"
        else:
            norm0, cmap0 = Normalize(0.0, max(hi, 1e-6)), "viridis"
        shown0 = np.ma.masked_where(c0 == 0, c0)  # never hit (or no evidence left)
        no_depth = z <= 0
    depth = np.ma.masked_where(no_depth, z)
    labels = channel_labels(spec, kind, scale)
    extent = (spec.x_min, spec.x_max, spec.y_max, spec.y_min)  # y grows downward, image-like
    z_lo, z_hi = (float(depth.min()), float(depth.max())) if not no_depth.all() else (spec.z_min, spec.z_max)
    if z_hi - z_lo < 1e-3:
        z_lo, z_hi = z_lo - 0.01, z_hi + 0.01

    fig = Figure(figsize=(12.0, 4.8), layout="constrained")
    ax0, ax1 = fig.subplots(1, 2)
    panels = (
        (ax0, shown0, cmap0, norm0, "0"),
        (ax1, depth, "turbo_r", Normalize(z_lo, z_hi), "1"),
    )
    cells = f"{spec.width} x {spec.height} cells of {spec.resolution:g} m"
    for ax, data, cmap, norm, ch in panels:
        image = ax.imshow(data, cmap=cmap, norm=norm, extent=extent, interpolation="nearest", origin="upper")
        ax.set_facecolor("white")
        ax.set_xlabel("x [m] (right)")
        ax.set_ylabel("y [m] (down)")
        ax.set_title(f"{labels['title' + ch]}\n{cells}; {labels['blank' + ch]}", fontsize=10)
        ax.set_aspect("equal")
        fig.colorbar(image, ax=ax, label=labels["bar" + ch], shrink=0.9)
    if title:
        fig.suptitle(title)
    return fig


def plot_cgm(
    cgm: np.ndarray,
    spec: GridSpec,
    path: str | os.PathLike[str],
    title: str = "",
    count_scale: CountScale = "auto",
    input_kind: InputKind | None = None,
) -> Path:
    """Draw a CGM's two channels side by side and write them as a PNG.

    Left: channel 0, hit counts (points per cell) or, for a fused map, log-odds of occupancy; right: channel 1,
    the depth z per cell in metres, mean or nearest by ``spec.cell_depth``. Titles and colour bars say which,
    with units and scale. Empty cells are left white in both. Axes are the grid's x (right) and y (down, so the
    y axis runs downward like an image), in metres.

    Args:
        cgm: (2, H, W) float array, ``spec.shape``: channel 0 counts or log-odds, channel 1 depth z (metres,
            0 where empty).
        spec: the grid the map was made with (its extent labels the axes; its ``cell_depth`` names channel 1).
        path: PNG file to write (folders are created).
        title: figure title (optional).
        count_scale: colour scale of hit counts: ``"auto"`` (log where the counts span more than 2 decades,
            :func:`count_scale_for`), ``"linear"`` or ``"log"``; log-odds are always linear (already a log).
        input_kind: what channel 0 holds, ``"counts"`` or ``"log_odds"`` (a data set card's ``input_kind``);
            None: read off the values (:func:`cgm_input_kind`).

    Returns:
        The path written.
    """
    _check_path(path)
    return _save(cgm_figure(cgm, spec, title, count_scale, input_kind), path)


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
    fig.colorbar(image, ax=ax, label="depth z [m], linear scale", shrink=0.9)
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
    names = ("background", "ego lane", "other lanes")
    palette = np.array(LAYOUT_COLOURS, np.uint8)  # background, ego lane, other lanes
    for row, (name, stats) in zip(axes, sets.items(), strict=True):
        for ax, (what, layer) in zip(row[:2], (("ego lane", 1), ("other lanes", 2)), strict=True):
            im = ax.imshow(stats.frequency[layer], cmap="magma", norm=Normalize(0.0, 1.0), interpolation="nearest")
            ax.set_title(f"{name} ({stats.frames} maps): share of maps with {what}", fontsize=9)
            bar = fig.colorbar(im, ax=ax, shrink=0.85)
            bar.set_label("share of maps, linear", fontsize=8)
        row[2].imshow(palette[layout_prior(stats)], interpolation="nearest")
        row[2].set_title(f"{name}: layout prior (most frequent class)", fontsize=9)
        handles = [
            Patch(facecolor=np.asarray(c) / 255.0, edgecolor="black", label=n)
            for c, n in zip(palette, names, strict=True)
        ]
        row[2].legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.85)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    if title:
        fig.suptitle(title)
    return _save(fig, path)
