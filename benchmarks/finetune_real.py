"""Few real frames: fine-tune a simulator-trained segmenter on real BDD100K frames, leave-one-out.

The path of a user with a handful of labelled real frames: pretrain on the simulator (``freespace drive train``),
then fine-tune on the real ones (``freespace drive train --init CKPT``). With the 7 real frames in shared/, every
frame is scored by a model fine-tuned on the other 6 (leave-one-out), and the 7 held-out predictions are pooled
into one confusion matrix. The same run scores the simulator-only checkpoint on the same 7 frames, the baseline.

The real sample's drivable maps carry no object labels (no detection JSON), so a pixel the model calls
"obstacle" is scored as background there: the table merges obstacle into background and reports IoU for
background, ego lane and other lanes, their mean, and the binary drivable IoU (ego + other lanes against the
rest, the figure peers publish). Never asserts.

Usage: ``python benchmarks/finetune_real.py --checkpoint runs/light320 [--data ../shared/data/bdd100k]
[--iterations 150] [--lr 0.002] [--batch-size 6] [--out DIR] [--seed 0] [--json PATH]``
(about 0.3 s an iteration at 320 x 180 on 2 cores: 7 folds of 150 iterations take 5 to 6 minutes).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.drive.datasets import load_road_dataset
from freespace.eval.metrics.segmentation import ConfusionMatrix, binary_drivable_iou
from freespace.eval.segmentation import evaluate_segmentation
from freespace.models.checkpoint import load_checkpoint
from freespace.predict.segmentation import load_segmenter
from freespace.train.segmentation import SegTrainConfig, train_segmentation

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bdd100k"


def scores(cm: ConfusionMatrix, classes: tuple[str, ...]) -> dict[str, float | None]:
    """IoU of background (obstacle merged in), ego and other lanes, their mean, and the binary drivable IoU."""
    obstacle = classes.index("obstacle") if "obstacle" in classes else None
    groups = [[0] + ([obstacle] if obstacle is not None else [])] + [
        [i] for i in range(1, len(classes)) if i != obstacle
    ]
    merged = cm.merge_classes(groups)
    iou = merged.iou()
    names = ["background"] + [classes[g[0]] for g in groups[1:]]
    out: dict[str, float | None] = {n: (None if np.isnan(v) else float(v)) for n, v in zip(names, iou, strict=True)}
    out["miou"] = merged.miou()
    out["binary_drivable_iou"] = binary_drivable_iou(merged, tuple(range(1, len(names))))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="simulator-trained run folder or checkpoint")
    parser.add_argument("--data", default=str(DEFAULT_DATA), help="BDD100K root (default: shared/data/bdd100k)")
    parser.add_argument("--split", default="train", help="split holding the real frames (default train)")
    parser.add_argument("--iterations", type=int, default=150, help="fine-tuning steps per fold (default 150)")
    parser.add_argument("--lr", type=float, default=0.002, help="base learning rate (default 0.002)")
    parser.add_argument("--batch-size", type=int, default=6, help="crops per step (default 6)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every fold (default 0)")
    parser.add_argument("--out", default=None, help="keep the fold checkpoints here (default: a temporary folder)")
    parser.add_argument("--json", metavar="PATH", default=None, help="also write the scores as JSON")
    args = parser.parse_args(argv)
    try:
        if args.iterations < 1 or args.batch_size < 1 or not args.lr > 0:
            raise FreespaceInputError("--iterations and --batch-size must be >= 1 and --lr > 0")
        _, info = load_checkpoint(args.checkpoint)
        meta = info.get("metadata") or {}
        if "train_config" not in meta:
            raise FreespaceInputError("the checkpoint records no training config", args.checkpoint)
        base = SegTrainConfig.from_dict(meta["train_config"])
        config = replace(
            base,
            iterations=args.iterations,
            epochs=None,
            lr=args.lr,
            batch_size=args.batch_size,
            seed=args.seed,
            checkpoint_every=args.iterations,
            workers=0,
        )
        data = load_road_dataset(args.data, "bdd100k", args.split, base.scheme)
        n = len(data)
        if n < 2:
            raise FreespaceInputError(f"leave-one-out needs at least 2 labelled frames, found {n}", args.data)
        classes = data.scheme.classes
        start = time.perf_counter()
        pretrained = load_segmenter(args.checkpoint)
        before = evaluate_segmentation(pretrained, data).confusion
        after = ConfusionMatrix(len(classes), data.scheme.ignore_index)
        folds = []
        scratch = tempfile.TemporaryDirectory(prefix="freespace-loo-") if args.out is None else None
        out = Path(scratch.name if scratch else args.out)
        for i in range(n):
            fold_dir = out / f"fold{i}"
            train = data.subset([j for j in range(n) if j != i])
            held = data.subset([i])
            train_segmentation(train, config, fold_dir, init=args.checkpoint, log=None)
            cm = evaluate_segmentation(load_segmenter(fold_dir), held).confusion
            after += cm
            folds.append({"frame": data.names[i], **scores(cm, classes)})
            print(f"fold {i + 1}/{n} ({data.names[i]}): binary drivable IoU {folds[-1]['binary_drivable_iou']:.3f}")
        seconds = time.perf_counter() - start
        if scratch is not None:
            scratch.cleanup()
    except FreespaceInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    rows = {"simulator only": scores(before, classes), "fine-tuned, leave-one-out": scores(after, classes)}
    print(
        f"\n{n} real frames; {args.iterations} iterations per fold, lr {args.lr}, batch {args.batch_size}, "
        f"seed {args.seed}; {seconds:.0f} s"
    )
    names = [k for k in rows["simulator only"] if k not in ("miou", "binary_drivable_iou")]
    print("| model | " + " | ".join(f"{k} IoU" for k in names) + " | mean IoU | binary drivable IoU |")
    print("|---|" + "---:|" * (len(names) + 2))

    def pct(v: float | None) -> str:
        return "n/a" if v is None or np.isnan(v) else f"{100 * v:.1f} %"

    for label, s in rows.items():
        cells = [pct(s[k]) for k in names] + [pct(s["miou"]), pct(s["binary_drivable_iou"])]
        print(f"| {label} | " + " | ".join(cells) + " |")
    b, a = rows["simulator only"]["binary_drivable_iou"], rows["fine-tuned, leave-one-out"]["binary_drivable_iou"]
    if b and a and not (np.isnan(a) or np.isnan(b)):
        print(f"binary drivable IoU: {a / b:.2f}x the simulator-only model's")
    if args.json:
        payload = {"frames": n, "iterations": args.iterations, "lr": args.lr, "seconds": seconds, "rows": rows}
        payload["folds"] = folds
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps(payload, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
