"""Where a collision prediction's time goes: each part of the native path, timed alone on one core.

For a trained CGMNet checkpoint, on simulated D435 848x480 frames: the CGM build (z16 depth -> CGM, C++), the
fence-plane fit of a ``fence_plane`` network (``NativeCGMNet.side_input``), the C++ kernel's features
(normalisation and the two conv stages) and its logits given the plane, with FC 1 in int8 and in float32.
Each figure is the median of ``--iters`` calls cycling through ``--frames`` frames, warm caches (the pipeline of
``freespace bench predict`` runs them back to back, slower). Prints figures, never asserts. Usage:
``python benchmarks/collision_predict_parts.py --checkpoint paper/cgmnet_nearest``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from freespace.models import NativeCGMNet


def median_ms(fn: Callable[[int], object], n_frames: int, iters: int) -> float:
    for i in range(min(3, n_frames)):  # warm up
        fn(i)
    times = []
    for k in range(iters):
        t0 = time.perf_counter()
        fn(k % n_frames)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def main() -> None:
    from freespace.grid import depth_to_cgm
    from freespace.models import NativeCGMNet
    from freespace.predict.collision import load_collision_model
    from freespace.synth.barn import BarnConfig, barn_frame

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="a trained CGMNet run folder")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--iters", type=int, default=200)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    torch.set_num_threads(1)

    model = load_collision_model(args.checkpoint)
    shots = [
        barn_frame(i, collision=bool(i % 2), config=BarnConfig(label_region=model.spec)) for i in range(args.frames)
    ]
    intr, scale = shots[0].camera.intrinsics, shots[0].camera.depth_scale
    cgms = [depth_to_cgm(s.depth, intr, depth_scale=scale, spec=model.spec) for s in shots]
    n, it = args.frames, args.iters
    print(f"{args.checkpoint}: {n} simulated 848x480 frames, one core, median of {it} calls, each part alone")

    def build(i: int) -> object:
        return depth_to_cgm(shots[i].depth, intr, depth_scale=scale, spec=model.spec)

    print(f"CGM build: {median_ms(build, n, it):.2f} ms")
    for weights in ("int8", "float32"):
        report_kernel(NativeCGMNet(model.net, weights=weights), cgms, it, first=weights == "int8")


def report_kernel(fast: NativeCGMNet, cgms: list[np.ndarray], iters: int, first: bool) -> None:
    """Print the plane fit and features (``first``: once) and the logits of one kernel."""
    n = len(cgms)
    sides = [fast.side_input(c) for c in cgms]
    if first:
        if sides[0] is None:
            print("fence-plane fit: none (this network needs no plane)")
        else:
            print(f"fence-plane fit: {median_ms(lambda i: fast.side_input(cgms[i]), n, iters):.2f} ms")
        print(f"normalisation + conv stages: {median_ms(lambda i: fast.features(cgms[i], sides[i]), n, iters):.2f} ms")
    rows: list[int] = []

    def logits(i: int) -> None:
        fast.logits(cgms[i], sides[i])
        rows.append(fast.rows_read)

    t = median_ms(logits, n, iters)
    print(
        f"logits, FC 1 {fast.weights}, plane given: {t:.2f} ms "
        f"(FC 1 read {np.median(rows):.0f} of {fast.feature_count} rows)"
    )


if __name__ == "__main__":
    main()
