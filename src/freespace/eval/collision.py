"""Collision models scored on a data set split: accuracy with its interval, the confusion matrix, calibration,
the false-alarm rate on scenes with no head near the fence, and accuracy per scene family.

The models come through :class:`freespace.predict.collision.CollisionModel`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.eval.metrics import Accuracy, accuracy, confusion_figure13, expected_calibration_error
from freespace.predict.collision import CollisionModel

#: A no-collision frame is a *clear* one when no cow part comes within this of the fence's face (metres).
CLEAR_MARGIN_M = 0.05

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
    frames: Sequence[Mapping[str, Any]] = ()

    @property
    def false_alarms(self) -> tuple[int, int]:
        """(frames called collisions, clear frames): on the no-collision frames with no cow part within
        :data:`CLEAR_MARGIN_M` of the face (:func:`clear_frames`); (0, 0) without frame metadata."""
        clear = clear_frames(self.frames, len(self.labels))
        return int(((self.probabilities >= 0.5) & clear).sum()), int(clear.sum())

    def families(self) -> list[dict[str, Any]]:
        """Accuracy and false alarms per scene family, one row per (axis, family) seen in the frames."""
        return family_scores(self, self.frames)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.accuracy.interval
        out = {
            "model": self.name,
            "accuracy": self.accuracy.value,
            "ci95": [lo, hi],
            "n": self.accuracy.total,
            "confusion_figure13": self.confusion.tolist(),
            "ece": self.ece,
            "seconds_per_frame": self.seconds_per_frame,
        }
        alarms, clear = self.false_alarms
        if clear:
            out["false_alarms"] = {"frames": alarms, "clear_frames": clear, "rate": alarms / clear}
        rows = self.families()
        if rows:
            out["families"] = rows
        return out


def clear_frames(frames: Sequence[Mapping[str, Any]], n: int, margin_m: float = CLEAR_MARGIN_M) -> np.ndarray:
    """(n,) bool: no-collision frames whose every cow part stays ``margin_m`` or more behind the fence's face
    (``protrusion_all_m`` <= -margin, or no cow); all False when the frames carry no metadata."""
    out = np.zeros(n, dtype=bool)
    if len(frames) != n:
        return out
    for i, f in enumerate(frames):
        p = f.get("protrusion_all_m") if isinstance(f, Mapping) else None
        label = f.get("label") if isinstance(f, Mapping) else None
        if label == 0 and (p is None or (isinstance(p, int | float) and p <= -margin_m)):
            out[i] = True
    return out


def family_scores(evaluation: Evaluation, frames: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Rows ``{axis, family, frames, accuracy, false_alarms, clear_frames}`` for every scene family in the
    frames' metadata (``families``, :mod:`freespace.synth.barn_families`); [] for classic frames."""
    n = len(evaluation.labels)
    if len(frames) != n:
        return []
    pred = (evaluation.probabilities >= 0.5).astype(np.int64)
    clear = clear_frames(frames, n)
    table: dict[tuple[str, str], list[int]] = {}
    for i, f in enumerate(frames):
        families = f.get("families") if isinstance(f, Mapping) else None
        if isinstance(families, Mapping):
            for axis, family in families.items():
                table.setdefault((str(axis), str(family)), []).append(i)
    rows = []
    for (axis, family), idx in table.items():
        sel = np.asarray(idx)
        acc = accuracy(evaluation.labels[sel], pred[sel])
        rows.append(
            {
                "axis": axis,
                "family": family,
                "frames": int(sel.size),
                "accuracy": acc.value,
                "false_alarms": int((pred[sel] * clear[sel]).sum()),
                "clear_frames": int(clear[sel].sum()),
            }
        )
    return rows


def markdown_families(evaluations: Sequence[Evaluation]) -> str:
    """A Markdown table: accuracy (and false alarms / clear frames) per scene family, a column per model."""
    by_model = [{(r["axis"], r["family"]): r for r in e.families()} for e in evaluations]
    if not by_model or not by_model[0]:
        return ""
    keys = list(by_model[0])
    lines = [
        "| axis | family | frames | " + " | ".join(f"{e.name}: accuracy, false alarms" for e in evaluations) + " |",
        "|---|---|---:|" + "---:|" * len(evaluations),
    ]
    for key in keys:
        cells = []
        for rows in by_model:
            r = rows[key]
            alarms = f"{r['false_alarms']} / {r['clear_frames']}" if r["clear_frames"] else "-"
            cells.append(f"{100 * r['accuracy']:.1f} %, {alarms}")
        lines.append(f"| {key[0]} | {key[1]} | {by_model[0][key]['frames']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def evaluate(model: CollisionModel, split: Any, name: str | None = None, pose: bool = False) -> Evaluation:
    """Accuracy (95 % interval), Figure 13 confusion matrix and calibration of ``model`` on a split.

    ``seconds_per_frame`` is the mean over the split after one warm-up frame (first-call costs: buffers, page
    faults), of the stored inputs (no CGM build). ``pose``: give the model each frame's sensor pose from the
    frames' metadata (:meth:`~freespace.grid.pose.SensorPose.from_metadata`; a model that does not use one
    ignores it).
    """
    from freespace.grid.pose import SensorPose

    inputs = model.inputs_from_split(split)
    frames = list(getattr(split, "frames", ()) or ())
    poses = [SensorPose.from_metadata(f) for f in frames] if pose and len(frames) == len(inputs) else None
    if pose and poses is None:
        raise FreespaceInputError("pose: the split's frames carry no metadata to read the sensor poses from")
    if len(inputs):
        model.predict_proba(inputs[:1], poses=None if poses is None else poses[:1])  # warm-up, not timed
    t0 = time.perf_counter()
    p = model.predict_proba(inputs, poses=poses)
    dt = (time.perf_counter() - t0) / max(len(inputs), 1)
    y = np.asarray(split.labels, dtype=np.int64)
    pred = (p >= 0.5).astype(np.int64)
    return Evaluation(
        name or model.kind,
        accuracy(y, pred),
        confusion_figure13(y, pred),
        expected_calibration_error(y, p),
        p,
        y,
        dt,
        frames if len(frames) == len(y) else [],
    )
