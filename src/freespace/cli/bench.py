"""``freespace bench cgm``: speed of the CGM kernels against the NumPy reference, measured in the same run.

Inputs are the size of a D435 848x480 frame, in two kinds, since the kernel's speed depends on them: a
scene-like frame (a rendered feed-fence scene: smooth surfaces, D435 noise) and uniform noise (every pixel a
random depth in 0..4 m, so that about half the pixels fall outside the grid at random). Figures are printed,
never asserted: this is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable

import numpy as np

from freespace.cli import EXIT_OK

TARGET_POINTS_RATIO = 10.0
TARGET_DEPTH_FPS = 1000.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks that print figures")
    bs = p.add_subparsers(dest="bench_command", metavar="BENCHMARK")
    bs.required = True
    c = bs.add_parser("cgm", help="points/s and frames/s of the CGM kernels vs the NumPy reference")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--min-time", type=float, default=0.4, metavar="S", help="seconds per measurement")
    c.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    c.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    c.set_defaults(run=run_cgm)


def best_time(fn: Callable[[], object], min_time: float) -> float:
    """Seconds per call: the best of 3 rounds, each of as many calls as fill ``min_time`` / 3."""
    fn()  # warm up (allocations, code paths)
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    calls = max(1, int(min_time / 3 / one))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def frames(seed: int) -> dict[str, np.ndarray]:
    """z16 depth frames (480, 848): a rendered fence scene with a cow's head, and uniform noise."""
    from freespace.core.camera import PRESETS
    from freespace.synth.depth_camera import D435Config, render_depth
    from freespace.synth.fence import fence_scene
    from freespace.synth.raycast import render_scene

    intr = PRESETS["d435-848x480"]
    rng = np.random.default_rng(seed)
    scene = render_depth(render_scene(fence_scene(seed, head=True), intr), D435Config(), rng)
    noise = rng.integers(0, 4000, size=(intr.height, intr.width), dtype=np.uint16)
    return {"scene-like": scene, "uniform noise": noise}


def measure(seed: int, min_time: float) -> dict:
    from freespace.core.camera import PRESETS
    from freespace.grid import collision_grid_map, depth_to_cgm
    from freespace.grid.reference import reference_depth_points

    intr = PRESETS["d435-848x480"]
    rows = []
    for kind, depth in frames(seed).items():
        # The cloud of the same frame, every pixel a point (invalid pixels as NaN rows), float32 as sensors give.
        n = depth.size
        pts = np.full((n, 3), np.nan, dtype=np.float32)
        valid = depth.reshape(-1) != 0
        pts[valid] = reference_depth_points(depth, intr, 0.001).astype(np.float32)
        t_ref = best_time(lambda p=pts: collision_grid_map(p, backend="reference"), min_time)
        t_nat = best_time(lambda p=pts: collision_grid_map(p, backend="native"), min_time)
        d_ref = best_time(lambda d=depth: depth_to_cgm(d, intr, backend="reference"), min_time)
        d_nat = best_time(lambda d=depth: depth_to_cgm(d, intr, backend="native"), min_time)
        rows.append(
            {
                "input": kind,
                "points": n,
                "points_in_grid": int(collision_grid_map(pts)[0].sum()),
                "reference_points_per_s": n / t_ref,
                "native_points_per_s": n / t_nat,
                "points_ratio": t_ref / t_nat,
                "reference_depth_fps": 1 / d_ref,
                "native_depth_fps": 1 / d_nat,
                "depth_ratio": d_ref / d_nat,
            }
        )
    return {"frame": f"{intr.width}x{intr.height}", "rows": rows}


def run_cgm(args: argparse.Namespace) -> int:
    pinned = None
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        pinned = cpu
    result = measure(args.seed, args.min_time)
    result["pinned_cpu"] = pinned
    if args.json:
        print(json.dumps(result))
        return EXIT_OK
    where = f"one core (CPU {pinned})" if pinned is not None else "all cores"
    print(f"freespace bench cgm: {result['frame']} frames, {where}, best of 3 rounds")
    print(f"{'input':<16}{'path':<20}{'reference':>16}{'native':>16}{'ratio':>9}")
    for r in result["rows"]:
        print(
            f"{r['input']:<16}{'cloud -> CGM':<20}{r['reference_points_per_s'] / 1e6:>11.1f} Mp/s"
            f"{r['native_points_per_s'] / 1e6:>11.1f} Mp/s{r['points_ratio']:>8.1f}x"
        )
        print(
            f"{'':<16}{'z16 depth -> CGM':<20}{r['reference_depth_fps']:>12.0f} fps"
            f"{r['native_depth_fps']:>12.0f} fps{r['depth_ratio']:>8.1f}x"
        )
    worst_ratio = min(r["points_ratio"] for r in result["rows"])
    worst_fps = min(r["native_depth_fps"] for r in result["rows"])
    print(
        f"targets: native >= {TARGET_POINTS_RATIO:.0f}x reference on clouds: worst {worst_ratio:.1f}x "
        f"({'met' if worst_ratio >= TARGET_POINTS_RATIO else 'NOT met'}); depth -> CGM >= "
        f"{TARGET_DEPTH_FPS:.0f} fps: worst {worst_fps:.0f} fps "
        f"({'met' if worst_fps >= TARGET_DEPTH_FPS else 'NOT met'})"
    )
    return EXIT_OK
