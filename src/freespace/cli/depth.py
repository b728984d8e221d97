"""``freespace depth train | eval | predict``: metric monocular depth of road images (DepthNet).

Data sets are the road simulator's (``freespace drive generate``): ``images/100k/{split}/<name>.jpg`` with
``depth/{split}/<name>_depth.png`` (uint16, metres * 256, 0 = no depth, KITTI's encoding). Training configs are
TOML or JSON files with :class:`~freespace.train.depth.DepthTrainConfig`'s fields (a ``[model]`` table for the
network); flags override them. ``--resume`` continues the run in RUN_DIR with the config it was started with
(``--iterations`` may extend it).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from freespace.cli import EXIT_OK, options
from freespace.core.errors import FreespaceInputError
from freespace.io.configfile import read_config_file

FLIP_AVERAGE_HELP = "average each prediction with the mirrored image's (in inverse depth; twice the time)"


def register(sub: argparse._SubParsersAction) -> None:
    """``depth train | eval | predict`` and their options. Long because it is a table: one call per option, each
    with its help."""
    ds = options.command_group(sub, "depth", "metric monocular depth of road images: train, evaluate, predict")

    t = ds.add_parser("train", help="train DepthNet on a simulated road data set with depth maps (resumable)")
    options.add_training_data(t, "the data set's root folder; several train on all their frames together (required)")
    t.add_argument("--config", metavar="FILE", help="training config, .toml or .json (default: the built-in one)")
    options.add_split_options(t, "split scored at the end when present (default val)")
    t.add_argument(
        "--iterations", type=int, metavar="N", help="optimiser steps (default: the config's, 2000 in the built-in one)"
    )
    t.add_argument(
        "--batch-size", type=int, metavar="N", help="frames per step (default: the config's, 8 in the built-in one)"
    )
    t.add_argument(
        "--lr", type=float, metavar="LR", help="base learning rate (default: the config's, 0.001 in the built-in one)"
    )
    options.add_seed_option(
        t, "seeds initialisation, frame order and augmentation (default: the config's seed, 0 in the built-in one)"
    )
    t.add_argument(
        "--height",
        type=int,
        metavar="PIXELS",
        help="input height frames are resized to, with --width (default: the config's, 180 in the built-in one)",
    )
    t.add_argument(
        "--width",
        type=int,
        metavar="PIXELS",
        help="input width frames are resized to, with --height (default: the config's, 320 in the built-in one)",
    )
    t.add_argument(
        "--ground-prior",
        action="store_true",
        help="the model takes each frame's flat-ground depth from calib/<split>/<name>.json (model.ground_prior)",
    )
    options.add_run_options(t, "start from a local depthnet (or deeplabv3plus backbone) checkpoint")
    options.add_device_options(t)
    t.set_defaults(run=run_train)
    options.path_roles(t, config=options.INPUT)

    e = ds.add_parser("eval", help="AbsRel, SqRel, RMSE, RMSE log, delta 1-3, metric and median-scaled")
    e.add_argument("--checkpoint", required=True, metavar="PATH", help="run folder or checkpoint file (required)")
    e.add_argument("--data", required=True, metavar="DIR", help="the data set's root folder (required)")
    e.add_argument("--split", metavar="NAME", default="val", help="split to score (default val)")
    e.add_argument("--limit", type=int, metavar="N", help="only the first N frames (default: all)")
    e.add_argument(
        "--max-depth",
        type=float,
        default=80.0,
        metavar="METRES",
        help="valid ground truth below this depth, metres (default 80)",
    )
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument(
        "--flip-average",
        action="store_true",
        help=FLIP_AVERAGE_HELP,
    )
    e.add_argument(
        "--report", metavar="DIR", help="also write report.json, report.md and pictures into DIR (default: no report)"
    )
    e.add_argument("--pictures", type=int, default=4, metavar="N", help="pictures in the report (default 4)")
    options.add_overwrite_option(e, "the --report folder")
    options.add_device_options(e)
    e.set_defaults(run=run_eval)
    options.path_roles(e, checkpoint=options.INPUT, data=options.INPUT_TREE, report=options.OUTPUT_DIR)

    r = ds.add_parser("predict", help="depth map (uint16 PNG, metres * 256) and a colour picture of each image")
    r.add_argument("--checkpoint", required=True, metavar="PATH", help="run folder or checkpoint file (required)")
    options.add_image_inputs(r)
    r.add_argument(
        "--out", required=True, metavar="DIR", help="<stem>_depth.png and <stem>_depth_color.png go here (required)"
    )
    r.add_argument(
        "--calib",
        metavar="PRESET_OR_FILE",
        help="road camera calibration: a preset (bdd100k, kitti, sim), a calibration JSON or a KITTI calib .txt "
        "(docs/calibration.md); a ground-prior model needs it (default: none)",
    )
    r.add_argument(
        "--hood-rows",
        type=int,
        metavar="ROWS",
        help="bottom image rows the car's hood covers: written as 0 (no depth); default: the calibration's "
        "hood_rows when it is a number, else 0",
    )
    r.add_argument(
        "--flip-average",
        action="store_true",
        help=FLIP_AVERAGE_HELP,
    )
    options.add_device_options(r)
    options.add_overwrite_files_option(r)
    r.set_defaults(run=run_predict)
    options.path_roles(r, checkpoint=options.INPUT, out=options.OUTPUT_FILES, calib=options.INPUT)


def load_train_config(path: str | Path):
    """A DepthTrainConfig from a ``.toml`` or ``.json`` file; errors name the file."""
    from freespace.train.depth import DepthTrainConfig

    return DepthTrainConfig.from_dict(read_config_file(path, "training config"), Path(path))


def _saved_config(run_dir: Path):
    """The training config a run in ``run_dir`` was started with."""
    from freespace.train.depth import DepthTrainConfig

    card = run_dir / "model.json"
    if not card.is_file():
        raise FreespaceInputError(
            "nothing to resume: no model.json (a run folder holds model.* and optimizer.*)", run_dir
        )
    from freespace.models.checkpoint import read_card

    doc = read_card(card)  # checked: its schema, no NaN outside the metrics, nothing nested deep
    saved = doc.get("metadata", {}).get("train_config")
    if not isinstance(saved, dict):
        raise FreespaceInputError("the checkpoint records no training config to resume with", card)
    return DepthTrainConfig.from_dict(saved, card)


# --------------------------------------------------------------------------------------------------- commands


def run_train(args: argparse.Namespace) -> int:
    from freespace.drive.depth_maps import concat_depth_datasets, load_depth_dataset
    from freespace.train.depth import DepthTrainConfig, train_depth
    from freespace.train.engine import check_run_folder

    for name in ("iterations", "batch_size", "height", "width"):
        options.check_at_least(f"--{name.replace('_', '-')}", getattr(args, name))
    options.check_at_least("--seed", args.seed, 0)
    options.check_at_least("--stop-after", args.stop_after, 0)
    if args.lr is not None and not args.lr > 0:
        raise FreespaceInputError(f"--lr must be > 0, got {args.lr}")
    if (args.height is None) != (args.width is None):
        raise FreespaceInputError("--height and --width go together")
    if args.init is not None and not Path(args.init).exists():
        raise FreespaceInputError("--init checkpoint not found", args.init)
    run_dir = Path(args.out)
    check_run_folder(run_dir, args.resume, args.overwrite)  # before the data loads
    if args.resume and args.config is None:
        config = _saved_config(run_dir)
    else:
        config = load_train_config(args.config) if args.config else DepthTrainConfig()
    changes = options.given(args, "iterations", "batch_size", "lr", "seed")
    if args.height is not None:
        changes["input_size"] = (args.height, args.width)
    if args.ground_prior:
        changes["model"] = dataclasses.replace(config.model, ground_prior=True)
    config = dataclasses.replace(config, **changes)
    device = options.torch_device(args)

    def has_val_split(root: Path) -> bool:
        return (root / "depth" / args.val_split).is_dir()

    train, val, metadata = options.load_training_folders(
        args, load_depth_dataset, concat_depth_datasets, has_val_split, options.note
    )
    metadata["config_file"] = args.config
    run = options.run_options(args)
    result = train_depth(train, config, run_dir, val=val, device=device, metadata=metadata, log=options.note, **run)
    val_metrics = (result.metrics.get("val") or {}).get("metric") or {}
    abs_rel = val_metrics.get("abs_rel")
    print(options.trained_line("depthnet", result, "" if abs_rel is None else f", val AbsRel {abs_rel:.4f}", run_dir))
    return EXIT_OK


def run_eval(args: argparse.Namespace) -> int:
    from freespace.eval.depth import evaluate_depth_model
    from freespace.predict.depth import load_depth_model

    options.check_at_least("--limit", args.limit)
    options.check_at_least("--pictures", args.pictures, 0)
    if not args.max_depth > 0:
        raise FreespaceInputError(f"--max-depth must be > 0, got {args.max_depth}")
    predictor = load_depth_model(args.checkpoint, device=options.torch_device(args), flip_average=args.flip_average)
    with options.staged_output(args.report, args.overwrite) as report_dir:  # the report appears whole, or not at all
        result = evaluate_depth_model(
            predictor,
            args.data,
            args.split,
            max_depth=args.max_depth,
            limit=args.limit,
            report_dir=report_dir,
            pictures=args.pictures if args.report else 0,
            log=None if args.json else options.note,
        )
    doc = None
    if args.json:
        doc = {**result.to_dict(), "flip_average": bool(args.flip_average)}
        doc.pop("per_frame")
    options.print_evaluation(args, result, doc)
    return EXIT_OK


def run_predict(args: argparse.Namespace) -> int:
    from freespace.drive.depth_maps import encode_depth_png
    from freespace.io.images import png_bytes, read_rgb
    from freespace.predict.depth import depth_color_picture, load_depth_model

    images = options.EachImage(args.images, Path(args.out), ("_depth.png", "_depth_color.png"), args.overwrite)
    predictor = load_depth_model(args.checkpoint, device=options.torch_device(args), flip_average=args.flip_average)
    if predictor.needs_camera and args.calib is None:
        raise FreespaceInputError(
            "this depth model takes the flat road's depth from the camera calibration (ground prior); give --calib",
            predictor.path,
        )
    cameras = None if args.calib is None else options.CalibrationCameras(args.calib)
    if args.hood_rows is not None and args.hood_rows < 0:
        raise FreespaceInputError(f"--hood-rows must be >= 0, got {args.hood_rows}")
    if args.hood_rows is None and cameras is not None and cameras.source.hood_auto:
        options.note(
            f"note: {cameras.source.label} finds the hood in each frame's segmentation, which depth predict does "
            "not run: the hood is not masked (--hood-rows N masks N rows)"
        )
    lo, hi = predictor.depth_range or (0.5, 80.0)

    def predict(path: Path) -> tuple[tuple[bytes, ...], tuple[tuple[int, ...], float, float]]:
        image = read_rgb(path)
        camera = None if cameras is None else cameras.for_size(image.shape[:2])
        depth = predictor.predict(image, camera if predictor.needs_camera else None)  # (H, W) float32 metres
        hood = args.hood_rows if args.hood_rows is not None else 0 if camera is None else camera.hood_rows
        if isinstance(hood, int) and hood > 0:
            if hood >= depth.shape[0]:
                raise FreespaceInputError(f"--hood-rows {hood} covers the whole {depth.shape[0]}-row image", path)
            depth = depth.copy()
            depth[depth.shape[0] - hood :] = 0.0  # the car's hood: no depth, as in the depth PNGs' convention
        blobs = (png_bytes(encode_depth_png(depth)), png_bytes(depth_color_picture(depth, lo, hi)))
        seen = depth[depth > 0]  # the hood's rows hold 0
        return blobs, (image.shape, float(seen.min()) if seen.size else 0.0, float(depth.max()))

    for path, targets, (shape, near, far) in images.each(predict):
        print(f"{path}: {targets[0]} ({shape[1]} x {shape[0]}, {near:.1f}...{far:.1f} m), {targets[1].name}")
    return images.exit_code()
