"""What a barn frame's CGM shows of the head that decides its label, against the simulator's truth.

The simulator's metadata (:func:`freespace.synth.barn.barn_frame`) gives the fence's front face (its depth on the
optical axis, yaw and pitch) and the most protruding seen head point (sensor frame). From those,
:func:`true_face_depth` gives the face's depth at every cell, and :func:`head_reading` what a map's cells say of
the head's protrusion: the largest ``reference - depth`` over the occupied cells near the head point. Read
against the true face, it tells how precisely the map itself resolves a protrusion (the information a model
has); read against a model's own fence plane, what that model was shown. ``benchmarks/collision_errors.py``
sorts a model's misclassified frames by these.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.grid.plane import floor_cells
from freespace.grid.spec import GridSpec


def _check_maps(cgms: object, spec: GridSpec, what: str = "cgms") -> np.ndarray:
    if not isinstance(cgms, np.ndarray) or cgms.ndim != 4 or cgms.shape[1:] != spec.shape:
        got = cgms.shape if isinstance(cgms, np.ndarray) else type(cgms).__name__
        raise FreespaceInputError(f"{what} must be (N, {', '.join(map(str, spec.shape))}) on the grid, got {got}")
    return cgms


def true_face_depth(frames: Sequence[Mapping[str, Any]], spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """The simulator's fence front face at every cell centre.

    Args:
        frames: per-frame metadata with ``fence_distance_m`` (depth of the face on the optical axis, metres),
            ``yaw_deg`` and ``pitch_deg``; a frame lacking one of them is not known.
        spec: the maps' grid.

    Returns:
        (N, 1, H, W) float32 face depth ``z = d + tan(yaw) x + tan(pitch) y`` (metres; exact for yaw or pitch
        alone, to second order for both), 0 where not known; and (N,) bool, the frames whose metadata has it.
    """
    xs, ys = spec.cell_centers()
    out = np.zeros((len(frames), 1, len(ys), len(xs)), dtype=np.float32)
    known = np.zeros(len(frames), dtype=bool)
    for i, frame in enumerate(frames):
        d, yaw, pitch = (frame.get(k) for k in ("fence_distance_m", "yaw_deg", "pitch_deg"))
        if d is None or yaw is None or pitch is None:
            continue
        known[i] = True
        out[i, 0] = (
            float(d) + np.tan(np.radians(float(yaw))) * xs[None, :] + np.tan(np.radians(float(pitch))) * ys[:, None]
        )
    return out, known


def head_reading(
    cgms: np.ndarray,
    reference: np.ndarray,
    frames: Sequence[Mapping[str, Any]],
    spec: GridSpec,
    window_m: float = 0.05,
    floor_slope: float | None = None,
) -> np.ndarray:
    """What each map's cells say of its deciding head's protrusion, metres toward the sensor.

    Args:
        cgms: (N, 2, H, W) maps on ``spec`` (channel 1 the cells' depth, metres).
        reference: (N, 1, H, W) the depth each cell is measured from, metres: the true face
            (:func:`true_face_depth`) or a model's fence plane.
        frames: per-frame metadata with ``head_x_m`` and ``head_y_m`` (sensor frame, metres: the most protruding
            seen head point), None for a frame without one.
        spec: the grid.
        window_m: cells whose centre is within this of the head point along x and along y count, metres.
        floor_slope: None, or the floor-like cells of :func:`freespace.grid.plane.floor_cells` with this slope
            are left out (the alley floor in front of the fence is not a head).

    Returns:
        (N,) float64: the largest ``reference - depth`` over the occupied cells in the window (the head's
        protrusion as the map shows it); NaN where the frame has no head point or no such cell.

    Raises:
        FreespaceInputError: arrays of the wrong shape, a window that is not a positive number.
    """
    cgms = _check_maps(cgms, spec)
    if not isinstance(reference, np.ndarray) or reference.shape != (len(cgms), 1, *spec.shape[1:]):
        got = reference.shape if isinstance(reference, np.ndarray) else type(reference).__name__
        raise FreespaceInputError(f"reference must be (N, 1, H, W) = {(len(cgms), 1, *spec.shape[1:])}, got {got}")
    if len(frames) != len(cgms):
        raise FreespaceInputError(f"{len(frames)} frames' metadata for {len(cgms)} maps")
    if not (isinstance(window_m, int | float) and np.isfinite(window_m) and window_m > 0):
        raise FreespaceInputError(f"window_m must be a number > 0, got {window_m!r}")
    xs, ys = spec.cell_centers()
    out = np.full(len(cgms), np.nan)
    for i, frame in enumerate(frames):
        hx, hy = frame.get("head_x_m"), frame.get("head_y_m")
        if hx is None or hy is None:
            continue
        cols = np.abs(xs - float(hx)) <= window_m
        rows = np.abs(ys - float(hy)) <= window_m
        cells = (cgms[i, 0] > 0) & rows[:, None] & cols[None, :]
        if floor_slope is not None:
            cells &= ~floor_cells(cgms[i], spec, floor_slope)
        if cells.any():
            rel = reference[i, 0].astype(np.float64) - cgms[i, 1].astype(np.float64)
            out[i] = float(rel[cells].max())
    return out
