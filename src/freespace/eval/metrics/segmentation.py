"""Segmentation metrics of drivable free space: a confusion matrix accumulator, IoU, and per-condition splits.

The confusion matrix counts pixels: ``matrix[t, p]`` is the number of pixels of target class ``t`` predicted as
class ``p`` (rows target, columns prediction). Pixels whose target is the ignore index are not counted.

    cm = ConfusionMatrix(4)
    for pred, target in batches:            # (B, H, W) or (H, W) integer class ids
        cm.update(pred, target)
    cm.iou()                                # (4,) per class, NaN for a class in neither pred nor target
    binary_drivable_iou(cm, (1, 2))         # ego + other lanes as one "drivable" class
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from freespace.core.errors import FreespaceInputError

#: The key of the whole-set matrix in per-condition results.
ALL = "all"


def _as_array(values: object, what: str) -> np.ndarray:
    if hasattr(values, "detach"):  # a torch tensor, without importing torch here
        values = values.detach().cpu().numpy()  # type: ignore[union-attr]
    array = np.asarray(values)
    if array.dtype.kind not in "iub":
        raise FreespaceInputError(f"{what} must hold integer class ids, got dtype {array.dtype}")
    return array


class ConfusionMatrix:
    """Accumulates a (num_classes, num_classes) pixel confusion matrix.

    Args:
        num_classes: number of classes C; ids 0..C-1.
        ignore_index: target value whose pixels are not counted (None: every target must be a class id). It
            must not be a class id.
        matrix: (C, C) int64 counts to start from (rows target, columns prediction); default zeros.
    """

    def __init__(self, num_classes: int, ignore_index: int | None = 255, matrix: np.ndarray | None = None) -> None:
        if isinstance(num_classes, bool) or not isinstance(num_classes, int | np.integer) or num_classes < 1:
            raise FreespaceInputError(f"num_classes must be a positive integer, got {num_classes!r}")
        if ignore_index is not None and 0 <= ignore_index < num_classes:
            raise FreespaceInputError(f"ignore_index {ignore_index} is a class id (0..{num_classes - 1})")
        self.num_classes = int(num_classes)
        self.ignore_index = None if ignore_index is None else int(ignore_index)
        if matrix is None:
            self.matrix = np.zeros((self.num_classes, self.num_classes), dtype=np.int64)
        else:
            m = np.asarray(matrix)
            if m.shape != (self.num_classes, self.num_classes) or m.dtype.kind not in "iu" or (m.size and m.min() < 0):
                raise FreespaceInputError(
                    f"matrix must be ({num_classes}, {num_classes}) non-negative integers, got {m.shape} {m.dtype}"
                )
            self.matrix = m.astype(np.int64, copy=True)

    def update(self, pred: object, target: object) -> ConfusionMatrix:
        """Add the pixels of one prediction (or a batch) to the counts.

        Args:
            pred: (...) integer class ids 0..C-1 (NumPy array or torch tensor), e.g. (H, W) or (B, H, W).
            target: same shape: class ids 0..C-1 or ``ignore_index``.

        Returns:
            self, to chain.

        Raises:
            FreespaceInputError: shapes differ, non-integer dtypes, or values outside the class ids (a
                prediction of the ignore index included).
        """
        p = _as_array(pred, "pred")
        t = _as_array(target, "target")
        if p.shape != t.shape:
            raise FreespaceInputError(f"pred {p.shape} and target {t.shape} must have the same shape")
        p = p.reshape(-1).astype(np.int64, copy=False)
        t = t.reshape(-1).astype(np.int64, copy=False)
        if self.ignore_index is not None:
            keep = t != self.ignore_index
            p, t = p[keep], t[keep]
        c = self.num_classes
        for what, values in (("target", t), ("pred", p)):
            if values.size and (int(values.min()) < 0 or int(values.max()) >= c):
                bad = np.unique(values[(values < 0) | (values >= c)])[:8].tolist()
                extra = ""
                if what == "target" and self.ignore_index is not None:
                    extra = f" or the ignore index {self.ignore_index}"
                raise FreespaceInputError(f"{what} holds values {bad} outside the class ids 0..{c - 1}{extra}")
        self.matrix += np.bincount(t * c + p, minlength=c * c).reshape(c, c)
        return self

    # --- combining ---

    def _check_compatible(self, other: object) -> ConfusionMatrix:
        if not isinstance(other, ConfusionMatrix):
            raise TypeError(f"can only combine a ConfusionMatrix with another, got {type(other).__name__}")
        if (other.num_classes, other.ignore_index) != (self.num_classes, self.ignore_index):
            raise FreespaceInputError(
                f"cannot combine confusion matrices of {self.num_classes} classes (ignore {self.ignore_index}) and "
                f"{other.num_classes} classes (ignore {other.ignore_index})"
            )
        return other

    def merge(self, other: ConfusionMatrix) -> ConfusionMatrix:
        """A new matrix holding the counts of both (e.g. from two workers or two splits)."""
        o = self._check_compatible(other)
        return ConfusionMatrix(self.num_classes, self.ignore_index, self.matrix + o.matrix)

    def __add__(self, other: ConfusionMatrix) -> ConfusionMatrix:
        return self.merge(other)

    def __iadd__(self, other: ConfusionMatrix) -> ConfusionMatrix:
        self.matrix += self._check_compatible(other).matrix
        return self

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ConfusionMatrix):
            return NotImplemented
        return (self.num_classes, self.ignore_index) == (other.num_classes, other.ignore_index) and bool(
            np.array_equal(self.matrix, other.matrix)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable

    def __repr__(self) -> str:
        return f"ConfusionMatrix({self.num_classes} classes, {self.total} pixels, mIoU {self.miou():.4f})"

    def copy(self) -> ConfusionMatrix:
        """An independent copy."""
        return ConfusionMatrix(self.num_classes, self.ignore_index, self.matrix)

    def merge_classes(self, groups: Sequence[Sequence[int]]) -> ConfusionMatrix:
        """A matrix over groups of classes: new class ``g`` is the union of ``groups[g]``.

        Args:
            groups: a partition of 0..C-1 (every class in exactly one group), e.g. ``[[0, 3], [1, 2]]``.

        Raises:
            FreespaceInputError: the groups are not a partition of the class ids.
        """
        flat = [int(c) for g in groups for c in g]
        if sorted(flat) != list(range(self.num_classes)) or any(len(g) == 0 for g in groups):
            raise FreespaceInputError(
                f"groups {[list(g) for g in groups]} must split the class ids 0..{self.num_classes - 1}, each once"
            )
        onehot = np.zeros((self.num_classes, len(groups)), dtype=np.int64)
        for g, members in enumerate(groups):
            onehot[list(members), g] = 1
        # ignore_index >= C > len(groups), so it stays valid for the merged matrix.
        return ConfusionMatrix(len(groups), self.ignore_index, onehot.T @ self.matrix @ onehot)

    # --- metrics ---

    @property
    def total(self) -> int:
        """Pixels counted (ignored pixels excluded)."""
        return int(self.matrix.sum())

    def iou(self) -> np.ndarray:
        """Per-class intersection over union TP / (TP + FP + FN).

        Returns:
            (C,) float64; NaN for a class absent from both predictions and targets.
        """
        tp = np.diag(self.matrix).astype(np.float64)
        union = self.matrix.sum(axis=0) + self.matrix.sum(axis=1) - np.diag(self.matrix)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(union > 0, tp / np.maximum(union, 1), np.nan)

    def miou(self) -> float:
        """Mean IoU over the classes present in predictions or targets (NaN when nothing was counted)."""
        iou = self.iou()
        present = ~np.isnan(iou)
        return float(iou[present].mean()) if present.any() else float("nan")

    def pixel_accuracy(self) -> float:
        """Correct pixels / counted pixels (NaN when nothing was counted)."""
        total = self.total
        return float(np.trace(self.matrix) / total) if total else float("nan")

    def recall(self) -> np.ndarray:
        """(C,) float64 per-class recall TP / (TP + FN); NaN for a class absent from the targets."""
        rows = self.matrix.sum(axis=1)
        return np.where(rows > 0, np.diag(self.matrix) / np.maximum(rows, 1), np.nan)

    def precision(self) -> np.ndarray:
        """(C,) float64 per-class precision TP / (TP + FP); NaN for a class never predicted."""
        cols = self.matrix.sum(axis=0)
        return np.where(cols > 0, np.diag(self.matrix) / np.maximum(cols, 1), np.nan)

    def to_dict(self, class_names: Sequence[str] | None = None) -> dict[str, Any]:
        """A JSON-ready summary; NaN becomes None.

        Args:
            class_names: names of the C classes, to key the per-class values; default ``"0"``, ``"1"``, ...
        """
        if class_names is None:
            class_names = [str(i) for i in range(self.num_classes)]
        if len(class_names) != self.num_classes:
            raise FreespaceInputError(f"{len(class_names)} class names for {self.num_classes} classes")

        def clean(x: float) -> float | None:
            return None if np.isnan(x) else float(x)

        return {
            "num_classes": self.num_classes,
            "ignore_index": self.ignore_index,
            "classes": list(class_names),
            "pixels": self.total,
            "matrix": self.matrix.tolist(),
            "iou": {n: clean(v) for n, v in zip(class_names, self.iou(), strict=True)},
            "miou": clean(self.miou()),
            "pixel_accuracy": clean(self.pixel_accuracy()),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ConfusionMatrix:
        """Rebuild from :meth:`to_dict`'s output (only ``num_classes``, ``ignore_index`` and ``matrix`` are read)."""
        try:
            return cls(int(data["num_classes"]), data.get("ignore_index"), np.asarray(data["matrix"], dtype=np.int64))
        except (KeyError, TypeError, ValueError) as exc:
            raise FreespaceInputError(f"not a confusion matrix dict ({type(exc).__name__}: {exc})") from exc


def binary_drivable_iou(cm: ConfusionMatrix, drivable_ids: Iterable[int] = (1, 2)) -> float:
    """IoU of "drivable" (the union of ``drivable_ids``) against every other class.

    For the default scheme ``drivable_ids=(1, 2)``: ego lane and other lanes together, so a pixel of the ego lane
    predicted as another lane still counts as drivable.

    Args:
        cm: the accumulated confusion matrix.
        drivable_ids: the class ids that make up "drivable".

    Returns:
        TP / (TP + FP + FN) of the merged class; NaN when it is neither predicted nor present.

    Raises:
        FreespaceInputError: an id outside 0..C-1, or no ids.
    """
    ids = sorted({int(i) for i in drivable_ids})
    if not ids or ids[0] < 0 or ids[-1] >= cm.num_classes:
        raise FreespaceInputError(f"drivable_ids {ids} must be non-empty class ids in 0..{cm.num_classes - 1}")
    is_drivable = np.zeros(cm.num_classes, dtype=bool)
    is_drivable[ids] = True
    m = cm.matrix
    tp = int(m[np.ix_(is_drivable, is_drivable)].sum())
    fn = int(m[np.ix_(is_drivable, ~is_drivable)].sum())
    fp = int(m[np.ix_(~is_drivable, is_drivable)].sum())
    union = tp + fp + fn
    return tp / union if union else float("nan")


class ConditionalConfusion:
    """One confusion matrix for the whole set (key :data:`ALL`) and one per condition tag.

    Args:
        num_classes: number of classes.
        ignore_index: as in :class:`ConfusionMatrix`.
    """

    def __init__(self, num_classes: int, ignore_index: int | None = 255) -> None:
        self.num_classes = num_classes
        self.ignore_index = ignore_index
        self.matrices: dict[str, ConfusionMatrix] = {ALL: ConfusionMatrix(num_classes, ignore_index)}

    def update(self, pred: object, target: object, conditions: Iterable[str] = ()) -> None:
        """Add one frame (or a batch sharing the same conditions) to the whole-set matrix and to each tag's.

        Args:
            pred, target: as in :meth:`ConfusionMatrix.update`.
            conditions: the frame's condition tags (e.g. ``RoadSample.conditions``); :data:`ALL` is reserved.
        """
        frame = ConfusionMatrix(self.num_classes, self.ignore_index).update(pred, target)
        self.matrices[ALL] += frame
        for tag in sorted(set(conditions)):
            if tag == ALL:
                raise FreespaceInputError(f"condition tag {ALL!r} is reserved for the whole set")
            if tag not in self.matrices:
                self.matrices[tag] = ConfusionMatrix(self.num_classes, self.ignore_index)
            self.matrices[tag] += frame

    def to_dict(self, class_names: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
        """Tag -> :meth:`ConfusionMatrix.to_dict`, the whole set first, then tags in alphabetical order."""
        order = [ALL, *sorted(k for k in self.matrices if k != ALL)]
        return {k: self.matrices[k].to_dict(class_names) for k in order}


def evaluate_by_condition(
    items: Iterable[tuple[object, object, Iterable[str]]], num_classes: int, ignore_index: int | None = 255
) -> dict[str, ConfusionMatrix]:
    """Confusion matrices of a whole evaluation, split by condition.

    Args:
        items: (pred, target, conditions) per frame: (H, W) integer class ids each, and the frame's tags (e.g.
            ``(model(sample.image), sample.labels, sample.conditions)``).
        num_classes: number of classes.
        ignore_index: target value not counted.

    Returns:
        :data:`ALL` -> the whole set's matrix, and tag -> the matrix of the frames that carry that tag.
    """
    acc = ConditionalConfusion(num_classes, ignore_index)
    for pred, target, tags in items:
        acc.update(pred, target, tags)
    return dict(acc.matrices)
