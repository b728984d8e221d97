"""Where a depth network's error sits: AbsRel on the visible flat road and on everything else, by range.

For each scored frame of a depth data set with calibrations (the road simulator's layout: ``depth/<split>``,
``calib/<split>``), the valid ground truth (0 < gt < ``--max-depth``) is split into **flat road**, where the
ground truth lies within 2 % of the calibrated flat-ground depth (:func:`freespace.geometry.ground_inverse_depth`),
and **the rest** (vehicles, people, buildings, trees, kerbs, poles). Prints a Markdown table of AbsRel (mean of
|pred - gt| / gt over the pixels of each part, pooled over frames), its median, the share of pixels, and the rest
split by true depth. A ground-prior model gets each frame's camera; other models ignore it. Never asserts.

Usage: ``python benchmarks/depth_error_regions.py --checkpoint RUN --data simtest [--split val] [--every 5]``
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.drive.depth_maps import load_depth_dataset
from freespace.geometry import ground_inverse_depth
from freespace.predict.depth import load_depth_model

RANGES_M: tuple[tuple[float, float], ...] = ((0, 5), (5, 10), (10, 20), (20, 40), (40, 80))
FLAT_TOLERANCE = 0.02


def region_errors(checkpoint: str, data: str, split: str, every: int, max_depth: float) -> dict[str, np.ndarray]:
    """Per-pixel AbsRel ``err`` (pooled), true depth ``gt`` and ``flat`` (bool) of every ``every``-th frame."""
    predictor = load_depth_model(checkpoint)
    frames = load_depth_dataset(data, split)
    errs, gts, flats = [], [], []
    for i in range(0, len(frames), every):
        frame = frames[i]
        camera = frame.camera()
        pred = predictor.predict(frame.image, camera if predictor.needs_camera else None)
        gt = frame.depth.astype(np.float64)
        valid = (gt > 1e-3) & (gt < max_depth)
        g = ground_inverse_depth(camera).astype(np.float64)
        with np.errstate(divide="ignore"):
            road = np.where(g > 0, 1.0 / np.maximum(g, 1e-12), np.inf)
        flat = np.abs(road - gt) <= FLAT_TOLERANCE * gt
        errs.append((np.abs(pred - gt) / np.where(valid, gt, 1.0))[valid])
        gts.append(gt[valid])
        flats.append(flat[valid])
    return {"err": np.concatenate(errs), "gt": np.concatenate(gts), "flat": np.concatenate(flats)}


def markdown_table(r: dict[str, np.ndarray]) -> str:
    """The table the script prints."""
    err, gt, flat = r["err"], r["gt"], r["flat"]
    n = err.size
    lines = ["| pixels | share | AbsRel | median |", "|---|---:|---:|---:|"]

    def row(label: str, mask: np.ndarray) -> None:
        if mask.any():
            lines.append(
                f"| {label} | {mask.sum() / n * 100:.0f} % | {err[mask].mean():.3f} | {np.median(err[mask]):.3f} |"
            )

    row("all valid", np.ones(n, dtype=bool))
    row("flat road (within 2 % of the calibrated plane)", flat)
    row("the rest", ~flat)
    for lo, hi in RANGES_M:
        row(f"the rest, true depth {lo}-{hi} m", ~flat & (gt >= lo) & (gt < hi))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="a depth checkpoint (run folder)")
    parser.add_argument("--data", required=True, help="a depth data set with calib/<split>/<name>.json")
    parser.add_argument("--split", default="val", help="split (default val)")
    parser.add_argument("--every", type=int, default=5, help="score every N-th frame (default 5)")
    parser.add_argument("--max-depth", type=float, default=80.0, help="valid ground truth below this (80 m)")
    args = parser.parse_args(argv)
    if args.every < 1 or not args.max_depth > 0:
        print("error: --every must be >= 1 and --max-depth > 0", file=sys.stderr)
        return 2
    try:
        result = region_errors(args.checkpoint, args.data, args.split, args.every, args.max_depth)
    except FreespaceInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    frames = len(range(0, len(load_depth_dataset(args.data, args.split)), args.every))
    print(f"{args.checkpoint} on {frames} frames of {args.data} ({args.split}), pixels pooled\n")
    print(markdown_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
