"""``freespace cgm build`` and ``freespace cgm info``: Collision Grid Maps from files, and what a CGM file holds."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from freespace.cli import EXIT_OK, EXIT_USAGE
from freespace.cli.options import (
    INPUT,
    INPUT_CLOUDS,
    OUTPUT_FILES,
    add_depth_options,
    add_grid_options,
    add_overwrite_files_option,
    command_group,
    expand_inputs,
    grid_from_args,
    input_failed,
    path_roles,
    refuse_existing_outputs,
)
from freespace.cli.streams import add_bag_options, build_streams, split_bags
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.core.outputs import created_folder
from freespace.grid import GridSpec, collision_grid_map, save_cgm
from freespace.grid.storage import SUFFIX, read_cgm_header
from freespace.io.bags import bag_path

#: KITTI velodyne (x forward, y left, z up) -> sensor frame (x right, y down, z forward).
KITTI_TO_SENSOR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def register(sub: argparse._SubParsersAction) -> None:
    cg = command_group(sub, "cgm", "Collision Grid Maps: build from clouds and depth images, inspect files")

    b = cg.add_parser(
        "build",
        help="one CGM per input cloud or depth image",
        description="Build one CGM (<stem>.cgm.npz) per input: PLY, PCD, NPY/NPZ, KITTI .bin, LAS/LAZ, or a 16-bit "
        "depth image (PNG, PGM) with intrinsics. Folders are expanded to the supported files inside them. A bag "
        "(ROS 1 .bag, RealSense recordings too, or a ROS 2 bag folder) or a live RealSense camera (--realsense) "
        "gives one <stem>.cgm.npz holding a CGM per frame.",
    )
    b.add_argument("inputs", nargs="*", metavar="INPUT", help="files, folders or bags")
    b.add_argument(
        "--out", required=True, metavar="DIR", help="output folder, made if missing; may hold other files (required)"
    )
    b.add_argument("--plot", action="store_true", help="also write <stem>.png with both channels")
    b.add_argument("--float16", action="store_true", help="store float16 (half the bytes)")
    b.add_argument(
        "--keep-kitti-frame",
        action="store_true",
        help="bin KITTI velodyne clouds as stored (x forward, z up) instead of turning them into the sensor frame",
    )
    add_grid_options(b)
    add_depth_options(b)
    add_bag_options(b)
    add_overwrite_files_option(b)
    b.set_defaults(run=run_build)
    path_roles(b, inputs=INPUT_CLOUDS, out=OUTPUT_FILES)

    i = cg.add_parser("info", help="spec and bytes per frame of CGM files")
    i.add_argument("files", nargs="+", metavar="FILE", help="CGM files (.cgm.npz)")
    i.add_argument("--json", action="store_true", help="one JSON object per file")
    i.set_defaults(run=run_info)
    path_roles(i, files=INPUT)


def _depth_encoding(args: argparse.Namespace):
    from freespace.io import DEPTH_ENCODINGS, DepthEncoding

    if args.depth_scale is None:
        return args.depth_encoding
    base = DEPTH_ENCODINGS[args.depth_encoding] if args.depth_encoding else DepthEncoding()
    return dataclasses.replace(base, scale=args.depth_scale)


#: What ``cgm build`` can write for an input's name: its CGM and its picture (``--plot``).
OUTPUT_SUFFIXES: tuple[str, ...] = (SUFFIX, ".png")


def _stem(path: Path) -> str:
    """The name of an input's outputs: ``scan`` of ``scan.ply`` and of ``scan.cgm.npz``."""
    return path.name.split(".")[0]


def _targets(path: Path, out_dir: Path, plot: bool) -> tuple[Path, ...]:
    """The files ``cgm build`` writes for the input ``path``: ``<stem>.cgm.npz`` and, with ``--plot``,
    ``<stem>.png``."""
    stem = _stem(path)
    return (out_dir / f"{stem}{SUFFIX}", *((out_dir / f"{stem}.png",) if plot else ()))


def _refuse_overwriting_inputs(paths: list[Path], out_dir: Path, plot: bool) -> None:
    """Refuse the run, before anything is written, when an output would replace an input (a depth image
    ``x.png`` and its picture ``x.png`` in the same folder), naming the input."""
    from freespace.core.atomic import is_input

    for path in paths:
        for target, what in zip(_targets(path, out_dir, plot), ("CGM", "picture (--plot)"), strict=False):
            itself = target.exists() and target.samefile(path)
            if itself or is_input(target):
                whose = "its" if itself else f"{path.name}'s"
                raise FreespaceInputError(
                    f"{whose} {what} {target.name} would overwrite this input; choose another --out", target
                )


def build_one(path: Path, out_dir: Path, spec: GridSpec, args: argparse.Namespace) -> dict:
    """Read one input, write its CGM (and picture; an earlier picture of its name goes when there is none now:
    ``--overwrite`` allowed it); returns what was written."""
    from freespace.core.outputs import remove_stale
    from freespace.io import read_points

    cloud = read_points(path, intrinsics=args.intrinsics, depth_encoding=_depth_encoding(args))
    points = cloud.points
    if cloud.frame == "kitti_velodyne" and not args.keep_kitti_frame:
        points = points.astype(np.float64) @ KITTI_TO_SENSOR.T
    cgm = collision_grid_map(points, spec)
    target = _targets(path, out_dir, plot=False)[0]
    meta = {
        "source": str(path),
        "points": len(cloud),
        "points_in_grid": int(cgm[0].sum()),
        "raw_cloud_bytes": 12 * len(cloud),  # float32 x, y, z per point
    }
    picture = _targets(path, out_dir, plot=True)[1]
    if not args.plot:
        remove_stale([picture])  # never an old picture beside a new map (remove_stale keeps inputs: x.png)
    written = [save_cgm(target, cgm, spec, float16=args.float16, meta=meta)]
    if args.plot:
        from freespace.eval.figures import plot_cgm

        try:
            written.append(plot_cgm(cgm, spec, picture, title=path.name))
        except BaseException:
            written[0].unlink(missing_ok=True)  # all or nothing for this input
            raise
    return {**meta, "outputs": [str(w) for w in written]}


def run_build(args: argparse.Namespace) -> int:
    spec = grid_from_args(args)
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise FreespaceInputError("--out must be a folder, it is a file", out_dir)
    bags, files = split_bags(args)
    paths = expand_inputs(files) if files else []
    stems: dict[str, Path] = {}
    for p in [*paths, *bags]:
        stem = (p if p in paths else bag_path(p)).name.split(".")[0]
        if stem in stems and stems[stem] != p:
            raise FreespaceInputError(f"{p} and {stems[stem]} would both write {stem}{SUFFIX}")
        stems[stem] = p
    _refuse_overwriting_inputs(paths, out_dir, args.plot)
    named = {p: _stem(p) for p in paths} | {b: _stem(bag_path(b)) for b in bags}
    refuse_existing_outputs(named, out_dir, OUTPUT_SUFFIXES, args.overwrite, stem=named.__getitem__)
    failed = 0
    with created_folder(out_dir):  # removed again when nothing lands in it (every input failed, Ctrl-C)
        for path in tqdm(paths, desc="cgm build", unit="file", disable=None, file=sys.stderr, leave=False):
            try:
                result = build_one(path, out_dir, spec, args)
            except FreespaceError as exc:
                input_failed(path, exc)
                failed += 1
                continue
            print(
                f"{path} -> {', '.join(result['outputs'])} ({result['points_in_grid']} of {result['points']} "
                "points in the grid)"
            )
        failed += build_streams(args, bags, out_dir, spec)  # one file of every frame's CGM per bag or camera
    return EXIT_USAGE if failed else EXIT_OK


def describe(path: Path) -> dict:
    """What `cgm info` reports of one file (sizes in bytes)."""
    f = read_cgm_header(path)  # the whole file checked, its maps never held in memory
    on_disk = path.stat().st_size
    s = f.spec
    info = {
        "file": str(path),
        "spec": s.to_dict(),
        "cells": [s.height, s.width],
        "frames": f.frames,
        "stored_dtype": f.stored_dtype,
        "bytes_on_disk": on_disk,
        "bytes_per_frame": on_disk / f.frames,
        "bytes_per_frame_uncompressed": int(np.prod(s.shape)) * (2 if f.stored_dtype == "float16" else 4),
    }
    raw = f.meta.get("raw_cloud_bytes")
    if isinstance(raw, int) and raw > 0:
        info["raw_cloud_bytes"] = raw
        info["raw_over_cgm"] = raw / info["bytes_per_frame"]
    if "source" in f.meta:
        info["source"] = f.meta["source"]
    return info


def run_info(args: argparse.Namespace) -> int:
    failed = 0
    for name in args.files:
        try:
            info = describe(Path(name))
        except FreespaceError as exc:
            input_failed(Path(name), exc)  # the machine's refusal (an unreadable file) ends the command: exit 1
            failed += 1
            continue
        if args.json:
            print(json.dumps(info))
            continue
        s = info["spec"]
        print(f"{info['file']}")
        print(
            f"  grid        {info['cells'][1]} x {info['cells'][0]} cells of {s['resolution']} m: "
            f"x [{s['x_min']}, {s['x_max']}) y [{s['y_min']}, {s['y_max']}) z ({s['z_min']}, {s['z_max']}] m"
        )
        which = "nearest (smallest)" if s.get("cell_depth") == "nearest" else "mean"
        print(f"  channel 1   the {which} z of each cell's points, metres (0 where empty)")
        print(f"  frames      {info['frames']} ({info['stored_dtype']})")
        print(
            f"  per frame   {info['bytes_per_frame'] / 1000:.1f} KB on disk (compressed), "
            f"{info['bytes_per_frame_uncompressed'] / 1000:.1f} KB in memory"
        )
        if "raw_cloud_bytes" in info:
            print(
                f"  raw cloud   {info['raw_cloud_bytes'] / 1000:.1f} KB as float32 xyz "
                f"({info['raw_over_cgm']:.0f}x the CGM); source {info.get('source', '?')}"
            )
    return EXIT_USAGE if failed else EXIT_OK
