"""Monocular depth metrics of Eigen et al. (NIPS 2014), as the KITTI depth literature computes them.

Per image, over the pixels where the ground truth is valid (finite, ``gt > min_depth``, ``gt < max_depth`` when a
cap is set, and inside the optional mask), with d the prediction and d* the ground truth (metres) and n pixels::

    AbsRel   = mean(|d - d*| / d*)
    SqRel    = mean((d - d*)^2 / d*)
    RMSE     = sqrt(mean((d - d*)^2))                       metres
    RMSE log = sqrt(mean((ln d - ln d*)^2))
    delta_k  = fraction of pixels with max(d / d*, d* / d) < 1.25^k,  k = 1, 2, 3   (strict)

Conventions (those of monodepth2's ``evaluate_depth.py``, which most papers since 2017 report):

* **median scaling** (optional; for methods whose depth has no scale, e.g. trained on monocular video):
  ``d *= median(d*) / median(d)`` per image, over the valid pixels, before clipping;
* the prediction is then **clipped** to ``[min_depth, max_depth]`` (``clip_pred``, on by default; without a
  max cap only the lower bound applies);
* the data-set figure is the **mean over images** of the per-image metrics (RMSE too: the mean of per-image
  RMSEs, not the RMSE of all pixels pooled), each image weighted equally whatever its number of valid pixels.

The usual KITTI settings are ``min_depth=1e-3``, ``max_depth=80`` m (and the Garg/Eigen crop as ``mask``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from freespace.core.errors import FreespaceInputError

#: The threshold base of the delta accuracies.
DELTA_BASE = 1.25
#: Metric names, in the order papers print them (errors, lower is better; then accuracies, higher is better).
METRIC_NAMES: tuple[str, ...] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")


@dataclass(frozen=True)
class DepthMetrics:
    """Eigen et al. depth metrics of one image, or their mean over images.

    Attributes:
        abs_rel, sq_rel: relative errors (sq_rel in metres).
        rmse: metres; rmse_log: natural-log units.
        a1, a2, a3: fractions in [0, 1] with ratio < 1.25, 1.25^2, 1.25^3.
        n_valid: valid pixels (of one image; summed over images in a mean).
        scale: the median-scaling factor applied (1.0 without scaling; the median over images in a mean).
        n_images: images averaged (1 for one image; images without a valid pixel are not counted).
    """

    abs_rel: float
    sq_rel: float
    rmse: float
    rmse_log: float
    a1: float
    a2: float
    a3: float
    n_valid: int
    scale: float = 1.0
    n_images: int = 1

    def as_dict(self) -> dict[str, float]:
        """The seven metrics by name (:data:`METRIC_NAMES` order)."""
        return {name: getattr(self, name) for name in METRIC_NAMES}


def _check_depth_args(min_depth: float, max_depth: float | None) -> tuple[float, float | None]:
    if isinstance(min_depth, bool) or not isinstance(min_depth, int | float) or not 0 <= min_depth < math.inf:
        raise FreespaceInputError(f"min_depth must be a finite number >= 0 (metres), got {min_depth!r}")
    if max_depth is not None and (
        isinstance(max_depth, bool) or not isinstance(max_depth, int | float) or not min_depth < max_depth
    ):
        raise FreespaceInputError(
            f"max_depth must be None or a number > min_depth {min_depth} (metres), got {max_depth!r}"
        )
    return float(min_depth), None if max_depth is None else float(max_depth)


def _as_depth(value: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FreespaceInputError(
            f"{name} must be a numeric depth array (metres), got {type(value).__name__}"
        ) from None
    if arr.ndim == 0 or arr.size == 0:
        raise FreespaceInputError(f"{name} must be a non-empty depth image (H, W), got shape {arr.shape}")
    return arr


def depth_metrics(
    pred: object,
    gt: object,
    *,
    min_depth: float = 1e-3,
    max_depth: float | None = 80.0,
    mask: object | None = None,
    median_scaling: bool = False,
    clip_pred: bool = True,
) -> DepthMetrics:
    """The depth metrics of one image.

    Args:
        pred: (H, W) predicted depth, metres (any shape equal to gt's; float or integer).
        gt: (H, W) ground-truth depth, metres; invalid pixels are 0, negative, NaN or inf.
        min_depth: ground truth must exceed this (metres).
        max_depth: ground truth must be below this (metres); None: no cap.
        mask: (H, W) bool, True where the pixel counts (e.g. the Garg crop); None: all.
        median_scaling: scale pred by median(gt) / median(pred) over the valid pixels first.
        clip_pred: clip pred to [min_depth, max_depth] (after scaling).

    Returns:
        :class:`DepthMetrics`; all seven metrics NaN and ``n_valid == 0`` when no pixel is valid.

    Raises:
        FreespaceInputError: shapes differ, the mask is not bool, or a valid pixel's prediction is not a
            positive finite depth (after clipping).
    """
    min_depth, max_depth = _check_depth_args(min_depth, max_depth)
    p = _as_depth(pred, "pred")
    g = _as_depth(gt, "gt")
    if p.shape != g.shape:
        raise FreespaceInputError(f"pred and gt must have one shape, got pred {p.shape} and gt {g.shape}")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(g) & (g > min_depth)
        if max_depth is not None:
            valid &= g < max_depth
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != g.shape or m.dtype != bool:
            raise FreespaceInputError(f"mask must be a {g.shape} bool array, got {m.shape} {m.dtype}")
        valid &= m
    n = int(valid.sum())
    if n == 0:
        nan = float("nan")
        return DepthMetrics(nan, nan, nan, nan, nan, nan, nan, n_valid=0, scale=nan if median_scaling else 1.0)
    d_star, d = g[valid], p[valid]
    if np.isnan(d).any():
        raise FreespaceInputError(f"pred holds NaN at {int(np.isnan(d).sum())} of the {n} valid ground-truth pixels")
    scale = 1.0
    if median_scaling:
        med_pred = float(np.median(d))
        if not 0 < med_pred < math.inf:
            raise FreespaceInputError(f"median scaling needs a positive finite median prediction, got {med_pred}")
        scale = float(np.median(d_star)) / med_pred
        d = d * scale
    if clip_pred:
        d = np.clip(d, min_depth, math.inf if max_depth is None else max_depth)
    bad = ~(np.isfinite(d) & (d > 0))
    if bad.any():
        raise FreespaceInputError(
            f"pred must be a positive finite depth at every valid ground-truth pixel; {int(bad.sum())} of {n} are "
            f"not (e.g. {float(d[bad][0])}); pass clip_pred=True to clip them"
        )
    diff = d - d_star
    ratio = np.maximum(d / d_star, d_star / d)
    return DepthMetrics(
        abs_rel=float(np.mean(np.abs(diff) / d_star)),
        sq_rel=float(np.mean(diff**2 / d_star)),
        rmse=float(np.sqrt(np.mean(diff**2))),
        rmse_log=float(np.sqrt(np.mean((np.log(d) - np.log(d_star)) ** 2))),
        a1=float(np.mean(ratio < DELTA_BASE)),
        a2=float(np.mean(ratio < DELTA_BASE**2)),
        a3=float(np.mean(ratio < DELTA_BASE**3)),
        n_valid=n,
        scale=scale,
    )


def mean_depth_metrics(per_image: Iterable[DepthMetrics]) -> DepthMetrics:
    """The mean over images of per-image metrics; images without a valid pixel are left out.

    ``n_valid`` is the total of valid pixels, ``scale`` the median of the per-image scales, ``n_images`` the
    images averaged.

    Raises:
        FreespaceInputError: no image has a valid pixel.
    """
    items = [m for m in per_image if m.n_valid > 0]
    if not items:
        raise FreespaceInputError("no image has a valid ground-truth pixel: nothing to average")
    means = {name: float(np.mean([getattr(m, name) for m in items])) for name in METRIC_NAMES}
    return DepthMetrics(
        **means,
        n_valid=sum(m.n_valid for m in items),
        scale=float(np.median([m.scale for m in items])),
        n_images=len(items),
    )


@dataclass(frozen=True)
class DepthEvaluation:
    """Metrics of a set of images.

    Attributes:
        per_image: one :class:`DepthMetrics` per input image, in order (NaN ones for images without valid pixels).
        mean: :func:`mean_depth_metrics` of them.
        scale_std: standard deviation of the per-image median-scaling factors (0 without scaling); monodepth2
            prints it to show how stable the scale of a monocular method is.
    """

    per_image: tuple[DepthMetrics, ...]
    mean: DepthMetrics
    scale_std: float


def evaluate_depth(
    preds: Sequence[object],
    gts: Sequence[object],
    masks: Sequence[object | None] | None = None,
    *,
    min_depth: float = 1e-3,
    max_depth: float | None = 80.0,
    median_scaling: bool = False,
    clip_pred: bool = True,
) -> DepthEvaluation:
    """Per-image metrics of paired predictions and ground truths, and their mean over images.

    Args:
        preds, gts: equally long sequences of (H, W) depth images, metres (sizes may differ between pairs).
        masks: None, or one (H, W) bool mask (or None) per pair.
        min_depth, max_depth, median_scaling, clip_pred: as in :func:`depth_metrics`.

    Raises:
        FreespaceInputError: sequence lengths differ, a pair is malformed (the message names its index), or no
            image has a valid pixel.
    """
    if len(preds) != len(gts) or (masks is not None and len(masks) != len(gts)):
        raise FreespaceInputError(
            f"preds, gts (and masks) must be equally long, got {len(preds)}, {len(gts)}"
            + ("" if masks is None else f", {len(masks)}")
        )
    per_image = []
    for i, (p, g) in enumerate(zip(preds, gts, strict=True)):
        try:
            per_image.append(
                depth_metrics(
                    p,
                    g,
                    min_depth=min_depth,
                    max_depth=max_depth,
                    mask=None if masks is None else masks[i],
                    median_scaling=median_scaling,
                    clip_pred=clip_pred,
                )
            )
        except FreespaceInputError as exc:
            raise FreespaceInputError(f"image {i}: {exc}") from None
    mean = mean_depth_metrics(per_image)
    scales = [m.scale for m in per_image if m.n_valid > 0]
    return DepthEvaluation(per_image=tuple(per_image), mean=mean, scale_std=float(np.std(scales)))


def format_depth_metrics(metrics: DepthMetrics) -> str:
    """The seven metrics as a two-line table (names, then values to 3 decimals), the order papers use."""
    names = [f.name for f in fields(DepthMetrics) if f.name in METRIC_NAMES]
    return "  ".join(f"{n:>8}" for n in names) + "\n" + "  ".join(f"{getattr(metrics, n):8.3f}" for n in names)


__all__ = [
    "DELTA_BASE",
    "METRIC_NAMES",
    "DepthEvaluation",
    "DepthMetrics",
    "depth_metrics",
    "evaluate_depth",
    "format_depth_metrics",
    "mean_depth_metrics",
]
