"""``freespace barn generate``: the barn collision data set (D435 frames of a feed fence with cows) on disk."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from freespace.cli import EXIT_OK
from freespace.cli.options import (
    DEFAULT_CELL_DEPTH,
    OUTPUT_DIR,
    add_cell_depth_option,
    add_overwrite_option,
    add_seed_option,
    command_group,
    path_roles,
)

#: ``freespace.synth.barn_dataset.BARN_SPEC.cell_depth``, named here so that building the parser imports no
#: simulator (a test keeps the two the same): the commands' default.
BARN_CELL_DEPTH = DEFAULT_CELL_DEPTH

if TYPE_CHECKING:
    from freespace.synth.barn import BarnConfig


def register(sub: argparse._SubParsersAction) -> None:
    bs = command_group(sub, "barn", "barn feed-fence data sets for collision prediction", metavar="ACTION")
    g = bs.add_parser(
        "generate",
        help="generate a data set: CGMs and voxel grids of collision / no-collision frames, train and test splits",
    )
    g.add_argument(
        "--per-class", type=int, required=True, metavar="N", help="frames per class (required; the paper: 2000)"
    )
    g.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder, absent or empty: the set appears in it whole once complete (required)",
    )
    add_seed_option(g, "seed of the whole set, an integer >= 0 (required)", required=True)
    g.add_argument(
        "--test-fraction",
        type=float,
        default=0.1,
        metavar="FRACTION",
        help="share of each class in the test split (default 0.1: 1800 + 200 per class at N=2000)",
    )
    g.add_argument("--voxel-size", type=int, default=32, metavar="N", help="voxels per axis (default 32)")
    g.add_argument("--save-clouds", action="store_true", help="also write each frame's cloud as clouds/*.ply")
    g.add_argument("--workers", type=int, default=1, metavar="N", help="processes (default 1; same bytes)")
    g.add_argument(
        "--sequence",
        type=int,
        default=1,
        metavar="N",
        help="frames per sample: N > 1 renders an approach of N frames toward the fence, fused into one log-odds "
        "CGM in the last frame (the paper's Eq. 4), with every frame's sensor pose (default 1: single frames)",
    )
    g.add_argument(
        "--step",
        type=float,
        default=0.08,
        metavar="METRES",
        help="with --sequence: metres between frames (default 0.08)",
    )
    g.add_argument(
        "--generator",
        choices=("barn", "mesh"),
        default="barn",
        help="barn: the simulator the collision networks train on (default); mesh: a second, independent one "
        "for testing only (triangle-mesh barns, every frame in the test split; docs/meshbarn.md)",
    )
    add_cell_depth_option(g)
    add_scene_options(g)
    add_overwrite_option(g, "the data set folder (clouds/ too)")
    g.set_defaults(run=run)
    path_roles(g, out=OUTPUT_DIR)


#: Scene ranges that the command line can change: option -> (BarnConfig field, what it is).
SCENE_RANGES: dict[str, tuple[str, str]] = {
    "--distance": ("distance_m", "fence distance on the optical axis, metres"),
    "--subpixel": ("subpixel", "D435 stereo subpixel error (depth noise sigma = subpixel * z^2 / (f * b))"),
    "--dropout": ("dropout_fraction", "share of pixels dropped at random"),
    "--yaw": ("yaw_deg", "sensor yaw to the fence, degrees"),
    "--pitch": ("pitch_deg", "sensor pitch (> 0 looks down), degrees; classic scenes (a camera family draws its own)"),
    "--through": ("through_m", "a collision frame's head out past the fence's face, metres (>= 0.05)"),
    "--hard-through": ("hard_through_m", "the same for the hard collision frames (a share of 0.2), metres"),
    "--slight": ("slight_m", "a hard no-collision frame's head past the face, metres (< 0.05)"),
    "--inside": ("inside_m", "another no-collision frame's head past the face (< 0: behind it), metres"),
    "--setback": ("fence_setback_m", "the most a kind of fence part (posts, rails, bars) is set back, metres"),
}


def add_scene_options(parser: argparse.ArgumentParser) -> None:
    """``--distance LO HI`` etc.: ranges the scenes are drawn from (default: ``BarnConfig``'s); ``--families``
    and ``--hold-out``: the scene families drawn (:mod:`freespace.synth.barn_families`)."""
    from freespace.synth.barn import BarnConfig
    from freespace.synth.barn_families import FAMILY_AXES

    axes = "; ".join(f"{a}: {', '.join(v)}" for a, v in FAMILY_AXES.items())
    parser.add_argument(
        "--families",
        nargs="+",
        default=None,
        metavar="SPEC",
        help=f"scene families to draw: 'all', 'classic' (the default: the classic scenes, no families) or "
        f"AXIS=F1,F2 items restricting one axis each (the others keep all their families). Axes and families: "
        f"{axes}",
    )
    parser.add_argument(
        "--hold-out",
        nargs="+",
        default=(),
        metavar="SPEC",
        help="families left out (the rest of every axis is drawn; with no --families, from all of them): "
        "a training set for a held-out family (default: none)",
    )
    defaults = BarnConfig()
    for option, (name, text) in SCENE_RANGES.items():
        lo, hi = getattr(defaults, name)
        parser.add_argument(
            option,
            type=float,
            nargs=2,
            metavar=("LO", "HI"),
            default=None,
            help=f"{text}, drawn uniformly (default {lo:g} {hi:g}; LO = HI fixes it)",
        )


def _dest(option: str) -> str:
    """The argparse attribute of ``option`` (``--hard-through`` -> ``hard_through``)."""
    return option[2:].replace("-", "_")


def scene_config(args: argparse.Namespace, **overrides: object) -> BarnConfig:
    """The BarnConfig of the parsed scene options (FreespaceInputError on a bad range)."""
    from freespace.core.errors import FreespaceInputError
    from freespace.synth.barn import BarnConfig
    from freespace.synth.barn_families import parse_families

    fields = {
        name: tuple(getattr(args, _dest(option)))
        for option, (name, _) in SCENE_RANGES.items()
        if getattr(args, _dest(option), None) is not None
    }
    families = parse_families(getattr(args, "families", None), getattr(args, "hold_out", ()))
    if families is not None and "pitch_deg" in fields:
        raise FreespaceInputError(
            "--pitch does not apply to scene families: their camera family draws the pitch "
            "(camera=low,mid,high,steep,up; see --help)"
        )
    return BarnConfig(**fields, families=families, **overrides)


def run(args: argparse.Namespace) -> int:
    from freespace.io.barn import load_barn_dataset
    from freespace.synth.barn_dataset import generate_barn_dataset

    t0 = time.perf_counter()
    if getattr(args, "generator", "barn") == "mesh":
        out = _generate_mesh(args)
    else:
        out = generate_barn_dataset(
            **_generate_options(args),
            test_fraction=args.test_fraction,
            config=scene_config(args),
            sequence=args.sequence,
            step_m=args.step,
        )
    seconds = time.perf_counter() - t0
    data = load_barn_dataset(out)
    total = len(data.train) + len(data.test)
    print(
        f"freespace barn generate -> {out}/ ({total} frames in {seconds:.1f} s, "
        f"{1000 * seconds / max(total, 1):.0f} ms per frame with {args.workers} worker(s))"
    )
    print(f"{'split':<7}{'no_collision':>14}{'collision':>11}{'CGM bytes/frame':>17}{'voxel bytes/frame':>19}")
    for name, split in (("train", data.train), ("test", data.test)):
        counts = data.card["counts"][name]
        n = max(len(split), 1)
        cgm_bytes = data.card["files"][f"{name}.cgm.npz"]["bytes"] / n
        vox_bytes = data.card["files"][f"{name}.vox.npz"]["bytes"] / n
        print(f"{name:<7}{counts['no_collision']:>14}{counts['collision']:>11}{cgm_bytes:>17.0f}{vox_bytes:>19.0f}")
    c, h, w = data.spec.shape
    print(
        f"(compressed file size / frames; a CGM is ({c}, {h}, {w}) float32 = {4 * c * h * w} bytes raw; "
        f"labels: 0 no_collision, 1 collision)"
    )
    return EXIT_OK


def _generate_mesh(args: argparse.Namespace) -> Path:
    """``--generator mesh``: the test-only mesh barns (:mod:`freespace.synth.meshbarn`); the barn simulator's
    scene options and split do not apply to it."""
    from freespace.core.errors import FreespaceInputError
    from freespace.synth.meshbarn import generate_mesh_barn_dataset

    barn_only = [option for option in SCENE_RANGES if getattr(args, _dest(option), None) is not None]
    barn_only += ["--families"] if getattr(args, "families", None) is not None else []
    barn_only += ["--hold-out"] if getattr(args, "hold_out", ()) else []
    barn_only += ["--test-fraction"] if args.test_fraction != 0.1 else []
    barn_only += ["--sequence"] if getattr(args, "sequence", 1) != 1 else []
    if barn_only:
        raise FreespaceInputError(
            f"--generator mesh takes no {', '.join(barn_only)}: those shape the barn simulator's scenes and split; "
            "a mesh set draws its own scenes and puts every frame in the test split"
        )
    return generate_mesh_barn_dataset(**_generate_options(args))


def _generate_options(args: argparse.Namespace) -> dict[str, Any]:
    """What both generators take: the folder, the size and seed of the set, voxels, clouds, workers, the grid,
    --overwrite."""
    from freespace.grid import GridSpec

    return {
        "out_dir": Path(args.out),
        "per_class": args.per_class,
        "seed": args.seed,
        "voxel_size": args.voxel_size,
        "save_clouds": args.save_clouds,
        "workers": args.workers,
        "spec": GridSpec(cell_depth=args.cell_depth or BARN_CELL_DEPTH),
        "overwrite": args.overwrite,
    }
