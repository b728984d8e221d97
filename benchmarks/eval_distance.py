"""Is the free distance ahead within 5 % of the truth up to 40 m? The distance-error table against range.

Simulates ``--n`` held-out road frames (seeds ``--seed`` .. ``--seed + n - 1``, default 70000: never a training
seed) at ``--width`` x ``--height`` and compares, per frame, the scene's true free distance ahead in the 1.8 m ego
corridor with flat-ground geometry on the ground-truth class map (correct calibration, then the pitch off by
+-0.5 and +-1 degree) and with the true depth map (:mod:`freespace.eval.distance_eval` says how each is
computed). Prints Markdown tables: the geometry against range, the same split by what ends the free space (a
grazing lane edge or an edge across the corridor), the pitch sensitivity and the true-depth bound; ``--json PATH``
also writes every row and every frame. Never asserts.

Usage: ``python benchmarks/eval_distance.py [--n 200] [--seed 70000] [--width 640] [--height 360]
[--workers 2] [--depth-checkpoint RUN] [--json out.json]`` (about 0.4 s a frame at 640 x 360 on one core).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.eval.distance_eval import (
    DEFAULT_SEED,
    EVAL_CONFIG,
    TARGET_RANGE_M,
    TARGET_TOLERANCE,
    evaluate_distances,
    markdown_distance_table,
    summarize,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200, help="frames (default 200)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"first seed (default {DEFAULT_SEED})")
    parser.add_argument("--width", type=int, default=EVAL_CONFIG.width, help="image width, pixels (640)")
    parser.add_argument("--height", type=int, default=EVAL_CONFIG.height, help="image height, pixels (360)")
    parser.add_argument("--corridor", type=float, default=None, help="corridor width, metres (default 1.8)")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument(
        "--depth-checkpoint", metavar="PATH", default=None, help="a depth network: also its and the fused estimate"
    )
    parser.add_argument("--json", metavar="PATH", default=None, help="also write the rows and frames as JSON")
    args = parser.parse_args(argv)
    try:
        config = replace(EVAL_CONFIG, width=args.width, height=args.height)
        start = time.perf_counter()
        frames = evaluate_distances(
            args.n, args.seed, config, args.corridor, depth_checkpoint=args.depth_checkpoint, workers=args.workers
        )
        seconds = time.perf_counter() - start
    except FreespaceInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    summary = summarize(frames)
    rows = summary.rows
    print(
        f"{summary.frames} frames (seeds {args.seed}..{args.seed + args.n - 1}), {args.width} x {args.height}, "
        f"{seconds:.0f} s; flat road in every frame (the simulator has no slopes)"
    )
    print(
        f"no truth (nothing blocks the corridor): {summary.no_truth}; truth hidden under the hood or below the "
        f"image: {summary.hidden} (both left out of the tables)"
    )
    print("what ends the free space: " + ", ".join(f"{k} {v}" for k, v in summary.causes.items()))
    print()
    print("## Flat-ground geometry, ground-truth class map, correct calibration\n")
    print(markdown_distance_table(rows["geometry"]))
    print("\n## The same, by what ends the free space\n")
    print(markdown_distance_table([r for part in summary.by_cause.values() for r in part]))
    print("\n## Pitch error (believed pitch = true + error)\n")
    pitch = [m for m in rows if m.startswith("pitch")]
    print(markdown_distance_table([r for m in pitch for r in rows[m]]))
    if "depth" in rows:
        print("\n## True depth map (no road plane): the bound for a depth network\n")
        print(markdown_distance_table(rows["depth"]))
    if "depthnet" in rows:
        print(f"\n## Depth network ({args.depth_checkpoint}) and the fusion with the geometry\n")
        print(markdown_distance_table(rows["depthnet"] + rows["fused"]))
        print("\n## Depth network and fusion with the pitch believed off (geometry, back-projection and prior)\n")
        off = [m for m in rows if m.startswith(("depthnet pitch", "fused pitch"))]
        print(markdown_distance_table([r for m in sorted(off, key=lambda m: (m.split()[1], m)) for r in rows[m]]))
    print()
    tol = f"{TARGET_TOLERANCE * 100:g} %"
    for method, share in summary.target_share_pct.items():
        text = "no frames" if share is None else f"{share:.1f} % of frames within {tol}"
        print(f"target (< {TARGET_RANGE_M:g} m) {method}: {text}")
    if args.json:
        out = {
            "n": args.n,
            "seed": args.seed,
            "image_size": [args.width, args.height],
            "seconds": round(seconds, 1),
            "summary": summary.to_dict(),
            "frames": [f.to_dict() for f in frames],
        }
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
