"""Collision models scored on a data set split: accuracy with its interval, the confusion matrix, calibration.

The models come through :class:`freespace.predict.collision.CollisionModel`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from freespace.eval.metrics import Accuracy, accuracy, confusion_figure13, expected_calibration_error
from freespace.predict.collision import CollisionModel

Kind = Literal["cgmnet", "voxnet", "rule"]


@dataclass(frozen=True)
class Evaluation:
    """What a model reaches on one split."""

    name: str
    accuracy: Accuracy
    confusion: np.ndarray
    ece: float
    probabilities: np.ndarray
    labels: np.ndarray
    seconds_per_frame: float

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.accuracy.interval
        return {
            "model": self.name,
            "accuracy": self.accuracy.value,
            "ci95": [lo, hi],
            "n": self.accuracy.total,
            "confusion_figure13": self.confusion.tolist(),
            "ece": self.ece,
            "seconds_per_frame": self.seconds_per_frame,
        }


def evaluate(model: CollisionModel, split: Any, name: str | None = None) -> Evaluation:
    """Accuracy (95 % interval), Figure 13 confusion matrix and calibration of ``model`` on a split.

    ``seconds_per_frame`` is the mean over the split after one warm-up frame (first-call costs: buffers, page
    faults), of the stored inputs (no CGM build).
    """
    inputs = model.inputs_from_split(split)
    if len(inputs):
        model.predict_proba(inputs[:1])  # warm-up, not timed
    t0 = time.perf_counter()
    p = model.predict_proba(inputs)
    dt = (time.perf_counter() - t0) / max(len(inputs), 1)
    y = np.asarray(split.labels, dtype=np.int64)
    pred = (p >= 0.5).astype(np.int64)
    return Evaluation(
        name or model.kind, accuracy(y, pred), confusion_figure13(y, pred), expected_calibration_error(y, p), p, y, dt
    )
