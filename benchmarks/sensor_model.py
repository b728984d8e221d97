"""Real D435 frames against the simulated D435: holes, edge dropouts, flying pixels and noise, side by side.

The real frames are the RealSense Viewer CSV exports in ``shared/data/realsense-cow`` (6 consecutive 848 x 480
frames looking down at a cow in a squeeze chute). The simulated ones are :func:`freespace.synth.depth_camera.
render_depth` frames of :func:`chute_scene`, a top-down chute at the same ranges (beams at 0.5-0.6 m, barred
panels at 1.0-1.4 m, the animal's back at 1.25 m, the floor at 2.4-2.8 m), one seed per frame of a still scene,
with the default D435 model and with :meth:`D435Config.tuned_to_real`. Every column is measured by
:func:`freespace.eval.sensor_stats.sensor_stats` with its default thresholds; the real frames carry a breathing
animal, which adds to their frame-to-frame noise between 1 and 2 m (the beams and the floor stand still).

Usage: ``python benchmarks/sensor_model.py [--real DIR] [--frames 6] [--seed 0] [--json PATH]``. Prints one
markdown table; without the real frames it says so and prints the simulated columns only. About 15 s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.eval.sensor_stats import SensorStats, markdown_stats, sensor_stats
from freespace.io import read_realsense_csv
from freespace.synth.depth_camera import D435Config, render_depth
from freespace.synth.raycast import Box, Cylinder, Ellipsoid, Plane, Scene, axis_angle, render_scene

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "realsense-cow"


def chute_scene() -> Scene:
    """A cow in a squeeze chute seen from 2.6 m above the floor, sensor frame (x right, y down, z forward), metres.

    Near beams across the top and bottom of the view (0.5-0.62 m), a rail (1.0 m), slanted slats of the two side
    panels (1.0 m), a gate of vertical bars on the right (1.4 m), the animal as three ellipsoids (back from
    1.25 m, flanks from 1.55 m, head and neck from 1.57 m) and the floor, tilted 8.5 degrees (2.4-2.8 m).
    """
    prims: list = []
    names: list[str] = []

    def add(prim, name: str) -> None:
        prims.append(prim)
        names.append(name)

    add(Box((0.0, -0.32, 0.62), (1.2, 0.012, 0.03)), "beam")
    add(Box((0.0, -0.465, 1.0), (1.4, 0.025, 0.03)), "rail")
    add(Box((0.0, 0.132, 0.55), (1.0, 0.022, 0.03)), "beam")
    add(Box((0.0, 0.207, 0.50), (1.0, 0.034, 0.03)), "beam")
    tilt = axis_angle((0, 0, 1), math.radians(30))
    for x in np.arange(-0.75, 0.45, 0.16):
        add(Box((float(x), -0.375, 1.0), (0.014, 0.07, 0.02), tilt), "slat")
        add(Box((float(x), 0.14, 1.0), (0.014, 0.055, 0.02), tilt.T), "slat")
    for x in np.arange(0.62, 1.05, 0.09):
        add(Cylinder.between((float(x), -0.45, 1.4), (float(x), 0.16, 1.4), 0.02), "bar")
    add(Ellipsoid((-0.23, -0.14, 1.62), (0.57, 0.23, 0.37)), "back")
    add(Ellipsoid((-0.2, -0.13, 2.05), (0.95, 0.37, 0.5)), "flank")
    add(Ellipsoid((-0.78, -0.1, 1.72), (0.35, 0.12, 0.15)), "head")
    add(Plane((0.0, 0.0, 2.6), (0.0, -0.15, -1.0)), "floor")
    return Scene(tuple(prims), tuple(names))


def simulated_frames(config: D435Config, frames: int, seed: int) -> np.ndarray:
    """(frames, 480, 848) metres, 0 = no depth: the chute through ``config``, one seed a frame from ``seed`` on."""
    ideal = render_scene(chute_scene(), config.intrinsics)
    return np.stack(
        [render_depth(ideal, config, np.random.default_rng(seed + i)) * config.depth_scale for i in range(frames)]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", default=str(REAL), help="folder of RealSense Viewer depth CSVs (default: shared/)")
    parser.add_argument("--frames", type=int, default=6, help="simulated frames per model (default 6)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first simulated frame")
    parser.add_argument("--json", metavar="PATH", help="also write every statistic as JSON")
    args = parser.parse_args()
    if args.frames < 1:
        parser.error("--frames must be at least 1")

    columns: dict[str, SensorStats] = {}
    real_dir = Path(args.real)
    paths = sorted(real_dir.glob("*.csv")) if real_dir.is_dir() else []
    if paths:
        real = np.stack([read_realsense_csv(p) for p in paths])
        start = time.perf_counter()
        columns["real D435"] = sensor_stats(real)
        per_frame = (time.perf_counter() - start) / len(paths)
        print(
            f"real: {len(paths)} frames from {real_dir}; sensor_stats {1000 * per_frame:.0f} ms a frame",
            file=sys.stderr,
        )
    else:
        print(f"real frames not found ({real_dir} has no .csv files): simulated columns only", file=sys.stderr)
    for name, config in (
        ("simulated, default", D435Config()),
        ("simulated, tuned_to_real", D435Config.tuned_to_real()),
    ):
        columns[name] = sensor_stats(simulated_frames(config, args.frames, args.seed))
    print(markdown_stats(columns))
    if args.json:
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps({k: v.to_dict() for k, v in columns.items()}, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
