"""Statistics of depth frames that a depth-sensor model can be tuned against: holes, edges, flying pixels, noise.

:func:`sensor_stats` measures one frame, or pools several, given only the measured depth (metres, 0 = no depth)
and no ground truth, so that a real camera's frames and a simulator's frames are measured the same way. All
windows are square (Chebyshev radius r: (2r + 1) x (2r + 1) pixels) and cut at the image border. With z_p the
depth of pixel p, the quantities are:

* **Holes**: pixels without depth. A hole is put in a range bin by the mean depth of the valid pixels within
  ``hole_radius_px`` of it; a hole with none is *unassigned* (inside a large region without depth).
  ``hole_fraction`` of a bin = holes / (holes + valid pixels) of the bin, valid pixels binned by their own depth.
* **Depth discontinuity** (the *edge zone*): pixels whose window of radius ``edge_radius_px`` holds valid depths
  ``near = min z`` and ``far = max z`` with ``far - near > jump_rel * near``. Holes in the window are skipped,
  so a band of holes along an edge lies inside the zone when it is narrower than the window.
  ``edge_hole_fraction``: holes among the pixels of the edge zone; ``other_hole_fraction``: holes among the
  pixels outside it that have a valid pixel within ``hole_radius_px`` (large empty regions are left out of both).
* **Flying pixels**: valid pixels lying between two surfaces instead of on one. With ``near`` and ``far`` the
  smallest and largest valid depth in the window of radius ``flying_radius_px`` around p (p included), p flies
  when the window spans a jump, ``far - near > jump_rel * near``, and p keeps clear of both levels:
  ``min(z_p - near, far - z_p) > max(flying_margin * (far - near), flying_min_offset_rel * z_p)``.
  A pixel on either surface (whatever its noise, up to the margin) or at the window's extreme never flies; a
  steep smooth slope can (its window spans more than ``jump_rel``): measure real and simulated frames alike.
  ``flying_fraction``: flying / valid pixels; ``flying_edge_fraction``: flying / valid pixels of the edge zone.
* **Noise**: for every pixel whose 5 x 5 window is all valid and smooth (``far - near <= jump_rel * near``), the
  residual of the least-squares plane ``z = a + b u + c v`` fitted to the window, at its centre. On the centred
  5 x 5 grid the fit's value at the centre is the window mean, so the residual is ``z_p - mean`` and its variance
  is ``sigma^2 (1 - 1/25)`` for white noise of RMS sigma (the centre's leverage is 1/25). Per range bin (by z_p),
  ``noise_sigma_m = robust_rms(residual) / sqrt(24/25)``, the RMS of the residuals within 4 sigmas of their median
  (:func:`robust_rms`: robust to the odd outlier and step, and to depths that come in steps). Compare it with
  Intel's stereo RMS error ``sigma(z) = subpixel * z^2 / (fx * baseline)`` (:func:`intel_sigma`):
  ``implied_subpixel`` inverts it at the bin's median depth, and ``fitted_subpixel`` is the same robust RMS
  over all patches of all bins with each residual normalised by ``z_p^2 / (fx * baseline)``. The residual sees
  only the noise that varies from pixel to pixel: a stereo camera's matching window (and any smoothing filter)
  correlates neighbours, which lowers it against the absolute error a flat target would show.
* **Temporal noise** (two frames or more of a static scene, in order): at the pixels valid and smooth (as above)
  in two consecutive frames, the difference of the two depths; per range bin (by their mean),
  ``temporal_sigma_m = robust_rms(difference) / sqrt(2)``, and ``temporal_subpixel`` / ``fitted_temporal_subpixel``
  as for the spatial noise. It holds the spatially correlated part of the noise too: where it exceeds the plane
  residual, neighbouring pixels err together. Anything that moves between the frames adds to it.

Everything is vectorised NumPy: an 848 x 480 frame takes well under a second.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from freespace.core.camera import PRESETS
from freespace.core.errors import FreespaceInputError

#: Default range bins, metres: the D435 in a barn sees rails at 0.5-1 m, an animal at 1-2 m, the floor at 2-3.5 m.
RANGE_EDGES_M: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
#: Noise figures keep the values within this many sigmas of the median (:func:`robust_rms`).
CLIP_SIGMAS = 4.0
#: Fewest samples (patches, pixel pairs) a noise figure is given for.
MIN_SAMPLES = 50
_MAD_TO_SIGMA = 1.4826  # sigma / MAD of a Gaussian
_CENTRE_LEVERAGE = 1.0 / 25.0  # hat-matrix diagonal at the centre of a plane fit on a 5 x 5 grid


@dataclass(frozen=True)
class RangeBin:
    """Holes and noise in one range bin ``[lo_m, hi_m)``.

    Attributes:
        lo_m, hi_m: the bin, metres.
        valid_pixels: pixels with depth in the bin.
        hole_pixels: holes whose neighbourhood depth falls in the bin.
        hole_fraction: hole_pixels / (hole_pixels + valid_pixels), NaN for an empty bin.
        other_hole_fraction: the same outside the edge zone (holes that no depth edge explains).
        noise_patches: smooth all-valid 5 x 5 windows centred in the bin.
        median_depth_m: median depth of those patch centres (NaN without patches).
        noise_sigma_m: robust RMS of the plane residual, metres (NaN with fewer than :data:`MIN_SAMPLES` patches).
        implied_subpixel: ``noise_sigma_m * fx * baseline / median_depth_m^2``, pixels.
        temporal_pairs: pixel pairs of consecutive frames in the bin (0 for one frame).
        temporal_sigma_m: robust RMS of the frame-to-frame change over sqrt(2), metres (NaN under
            :data:`MIN_SAMPLES` pairs).
        temporal_subpixel: ``temporal_sigma_m * fx * baseline / z^2`` at the pairs' median depth z, pixels.
    """

    lo_m: float
    hi_m: float
    valid_pixels: int
    hole_pixels: int
    hole_fraction: float
    other_hole_fraction: float
    noise_patches: int
    median_depth_m: float
    noise_sigma_m: float
    implied_subpixel: float
    temporal_pairs: int
    temporal_sigma_m: float
    temporal_subpixel: float


@dataclass(frozen=True)
class SensorStats:
    """What :func:`sensor_stats` measured (the module docstring defines each quantity).

    Attributes:
        frames: frames pooled.
        pixels: pixels in all.
        valid_pixels: pixels with depth.
        valid_fraction: valid_pixels / pixels.
        median_depth_m: median of the valid depths, metres.
        unassigned_hole_fraction: holes with no valid pixel within ``hole_radius_px``, per pixel.
        edge_zone_fraction: pixels in the edge zone / pixels.
        edge_hole_fraction: holes / pixels in the edge zone.
        other_hole_fraction: holes / pixels outside it (with a valid pixel near).
        flying_pixels: flying pixels.
        flying_fraction: flying_pixels / valid_pixels.
        flying_edge_fraction: flying pixels / valid pixels in the edge zone.
        fitted_subpixel: Intel's ``subpixel`` that best explains the noise of all bins, pixels.
        fitted_temporal_subpixel: the same for the temporal noise (NaN for one frame).
        bins: per range bin.
        settings: the thresholds used (``jump_rel``, radii, ``fx``, ``baseline_m``, ...).
    """

    frames: int
    pixels: int
    valid_pixels: int
    valid_fraction: float
    median_depth_m: float
    unassigned_hole_fraction: float
    edge_zone_fraction: float
    edge_hole_fraction: float
    other_hole_fraction: float
    flying_pixels: int
    flying_fraction: float
    flying_edge_fraction: float
    fitted_subpixel: float
    fitted_temporal_subpixel: float
    bins: tuple[RangeBin, ...]
    settings: Mapping[str, float]

    @property
    def hole_fraction(self) -> float:
        """Pixels without depth / pixels."""
        return 1.0 - self.valid_fraction

    def to_dict(self) -> dict:
        """JSON-ready (NaN becomes None)."""
        out = asdict(self)
        out["settings"] = dict(self.settings)
        return _finite_or_none(out)


def _finite_or_none(value):
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def intel_sigma(z_m: np.ndarray | float, subpixel: float, fx: float, baseline_m: float) -> np.ndarray | float:
    """Intel's RMS depth error of a stereo camera, metres: ``subpixel * z^2 / (fx * baseline)``.

    Args:
        z_m: depth, metres.
        subpixel: RMS disparity error, pixels (about 0.08 for a D435 on a textured surface).
        fx: focal length, pixels (446.8 for the D435 at 848 x 480).
        baseline_m: stereo baseline, metres (0.050 for the D435).
    """
    return subpixel * np.square(z_m) / (fx * baseline_m)


def _windowed(values: np.ndarray, radius: int, ufunc: np.ufunc, fill: float) -> np.ndarray:
    """(2r + 1) x (2r + 1) running ``ufunc`` (np.minimum / np.maximum) over the last two axes, ``fill`` outside;
    separable, one shifted slice at a time (faster than a reduction over a strided window axis)."""
    out = values
    for axis in (values.ndim - 1, values.ndim - 2):
        n = out.shape[axis]
        pad = [(0, 0)] * out.ndim
        pad[axis] = (radius, radius)
        moved = np.moveaxis(np.pad(out, pad, constant_values=fill), axis, 0)  # a view, the window axis first
        acc = moved[:n].copy()
        for shift in range(1, 2 * radius + 1):
            ufunc(acc, moved[shift : shift + n], out=acc)
        out = np.moveaxis(acc, 0, axis)
    return out


def _box_sum(values: np.ndarray, radius: int) -> np.ndarray:
    """Sum over the (2r + 1) x (2r + 1) window of each pixel (zeros outside), last two axes; integral image."""
    pad = [(0, 0)] * (values.ndim - 2)
    c = np.pad(values.astype(np.float64), [*pad, (radius + 1, radius), (radius + 1, radius)])
    c = c.cumsum(axis=-1).cumsum(axis=-2)
    k = 2 * radius + 1
    return c[..., k:, k:] - c[..., :-k, k:] - c[..., k:, :-k] + c[..., :-k, :-k]


def _checked_frames(depth_m: object) -> np.ndarray:
    if not isinstance(depth_m, np.ndarray) or depth_m.ndim not in (2, 3) or depth_m.dtype.kind not in "fiu":
        got = f"{depth_m.shape} {depth_m.dtype}" if isinstance(depth_m, np.ndarray) else type(depth_m).__name__
        raise FreespaceInputError(f"depth_m must be an (H, W) or (N, H, W) array of metres, got {got}")
    frames = depth_m.astype(np.float64)[None] if depth_m.ndim == 2 else depth_m.astype(np.float64)
    if frames.shape[0] == 0 or frames.shape[1] < 5 or frames.shape[2] < 5:
        raise FreespaceInputError(f"depth_m must hold frames of at least 5 x 5 pixels, got {depth_m.shape}")
    return frames


def sensor_stats(
    depth_m: np.ndarray,
    *,
    range_edges_m: Sequence[float] = RANGE_EDGES_M,
    jump_rel: float = 0.08,
    edge_radius_px: int = 3,
    hole_radius_px: int = 5,
    flying_radius_px: int = 2,
    flying_margin: float = 0.2,
    flying_min_offset_rel: float = 0.02,
    fx: float = PRESETS["d435-848x480"].fx,
    baseline_m: float = 0.050,
) -> SensorStats:
    """Measure holes, edge dropouts, flying pixels and noise against range (definitions: the module docstring).

    Args:
        depth_m: (H, W) or (N, H, W) depth z in metres (sensor frame); 0, negative or non-finite = no depth.
            N frames are pooled: counts add up, medians run over all of them.
        range_edges_m: increasing bin edges, metres.
        jump_rel: a depth discontinuity is a spread of valid depths over this share of the nearer one.
        edge_radius_px: window radius of the edge zone, pixels.
        hole_radius_px: window radius that gives a hole its range, pixels.
        flying_radius_px: window radius of the flying-pixel test, pixels.
        flying_margin: share of the jump a flying pixel keeps from both levels.
        flying_min_offset_rel: and at least this share of its own depth (above the noise).
        fx: focal length, pixels, and baseline_m: stereo baseline, metres, for ``implied_subpixel``
            (defaults: the D435 at 848 x 480).

    Returns:
        SensorStats (counts pooled over the frames).
    """
    frames = _checked_frames(depth_m)
    settings = {
        "jump_rel": jump_rel,
        "edge_radius_px": edge_radius_px,
        "hole_radius_px": hole_radius_px,
        "flying_radius_px": flying_radius_px,
        "flying_margin": flying_margin,
        "flying_min_offset_rel": flying_min_offset_rel,
        "fx": fx,
        "baseline_m": baseline_m,
    }
    edges = _checked_settings(range_edges_m, settings)
    px = _pixel_classes(frames, settings)
    noise = _noise_samples(frames, px.valid, jump_rel)
    scale = fx * baseline_m
    bins = tuple(_range_bin(float(lo), float(hi), px, noise, scale) for lo, hi in itertools.pairwise(edges))
    in_bins = (noise.patch_z >= edges[0]) & (noise.patch_z < edges[-1])
    fitted = _binned_sigma(noise.patch_r[in_bins] * scale / np.square(noise.patch_z[in_bins]), noise.patch_z[in_bins])
    pairs_in = (noise.pair_z >= edges[0]) & (noise.pair_z < edges[-1])
    fitted_temporal = _binned_sigma(
        noise.pair_d[pairs_in] * scale / np.square(noise.pair_z[pairs_in]), noise.pair_z[pairs_in]
    )
    valid, holes = px.valid, ~px.valid
    n_valid = int(valid.sum())
    return SensorStats(
        frames=int(frames.shape[0]),
        pixels=int(valid.size),
        valid_pixels=n_valid,
        valid_fraction=n_valid / valid.size,
        median_depth_m=float(np.median(frames[valid])) if n_valid else math.nan,
        unassigned_hole_fraction=float(np.count_nonzero(holes & ~px.near_valid)) / valid.size,
        edge_zone_fraction=float(px.edge_zone.mean()),
        edge_hole_fraction=_share(holes, px.edge_zone),
        other_hole_fraction=_share(holes, ~px.edge_zone & px.near_valid),
        flying_pixels=int(np.count_nonzero(px.flying)),
        flying_fraction=_share(px.flying, valid),
        flying_edge_fraction=_share(px.flying, valid & px.edge_zone),
        fitted_subpixel=fitted[0],
        fitted_temporal_subpixel=fitted_temporal[0],
        bins=bins,
        settings={k: v if k.endswith("_px") else float(v) for k, v in settings.items()},
    )


def _checked_settings(range_edges_m: Sequence[float], settings: Mapping[str, float]) -> np.ndarray:
    """The range bin edges (B + 1,) float64 metres, with every setting of :func:`sensor_stats` checked.

    Raises:
        FreespaceInputError: edges not increasing and finite, a radius not in [1, 32], a threshold or the camera
            not a finite number > 0, or ``flying_margin`` >= 0.5.
    """
    edges = np.asarray(range_edges_m, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or not np.all(np.isfinite(edges)) or np.any(np.diff(edges) <= 0):
        raise FreespaceInputError(f"range_edges_m must be at least 2 increasing finite metres, got {range_edges_m!r}")
    for name in ("edge_radius_px", "hole_radius_px", "flying_radius_px"):
        r = settings[name]
        if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= 32:
            raise FreespaceInputError(f"{name} must be an integer in [1, 32], got {r!r}")
    for name in ("jump_rel", "flying_margin", "flying_min_offset_rel", "fx", "baseline_m"):
        value = settings[name]
        if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
            raise FreespaceInputError(f"{name} must be a finite number > 0, got {value!r}")
    if settings["flying_margin"] >= 0.5:
        raise FreespaceInputError(
            f"flying_margin must be < 0.5 (a share of the jump on each side), got {settings['flying_margin']}"
        )
    return edges


@dataclass(frozen=True)
class _PixelClasses:
    """Per pixel of the (N, H, W) frames (module notes): ``valid`` (has depth), ``z`` (its depth, metres, NaN for
    a hole), ``edge_zone``, ``hole_range`` (a hole's neighbourhood depth, metres, NaN with no valid pixel near),
    ``near_valid`` (a valid pixel within ``hole_radius_px``) and ``flying``."""

    valid: np.ndarray
    z: np.ndarray
    edge_zone: np.ndarray
    hole_range: np.ndarray
    near_valid: np.ndarray
    flying: np.ndarray


def _pixel_classes(frames: np.ndarray, settings: Mapping[str, Any]) -> _PixelClasses:
    """The edge zone, the holes' ranges and the flying pixels of (N, H, W) depth frames, metres."""
    jump_rel = settings["jump_rel"]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(frames) & (frames > 0)
    z = np.where(valid, frames, np.nan)  # (N, H, W) metres
    z_lo = np.where(valid, frames, np.inf)
    z_hi = np.where(valid, frames, -np.inf)

    # Edge zone: the window's valid depths spread over jump_rel of the nearer one.
    near = _windowed(z_lo, settings["edge_radius_px"], np.minimum, np.inf)
    far = _windowed(z_hi, settings["edge_radius_px"], np.maximum, -np.inf)
    with np.errstate(invalid="ignore"):
        edge_zone = np.isfinite(near) & (far - near > jump_rel * near)

    # Hole ranges: the mean depth of the valid pixels within hole_radius_px.
    hole_radius = settings["hole_radius_px"]
    count = _box_sum(valid, hole_radius)
    with np.errstate(invalid="ignore", divide="ignore"):
        hole_range = np.where(count > 0, _box_sum(np.where(valid, frames, 0.0), hole_radius) / count, np.nan)

    # Flying pixels: between the two depth levels of a jump, clear of both.
    f_near = _windowed(z_lo, settings["flying_radius_px"], np.minimum, np.inf)
    f_far = _windowed(z_hi, settings["flying_radius_px"], np.maximum, -np.inf)
    with np.errstate(invalid="ignore"):
        gap = f_far - f_near
        clearance = np.minimum(z - f_near, f_far - z)
        keep_clear = np.maximum(settings["flying_margin"] * gap, settings["flying_min_offset_rel"] * z)
        flying = valid & (gap > jump_rel * f_near) & (clearance > keep_clear)
    return _PixelClasses(valid, z, edge_zone, hole_range, count > 0, flying)


@dataclass(frozen=True)
class _NoiseSamples:
    """The spatial noise's patch centres (depth ``patch_z``, metres; residual ``patch_r`` scaled to the noise's
    RMS, metres) and the temporal noise's pixel pairs (mean depth ``pair_z``, change over sqrt(2) ``pair_d``)."""

    patch_z: np.ndarray
    patch_r: np.ndarray
    pair_z: np.ndarray
    pair_d: np.ndarray


def _noise_samples(frames: np.ndarray, valid: np.ndarray, jump_rel: float) -> _NoiseSamples:
    """The noise samples of (N, H, W) depth frames, metres: smooth, all-valid 5 x 5 windows (module notes)."""
    # Noise: centre residual of the plane fit on smooth, all-valid 5 x 5 windows.
    full = _box_sum(valid, 2) == 25
    s_near = _windowed(np.where(valid, frames, np.inf), 2, np.minimum, np.inf)
    s_far = _windowed(np.where(valid, frames, -np.inf), 2, np.maximum, -np.inf)
    with np.errstate(invalid="ignore"):
        smooth = full & (s_far - s_near <= jump_rel * s_near)
    residual = frames - _box_sum(np.where(valid, frames, 0.0), 2) / 25.0
    patch_z = frames[smooth]
    patch_r = residual[smooth] / math.sqrt(1.0 - _CENTRE_LEVERAGE)  # unit variance for white noise of RMS sigma

    # Temporal noise: consecutive frames, where both are smooth; the change over sqrt(2).
    both = smooth[1:] & smooth[:-1]
    pair_z = (0.5 * (frames[1:] + frames[:-1]))[both]
    pair_d = (frames[1:] - frames[:-1])[both] / math.sqrt(2.0)
    return _NoiseSamples(patch_z, patch_r, pair_z, pair_d)


def _range_bin(lo: float, hi: float, px: _PixelClasses, noise: _NoiseSamples, scale: float) -> RangeBin:
    """The holes and noise of the range bin [lo, hi) metres; ``scale`` is fx * baseline (pixels x metres)."""
    with np.errstate(invalid="ignore"):
        valid_in = px.valid & (px.z >= lo) & (px.z < hi)
        holes_in = ~px.valid & (px.hole_range >= lo) & (px.hole_range < hi)
    n_valid_in, n_holes_in = int(np.count_nonzero(valid_in)), int(np.count_nonzero(holes_in))
    other_valid = int(np.count_nonzero(valid_in & ~px.edge_zone))
    other_holes = int(np.count_nonzero(holes_in & ~px.edge_zone))
    sel = (noise.patch_z >= lo) & (noise.patch_z < hi)
    sigma, median_z = _binned_sigma(noise.patch_r[sel], noise.patch_z[sel])
    pair = (noise.pair_z >= lo) & (noise.pair_z < hi)
    t_sigma, t_z = _binned_sigma(noise.pair_d[pair], noise.pair_z[pair])
    return RangeBin(
        lo_m=lo,
        hi_m=hi,
        valid_pixels=n_valid_in,
        hole_pixels=n_holes_in,
        hole_fraction=_ratio(n_holes_in, n_holes_in + n_valid_in),
        other_hole_fraction=_ratio(other_holes, other_holes + other_valid),
        noise_patches=int(np.count_nonzero(sel)),
        median_depth_m=median_z,
        noise_sigma_m=sigma,
        implied_subpixel=sigma * scale / median_z**2,
        temporal_pairs=int(np.count_nonzero(pair)),
        temporal_sigma_m=t_sigma,
        temporal_subpixel=t_sigma * scale / t_z**2,
    )


def _share(mask: np.ndarray, among: np.ndarray) -> float:
    return _ratio(int(np.count_nonzero(mask & among)), int(np.count_nonzero(among)))


def _ratio(part: int, whole: int) -> float:
    return part / whole if whole else math.nan


def _binned_sigma(values: np.ndarray, depths: np.ndarray) -> tuple[float, float]:
    """(:func:`robust_rms` of ``values``, the median of ``depths``); the RMS is NaN under :data:`MIN_SAMPLES`."""
    median_z = float(np.median(depths)) if depths.size else math.nan
    return (robust_rms(values) if values.size >= MIN_SAMPLES else math.nan), median_z


def robust_rms(values: np.ndarray, clip: float = CLIP_SIGMAS) -> float:
    """RMS about the median of the values within ``clip`` sigmas of it, sigma re-estimated twice.

    The first sigma is 1.4826 x the median absolute deviation (the RMS of Gaussian values), or the plain RMS when
    that is 0: a camera's depths come in steps (1 mm z16 units, 1/32 px of disparity), and when most differences
    are 0 the MAD is 0 or a whole step whatever the spread. The RMS of the kept values does not jump with the
    steps; the clip keeps the odd outlier (a step in a patch, a pixel that moved) out. Clipping Gaussian values at
    4 sigmas lowers their RMS by 0.1 %.

    Args:
        values: (N,) float.
        clip: sigmas kept on each side of the median.

    Returns:
        The RMS, in the values' unit; NaN for no values.
    """
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.size == 0:
        return math.nan
    centre = float(np.median(x))
    dev = x - centre
    sigma = _MAD_TO_SIGMA * float(np.median(np.abs(dev)))
    if sigma == 0:
        sigma = float(np.sqrt(np.mean(np.square(dev))))
    for _ in range(2):
        kept = dev[np.abs(dev) <= clip * sigma]
        if kept.size == 0 or sigma == 0:
            break
        sigma = float(np.sqrt(np.mean(np.square(kept))))
    return sigma


def markdown_stats(columns: Mapping[str, SensorStats]) -> str:
    """A markdown table, a column per named :class:`SensorStats` (e.g. ``{"real": ..., "simulated": ...}``), a
    row per quantity; range bins by their edges in metres, noise in millimetres."""
    if not columns:
        raise FreespaceInputError("markdown_stats needs at least one column")
    stats = list(columns.values())
    first = stats[0].bins
    if any([(b.lo_m, b.hi_m) for b in s.bins] != [(b.lo_m, b.hi_m) for b in first] for s in stats):
        raise FreespaceInputError("markdown_stats columns must share their range bins")

    def pct(x: float) -> str:
        return "-" if not math.isfinite(x) else f"{100 * x:.1f} %"

    def num(x: float, digits: int, scale: float = 1.0) -> str:
        return "-" if not math.isfinite(x) else f"{scale * x:.{digits}f}"

    rows: list[tuple[str, list[str]]] = [
        ("frames", [str(s.frames) for s in stats]),
        ("valid pixels", [pct(s.valid_fraction) for s in stats]),
        ("median depth (m)", [num(s.median_depth_m, 2) for s in stats]),
        ("holes in large empty regions", [pct(s.unassigned_hole_fraction) for s in stats]),
        ("edge zone (share of pixels)", [pct(s.edge_zone_fraction) for s in stats]),
        ("holes in the edge zone", [pct(s.edge_hole_fraction) for s in stats]),
        ("holes elsewhere", [pct(s.other_hole_fraction) for s in stats]),
        ("flying pixels (of valid)", [pct(s.flying_fraction) for s in stats]),
        ("flying pixels (of valid, edge zone)", [pct(s.flying_edge_fraction) for s in stats]),
        ("fitted subpixel, plane residual (px)", [num(s.fitted_subpixel, 3) for s in stats]),
        ("fitted subpixel, frame to frame (px)", [num(s.fitted_temporal_subpixel, 3) for s in stats]),
    ]
    per_bin = (
        ("holes", lambda b: pct(b.hole_fraction)),
        ("holes outside the edge zone", lambda b: pct(b.other_hole_fraction)),
        ("noise sigma, plane residual (mm)", lambda b: num(b.noise_sigma_m, 2, 1000.0)),
        ("noise sigma, frame to frame (mm)", lambda b: num(b.temporal_sigma_m, 2, 1000.0)),
    )
    for label, cell in per_bin:
        for i, b in enumerate(first):
            rows.append((f"{label}, {b.lo_m:g}-{b.hi_m:g} m", [cell(s.bins[i]) for s in stats]))
    names = list(columns)
    lines = ["| quantity | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    lines += [f"| {label} | " + " | ".join(cells) + " |" for label, cells in rows]
    return "\n".join(lines)


__all__ = [
    "CLIP_SIGMAS",
    "MIN_SAMPLES",
    "RANGE_EDGES_M",
    "RangeBin",
    "SensorStats",
    "intel_sigma",
    "markdown_stats",
    "robust_rms",
    "sensor_stats",
]
