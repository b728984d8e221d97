"""A D435-like active-stereo model that works on disparity: ideal depth and surface materials in, z16 out.

The D435 matches its left and right infrared images and reports depth in the left imager's frame; everything
here happens on the disparity ``d = f B / z`` (pixels), where the matcher makes its errors:

1. **Right-imager visibility** by forward warping: every left pixel lands at column ``u - d`` of the right
   image; a right column keeps the largest disparity that lands there (the nearest surface), and a left pixel
   whose landing column holds a disparity more than ``occlusion_tol_px`` larger is hidden from the right
   imager (the stereo shadow left of anything in front). Columns ``u - d < -0.5`` are outside the right
   image: the band without depth at the left border. ``left_band_px`` more columns at the left border are
   invalid on top (the matcher's window does not fit there).
2. **Search range**: disparities above ``f B / min_range_m`` (nearer than the minimum Z) or below
   ``f B / max_range_m`` give no depth.
3. **Disparity noise**: white plus spatially correlated (value noise over ``correlation_px``, the size of the
   matching window), RMS ``sigma_px`` times the surface material's texture factor (poorly textured or shiny
   surfaces match worse). The depth error is then ``z^2 / (f B)`` times it, as in Intel's model.
4. **Flying pixels**: next to a disparity jump of over ``edge_jump_px``, a pixel takes with probability
   ``flying_prob`` a disparity part way to its neighbour across the jump (mixed matching windows), or is
   dropped with probability ``edge_hole_prob``.
5. **Holes**: speckle blobs (value noise over ``speckle_px`` above a quantile, about ``speckle_fraction`` of
   the image), material holes (wet, specular floor: per-pixel probability of the material), and random
   single-pixel dropouts (``dropout_fraction``).
6. **Quantisation**: disparity to ``1 / subpixel_steps`` pixel, depth to ``depth_scale`` metres (z16).

Everything random comes from the generator passed in, in a fixed order of fixed-size draws whatever the
parameters, so a seed fixes the bytes. Sensor frame throughout: x right, y down, z forward, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.synth.meshbarn.noise import value_noise

#: Surface materials: name -> (texture factor on the disparity noise, probability of a hole per pixel).
MATERIALS: dict[str, tuple[float, float]] = {
    "concrete": (1.0, 0.0),
    "wet": (2.5, 0.45),
    "feed": (0.8, 0.0),
    "steel": (1.4, 0.03),
    "wood": (0.9, 0.0),
    "coat": (1.0, 0.005),
    "cloth": (1.1, 0.0),
    "plastic": (1.6, 0.02),
    "wall": (1.5, 0.01),
}
MATERIAL_NAMES: tuple[str, ...] = tuple(MATERIALS)


@dataclass(frozen=True)
class StereoParams:
    """One frame's D435-like sensor: geometry fixed, noise drawn per frame by the scene generator (the steps of
    the model in the module notes)."""

    baseline_m: float = 0.050
    """Left-to-right imager distance, metres (50 mm; > 0)."""
    min_range_m: float = 0.28
    """Nearest depth the disparity search covers, metres (0 < min_range_m < max_range_m): disparities above
    ``f B / min_range_m`` give no depth."""
    max_range_m: float = 10.0
    """Farthest depth the disparity search covers, metres."""
    subpixel_steps: int = 32
    """Disparity quantum is 1 / this, pixels (an integer >= 1)."""
    depth_scale: float = 0.001
    """Metres per z16 unit (> 0)."""
    occlusion_tol_px: float = 0.5
    """Disparity margin of the right-imager visibility test, pixels (>= 0): a pixel whose landing column holds a
    disparity larger by more is in the stereo shadow."""
    left_band_px: int = 0
    """Extra invalid columns at the left border, pixels (an integer >= 0)."""
    sigma_px: float = 0.08
    """RMS disparity noise on a well textured surface, pixels (>= 0); the surface material's texture factor
    scales it."""
    correlated_share: float = 0.5
    """Share of the noise variance that is spatially correlated, in [0, 1]."""
    correlation_px: float = 8.0
    """Size of the correlated noise's cells, pixels (>= 1; the size of the matching window)."""
    edge_jump_px: float = 1.0
    """Disparity jump between 4-neighbours that makes an edge, pixels (>= 0): flying pixels and edge holes lie
    next to one."""
    flying_prob: float = 0.15
    """Per edge pixel: probability of a mixed (flying) disparity, in [0, 1]."""
    edge_hole_prob: float = 0.3
    """Per edge pixel: probability of a hole, in [0, 1]."""
    speckle_fraction: float = 0.01
    """Share of the image in speckle holes, in [0, 1): the pixels where a value-noise field over ``speckle_px``
    lies above its matching quantile."""
    speckle_px: float = 5.0
    """Size of the speckle blobs, pixels (>= 1)."""
    dropout_fraction: float = 0.002
    """Probability of a single-pixel dropout, in [0, 1]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise FreespaceInputError(f"StereoParams.{f.name} must be a finite number, got {value!r}")
        if not (self.baseline_m > 0 and self.depth_scale > 0 and 0 < self.min_range_m < self.max_range_m):
            raise FreespaceInputError(
                "StereoParams needs baseline_m > 0, depth_scale > 0 and 0 < min_range_m < max_range_m, got "
                f"{self.baseline_m}, {self.depth_scale}, {self.min_range_m}, {self.max_range_m}"
            )
        if not isinstance(self.subpixel_steps, int) or self.subpixel_steps < 1:
            raise FreespaceInputError(f"StereoParams.subpixel_steps must be an integer >= 1, got {self.subpixel_steps}")
        if not isinstance(self.left_band_px, int) or self.left_band_px < 0:
            raise FreespaceInputError(f"StereoParams.left_band_px must be an integer >= 0, got {self.left_band_px}")
        probs = ("correlated_share", "flying_prob", "edge_hole_prob", "dropout_fraction")
        if any(not 0 <= getattr(self, n) <= 1 for n in probs) or not 0 <= self.speckle_fraction < 1:
            raise FreespaceInputError(
                f"StereoParams: {', '.join(probs)} must lie in [0, 1], speckle_fraction in [0, 1)"
            )
        if (
            min(self.sigma_px, self.occlusion_tol_px, self.edge_jump_px) < 0
            or min(self.correlation_px, self.speckle_px) < 1
        ):
            raise FreespaceInputError("StereoParams: sigma, tolerance and jump >= 0, cell sizes >= 1 pixel")


def _disparity(depth_m: np.ndarray, fb: float) -> np.ndarray:
    """(H, W) disparity, pixels; 0 where there is no surface."""
    z = np.asarray(depth_m, dtype=np.float64)
    surface = np.isfinite(z) & (z > 0)
    return np.where(surface, fb / np.where(surface, z, 1.0), 0.0)


def right_visible(disparity_px: np.ndarray, tol_px: float) -> np.ndarray:
    """(H, W) bool: left pixels with a surface (disparity > 0) that the right imager sees (step 1)."""
    h, w = disparity_px.shape
    d = disparity_px
    surface = d > 0
    col = np.rint(np.arange(w)[None, :] - d).astype(np.int64)  # (H, W) landing column in the right image
    inside = surface & (col >= 0) & (col < w)
    nearest = np.zeros(h * w)
    flat = (np.arange(h)[:, None] * w + np.clip(col, 0, w - 1)).ravel()
    np.maximum.at(nearest, flat[inside.ravel()], d.ravel()[inside.ravel()])
    return inside & (nearest[flat].reshape(h, w) <= d + tol_px)


def measurable(depth_m: np.ndarray, intrinsics: PinholeIntrinsics, params: StereoParams) -> np.ndarray:
    """(H, W) bool: pixels whose surface the sensor can measure, from the geometry alone (no noise): in range,
    seen by the right imager and right of the left band (steps 1 and 2)."""
    fb = intrinsics.fx * params.baseline_m
    d = _disparity(depth_m, fb)
    ok = (d >= fb / params.max_range_m) & (d <= fb / params.min_range_m) & right_visible(d, params.occlusion_tol_px)
    ok[:, : params.left_band_px] = False
    return ok


def stereo_depth(
    depth_m: np.ndarray,
    material: np.ndarray,
    intrinsics: PinholeIntrinsics,
    params: StereoParams,
    rng: np.random.Generator,
) -> np.ndarray:
    """What the D435-like sensor reports for an ideal depth image.

    Args:
        depth_m: (H, W) ideal depth z, metres, ``inf`` where nothing is hit.
        material: (H, W) integer indices into :data:`MATERIAL_NAMES` (any value where nothing is hit).
        intrinsics: the camera; (H, W) its size.
        params: the sensor.
        rng: source of all randomness.

    Returns:
        (H, W) uint16 z16 depth, metres = value * ``params.depth_scale``, 0 = no depth.
    """
    z = np.asarray(depth_m, dtype=np.float64)
    h, w = intrinsics.height, intrinsics.width
    if z.shape != (h, w) or np.shape(material) != (h, w):
        raise FreespaceInputError(
            f"depth_m and material must be ({h}, {w}) for these intrinsics, got {z.shape} and {np.shape(material)}"
        )
    fb = intrinsics.fx * params.baseline_m
    d = _disparity(z, fb)
    valid = measurable(z, intrinsics, params)
    texture = np.array([MATERIALS[m][0] for m in MATERIAL_NAMES])
    hole_p = np.array([MATERIALS[m][1] for m in MATERIAL_NAMES])
    mat = np.clip(np.asarray(material, dtype=np.int64), 0, len(MATERIAL_NAMES) - 1)

    # Fixed draw order and sizes: white, correlated, speckle field, flying u and t, edge holes, dropouts, material.
    white = rng.standard_normal((h, w))
    correlated = value_noise(rng, (h, w), params.correlation_px)
    speckle = value_noise(rng, (h, w), params.speckle_px)
    u_fly, t_fly, u_edge, u_drop, u_mat = (rng.random((h, w)) for _ in range(5))

    share = params.correlated_share
    noise = math.sqrt(1 - share) * white + math.sqrt(share) * correlated / 0.6  # value noise RMS is about 0.6
    measured = d + params.sigma_px * texture[mat] * noise

    # Flying pixels and holes at jumps of the ideal disparity (4-neighbours; no surface = disparity 0).
    hi = np.zeros_like(d)  # largest neighbour disparity
    lo = np.full_like(d, np.inf)  # smallest
    for sl_a, sl_b in (
        ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
        ((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
        ((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
        ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
    ):
        hi[sl_a] = np.maximum(hi[sl_a], d[sl_b])
        lo[sl_a] = np.minimum(lo[sl_a], d[sl_b])
    forward = hi - d > params.edge_jump_px  # a nearer surface next to this pixel
    backward = (d - lo > params.edge_jump_px) & (lo > 0) & ~forward  # a farther one (not the empty sky)
    edge = forward | backward
    fly = edge & (u_fly < params.flying_prob)
    target = np.where(forward, hi, lo)
    measured = np.where(fly, d + (0.15 + 0.7 * t_fly) * (target - d), measured)
    valid &= ~(edge & ~fly & (u_edge < params.edge_hole_prob))

    if params.speckle_fraction > 0:
        valid &= speckle < np.quantile(speckle, 1 - params.speckle_fraction)
    valid &= u_drop >= params.dropout_fraction
    valid &= u_mat >= hole_p[mat]
    valid &= (measured >= fb / params.max_range_m) & (measured <= fb / params.min_range_m)

    steps = params.subpixel_steps
    quantised = np.rint(np.where(valid, measured, 1.0) * steps) / steps
    out = np.where(valid & (quantised > 0), fb / np.maximum(quantised, 1e-9) / params.depth_scale, 0.0)
    return np.clip(np.rint(out), 0, 65535).astype(np.uint16)
