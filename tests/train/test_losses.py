"""The Lovász-softmax loss against IoU worked by hand, its gradient, and the ignore index; the partial-label loss."""

from __future__ import annotations

import math

import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.train.losses import lovasz_softmax, partial_label_cross_entropy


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


# --- set-valued (partial) labels ---


def _allowed() -> torch.Tensor:
    """Values 0..3 the classes themselves; 4 "road surface" = {0, 1, 2}; 5 "not road" = {0, 3}; the rest none."""
    allowed = torch.zeros(256, 4, dtype=torch.bool)
    allowed[torch.arange(4), torch.arange(4)] = True
    allowed[4, :3] = True
    allowed[5, [0, 3]] = True
    return allowed


def test_partial_ce_is_cross_entropy_for_class_labels():
    torch.manual_seed(0)
    logits = torch.randn(2, 4, 5, 6)
    labels = torch.randint(0, 4, (2, 5, 6))
    labels[0, 0, :3] = 255
    loss, count = partial_label_cross_entropy(logits, labels, _allowed())
    ref = torch.nn.functional.cross_entropy(logits, labels, ignore_index=255, reduction="sum")
    assert torch.allclose(loss, ref, atol=1e-5) and int(count) == 2 * 5 * 6 - 3


def test_partial_ce_of_a_set_by_hand():
    logits = torch.log(torch.tensor([0.1, 0.2, 0.3, 0.4])).view(1, 4, 1, 1)
    road = partial_label_cross_entropy(logits, torch.full((1, 1, 1), 4), _allowed())[0]
    not_road = partial_label_cross_entropy(logits, torch.full((1, 1, 1), 5), _allowed())[0]
    assert abs(float(road) + math.log(0.6)) < 1e-6  # -log(p0 + p1 + p2)
    assert abs(float(not_road) + math.log(0.5)) < 1e-6  # -log(p0 + p3)


def test_partial_ce_ignores_the_lane_split():
    """A road-surface pixel's loss and gradient do not care how ego and other lanes share the probability."""
    a = torch.tensor([0.0, 2.0, -1.0, 0.5]).view(1, 4, 1, 1).requires_grad_(True)
    b = torch.tensor([0.0, -1.0, 2.0, 0.5]).view(1, 4, 1, 1)  # ego and other lanes swapped
    label = torch.full((1, 1, 1), 4)
    la = partial_label_cross_entropy(a, label, _allowed())[0]
    lb = partial_label_cross_entropy(b, label, _allowed())[0]
    assert torch.allclose(la, lb)
    la.backward()
    g = a.grad.view(4)
    # the gradient moves the set's classes together against the excluded class, never one lane against the other:
    # d loss / d z_c = p_c - p_c / P(set) for c in the set, so ego and other lanes keep their ratio
    p = torch.softmax(a.detach().view(4), 0)
    expected = p - torch.cat([p[:3] / p[:3].sum(), torch.zeros(1)])
    assert torch.allclose(g, expected, atol=1e-6)


def test_partial_ce_unsupervised_values_give_no_loss_and_finite_gradients():
    logits = torch.randn(1, 4, 2, 2, requires_grad=True)
    labels = torch.tensor([[[255, 200], [255, 4]]])
    loss, count = partial_label_cross_entropy(logits, labels, _allowed())
    loss.backward()
    assert int(count) == 1 and torch.isfinite(logits.grad).all()
    assert torch.count_nonzero(logits.grad[0, :, 0, 0]) == 0


def test_partial_ce_bad_shapes():
    with pytest.raises(FreespaceInputError):
        partial_label_cross_entropy(torch.zeros(1, 4, 2, 2), torch.zeros(1, 3, 2, dtype=torch.long), _allowed())
    with pytest.raises(FreespaceInputError):
        partial_label_cross_entropy(torch.zeros(1, 3, 2, 2), torch.zeros(1, 2, 2, dtype=torch.long), _allowed())
