"""The Lovász-softmax loss against IoU worked by hand, its gradient, and the ignore index."""

from __future__ import annotations

import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.train.losses import lovasz_softmax


def _one_hot_logits(pred: list[int], classes: int, scale: float = 60.0) -> torch.Tensor:
    """(1, C, 1, N) logits whose softmax is (nearly) one-hot on ``pred``."""
    x = torch.full((1, classes, 1, len(pred)), -scale)
    for i, c in enumerate(pred):
        x[0, c, 0, i] = scale
    return x


def test_hard_predictions_give_one_minus_iou_per_class():
    labels = torch.tensor([[[0, 0, 1, 1]]])
    # class 0: predicted at pixel 0 only -> IoU 1/2; class 1: pixels 1-3 -> IoU 2/3; class 2 absent: not counted
    loss = lovasz_softmax(_one_hot_logits([0, 1, 1, 1], 3), labels, ignore_index=None)
    assert float(loss) == pytest.approx(((1 - 1 / 2) + (1 - 2 / 3)) / 2, abs=1e-6)
    perfect = lovasz_softmax(_one_hot_logits([0, 0, 1, 1], 3), labels, ignore_index=None)
    assert float(perfect) == pytest.approx(0.0, abs=1e-6)


def test_soft_errors_by_hand():
    # two pixels, both class 1, P(1) = 0.8 and 0.6: errors 0.4 (sorted first) and 0.2; Jaccard increments for
    # ground truth [1, 1]: J(1 pixel missed) = 1 - 1/2, then J(both) = 1 - 0 -> increments 0.5, 0.5
    p = torch.tensor([0.8, 0.6])
    logits = torch.log(torch.stack([1 - p, p]))[None, :, None, :]  # (1, 2, 1, 2)
    loss = lovasz_softmax(logits, torch.tensor([[[1, 1]]]), ignore_index=None)
    assert float(loss) == pytest.approx(0.5 * 0.4 + 0.5 * 0.2, abs=1e-6)


def test_ignored_pixels_do_not_count_and_the_gradient_flows():
    logits = torch.randn(2, 4, 5, 6, requires_grad=True)
    labels = torch.randint(0, 4, (2, 5, 6))
    masked = labels.clone()
    masked[:, :2] = 255
    loss = lovasz_softmax(logits, masked)
    loss.backward()
    assert torch.isfinite(loss.detach()) and logits.grad is not None
    assert torch.count_nonzero(logits.grad[:, :, :2]) == 0 and torch.count_nonzero(logits.grad[:, :, 2:]) > 0
    kept = lovasz_softmax(logits[:, :, 2:].detach(), labels[:, 2:])
    assert float(loss.detach()) == pytest.approx(float(kept), rel=1e-6)
    none = lovasz_softmax(logits, torch.full((2, 5, 6), 255))
    assert float(none.detach()) == 0.0


def test_bad_inputs():
    with pytest.raises(FreespaceInputError, match="logits"):
        lovasz_softmax(torch.zeros(1, 2, 3), torch.zeros(1, 3, dtype=torch.long))
    with pytest.raises(FreespaceInputError, match=r"class ids 0\.\.1"):
        lovasz_softmax(torch.zeros(1, 2, 2, 2), torch.full((1, 2, 2), 5))
