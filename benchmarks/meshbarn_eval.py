"""Collision models on a mesh-barn set: accuracy, false alarms and misses overall, per family, and for a few
groups of frames the families do not name (camera pose inside the training simulator's ranges, tall feed,
clutter). The per-family figures are those of ``freespace collision eval --json``. With ``--ideal`` also the
overall figures on the same frames made again from the ideal render's measurable pixels at their true depth
(no sensor noise, holes or flying pixels): what the scenes cost apart from the sensor. Usage::

    freespace barn generate --generator mesh --per-class 200 --out meshbarn --seed 7
    python benchmarks/meshbarn_eval.py --data meshbarn --checkpoint runs/cgmnet runs/rule --ideal
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from freespace.eval.collision import evaluate
from freespace.grid.cgm import depth_to_cgm
from freespace.io.barn import BarnSplit, load_barn_dataset
from freespace.predict.collision import load_collision_model
from freespace.synth.meshbarn import measurable, mesh_barn_frame

#: The training simulator's default pose ranges (freespace.synth.barn.BarnConfig): face depth on the optical
#: axis, metres; face yaw and pitch in the sensor frame, degrees; sensor height, metres.
TRAINING_POSE = {"fence_distance_m": (0.4, 1.5), "yaw_deg": (-15.0, 15.0), "pitch_deg": (-5.0, 30.0)}
TRAINING_HEIGHT_M = (0.4, 1.1)


def _row(name: str, labels: np.ndarray, pred: np.ndarray, mask: np.ndarray) -> str:
    neg, pos = mask & (labels == 0), mask & (labels == 1)
    acc = 100 * float(np.mean(pred[mask] == labels[mask])) if mask.any() else float("nan")
    alarms = f"{int(pred[neg].sum())} / {int(neg.sum())}"
    misses = f"{int((~pred[pos]).sum())} / {int(pos.sum())}"
    return f"| {name} | {int(mask.sum())} | {acc:.1f} % | {alarms} | {misses} |"


def report(checkpoint: str, data_dir: str) -> str:
    split = load_barn_dataset(data_dir).test
    ev = evaluate(load_collision_model(checkpoint), split)
    labels, pred, frames = ev.labels, ev.probabilities >= 0.5, split.frames

    def values(key: str) -> np.ndarray:
        return np.array([f.get(key) for f in frames], dtype=float)

    inside = np.ones(len(frames), dtype=bool)
    for key, (lo, hi) in TRAINING_POSE.items():
        inside &= (values(key) >= lo) & (values(key) <= hi)
    height = values("camera_height_m")
    inside &= (height >= TRAINING_HEIGHT_M[0]) & (height <= TRAINING_HEIGHT_M[1])
    lines = [
        f"## {checkpoint}: accuracy {ev.accuracy}",
        "",
        "| frames | n | accuracy | false alarms | misses |",
        "|---|---:|---:|---:|---:|",
        _row("all", labels, pred, np.ones(len(frames), dtype=bool)),
        _row("camera pose inside the training simulator's ranges", labels, pred, inside),
        _row("camera pose outside them", labels, pred, ~inside),
        _row("feed 15 cm high or more", labels, pred, values("feed_height_m") >= 0.15),
        _row("with clutter", labels, pred, np.array([f.get("clutter") != "none" for f in frames])),
    ]
    families: dict[tuple[str, str], np.ndarray] = {}
    for i, f in enumerate(frames):
        for axis, family in (f.get("families") or {}).items():
            families.setdefault((axis, family), np.zeros(len(frames), dtype=bool))[i] = True
    for axis, family in sorted(families):
        lines.append(_row(f"{axis} = {family}", labels, pred, families[(axis, family)]))
    return "\n".join(lines)


def ideal_split(data_dir: str) -> BarnSplit:
    """The set's test split with every CGM made again from its frame's ideal render (measurable pixels, 1 mm)."""
    data = load_barn_dataset(data_dir)
    split = data.test
    cgm = np.empty_like(split.cgm)
    for i, f in enumerate(split.frames):
        frame = mesh_barn_frame(int(f["seed"]), bool(f["label"]))
        ok = measurable(frame.ideal_m, frame.intrinsics, frame.params)
        z16 = np.where(ok, np.rint(frame.ideal_m / frame.params.depth_scale), 0).astype(np.uint16)
        cgm[i] = depth_to_cgm(z16, frame.intrinsics, data.spec, frame.params.depth_scale)
    return BarnSplit(cgm=cgm, voxels=split.voxels, labels=split.labels, frames=split.frames)


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="a mesh-barn set (barn generate --generator mesh)")
    p.add_argument("--checkpoint", nargs="+", required=True, help="run folders or checkpoint files")
    p.add_argument("--ideal", action="store_true", help="also score the frames made with an ideal sensor")
    args = p.parse_args(argv)
    for checkpoint in args.checkpoint:
        print(report(checkpoint, args.data), end="\n\n")
    if args.ideal:
        split = ideal_split(args.data)
        for checkpoint in args.checkpoint:
            ev = evaluate(load_collision_model(checkpoint), split)
            alarms, clear = ev.false_alarms
            print(f"{checkpoint}, ideal sensor: accuracy {ev.accuracy}, false alarms {alarms} / {clear}")


if __name__ == "__main__":
    main()
