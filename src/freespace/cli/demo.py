"""``freespace demo``: the main job on built-in data, end to end.

1. Collision Grid Maps of generated D435 frames of a feed fence (with and without a cow's head through it,
   single frames and fused over several frames) and of real RGB-D frames from the sample data
   (``../shared/data/rgbd``, when present), each saved with its picture, plus a table of bytes per frame.
2. The collision slice on a reduced data set: generate barn frames, train CGMNet and VoxNet, tune the geometric
   rule, evaluate all three on held-out frames and write the report (``collision/report/report.md``).
   ``--full`` runs the paper-sized reproduction instead (2000 frames per class).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from freespace.cli import EXIT_OK
from freespace.grid import FusedCGM, GridSpec, LogOddsConfig, depth_to_cgm, save_cgm
from freespace.grid.storage import SUFFIX, encode_cgm

#: Grid for room-sized RGB-D frames (the real samples are 2-4 m away, beyond the paper's 2 m grid).
ROOM_SPEC = GridSpec(x_min=-2.0, x_max=2.0, y_min=-1.5, y_max=1.5, z_min=0.0, z_max=5.0, resolution=0.02)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job on built-in data: CGMs of generated and real frames, pictures")
    p.add_argument("--out", default="demo_out", metavar="DIR", help="output folder (default demo_out)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generated scenes")
    p.add_argument("--data", metavar="DIR", help="sample data folder (default: ../shared/data if found)")
    p.add_argument("--per-class", type=int, default=150, metavar="N", help="barn frames per class (default 150)")
    p.add_argument("--epochs", type=int, default=8, metavar="N", help="training epochs (default 8)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="processes generating frames (default 2)")
    p.add_argument("--full", action="store_true", help="the paper-sized run: 2000 frames per class, 12 epochs")
    p.set_defaults(run=run)


def find_sample_data(explicit: str | None = None) -> Path | None:
    """The sample data folder: ``explicit``, $FREESPACE_DATA, or ``shared/data`` beside the project or cwd."""
    if explicit:
        return Path(explicit)
    candidates = [Path(os.environ["FREESPACE_DATA"])] if os.environ.get("FREESPACE_DATA") else []
    for base in (Path.cwd(), *Path(__file__).resolve().parents):
        candidates += [base / "shared" / "data", base.parent / "shared" / "data"]
    return next((c for c in candidates if (c / "rgbd").is_dir()), None)


def _row(name: str, cgm: np.ndarray, spec: GridSpec, cgm_path: Path, raw_points: int) -> dict:
    return {
        "sample": name,
        "in_grid": int(cgm[0].sum()),
        "cells": int((cgm[0] > 0).sum()),
        "cgm_kb": cgm_path.stat().st_size / 1000,
        "cgm16_kb": len(encode_cgm(cgm, spec, float16=True)) / 1000,
        "raw_kb": 12 * raw_points / 1000,
    }


def generated(out: Path, seed: int) -> list[dict]:
    from freespace.core.camera import PRESETS
    from freespace.eval.figures import plot_cgm, plot_depth
    from freespace.synth.depth_camera import D435Config, render_depth
    from freespace.synth.fence import fence_scene
    from freespace.synth.raycast import render_scene

    intr = PRESETS["d435-848x480"]
    camera = D435Config()
    spec = GridSpec()
    rows = []
    for head in (True, False):
        name = "fence_with_head" if head else "fence_no_head"
        ideal = render_scene(fence_scene(seed, head=head), intr)
        fused = FusedCGM(spec, LogOddsConfig(decay=0.2))
        for frame in range(5):
            z16 = render_depth(ideal, camera, np.random.default_rng([seed, int(head), frame]))
            fused.integrate_depth(z16, intr, camera.depth_scale)
            if frame == 0:
                cgm = depth_to_cgm(z16, intr, spec, camera.depth_scale)
                path = save_cgm(out / f"{name}{SUFFIX}", cgm, spec, meta={"source": "generated", "seed": seed})
                plot_depth(z16 * camera.depth_scale, out / f"{name}_depth.png", title=f"{name}: D435 depth (m)")
                plot_cgm(cgm, spec, out / f"{name}.png", title=f"{name}: single-frame CGM", count_scale="log")
                rows.append(_row(name, cgm, spec, path, int((z16 > 0).sum())))
        fused_cgm = fused.cgm()
        save_cgm(out / f"{name}_fused{SUFFIX}", fused_cgm, spec, meta={"source": "generated", "frames": 5})
        plot_cgm(fused_cgm, spec, out / f"{name}_fused.png", title=f"{name}: 5 frames fused (log-odds)")
    return rows


def real(out: Path, data: Path) -> list[dict]:
    from freespace.core.camera import PRESETS
    from freespace.eval.figures import plot_cgm
    from freespace.io import DEPTH_ENCODINGS, read_depth_raw, to_z16

    intr = PRESETS["primesense"]
    rows = []
    for stem, encoding in (("TUM_depth.png", "tum"), ("SUN_depth.png", "sun")):
        path = data / "rgbd" / stem
        enc = DEPTH_ENCODINGS[encoding]
        z16, scale = to_z16(read_depth_raw(path, byte_order=enc.byte_order), enc)
        cgm = depth_to_cgm(z16, intr, ROOM_SPEC, scale)
        name = f"real_{stem.split('_')[0].lower()}"
        cgm_path = save_cgm(out / f"{name}{SUFFIX}", cgm, ROOM_SPEC, meta={"source": str(path)})
        plot_cgm(cgm, ROOM_SPEC, out / f"{name}.png", title=f"{stem} ({encoding} encoding): CGM", count_scale="log")
        rows.append(_row(name, cgm, ROOM_SPEC, cgm_path, int((z16 > 0).sum())))
    return rows


def collision_slice(out: Path, seed: int, per_class: int, epochs: int, workers: int) -> list[str]:
    """Generate, train, evaluate and report; returns the lines of the summary table."""
    from freespace.eval.collision import evaluate, load_collision_model
    from freespace.eval.report_collision import write_report
    from freespace.io.barn import load_barn_dataset
    from freespace.synth.barn_dataset import generate_barn_dataset
    from freespace.train.classifier import TrainConfig
    from freespace.train.collision import train_collision_model

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = load_barn_dataset(generate_barn_dataset(out / "data", per_class, seed, workers=workers))
    print(
        f"barn data set: {len(data.train)} training and {len(data.test)} test frames ({time.perf_counter() - t0:.0f} s)"
    )
    config = TrainConfig(epochs=epochs, seed=seed)
    models, evaluations = {}, {}
    for kind in ("cgmnet", "voxnet", "rule"):
        t0 = time.perf_counter()
        train_collision_model(kind, data, out / kind, config, log=None)
        models[kind] = load_collision_model(out / kind)
        evaluations[kind] = evaluate(models[kind], data.test, name=kind)
        print(f"{kind}: trained in {time.perf_counter() - t0:.0f} s, test accuracy {evaluations[kind].accuracy}")
    report = write_report(out / "report", data, models, evaluations)
    return [f"collision report: {report}"]


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"freespace demo -> {out}/")
    rows = generated(out, args.seed)
    data = find_sample_data(args.data)
    if data is None:
        print("real sample: not found (looked for shared/data/rgbd beside the project; pass --data DIR); skipped")
    else:
        rows += real(out, data)
    print("Bytes per frame (the paper's Table 1: 5.7 KB per CGM against 4508.9 KB per raw cloud):")
    print(
        f"{'sample':<18}{'points in grid':>15}{'cells hit':>11}{'CGM KB':>9}{'f16 KB':>9}{'raw cloud KB':>14}"
        f"{'raw/CGM':>9}"
    )
    for r in rows:
        print(
            f"{r['sample']:<18}{r['in_grid']:>15}{r['cells']:>11}{r['cgm_kb']:>9.1f}{r['cgm16_kb']:>9.1f}"
            f"{r['raw_kb']:>14.1f}{r['raw_kb'] / r['cgm_kb']:>8.0f}x"
        )
    print(
        "(KB = 1000 bytes; CGM = compressed .cgm.npz, float32 and float16; raw cloud = float32 x, y, z of every "
        "valid pixel)"
    )
    print(f"pictures: {', '.join(sorted(p.name for p in out.glob('*.png')))}")
    per_class, epochs = (2000, 12) if args.full else (args.per_class, args.epochs)
    for line in collision_slice(out / "collision", args.seed, per_class, epochs, args.workers):
        print(line)
    return EXIT_OK
