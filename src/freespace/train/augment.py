"""The pieces the segmentation and depth augmentations share: colour jitter, random crop offsets, padding.

:func:`freespace.train.segmentation.augment_sample` and :func:`freespace.train.depth.augment_depth_sample` call
them in their own orders; each draws from the generator it is given only what its docstring says, so that the
order of a recipe's draws (and with it the same-seed-same-crops guarantee) is the caller's to keep.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Luma weights of the saturation and contrast jitter (ITU-R BT.601).
LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def jitter_color(x: np.ndarray, rng: np.random.Generator, amount: float) -> np.ndarray:
    """Brightness, contrast and saturation of an image, each scaled by a factor drawn from U(1 - a, 1 + a).

    Args:
        x: (h, w, 3) float32 RGB in [0, 1].
        rng: gives the three factors (brightness, contrast, saturation), one call; nothing is drawn when
            ``amount`` is 0.
        amount: a, in [0, 1).

    Returns:
        (h, w, 3) float32 in [0, 1] (``x`` itself when ``amount`` is 0).
    """
    if amount <= 0:
        return x
    b, c, sat = rng.uniform(1.0 - amount, 1.0 + amount, size=3)
    x = x * np.float32(b)
    grey = x @ LUMA  # (h, w)
    x = (x - grey.mean()) * np.float32(c) + grey.mean()
    grey = (x @ LUMA)[..., None]
    return np.clip(grey + (x - grey) * np.float32(sat), 0.0, 1.0)


def crop_offsets(rng: np.random.Generator, size: Sequence[int], crop: Sequence[int]) -> tuple[int, int]:
    """(y0, x0) of a random crop of ``crop`` (ch, cw) pixels out of a frame of ``size`` (h, w) pixels.

    Each offset is uniform over the positions that keep the crop inside the frame: drawn from ``rng`` (row first)
    where the frame is larger than the crop, 0 without a draw where it is not (the crop is padded there).
    """
    (h, w), (ch, cw) = (int(size[0]), int(size[1])), (int(crop[0]), int(crop[1]))
    y0 = int(rng.integers(0, h - ch + 1)) if h > ch else 0
    x0 = int(rng.integers(0, w - cw + 1)) if w > cw else 0
    return y0, x0


def pad_to(a: np.ndarray, size: Sequence[int], fill: float | Sequence[float]) -> np.ndarray:
    """``a`` (h, w[, c]) in the top-left corner of a new (H, W[, c]) array of ``a``'s dtype, ``fill`` elsewhere.

    Args:
        a: the cropped array; h <= H and w <= W.
        size: (H, W), the crop's size.
        fill: the padding value, or one per channel.
    """
    out = np.empty((int(size[0]), int(size[1]), *a.shape[2:]), dtype=a.dtype)
    out[...] = np.asarray(fill, dtype=a.dtype)
    out[: a.shape[0], : a.shape[1]] = a
    return out


__all__ = ["LUMA", "crop_offsets", "jitter_color", "pad_to"]
