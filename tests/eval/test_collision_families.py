"""Collision evaluation per scene family and the false-alarm rate on clear no-collision frames."""

from __future__ import annotations

import numpy as np

from freespace.eval.collision import Evaluation, clear_frames, family_scores, markdown_families
from freespace.eval.metrics import accuracy, confusion_figure13


def _evaluation(labels: list[int], probs: list[float], frames: list[dict]) -> Evaluation:
    y, p = np.array(labels), np.array(probs)
    pred = (p >= 0.5).astype(np.int64)
    return Evaluation("m", accuracy(y, pred), confusion_figure13(y, pred), 0.0, p, y, 0.0, frames)


FRAMES = [
    {"label": 1, "protrusion_all_m": 0.2, "families": {"fence": "cable", "feed": "none"}},
    {"label": 0, "protrusion_all_m": -0.2, "families": {"fence": "cable", "feed": "heaps"}},
    {"label": 0, "protrusion_all_m": -0.02, "families": {"fence": "headlock", "feed": "heaps"}},
    {"label": 0, "protrusion_all_m": None, "families": {"fence": "headlock", "feed": "none"}},
]


def test_clear_frames_are_no_collision_frames_with_every_cow_part_5_cm_behind() -> None:
    assert clear_frames(FRAMES, 4).tolist() == [False, True, False, True]
    assert not clear_frames(FRAMES, 3).any()  # metadata that does not fit the split counts nothing


def test_false_alarms_and_family_rows() -> None:
    # Frame 1 (clear) and frame 2 (a head 2 cm behind the face: not clear) are called collisions.
    e = _evaluation([1, 0, 0, 0], [0.9, 0.8, 0.7, 0.1], FRAMES)
    assert e.false_alarms == (1, 2)
    rows = {(r["axis"], r["family"]): r for r in family_scores(e, FRAMES)}
    assert rows[("fence", "cable")] == {
        "axis": "fence",
        "family": "cable",
        "frames": 2,
        "accuracy": 0.5,
        "false_alarms": 1,
        "clear_frames": 1,
    }
    assert rows[("fence", "headlock")]["accuracy"] == 0.5 and rows[("fence", "headlock")]["false_alarms"] == 0
    assert rows[("feed", "heaps")]["frames"] == 2
    d = e.to_dict()
    assert d["false_alarms"] == {"frames": 1, "clear_frames": 2, "rate": 0.5} and len(d["families"]) == 4
    table = markdown_families([e])
    assert "| fence | cable | 2 | 50.0 %, 1 / 1 |" in table


def test_classic_frames_have_no_family_rows() -> None:
    frames = [{"label": 0, "protrusion_all_m": None}]
    e = _evaluation([0], [0.2], frames)
    assert family_scores(e, frames) == [] and markdown_families([e]) == ""
    assert "families" not in e.to_dict() and e.to_dict()["false_alarms"]["rate"] == 0.0
