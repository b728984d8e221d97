"""Segmentation metrics against a confusion matrix and IoUs worked out by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.eval.metrics.segmentation import (
    ALL,
    ConditionalConfusion,
    ConfusionMatrix,
    binary_drivable_iou,
    evaluate_by_condition,
)

# 3 classes in use of 4 (class 3 absent from both), one ignored pixel (255).
TARGET = np.array([[0, 0, 1, 1], [1, 2, 2, 255]], dtype=np.uint8)
PRED = np.array([[0, 1, 1, 1], [2, 2, 0, 3]], dtype=np.uint8)
# Rows target, columns prediction; the ignored pixel (predicted 3) is not counted:
#   t0: p0 1, p1 1          -> row [1, 1, 0, 0]
#   t1: p1 2, p2 1          -> row [0, 2, 1, 0]
#   t2: p2 1, p0 1          -> row [1, 0, 1, 0]
EXPECTED = np.array([[1, 1, 0, 0], [0, 2, 1, 0], [1, 0, 1, 0], [0, 0, 0, 0]])


def test_matrix_by_hand() -> None:
    cm = ConfusionMatrix(4, ignore_index=255).update(PRED, TARGET)
    np.testing.assert_array_equal(cm.matrix, EXPECTED)
    assert cm.matrix.dtype == np.int64 and cm.total == 7
    # IoU = TP / (TP + FP + FN):
    #   class 0: TP 1, FN 1 (t0->p1), FP 1 (t2->p0)       -> 1/3
    #   class 1: TP 2, FN 1 (t1->p2), FP 1 (t0->p1)       -> 2/4
    #   class 2: TP 1, FN 1 (t2->p0), FP 1 (t1->p2)       -> 1/3
    #   class 3: absent from both (the 3 was predicted on the ignored pixel) -> NaN
    iou = cm.iou()
    np.testing.assert_allclose(iou[:3], [1 / 3, 1 / 2, 1 / 3])
    assert math.isnan(iou[3])
    assert cm.miou() == pytest.approx((1 / 3 + 1 / 2 + 1 / 3) / 3)
    assert cm.pixel_accuracy() == pytest.approx(4 / 7)
    np.testing.assert_allclose(cm.recall()[:3], [1 / 2, 2 / 3, 1 / 2])
    np.testing.assert_allclose(cm.precision()[:3], [1 / 2, 2 / 3, 1 / 2])


def test_class_predicted_but_absent_counts() -> None:
    # Predicting class 3 on a counted pixel makes its IoU 0, not NaN.
    cm = ConfusionMatrix(4).update(np.array([3, 0]), np.array([0, 0]))
    assert cm.iou()[3] == 0.0 and math.isnan(cm.iou()[1])
    assert cm.miou() == pytest.approx(0.25)  # (1/2 + 0) / 2


def test_ignore_index() -> None:
    target = np.full((3, 3), 255, np.uint8)
    cm = ConfusionMatrix(2).update(np.zeros((3, 3), np.uint8), target)
    assert cm.total == 0 and math.isnan(cm.miou()) and math.isnan(cm.pixel_accuracy())
    assert np.isnan(cm.iou()).all()
    # Without an ignore index, 255 is an error.
    with pytest.raises(FreespaceInputError, match=r"target holds values \[255\] outside the class ids 0..1$"):
        ConfusionMatrix(2, ignore_index=None).update(np.zeros((3, 3), np.uint8), target)
    with pytest.raises(FreespaceInputError, match="is a class id"):
        ConfusionMatrix(4, ignore_index=2)


def test_batches_merge_and_add() -> None:
    a = ConfusionMatrix(4).update(PRED, TARGET)
    b = ConfusionMatrix(4).update(PRED[None], TARGET[None])  # (B, H, W)
    assert a == b
    both = ConfusionMatrix(4).update(np.stack([PRED, PRED]), np.stack([TARGET, TARGET]))
    np.testing.assert_array_equal((a + b).matrix, 2 * EXPECTED)
    assert a.merge(b) == both and a.matrix.sum() == 7  # merge makes a new matrix
    a += b
    assert a == both
    with pytest.raises(FreespaceInputError, match="cannot combine"):
        _ = a + ConfusionMatrix(3)
    # torch tensors are accepted as they are.
    t = ConfusionMatrix(4).update(torch.from_numpy(PRED.astype(np.int64)), torch.from_numpy(TARGET.astype(np.int64)))
    np.testing.assert_array_equal(t.matrix, EXPECTED)


def test_update_rejects() -> None:
    cm = ConfusionMatrix(4)
    with pytest.raises(FreespaceInputError, match="same shape"):
        cm.update(np.zeros((2, 2), np.uint8), np.zeros((2, 3), np.uint8))
    with pytest.raises(FreespaceInputError, match="integer class ids"):
        cm.update(np.zeros((2, 2), np.float32), np.zeros((2, 2), np.uint8))
    with pytest.raises(FreespaceInputError, match=r"pred holds values \[4\]"):
        cm.update(np.array([4]), np.array([0]))
    with pytest.raises(FreespaceInputError, match=r"target holds values \[7\].*or the ignore index 255"):
        cm.update(np.array([0]), np.array([7]))
    assert cm.total == 0  # a rejected update adds nothing
    with pytest.raises(FreespaceInputError, match="positive integer"):
        ConfusionMatrix(0)


def test_binary_drivable_iou_by_hand() -> None:
    # Drivable = classes {1, 2}; from EXPECTED: TP = m[1,1]+m[1,2]+m[2,1]+m[2,2] = 2+1+0+1 = 4,
    # FN = m[1,0]+m[1,3]+m[2,0]+m[2,3] = 0+0+1+0 = 1, FP = m[0,1]+m[0,2]+m[3,1]+m[3,2] = 1+0+0+0 = 1 -> 4/6.
    cm = ConfusionMatrix(4).update(PRED, TARGET)
    assert binary_drivable_iou(cm, (1, 2)) == pytest.approx(4 / 6)
    merged = cm.merge_classes([[0, 3], [1, 2]])
    np.testing.assert_array_equal(merged.matrix, [[1, 1], [1, 4]])
    assert merged.iou()[1] == pytest.approx(4 / 6)
    assert math.isnan(binary_drivable_iou(ConfusionMatrix(4), (1, 2)))
    with pytest.raises(FreespaceInputError, match="drivable_ids"):
        binary_drivable_iou(cm, (1, 4))
    with pytest.raises(FreespaceInputError, match="must split"):
        cm.merge_classes([[0, 1], [1, 2, 3]])


def test_to_dict_round_trip() -> None:
    cm = ConfusionMatrix(4).update(PRED, TARGET)
    d = cm.to_dict(["background", "ego_lane", "other_lanes", "obstacle"])
    json.dumps(d)  # JSON-ready: NaN became None
    assert d["iou"]["obstacle"] is None and d["iou"]["ego_lane"] == pytest.approx(0.5)
    assert d["pixels"] == 7 and d["matrix"] == EXPECTED.tolist()
    assert ConfusionMatrix.from_dict(d) == cm
    with pytest.raises(FreespaceInputError, match="class names"):
        cm.to_dict(["a"])


def test_per_condition() -> None:
    ones = np.ones((2, 2), np.uint8)
    zeros = np.zeros((2, 2), np.uint8)
    items = [
        (ones, ones, {"night"}),  # night: all correct
        (zeros, ones, {"night", "rain"}),  # night and rain: all wrong
        (zeros, zeros, set()),  # clear day
    ]
    result = evaluate_by_condition(items, num_classes=2)
    assert set(result) == {ALL, "night", "rain"}
    assert result[ALL].total == 12 and result["night"].total == 8 and result["rain"].total == 4
    assert result["night"].pixel_accuracy() == pytest.approx(0.5)
    assert result["rain"].pixel_accuracy() == 0.0
    # night: class 1 TP 4, FN 4, FP 0 -> 1/2; class 0 TP 0, FP 4 -> 0.
    np.testing.assert_allclose(result["night"].iou(), [0.0, 0.5])
    acc = ConditionalConfusion(2)
    for pred, target, tags in items:
        acc.update(pred, target, tags)
    assert list(acc.to_dict()) == [ALL, "night", "rain"]
    with pytest.raises(FreespaceInputError, match="reserved"):
        acc.update(ones, ones, {ALL})
