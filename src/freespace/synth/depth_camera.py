"""A RealSense D435 depth-camera model: ideal depth (metres) in, a z16 depth frame (uint16, 0 = no depth) out.

What the model reproduces, in the order it is applied:

1. **Stereo occlusion** (``stereo_shadow``): the D435 reports depth in the frame of its left imager; a point
   the right imager (``baseline_m`` to the right) cannot see has no depth. That gives the band without depth
   at the left image border and the shadow to the left of anything standing in front of a background, of width
   ``f * B * (1/z_near - 1/z_far)`` pixels.
2. **Flying pixels** (``flying_pixel_prob``, off by default): a pixel whose window of radius
   ``flying_radius_px`` spans a jump of more than ``edge_jump_m`` in ideal depth reports, with this probability,
   the depth of the window's mean disparity ``1 / mean(1 / z)`` over the surfaces in it: the stereo matcher's
   window straddles both surfaces, so its depth lies between them. Across an edge that makes a ramp
   ``2 * flying_radius_px + 1`` pixels wide instead of a step, as the D435's edges look.
3. **Depth noise**: Gaussian with the RMS error of Intel's stereo model ("Tuning depth cameras for best
   performance", Intel RealSense white paper):
   ``sigma(z) = subpixel * z^2 / (f_px * baseline)``, f_px the horizontal focal length in pixels at the
   stream's resolution, ``subpixel`` ~0.08 px for a well textured surface (0.05-0.1 in Intel's measurements).
   At 848x480 (f_px = 447) that is 3.6 mm at 1 m and 14 mm at 2 m. White (independent per pixel), plus, with
   ``correlated_subpixel`` > 0 (off by default), a second Gaussian term of that RMS disparity error that
   neighbouring pixels share: white noise averaged over a square of radius ``correlation_radius_px`` and
   scaled back to unit variance (what the matching window and the camera's smoothing leave).
4. **Disparity steps** (``disparity_step_px``, off by default): the D435 computes disparity in steps of 1/32 px,
   so its depths come in steps of ``step * z^2 / (f_px * baseline)`` (8 mm at 2.4 m); the noisy depth is
   rounded to the nearest step of disparity.
5. **Range gating**: a pixel whose ideal or measured depth lies outside ``[min_range_m, max_range_m]``
   becomes 0 (nearer than min-Z the disparity is beyond the search range; at 12 m the noise alone is 0.5 m, so
   a far wall must not leak in through its noise).
6. **Quantisation** to z16 units of ``depth_scale`` metres (1 mm by default), rounding to nearest.
7. **Holes at depth discontinuities**: pixels within ``edge_radius_px`` of a jump in ideal depth larger than
   ``edge_jump_m`` between 4-neighbours are dropped with probability ``edge_dropout_prob`` (stereo matching
   fails on the mixed windows there).
8. **Random dropouts**: each pixel is dropped with probability ``dropout_fraction``.

Everything random comes from the ``numpy.random.Generator`` passed in, so a seed fixes the output bytes: three
arrays drawn in a fixed order whatever the settings, then one more for flying pixels when ``flying_pixel_prob`` >
0 and one more for correlated noise when ``correlated_subpixel`` > 0. With those two at 0 (and
``disparity_step_px`` at 0), the defaults, a frame is what it was before they existed, to the byte.

:meth:`D435Config.tuned_to_real` gives the settings fitted to real D435 frames (``benchmarks/sensor_model.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError

#: Depth-stream resolutions of the D435 this model has intrinsics for (keys of ``PRESETS`` without "d435-").
RESOLUTIONS = ("848x480", "1280x720")

#: The settings :meth:`D435Config.tuned_to_real` changes from the defaults (read-only); see there what they were
#: fitted on. Everything else (baseline, ranges, stereo shadow, edge jump and radius) keeps its default. The white
#: and correlated noise add up to an RMS disparity error of 0.030 px (1.4 mm at 1 m, 5.4 mm at 2 m), against the
#: default's 0.08 px; the 1/32 px disparity steps are 8 mm deep at 2.4 m.
TUNED_TO_REAL: Mapping[str, float | int] = MappingProxyType(
    {
        "subpixel": 0.005,
        "correlated_subpixel": 0.03,
        "correlation_radius_px": 5,
        "disparity_step_px": 1 / 32,
        "flying_pixel_prob": 0.95,
        "flying_radius_px": 2,
        "edge_dropout_prob": 0.4,
        "dropout_fraction": 0.02,
    }
)


@dataclass(frozen=True)
class D435Config:
    """Tunable parameters of the D435 model; defaults follow the data sheet and Intel's noise model.

    Attributes:
        resolution: "848x480" (default, the D435's best depth mode) or "1280x720"; the intrinsics are the
            ``PRESETS`` of that name (87 deg horizontal field of view, square pixels).
        min_range_m: nearest reported depth, metres (0.28 m: the D435's minimum Z at 1280x720).
        max_range_m: farthest reported depth, metres.
        baseline_m: stereo baseline, metres (50 mm).
        subpixel: RMS subpixel disparity error, pixels (0.08 typical).
        depth_scale: metres per z16 unit (0.001).
        stereo_shadow: drop what the right imager cannot see (occlusion shadow, left border band).
        edge_jump_m: depth jump between 4-neighbours, metres, that makes a discontinuity.
        edge_radius_px: pixels (Chebyshev distance) around a discontinuity that may be dropped.
        edge_dropout_prob: probability of dropping each such pixel, in [0, 1].
        dropout_fraction: probability of dropping any pixel, in [0, 1].
        flying_pixel_prob: probability that a pixel near a jump reports the mixed depth of its window, in
            [0, 1] (0: no flying pixels, the default).
        flying_radius_px: radius of that window, pixels (Chebyshev; 1..16).
        correlated_subpixel: RMS disparity error shared by neighbouring pixels, pixels (0: none, the default).
        correlation_radius_px: radius of the square over which that error is shared, pixels (1..32).
        disparity_step_px: disparity quantisation step, pixels (0: none, the default; the D435: 1/32).
    """

    resolution: str = "848x480"
    min_range_m: float = 0.28
    max_range_m: float = 10.0
    baseline_m: float = 0.050
    subpixel: float = 0.08
    depth_scale: float = 0.001
    stereo_shadow: bool = True
    edge_jump_m: float = 0.05
    edge_radius_px: int = 1
    edge_dropout_prob: float = 0.5
    dropout_fraction: float = 0.002
    flying_pixel_prob: float = 0.0
    flying_radius_px: int = 2
    correlated_subpixel: float = 0.0
    correlation_radius_px: int = 3
    disparity_step_px: float = 0.0

    def __post_init__(self) -> None:
        if self.resolution not in RESOLUTIONS:
            raise FreespaceInputError(f"D435Config.resolution must be one of {RESOLUTIONS}, got {self.resolution!r}")
        for name in (
            "min_range_m",
            "max_range_m",
            "baseline_m",
            "subpixel",
            "depth_scale",
            "edge_jump_m",
            "edge_dropout_prob",
            "dropout_fraction",
            "flying_pixel_prob",
            "correlated_subpixel",
            "disparity_step_px",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise FreespaceInputError(f"D435Config.{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("baseline_m", "depth_scale"):
            if getattr(self, name) <= 0:
                raise FreespaceInputError(f"D435Config.{name} must be > 0, got {getattr(self, name)}")
        for name in ("subpixel", "edge_jump_m", "correlated_subpixel", "disparity_step_px"):
            if getattr(self, name) < 0:
                raise FreespaceInputError(f"D435Config.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise FreespaceInputError(
                f"D435Config needs 0 <= min_range_m < max_range_m, got {self.min_range_m} and {self.max_range_m}"
            )
        if self.max_range_m / self.depth_scale > 65535:
            raise FreespaceInputError(
                f"D435Config.max_range_m {self.max_range_m} m does not fit z16 at depth_scale "
                f"{self.depth_scale} m (at most {65535 * self.depth_scale:g} m)"
            )
        for name in ("edge_dropout_prob", "dropout_fraction", "flying_pixel_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise FreespaceInputError(f"D435Config.{name} must be in [0, 1], got {getattr(self, name)}")
        if not isinstance(self.stereo_shadow, bool):
            raise FreespaceInputError(f"D435Config.stereo_shadow must be True or False, got {self.stereo_shadow!r}")
        r = self.edge_radius_px
        if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r <= 16:
            raise FreespaceInputError(f"D435Config.edge_radius_px must be an integer in [0, 16], got {r!r}")
        for name, top in (("flying_radius_px", 16), ("correlation_radius_px", 32)):
            r = getattr(self, name)
            if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= top:
                raise FreespaceInputError(f"D435Config.{name} must be an integer in [1, {top}], got {r!r}")

    @property
    def intrinsics(self) -> PinholeIntrinsics:
        """Pinhole intrinsics of the depth stream (pixels)."""
        return PRESETS[f"d435-{self.resolution}"]

    @property
    def horizontal_fov_deg(self) -> float:
        """Horizontal field of view, degrees (87 for both presets)."""
        k = self.intrinsics
        return math.degrees(2 * math.atan(k.width / 2 / k.fx))

    def noise_sigma(self, z_m: np.ndarray | float) -> np.ndarray | float:
        """RMS of the white depth error, metres, at depth ``z_m`` (metres): ``subpixel * z^2 / (f_px * baseline)``."""
        return self.subpixel * np.square(z_m) / (self.intrinsics.fx * self.baseline_m)

    def correlated_noise_sigma(self, z_m: np.ndarray | float) -> np.ndarray | float:
        """RMS of the correlated depth error, metres: ``correlated_subpixel * z^2 / (f_px * baseline)``."""
        return self.correlated_subpixel * np.square(z_m) / (self.intrinsics.fx * self.baseline_m)

    @classmethod
    def tuned_to_real(cls, resolution: str = "848x480") -> D435Config:
        """The D435 model fitted to real D435 depth frames (:data:`TUNED_TO_REAL` holds the values).

        Fitted on 6 consecutive 848 x 480 frames of a RealSense D435 looking down at a cow in a squeeze chute
        (barred panels at 0.5-1.5 m, the animal's back at 1.3 m, the floor at 2.6 m), exported by the RealSense
        Viewer, against simulated frames of a chute-like scene at the same ranges, with the statistics of
        :func:`freespace.eval.sensor_stats.sensor_stats` (``benchmarks/sensor_model.py`` prints both; the record
        is ``docs/sensor-model-2026-12-24.md``). Against the defaults: far less white noise (the real frames are
        smooth from pixel to pixel: a plane residual of 0.019 px), a correlated term and 1/32 px disparity
        steps (their frame-to-frame noise, 10 mm on the floor at 2.65 m), flying pixels at edges (the real
        edges are ramps a few pixels wide, not steps), a little fewer holes at edges and more elsewhere.

        Args:
            resolution: "848x480" (fitted there) or "1280x720" (the same settings: radii in pixels are not
                rescaled).
        """
        return cls(resolution=resolution, **TUNED_TO_REAL)


def stereo_occlusion(depth_m: np.ndarray, fx: float, baseline_m: float) -> np.ndarray:
    """Pixels of a left-imager depth image that the right imager cannot see.

    A left pixel u with depth z appears in the right image at ``r = u - fx * B / z``. Under the ordering
    constraint it is hidden when some pixel to its right lands further left in the right image
    (``min_{u' > u} r(u') < r(u)``: that pixel is nearer), and it is outside the right image when r < -0.5.

    Args:
        depth_m: (H, W) float, metres; non-finite or <= 0 = no surface (occludes nothing).
        fx: horizontal focal length, pixels.
        baseline_m: distance from the left to the right imager along +x, metres.

    Returns:
        (H, W) bool, True where the right imager does not see the surface.
    """
    z = np.asarray(depth_m, dtype=np.float64)
    surface = np.isfinite(z) & (z > 0)
    with np.errstate(divide="ignore"):
        disparity = np.where(surface, fx * baseline_m / np.where(surface, z, 1.0), 0.0)  # pixels
    r = np.arange(z.shape[1], dtype=np.float64)[None, :] - disparity  # (H, W) right-image column
    suffix_min = np.minimum.accumulate(r[:, ::-1], axis=1)[:, ::-1]  # min over u' >= u
    right_of = np.full_like(r, np.inf)
    right_of[:, :-1] = suffix_min[:, 1:]  # min over u' > u
    return surface & ((right_of < r) | (r < -0.5))


def depth_edges(depth_m: np.ndarray, jump_m: float, radius_px: int) -> np.ndarray:
    """Pixels within ``radius_px`` (Chebyshev) of a jump in depth over ``jump_m`` metres (4-neighbours).

    A surface next to a pixel with no surface (non-finite depth) counts as a jump.

    Args:
        depth_m: (H, W) float, metres.

    Returns:
        (H, W) bool.
    """
    z = np.asarray(depth_m, dtype=np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, np.inf)
    edge = np.zeros(z.shape, dtype=bool)
    with np.errstate(invalid="ignore"):  # inf - inf: both empty, no jump (NaN compares False)
        jump_x = np.abs(z[:, 1:] - z[:, :-1]) > jump_m
        jump_y = np.abs(z[1:, :] - z[:-1, :]) > jump_m
    edge[:, 1:] |= jump_x
    edge[:, :-1] |= jump_x
    edge[1:, :] |= jump_y
    edge[:-1, :] |= jump_y
    for _ in range(radius_px):  # 3x3 dilation, separable
        grown = edge.copy()
        grown[:, 1:] |= edge[:, :-1]
        grown[:, :-1] |= edge[:, 1:]
        edge = grown.copy()
        edge[1:, :] |= grown[:-1, :]
        edge[:-1, :] |= grown[1:, :]
    return edge


def _window_disparity_depth(
    z: np.ndarray, surface: np.ndarray, radius: int, jump_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The depth of the mean disparity over each pixel's window, and where that window spans a jump.

    Args:
        z: (H, W) float64 ideal depth, metres (anything where ``surface`` is False).
        surface: (H, W) bool, pixels that see a surface.
        radius: window radius, pixels (Chebyshev).
        jump_m: spread of depths in the window, metres, that makes a jump.

    Returns:
        mixed: (H, W) ``1 / mean(1 / z)`` over the window's surface pixels, metres (z where it has none).
        straddles: (H, W) bool, surface pixels whose window's depths spread over ``jump_m``.
    """
    inverse = np.where(surface, 1.0 / np.where(surface, z, 1.0), 0.0)  # 1/m, proportional to disparity
    count = _box_sum(surface.astype(np.float64), radius)
    with np.errstate(divide="ignore", invalid="ignore"):
        mixed = np.where(count > 0, count / _box_sum(inverse, radius), z)
    near = _window_reduce(np.where(surface, z, np.inf), radius, np.min)
    far = _window_reduce(np.where(surface, z, -np.inf), radius, np.max)
    return mixed, surface & (far - near > jump_m)


def _box_sum(values: np.ndarray, radius: int) -> np.ndarray:
    """(H, W) sums over the (2r + 1) x (2r + 1) square around each pixel, cut at the border (integral image)."""
    k = 2 * radius + 1
    c = np.pad(values, ((radius + 1, radius), (radius + 1, radius))).cumsum(axis=0).cumsum(axis=1)
    return c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]


def _box_mean_unit(white: np.ndarray, radius: int) -> np.ndarray:
    """White unit-variance noise (H, W) averaged over squares of ``radius``, scaled back to unit variance (the
    border's smaller squares too)."""
    count = _box_sum(np.ones_like(white), radius)
    return _box_sum(white, radius) / np.sqrt(count)


def _window_reduce(values: np.ndarray, radius: int, reduce) -> np.ndarray:
    """``reduce`` (np.min or np.max) over the (2r + 1) x (2r + 1) square around each pixel, separably; the
    border pads with the values' own edge."""
    rows = np.pad(values, ((0, 0), (radius, radius)), mode="edge")
    rows = reduce(sliding_window_view(rows, 2 * radius + 1, axis=1), axis=-1)
    cols = np.pad(rows, ((radius, radius), (0, 0)), mode="edge")
    return reduce(sliding_window_view(cols, 2 * radius + 1, axis=0), axis=-1)


def render_depth(ideal_depth_m: np.ndarray, config: D435Config, rng: np.random.Generator) -> np.ndarray:
    """Turn an ideal depth image into what a D435 would report.

    Args:
        ideal_depth_m: (H, W) float, depth z along the optical axis in metres (sensor frame: x right, y down,
            z forward); ``inf``, NaN or <= 0 where no surface is seen. (H, W) must be the config's resolution.
        config: the camera model.
        rng: source of all randomness; the same generator state gives the same bytes.

    Returns:
        (H, W) uint16 z16 depth, metres = value * ``config.depth_scale``, 0 = no depth.
    """
    if not isinstance(config, D435Config):
        raise FreespaceInputError(f"config must be a D435Config, got {type(config).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise FreespaceInputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    k = config.intrinsics
    if (
        not isinstance(ideal_depth_m, np.ndarray)
        or ideal_depth_m.shape != (k.height, k.width)
        or ideal_depth_m.dtype.kind not in "fiu"
    ):
        got = (
            f"{ideal_depth_m.shape} {ideal_depth_m.dtype}"
            if isinstance(ideal_depth_m, np.ndarray)
            else type(ideal_depth_m).__name__
        )
        raise FreespaceInputError(
            f"ideal_depth_m must be a ({k.height}, {k.width}) float array in metres for the D435 at "
            f"{config.resolution}, got {got}"
        )
    z = ideal_depth_m.astype(np.float64)
    surface = np.isfinite(z) & (z > 0)
    z = np.where(surface, z, 0.0)

    # Fixed draw order, whatever the settings: (H, W) normal, then two (H, W) uniform; then, only when their
    # features are on, one (H, W) uniform for flying pixels and one (H, W) normal for correlated noise.
    noise = rng.standard_normal(z.shape)
    u_edge = rng.random(z.shape)
    u_drop = rng.random(z.shape)
    u_fly = rng.random(z.shape) if config.flying_pixel_prob > 0 else None
    shared = rng.standard_normal(z.shape) if config.correlated_subpixel > 0 else None

    seen = z  # metres: the depth the matcher finds before noise
    if u_fly is not None:
        mixed, straddles = _window_disparity_depth(z, surface, config.flying_radius_px, config.edge_jump_m)
        seen = np.where(straddles & (u_fly < config.flying_pixel_prob), mixed, z)
    measured = seen + config.noise_sigma(seen) * noise  # metres
    if shared is not None:
        measured = measured + config.correlated_noise_sigma(seen) * _box_mean_unit(shared, config.correlation_radius_px)
    if config.disparity_step_px > 0:
        fb = k.fx * config.baseline_m  # pixels x metres
        with np.errstate(divide="ignore", invalid="ignore"):
            steps = np.rint(fb / measured / config.disparity_step_px)
            measured = np.where((measured > 0) & (steps > 0), fb / (steps * config.disparity_step_px), measured)
    in_range = (z >= config.min_range_m) & (z <= config.max_range_m)  # beyond max range: no return at all
    valid = surface & in_range & (measured >= config.min_range_m) & (measured <= config.max_range_m)
    if config.stereo_shadow:
        valid &= ~stereo_occlusion(np.where(surface, z, np.inf), k.fx, config.baseline_m)
    if config.edge_dropout_prob > 0:
        edges = depth_edges(np.where(surface, z, np.inf), config.edge_jump_m, config.edge_radius_px)
        valid &= ~(edges & (u_edge < config.edge_dropout_prob))
    valid &= u_drop >= config.dropout_fraction

    units = np.rint(np.where(valid, measured, 0.0) / config.depth_scale)
    return np.clip(units, 0, 65535).astype(np.uint16)
