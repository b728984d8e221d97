"""The collision report's per-kind robustness table, by hand."""

import numpy as np

from freespace.eval.collision import Evaluation
from freespace.eval.metrics import accuracy
from freespace.eval.report_collision import robustness_by_kind


def _evaluation(name: str, labels, probabilities) -> Evaluation:
    labels, probabilities = np.asarray(labels), np.asarray(probabilities, dtype=np.float64)
    acc = accuracy(labels, (probabilities >= 0.5).astype(np.int64))
    return Evaluation(name, acc, np.zeros((2, 2), np.int64), 0.0, probabilities, labels, 0.0)


def test_accuracy_per_fence_kind_by_hand():
    frames = [{"fence_kind": "neck_rail"}, {"fence_kind": "headlock"}, {"fence_kind": "neck_rail"}, {}]
    a = _evaluation("A", [1, 0, 0, 1], [0.9, 0.2, 0.7, 0.4])  # neck rail: 1 of 2 right; headlock 1 of 1; None 0 of 1
    b = _evaluation("B", [1, 0, 0, 1], [0.1, 0.8, 0.3, 0.6])
    table = robustness_by_kind([a, b], frames, "fence_kind").splitlines()
    assert table[0] == "| fence_kind | frames | A | B |"
    assert table[2:] == [
        "| None | 1 | 0.0 % | 100.0 % |",
        "| headlock | 1 | 100.0 % | 0.0 % |",
        "| neck_rail | 2 | 50.0 % | 50.0 % |",
    ]
