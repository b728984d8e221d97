"""Classification metrics of the collision task: accuracy with its interval, the confusion matrix, calibration.

Class order everywhere: index 0 = ``no_collision``, index 1 = ``collision`` (the data set card's ``classes``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from freespace.core.errors import FreespaceInputError

#: Two-sided 95 % standard normal quantile.
Z95 = 1.959963984540054


def _labels(name: str, values: object, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1 or (n is not None and len(arr) != n):
        raise FreespaceInputError(f"{name} must be a 1-D array{'' if n is None else f' of {n}'}, got {arr.shape}")
    if arr.size and (not np.issubdtype(arr.dtype, np.integer) or arr.min() < 0 or arr.max() > 1):
        raise FreespaceInputError(f"{name} must hold class indices 0 or 1, got {arr.dtype} {np.unique(arr)[:5]}")
    return arr.astype(np.int64)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default); (0, 1) when n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends: no 1e-17 rounding residue
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


@dataclass(frozen=True)
class Accuracy:
    """Accuracy with its 95 % Wilson interval."""

    correct: int
    total: int

    @property
    def value(self) -> float:
        return self.correct / self.total if self.total else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.correct, self.total)

    def __str__(self) -> str:
        lo, hi = self.interval
        return f"{100 * self.value:.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f}, n = {self.total})"


def accuracy(y_true: object, y_pred: object) -> Accuracy:
    """Fraction of frames whose predicted class is the true one."""
    t = _labels("y_true", y_true)
    p = _labels("y_pred", y_pred, len(t))
    return Accuracy(int((t == p).sum()), len(t))


def confusion_figure13(y_true: object, y_pred: object) -> np.ndarray:
    """Confusion matrix in the paper's Figure 13 layout, (2, 2) int64 counts.

    Rows: detected collision, detected no collision. Columns: true collision, true no collision.
    """
    t = _labels("y_true", y_true)
    p = _labels("y_pred", y_pred, len(t))
    m = np.zeros((2, 2), dtype=np.int64)
    for row, detected in enumerate((1, 0)):
        for col, true in enumerate((1, 0)):
            m[row, col] = int(((p == detected) & (t == true)).sum())
    return m


def expected_calibration_error(y_true: object, p_collision: object, bins: int = 10) -> float:
    """Expected calibration error (Guo et al. 2017) of the predicted class's confidence, equal-width bins.

    Args:
        y_true: (N,) class indices.
        p_collision: (N,) predicted probability of ``collision`` (class 1), in [0, 1].
        bins: number of confidence bins over [0.5, 1] (a two-class confidence is never below 0.5).
    """
    t = _labels("y_true", y_true)
    p = np.asarray(p_collision, dtype=np.float64)
    if p.shape != t.shape or (p.size and (not np.all(np.isfinite(p)) or p.min() < 0 or p.max() > 1)):
        raise FreespaceInputError(f"p_collision must be {t.shape} probabilities in [0, 1]")
    if not t.size:
        return float("nan")
    pred = (p >= 0.5).astype(np.int64)
    conf = np.where(pred == 1, p, 1 - p)
    edges = np.linspace(0.5, 1.0, bins + 1)
    which = np.clip(np.searchsorted(edges, conf, side="right") - 1, 0, bins - 1)
    ece = 0.0
    for b in range(bins):
        sel = which == b
        if sel.any():
            ece += sel.mean() * abs((pred[sel] == t[sel]).mean() - conf[sel].mean())
    return float(ece)


def markdown_confusion(m: np.ndarray) -> str:
    """The Figure 13 matrix as a Markdown table."""
    return "\n".join(
        [
            "| detected \\ true | collision | no collision |",
            "|---|---:|---:|",
            f"| collision | {m[0, 0]} | {m[0, 1]} |",
            f"| no collision | {m[1, 0]} | {m[1, 1]} |",
        ]
    )
