"""Simulated road layouts against real ones, and the layout prior as a baseline on real frames.

The 2,000 real BDD100K drivable maps in shared/ (``bdd100k-layouts``, every 35th map of the training split, no
images) show where real roads lie in a dash-camera frame. This script takes the same figures of the simulator's
maps (:mod:`freespace.drive.layouts`): pixel shares of ego and other lanes, how many frames show each, where the
road's top edge sits, the ego lane's width and offset in front of the car, the share of drivable cells in each
horizontal band of the image, and the mean per-cell distance between the two sets' class frequencies; then it
scores each set's *layout prior* (every cell's most frequent class, the same map for every frame) on the real
frames with images (``bdd100k``, 7 frames): the floor a segmenter that reads the image has to clear.

Usage: ``python benchmarks/compare_layouts.py [--sim DIR [--sim-split val]] [--n 200 --seed 77]
[--real ../shared/data/bdd100k-layouts] [--score ../shared/data/bdd100k] [--json PATH] [--figure PNG]``.
Without ``--sim`` it generates ``--n`` frames of ``--seed`` in a temporary folder first (``freespace drive
generate``; about a minute for 200 on 2 cores). Prints a table; never asserts.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.drive.layouts import LayoutStats, compare_layouts, layout_prior, layout_statistics, read_layouts
from freespace.eval.metrics.segmentation import ConfusionMatrix, binary_drivable_iou

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
#: The figures of the first table, by unit: shares in per cent ("%") and fractions of the image's size ("").
ROWS: dict[str, dict[str, str]] = {
    "%": {
        "share_direct": "ego-lane pixels",
        "share_alternative": "other-lane pixels",
        "with_direct": "frames with an ego lane",
        "with_alternative": "frames with other lanes",
        "background_only": "frames without drivable area",
    },
    "": {
        "top_row_median": "road's top edge, median (fraction of the height from the top)",
        "bottom_direct_width_median": "ego-lane width 85 % down, median (fraction of the width)",
        "bottom_direct_offset_median": "ego-lane offset from the centre there, median |.|",
    },
}


def prior_scores(stats: LayoutStats, frames: list[np.ndarray]) -> dict[str, float]:
    """IoU of each id, their mean and the binary drivable IoU of ``stats``' prior on ``frames`` (their sizes)."""
    prior = layout_prior(stats)
    cm = ConfusionMatrix(3, None)
    for target in frames:
        h, w = target.shape
        pred = np.asarray(Image.fromarray(prior).resize((w, h), Image.Resampling.NEAREST))
        cm.update(pred, target)
    iou = cm.iou()
    return {
        "background": float(iou[0]),
        "direct": float(iou[1]),
        "alternative": float(np.nan_to_num(iou[2])),
        "mean": float(np.nanmean(iou)),
        "binary": float(binary_drivable_iou(cm, (1, 2))),
    }


def _fmt(value: object, unit: str) -> str:
    if value is None:
        return "n/a"
    return f"{100 * float(value):.1f} %" if unit == "%" else f"{float(value):.3f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=SHARED / "bdd100k-layouts", help="real drivable maps (BDD layout)")
    parser.add_argument("--real-split", default="train")
    parser.add_argument("--sim", type=Path, help="a `freespace drive generate` folder (default: generate one)")
    parser.add_argument("--sim-split", default="val")
    parser.add_argument("--n", type=int, default=200, help="frames to generate without --sim (default 200)")
    parser.add_argument("--seed", type=int, default=77, help="their seed (default 77)")
    parser.add_argument("--score", type=Path, default=SHARED / "bdd100k", help="real frames to score the priors on")
    parser.add_argument("--score-split", default="train")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--figure", type=Path, help="also draw both sets' class frequencies and priors (PNG)")
    args = parser.parse_args(argv)
    try:
        real = layout_statistics(m for _, m in read_layouts(args.real, args.real_split))
        with tempfile.TemporaryDirectory() as tmp:
            sim_root, sim_split = args.sim, args.sim_split
            if sim_root is None:
                from freespace.synth.road_dataset import generate_road_dataset

                sim_root = Path(tmp) / "sim"
                generate_road_dataset(sim_root, args.n, seed=args.seed, val_fraction=0.0, workers=2, progress=False)
                sim_split = "train"
            sim = layout_statistics(m for _, m in read_layouts(sim_root, sim_split))
        scored = [m for _, m in read_layouts(args.score, args.score_split)]
    except FreespaceInputError as exc:
        print(f"compare_layouts: error: {exc}", file=sys.stderr)
        return 2
    dr, ds, diff = real.to_dict(), sim.to_dict(), compare_layouts(real, sim)
    print(f"real: {real.frames} maps ({args.real}); simulated: {sim.frames} maps; grid {dr['grid']}")
    print("| figure | real | simulated | simulated - real |")
    print("|---|---:|---:|---:|")
    for unit, names in ROWS.items():
        for key, name in names.items():
            d = diff.get(key)
            delta = "n/a" if d is None else (f"{100 * d:+.1f} points" if unit == "%" else f"{d:+.3f}")
            print(f"| {name} | {_fmt(dr[key], unit)} | {_fmt(ds[key], unit)} | {delta} |")
    print(f"| per-cell class frequencies, mean L1 distance (0 same, 2 disjoint) | | | {diff['frequency_l1']:.3f} |")
    print()
    print(
        "| band of the image (top to bottom) | "
        + " | ".join(str(i + 1) for i in range(len(dr["bands_drivable"])))
        + " |"
    )
    print("|---|" + "---:|" * len(dr["bands_drivable"]))
    for key in ("bands_direct", "bands_alternative"):
        for name, d in (("real", dr), ("simulated", ds)):
            print(f"| {key[6:]}, {name} | " + " | ".join(f"{100 * v:.1f}" for v in d[key]) + " |")
    priors = {name: prior_scores(s, scored) for name, s in (("real", real), ("simulated", sim))}
    print()
    print(f"layout prior (each cell's most frequent class) scored on {len(scored)} real frames ({args.score}):")
    print("| prior of | background | ego lane | other lanes | mean IoU | binary drivable IoU |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, p in priors.items():
        cells = " | ".join(f"{100 * p[k]:.1f} %" for k in ("background", "direct", "alternative", "mean", "binary"))
        print(f"| {name} maps | {cells} |")
    if args.figure:
        from freespace.eval.figures import plot_layouts

        plot_layouts({"real": real, "simulated": sim}, args.figure, "drivable maps: real BDD100K and simulated")
        print(f"figure: {args.figure}")
    if args.json:
        doc = {"real": dr, "simulated": ds, "difference": diff, "priors_on_real_frames": priors}
        with atomic_write(args.json) as tmp_path:
            tmp_path.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
