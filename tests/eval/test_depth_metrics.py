"""Eigen et al. depth metrics on worked examples computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.eval.metrics.depth import (
    METRIC_NAMES,
    depth_metrics,
    evaluate_depth,
    format_depth_metrics,
    mean_depth_metrics,
)

# Valid pixels (gt, pred): (2, 1), (4, 4), (8, 10); gt 0 is invalid.
GT = np.array([[2.0, 4.0], [8.0, 0.0]])
PRED = np.array([[1.0, 4.0], [10.0, 5.0]])


def test_worked_example() -> None:
    m = depth_metrics(PRED, GT)
    assert m.n_valid == 3 and m.scale == 1.0
    assert m.abs_rel == pytest.approx((1 / 2 + 0 + 2 / 8) / 3)  # 0.25
    assert m.sq_rel == pytest.approx((1 / 2 + 0 + 4 / 8) / 3)  # 1/3
    assert m.rmse == pytest.approx(math.sqrt((1 + 0 + 4) / 3))
    assert m.rmse_log == pytest.approx(math.sqrt((math.log(2) ** 2 + math.log(0.8) ** 2) / 3))
    # Ratios 2, 1, 1.25: thresholds are strict, so 1.25 is not < 1.25; 2 is not < 1.25^3 = 1.953.
    assert (m.a1, m.a2, m.a3) == pytest.approx((1 / 3, 2 / 3, 2 / 3))
    assert list(m.as_dict()) == list(METRIC_NAMES)
    assert "abs_rel" in format_depth_metrics(m)


def test_median_scaling() -> None:
    pred = np.array([[1.0, 2.0], [5.0, 99.0]])  # valid preds 1, 2, 5: median 2; gt median 4: scale 2
    m = depth_metrics(pred, GT, median_scaling=True)
    assert m.scale == pytest.approx(2.0)
    # Scaled (2, 4, 10) against (2, 4, 8).
    assert m.abs_rel == pytest.approx(0.25 / 3)
    assert m.rmse == pytest.approx(math.sqrt(4 / 3))
    assert (m.a1, m.a2, m.a3) == pytest.approx((2 / 3, 1.0, 1.0))


def test_validity_cap_mask_and_clipping() -> None:
    gt = np.array([2.0, 4.0, 90.0, np.nan, np.inf, -1.0, 1e-4])
    pred = np.array([2.0, 5.0, 90.0, 3.0, 3.0, 3.0, 3.0])
    m = depth_metrics(pred, gt)  # only 2 and 4 are valid (90 >= 80 cap, NaN, inf, negative, <= min_depth)
    assert m.n_valid == 2 and m.abs_rel == pytest.approx(0.25 / 2)
    assert depth_metrics(pred, gt, max_depth=None).n_valid == 3
    mask = np.array([False, True, True, True, True, True, True])
    assert depth_metrics(pred, gt, mask=mask).abs_rel == pytest.approx(0.25)
    # Clipping: a prediction of 0 becomes min_depth, one of 200 becomes max_depth (80).
    m = depth_metrics(np.array([0.0, 200.0]), np.array([2.0, 40.0]))
    assert m.abs_rel == pytest.approx((abs(1e-3 - 2) / 2 + 40 / 40) / 2)
    with pytest.raises(FreespaceInputError, match="positive finite"):
        depth_metrics(np.array([0.0, 200.0]), np.array([2.0, 40.0]), clip_pred=False)


def test_no_valid_pixel() -> None:
    m = depth_metrics(np.ones((2, 2)), np.zeros((2, 2)))
    assert m.n_valid == 0 and all(math.isnan(v) for v in m.as_dict().values())
    with pytest.raises(FreespaceInputError, match="no image"):
        mean_depth_metrics([m])


def test_mean_over_images_not_pooled() -> None:
    # Image 1: rmse 1; image 2: gt (4, 4), pred (4, 7): rmse sqrt(9 / 2). Mean of the two, not pooled sqrt(10 / 3).
    ev = evaluate_depth([np.array([1.0]), np.array([4.0, 7.0])], [np.array([2.0]), np.array([4.0, 4.0])])
    assert [m.rmse for m in ev.per_image] == pytest.approx([1.0, math.sqrt(4.5)])
    assert ev.mean.rmse == pytest.approx((1.0 + math.sqrt(4.5)) / 2)
    assert ev.mean.abs_rel == pytest.approx((0.5 + 0.375) / 2)
    assert ev.mean.n_valid == 3 and ev.mean.n_images == 2 and ev.scale_std == 0.0
    # An image without valid ground truth is kept in per_image (NaN) but left out of the mean.
    ev = evaluate_depth([np.array([1.0]), np.array([3.0])], [np.array([2.0]), np.array([0.0])])
    assert ev.mean.n_images == 1 and ev.mean.rmse == pytest.approx(1.0) and math.isnan(ev.per_image[1].rmse)


def test_median_scaling_over_images() -> None:
    ev = evaluate_depth(
        [np.array([1.0, 2.0]), np.array([3.0, 3.0])], [np.array([2.0, 4.0]), np.array([3.0, 3.0])], median_scaling=True
    )
    assert [m.scale for m in ev.per_image] == pytest.approx([2.0, 1.0])
    assert ev.mean.abs_rel == pytest.approx(0.0) and ev.scale_std == pytest.approx(0.5)


def test_errors() -> None:
    with pytest.raises(FreespaceInputError, match="one shape"):
        depth_metrics(np.ones((2, 2)), np.ones((2, 3)))
    with pytest.raises(FreespaceInputError, match="mask"):
        depth_metrics(np.ones((2, 2)), np.ones((2, 2)) * 2, mask=np.ones((2, 2)))
    with pytest.raises(FreespaceInputError, match="NaN"):
        depth_metrics(np.array([np.nan, 1.0]), np.array([2.0, 2.0]))
    with pytest.raises(FreespaceInputError, match="max_depth"):
        depth_metrics(np.ones(2), np.ones(2), min_depth=5.0, max_depth=1.0)
    with pytest.raises(FreespaceInputError, match="equally long"):
        evaluate_depth([np.ones(2)], [np.ones(2), np.ones(2)])
    with pytest.raises(FreespaceInputError, match="image 1: pred and gt"):
        evaluate_depth([np.ones(2), np.ones(3)], [np.ones(2) * 2, np.ones(2) * 2])
