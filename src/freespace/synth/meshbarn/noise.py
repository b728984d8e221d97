"""Smooth random fields: value noise (a coarse grid of normal draws, bilinearly upsampled), summed over octaves.

Used for feed height fields, wet patches and floor roughness (metres), and for the stereo model's correlated
disparity noise and speckle holes (pixels). Each call draws one fixed-size array per octave from ``rng``, so a
seed fixes the output.
"""

from __future__ import annotations

import math

import numpy as np


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """(H, W) float64 field of unit variance at the grid nodes, correlated over about ``cell`` samples.

    Bilinear interpolation of a ``(ceil(H / cell) + 2, ceil(W / cell) + 2)`` grid of standard normals, with a
    random offset of the grid so node positions do not repeat from frame to frame.
    """
    h, w = shape
    cell = max(float(cell), 1.0)
    gh, gw = math.ceil(h / cell) + 2, math.ceil(w / cell) + 2
    grid = rng.standard_normal((gh, gw))
    off_y, off_x = rng.random(2)
    ys = (np.arange(h) / cell) + off_y
    xs = (np.arange(w) / cell) + off_x
    y0, x0 = np.floor(ys).astype(np.int64), np.floor(xs).astype(np.int64)
    ty, tx = (ys - y0)[:, None], (xs - x0)[None, :]
    ty, tx = ty * ty * (3 - 2 * ty), tx * tx * (3 - 2 * tx)  # smoothstep: no creases along the grid lines
    g00 = grid[y0][:, x0]
    g01 = grid[y0][:, x0 + 1]
    g10 = grid[y0 + 1][:, x0]
    g11 = grid[y0 + 1][:, x0 + 1]
    return (g00 * (1 - tx) + g01 * tx) * (1 - ty) + (g10 * (1 - tx) + g11 * tx) * ty


def fractal_noise(
    rng: np.random.Generator, shape: tuple[int, int], cell: float, octaves: int = 3, gain: float = 0.5
) -> np.ndarray:
    """Sum of ``octaves`` value noises, cell halving and amplitude times ``gain`` each octave, scaled to unit
    RMS of the weights (the field's standard deviation is about 1)."""
    out = np.zeros(shape)
    norm = 0.0
    for k in range(octaves):
        amp = gain**k
        out += amp * value_noise(rng, shape, cell / 2**k)
        norm += amp * amp
    return out / math.sqrt(norm)
