"""``freespace drive train | eval | segment | measure | generate``: drivable-space segmentation of road images.

Training configs are TOML or JSON files with :class:`~freespace.train.segmentation.SegTrainConfig`'s fields (a
``[model]`` table for the network); without ``--config`` the built-in default trains (MobileNetV2 1.0, output
stride 16, 360 x 640 frames). Under ``torchrun`` the same ``train`` command runs data-parallel on every process.

``measure`` turns a segmentation (a freespace checkpoint, or any segmentation ONNX model through onnxruntime) and a
camera calibration into metres: the free distance ahead in the ego lane (or a vehicle-wide corridor of a binary
drivable map) and the free-space boundary's distance per image column (:mod:`freespace.predict.measure`). With
``--depth-checkpoint`` a depth network's map adds the depth and the fused distances (``FusionRule``); a
ground-prior DepthNet is fed the same ``--calib``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from freespace.cli import EXIT_OK, streams
from freespace.cli.options import (
    INPUT,
    INPUT_TREE,
    OUTPUT_DIR,
    OUTPUT_FILES,
    CalibrationCameras,
    EachImage,
    add_device_options,
    add_image_inputs,
    add_overwrite_files_option,
    add_overwrite_option,
    add_run_options,
    add_seed_option,
    add_split_options,
    add_training_data,
    check_at_least,
    checkpoint_or_shipped,
    command_group,
    given,
    load_training_folders,
    note,
    path_roles,
    print_evaluation,
    run_options,
    staged_output,
    torch_device,
    trained_line,
)
from freespace.cli.streams import (
    MEASURE_IMAGE_SUFFIXES,
    MEASURE_OUTPUTS,
    SEGMENT_IMAGE_SUFFIXES,
    SEGMENT_OUTPUTS,
    add_engine_option,
    add_frame_options,
    check_engine_options,
    segment_engine,
)
from freespace.core.errors import FreespaceInputError
from freespace.io.configfile import read_config_file

FORMATS = ("bdd100k", "kitti", "cityscapes", "camvid", "idd")
#: The choices of ``measure``'s ONNX options (as in :mod:`freespace.predict.onnx_segmenter`, not imported here: the
#: CLI starts without torch and onnxruntime).
ONNX_LAYOUTS = ("nchw", "nhwc")
ONNX_KINDS = ("logits", "probabilities", "binary", "ids")
ONNX_ACTIVATIONS = ("auto", "sigmoid", "none")
#: ``measure`` options that only mean something with ``--onnx`` (argparse dest names).
ONNX_ONLY = (
    "onnx_input_size", "onnx_layout", "onnx_output_layout", "onnx_scale", "onnx_mean", "onnx_std", "onnx_input",
    "onnx_output", "onnx_kind", "onnx_binary_activation", "drivable_channels", "ego_channel", "other_channel",
    "obstacle_channels",
)  # fmt: skip


#: ``eval``'s split when none is given, per format: KITTI road has ground truth for ``training`` only.
EVAL_SPLITS = {"bdd100k": "val", "kitti": "training", "cityscapes": "val", "camvid": "val", "idd": "val"}

CALIB_HELP = (
    "road camera calibration: a preset (bdd100k, kitti, sim: fitted to the image's size, with a note), a "
    "calibration JSON or a KITTI calib .txt (docs/calibration.md)"
)
HOOD_HELP = (
    "bottom image rows the car's hood covers, skipped: a number, or auto (found in each frame's segmentation); "
    "default: the calibration's hood_rows (0 when it has none; auto for the bdd100k and sim presets)"
)
FLIP_HELP = "also segment the left-right mirrored image and average the two (test-time flipping, twice the time)"
SCALES_HELP = (
    "segment at these factors of the model's input size and average the class probabilities (multi-scale "
    "inference, e.g. 0.75 1 1.25 1.5; one forward pass each; default 1)"
)


def register(sub: argparse._SubParsersAction) -> None:
    parts = (_add_train, _add_eval, _add_segment, _add_measure, _add_generate)
    command_group(
        sub, "drive", "drivable-space segmentation of road images: train, evaluate, segment, generate", parts=parts
    )


def _add_train(ds: argparse._SubParsersAction) -> None:
    t = ds.add_parser("train", help="train DeepLabV3+ on a road data set (resumable; data-parallel under torchrun)")
    t.add_argument("--config", metavar="FILE", help="training config, .toml or .json (default: the built-in one)")
    add_training_data(
        t,
        "the data set's root folder; several (of one format) train on all their frames together (required unless "
        "the config lists its [[sources]]; default: those sources)",
        required=False,
    )
    t.add_argument("--format", default="bdd100k", choices=FORMATS, help="data set layout (default bdd100k)")
    add_split_options(t, "split scored at the end when the data set has it (default val; KITTI road has none)")
    t.add_argument(
        "--drop-source",
        nargs="+",
        metavar="NAME",
        help="leave these of the config's [[sources]] out (a held-out-source run; the rest keep their weights; "
        "default: none)",
    )
    add_run_options(t, "start from this local checkpoint (fine-tuning, same classes)")
    t.add_argument("--iterations", type=int, metavar="N", help="SGD steps (default: the config's iterations or epochs)")
    t.add_argument(
        "--batch-size", type=int, metavar="N", help="global batch (default: the config's, 8 in the built-in one)"
    )
    add_seed_option(
        t,
        "seeds initialisation, frame order, augmentation and dropout (default: the config's seed, 0 in the "
        "built-in one)",
    )
    t.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="DataLoader worker processes, at most one per CPU (default: the config's, 4 in the built-in one)",
    )
    add_device_options(t, "torch CPU threads per process")
    t.set_defaults(run=run_train)
    path_roles(t, config=INPUT)


def _add_eval(ds: argparse._SubParsersAction) -> None:
    e = ds.add_parser("eval", help="per-class IoU, mIoU, pixel accuracy, binary drivable IoU, per condition, frames/s")
    e.add_argument("--checkpoint", required=True, metavar="PATH", help="run folder or checkpoint file (required)")
    e.add_argument("--data", required=True, metavar="DIR", help="the data set's root folder (required)")
    e.add_argument("--format", default="bdd100k", choices=FORMATS, help="data set layout (default bdd100k)")
    e.add_argument(
        "--split",
        metavar="NAME",
        help="split to score (default: val; training for KITTI road, the only split with ground truth)",
    )
    e.add_argument("--limit", type=int, metavar="N", help="only the first N frames (default: all)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument(
        "--report",
        metavar="DIR",
        help="also write report.json, report.md and overlay pictures into DIR (default: no report)",
    )
    e.add_argument("--overlays", type=int, default=4, metavar="N", help="overlay pictures in the report (default 4)")
    add_overwrite_option(e, "the --report folder")
    e.add_argument("--flip-average", action="store_true", help=FLIP_HELP)
    e.add_argument("--scales", type=float, nargs="+", metavar="FACTOR", help=SCALES_HELP)
    add_device_options(e)
    e.set_defaults(run=run_eval)
    path_roles(e, checkpoint=INPUT, data=INPUT_TREE, report=OUTPUT_DIR)


def _add_segment(ds: argparse._SubParsersAction) -> None:
    s = ds.add_parser("segment", help="class map and overlay of each image, at the image's size")
    add_image_inputs(s, "<stem>_overlay.mp4 and <stem>.jsonl, one JSON line of class shares per frame, land in --out")
    s.add_argument(
        "--checkpoint",
        metavar="PATH",
        help="run folder or checkpoint file (default: the shipped real-road model, weights/drive/default)",
    )
    s.add_argument(
        "--out", required=True, metavar="DIR", help="<stem>.png (class ids) and <stem>_overlay.png land here (required)"
    )
    s.add_argument("--flip-average", action="store_true", help=FLIP_HELP)
    s.add_argument("--scales", type=float, nargs="+", metavar="FACTOR", help=SCALES_HELP)
    add_device_options(s)
    add_engine_option(s)
    add_frame_options(s, "videos")
    add_overwrite_files_option(s)
    s.set_defaults(run=run_segment)
    path_roles(s, checkpoint=INPUT, out=OUTPUT_FILES)


def _add_measure(ds: argparse._SubParsersAction) -> None:
    """``drive measure`` and its options. Long because it is a table: one call per option, each with its help."""
    m = ds.add_parser(
        "measure", help="free distance ahead and the free-space boundary in metres, from a calibrated camera"
    )
    add_image_inputs(
        m,
        "with --out, <stem>_measure.mp4 and <stem>.jsonl, one JSON line per frame; with --json, those lines on stdout",
    )
    m.add_argument("--calib", required=True, metavar="PRESET_OR_FILE", help=CALIB_HELP + " (required)")
    m.add_argument(
        "--checkpoint",
        metavar="PATH",
        help="a freespace segmentation checkpoint, run folder or file (default, without --onnx: the shipped "
        "real-road model, weights/drive/default)",
    )
    m.add_argument(
        "--onnx",
        metavar="FILE",
        help="any segmentation ONNX model, run with onnxruntime (CPU), instead of --checkpoint (default: none)",
    )
    m.add_argument(
        "--depth-checkpoint",
        metavar="PATH",
        help="a freespace depth checkpoint: adds the depth network's and the fused distances (FusionRule; "
        "default: none, the flat-ground distances only)",
    )
    m.add_argument("--flip-average", action="store_true", help=FLIP_HELP + "; a --checkpoint model only")
    m.add_argument(
        "--scales", type=float, nargs="+", metavar="FACTOR", help=SCALES_HELP + "; a --checkpoint model only"
    )
    m.add_argument(
        "--depth-flip-average",
        action="store_true",
        help="average the depth network's map with the mirrored image's (twice its time)",
    )
    m.add_argument(
        "--corridor-m",
        type=float,
        default=1.8,
        metavar="METRES",
        help="width of the corridor ahead, metres (default 1.8)",
    )
    m.add_argument("--hood-rows", "--bottom-ignore-rows", type=hood_rows_option, metavar="ROWS", help=HOOD_HELP)
    m.add_argument(
        "--max-distance-m",
        type=float,
        default=100.0,
        metavar="METRES",
        help="range limit of free ahead, metres (default 100; inf: to the horizon); free that far reads 'at least "
        "METRES'",
    )
    m.add_argument(
        "--out", metavar="DIR", help="write <stem>_measure.png (overlay) and <stem>.json here (default: print only)"
    )
    m.add_argument("--json", action="store_true", help="print one JSON array, one object per image")
    m.add_argument("--device", metavar="DEVICE", help="cpu, cuda or cuda:N, for --checkpoint (default: cuda if any)")
    m.add_argument(
        "--threads", type=int, metavar="N", help="torch / onnxruntime CPU threads (default: the runtime's choice)"
    )
    add_engine_option(m)
    add_frame_options(m, "videos")
    add_overwrite_files_option(m)
    o = m.add_argument_group("ONNX model (with --onnx; defaults from a freespace-exported model's metadata)")
    o.add_argument(
        "--onnx-input-size", nargs=2, type=int, metavar=("HEIGHT", "WIDTH"), help="default: the model's static size"
    )
    o.add_argument("--onnx-layout", choices=ONNX_LAYOUTS, help="input layout (default nchw, or nhwc by its shape)")
    o.add_argument("--onnx-output-layout", choices=ONNX_LAYOUTS, help="layout of a 4-D output (default: the input's)")
    o.add_argument(
        "--onnx-scale", type=float, metavar="DIVISOR", help="pixels are divided by DIVISOR: 255 -> [0, 1] (default), 1"
    )
    o.add_argument(
        "--onnx-mean",
        nargs="+",
        type=float,
        metavar="MEAN",
        help="mean per RGB channel, after the scaling (default: none; freespace models normalise inside)",
    )
    o.add_argument(
        "--onnx-std",
        nargs="+",
        type=float,
        metavar="STD",
        help="std per RGB channel, after the scaling (default: none; freespace models normalise inside)",
    )
    o.add_argument("--onnx-input", metavar="NAME", help="graph input (default: the first)")
    o.add_argument("--onnx-output", metavar="NAME", help="graph output (default: the first)")
    o.add_argument(
        "--onnx-kind", choices=ONNX_KINDS, help="what the output is (default: ids if integer, binary if 1 channel)"
    )
    o.add_argument(
        "--onnx-binary-activation",
        choices=ONNX_ACTIVATIONS,
        help="one-channel output: sigmoid (logits), none (probabilities), auto (by its range; the default)",
    )
    o.add_argument(
        "--drivable-channels",
        nargs="+",
        type=int,
        metavar="INDEX",
        help="output channels that are drivable (default: from the metadata's class names)",
    )
    o.add_argument(
        "--ego-channel",
        type=int,
        metavar="INDEX",
        help="the ego-lane channel, then lanes are told apart (default: from the metadata's class names)",
    )
    o.add_argument(
        "--other-channel",
        type=int,
        metavar="INDEX",
        help="the other-lanes channel (default: from the metadata's class names)",
    )
    o.add_argument(
        "--obstacle-channels",
        nargs="+",
        type=int,
        metavar="INDEX",
        help="obstacle channels (default: from the metadata's class names)",
    )
    m.set_defaults(run=run_measure)
    path_roles(m, calib=INPUT, checkpoint=INPUT, onnx=INPUT, depth_checkpoint=INPUT, out=OUTPUT_FILES)


def _add_generate(ds: argparse._SubParsersAction) -> None:
    g = ds.add_parser("generate", help="simulated road frames with drivable labels, in the BDD100K 2018 layout")
    g.add_argument("--n", required=True, type=int, metavar="N", help="number of frames (required)")
    g.add_argument("--out", required=True, metavar="DIR", help="the data set's root folder (required)")
    add_seed_option(g, "seeds every frame (default 0)", default=0)
    g.add_argument(
        "--val-fraction", type=float, default=0.1, metavar="FRACTION", help="share of frames in val (default 0.1)"
    )
    g.add_argument(
        "--workers", type=int, default=1, metavar="N", help="processes rendering frames (default 1; the same frames)"
    )
    g.add_argument("--width", type=int, metavar="PIXELS", help="image width (default: the simulator's)")
    g.add_argument("--height", type=int, metavar="PIXELS", help="image height (default: the simulator's)")
    g.add_argument(
        "--config",
        metavar="FILE",
        help="simulator settings, .toml or .json: RoadConfig fields (camera height, pitch, field of view, lanes, "
        "condition probabilities...; configs/road/); the rest keep their defaults (default: the simulator's)",
    )
    add_overwrite_option(g, "the data set folder")
    g.set_defaults(run=run_generate)
    path_roles(g, out=OUTPUT_DIR, config=INPUT)


# --------------------------------------------------------------------------------------------------- helpers


def load_train_config(path: str | Path):
    """A :class:`SegTrainConfig` from a ``.toml`` or ``.json`` file; errors name the file."""
    from freespace.train.segmentation import SegTrainConfig

    return SegTrainConfig.from_dict(read_config_file(path, "training config"), Path(path))


def load_road_config(path: str | Path):
    """A simulator :class:`~freespace.synth.road_scene.RoadConfig` from a ``.toml`` or ``.json`` file of its
    fields (the others keep the data sets' defaults); errors name the file."""
    from freespace.synth.road_dataset import DATASET_CONFIG
    from freespace.synth.road_scene import RoadConfig

    data = read_config_file(path, "simulator config")
    try:
        return RoadConfig.from_dict({**DATASET_CONFIG.to_dict(), **data})
    except (FreespaceInputError, TypeError) as exc:
        raise FreespaceInputError(str(getattr(exc, "reason", exc)), Path(path)) from exc


def _has_split(root: Path, fmt: str, split: str) -> bool:
    """Whether a data set folder has images of a split (KITTI road has only 'training', with labels)."""
    if fmt == "bdd100k":
        return (root / "images" / "100k" / split).is_dir()
    if fmt == "cityscapes":
        return (root / "leftImg8bit" / split).is_dir()
    if fmt == "camvid":
        return (root / split).is_dir() and (root / f"{split}annot").is_dir()
    if fmt == "idd":
        lite = root / "idd20k_lite" if (root / "idd20k_lite").is_dir() else root
        return (lite / "gtFine" / split).is_dir()
    return False


# --------------------------------------------------------------------------------------------------- commands


def _load_folders(args: argparse.Namespace, scheme, log):
    """(train, val or None, metadata) of ``--data`` folders of one ``--format``."""
    from freespace.drive import concat_road_datasets, load_road_dataset

    def load(root: Path, split: str):
        return load_road_dataset(root, args.format, split, scheme)

    def has_val_split(root: Path) -> bool:
        return _has_split(root, args.format, args.val_split)

    return load_training_folders(args, load, concat_road_datasets, has_val_split, log, format=args.format)


def _load_sources(config, scheme):
    """(train sources, val or None, metadata) of a config's ``[[sources]]``."""
    from freespace.drive import concat_road_datasets, load_road_dataset
    from freespace.train.segmentation import TrainSource

    train, vals = [], []
    for spec in config.sources:
        root = Path(spec.path)
        if not root.is_dir():
            raise FreespaceInputError(f"source {spec.name!r}: no such folder", root)
        train.append(TrainSource(spec.name, load_road_dataset(root, spec.format, spec.split, scheme), spec.weight))
        if spec.val_split is not None:
            vals.append(load_road_dataset(root, spec.format, spec.val_split, scheme))
    val = concat_road_datasets(vals) if vals else None
    metadata = {
        "data": {
            "sources": [
                {**dataclasses.asdict(spec), "frames": len(src.data)}
                for spec, src in zip(config.sources, train, strict=True)
            ],
            "frames": sum(len(src.data) for src in train),
            "val_frames": 0 if val is None else len(val),
        }
    }
    return train, val, metadata


def run_train(args: argparse.Namespace) -> int:
    import torch

    from freespace.core.atomic import inputs_protected
    from freespace.drive import get_scheme
    from freespace.train.engine import check_run_folder
    from freespace.train.segmentation import SegTrainConfig, distributed_env, train_segmentation

    config = load_train_config(args.config) if args.config else SegTrainConfig()
    for name in ("iterations", "batch_size", "threads", "stop_after"):
        check_at_least(f"--{name.replace('_', '-')}", getattr(args, name))
    check_at_least("--workers", args.workers, 0)
    check_at_least("--seed", args.seed, 0)
    changes = given(args, "batch_size", "seed", "workers")
    if args.iterations is not None:
        changes.update(iterations=args.iterations, epochs=None)
    config = dataclasses.replace(config, **changes)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.init is not None and not Path(args.init).exists():
        raise FreespaceInputError("--init checkpoint not found", args.init)

    scheme = get_scheme(config.scheme)
    env = distributed_env()
    log = note if env.is_main else None
    if args.drop_source:
        known = [spec.name for spec in config.sources]
        unknown = sorted(set(args.drop_source) - set(known))
        if unknown:
            raise FreespaceInputError(f"--drop-source {unknown}: the config's sources are {known}", args.config)
        kept = tuple(spec for spec in config.sources if spec.name not in args.drop_source)
        if not kept:
            raise FreespaceInputError("--drop-source leaves no source to train on", args.config)
        config = dataclasses.replace(config, sources=kept)
    sources = [Path(spec.path) for spec in config.sources]  # data set folders the config names: inputs too
    for root in sources:
        if Path(args.out).resolve() == root.resolve():
            raise FreespaceInputError("--out is the folder of one of the config's [[sources]]; choose another", root)
    check_run_folder(Path(args.out), args.resume, args.overwrite)  # before the data loads
    if config.sources:
        if args.data:
            raise FreespaceInputError("the config lists its [[sources]]: leave out --data", args.config)
        train, val, metadata = _load_sources(config, scheme)
    else:
        if not args.data:
            raise FreespaceInputError("give --data DIR [DIR ...], or a --config that lists [[sources]]")
        train, val, metadata = _load_folders(args, scheme, log)
    metadata["config_file"] = args.config
    with inputs_protected([], sources, [args.out]):
        run = run_options(args)
        result = train_segmentation(
            train, config, args.out, val=val, device=args.device, metadata=metadata, log=log, **run
        )
    if env.is_main:
        val_metrics = result.metrics.get("val") or {}
        miou = val_metrics.get("miou")
        print(trained_line("deeplabv3plus", result, "" if miou is None else f", val mIoU {100 * miou:.1f} %", args.out))
    return EXIT_OK


def _load_segmenter(args: argparse.Namespace):
    """The ``--checkpoint`` segmenter with ``--flip-average`` and ``--scales`` (checked before the model loads)."""
    from freespace.predict.segmentation import check_scales, load_segmenter

    scales = check_scales((1.0,) if args.scales is None else args.scales, "--scales")
    from freespace.models.variants import DEFAULT_SEGMENTER

    check_engine_options(args)
    checkpoint = checkpoint_or_shipped(args.checkpoint, DEFAULT_SEGMENTER)
    segmenter = load_segmenter(checkpoint, device=torch_device(args), flip_average=args.flip_average, scales=scales)
    return segment_engine(segmenter, args)  # --engine onnxruntime: the same checkpoint on ONNX Runtime


def run_eval(args: argparse.Namespace) -> int:
    from freespace.drive import load_road_dataset
    from freespace.eval.segmentation import evaluate_segmentation, evaluation_scheme

    check_at_least("--limit", args.limit)
    check_at_least("--overlays", args.overlays, 0)
    segmenter = _load_segmenter(args)
    split = args.split or EVAL_SPLITS[args.format]
    data = load_road_dataset(args.data, args.format, split, evaluation_scheme(segmenter.scheme))
    with staged_output(args.report, args.overwrite) as report_dir:  # the report appears whole, or not at all
        result = evaluate_segmentation(
            segmenter,
            data,
            report_dir=report_dir,
            overlays=args.overlays if args.report else 0,
            limit=args.limit,
            log=None if args.json else note,
        )
    print_evaluation(args, result)
    return EXIT_OK


def run_segment(args: argparse.Namespace) -> int:
    from freespace.drive.pictures import overlay_picture
    from freespace.io.images import png_bytes, read_rgb

    videos = streams.videos_or_images(args)
    if videos:  # outputs that exist are refused before the model loads
        streams.refuse_existing_video_outputs(args, videos, SEGMENT_OUTPUTS)
        return streams.segment_videos(args, videos, _load_segmenter(args), overlay_picture)
    images = EachImage(args.images, Path(args.out), SEGMENT_IMAGE_SUFFIXES, args.overwrite, SEGMENT_OUTPUTS)
    segmenter = _load_segmenter(args)

    def segment(path: Path) -> tuple[tuple[bytes, ...], tuple[int, ...]]:
        image = read_rgb(path)
        classes = segmenter.segment(image)  # (H, W) uint8, the image's size
        return (png_bytes(classes), png_bytes(overlay_picture(image, classes, segmenter.scheme))), image.shape

    for path, targets, shape in images.each(segment):
        print(f"{path}: {targets[0]} ({shape[1]} x {shape[0]}), {targets[1].name}")
    return images.exit_code()


def _measure_segmenter(args: argparse.Namespace):
    """A function image (H, W, 3) uint8 -> (class map in measure's ids, ego_available, scheme for the colours)."""
    from freespace.drive import SCHEMES
    from freespace.predict.measure import standard_class_map

    if args.checkpoint is not None and args.onnx is not None:
        raise FreespaceInputError("give one of --checkpoint PATH or --onnx MODEL.onnx, not both")
    if args.onnx is None:
        given = [f"--{name.replace('_', '-')}" for name in ONNX_ONLY if getattr(args, name) is not None]
        if given:
            raise FreespaceInputError(f"{', '.join(given)} only apply to --onnx models")
        segmenter = _load_segmenter(args)

        def segment_checkpoint(image):
            class_map, ego = standard_class_map(segmenter.segment(image), segmenter.scheme)
            return class_map, ego, SCHEMES["default"] if ego else SCHEMES["binary"]

        return segment_checkpoint

    if args.flip_average or args.scales is not None:
        raise FreespaceInputError("--flip-average and --scales apply to a --checkpoint model, not to an --onnx one")
    if args.engine == "onnxruntime":
        raise FreespaceInputError("--engine applies to a --checkpoint model; an --onnx model runs in ONNX Runtime")
    from freespace.predict.onnx_segmenter import load_onnx_segmenter

    onnx = load_onnx_segmenter(
        args.onnx,
        input_size=None if args.onnx_input_size is None else tuple(args.onnx_input_size),
        layout=args.onnx_layout,
        output_layout=args.onnx_output_layout,
        scale=args.onnx_scale,
        mean=None if args.onnx_mean is None else tuple(args.onnx_mean),
        std=None if args.onnx_std is None else tuple(args.onnx_std),
        input_name=args.onnx_input,
        output_name=args.onnx_output,
        output_kind=args.onnx_kind,
        binary_activation=args.onnx_binary_activation or "auto",
        drivable_channels=None if args.drivable_channels is None else tuple(args.drivable_channels),
        ego_channel=args.ego_channel,
        other_channel=args.other_channel,
        obstacle_channels=None if args.obstacle_channels is None else tuple(args.obstacle_channels),
        threads=args.threads,
    )

    def segment_onnx(image):
        class_map = onnx.segment(image)
        return class_map, onnx.ego_available, onnx.scheme

    return segment_onnx


def hood_rows_option(text: str) -> int | str:
    """``--hood-rows``: ``auto`` or an integer >= 0 (argparse type)."""
    if text == "auto":
        return text
    try:
        rows = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of rows or auto, got {text!r}") from None
    if rows < 0:
        raise argparse.ArgumentTypeError(f"expected a number of rows >= 0 or auto, got {text!r}")
    return rows


def _measure_line(path: Path, record: dict, written: tuple[Path, ...]) -> str:
    from freespace.predict.measure import format_free_ahead

    where = "in ego lane" if record["ego_available"] else f"in a {record['corridor_m']:g} m corridor"
    text = f"{path}: free ahead {where}: " + format_free_ahead(record["free_ahead_m"], record["free_ahead_ended"])
    columns = record["boundary"]
    seen = sum(c["row"] is not None for c in columns)
    nearest = record["nearest_boundary_m"]
    text += f"; boundary in {seen}/{len(columns)} columns"
    if nearest is not None:
        text += f", nearest {nearest:.1f} m"
    if record["hood_rows"]:
        text += f"; hood {record['hood_rows']} rows ({record['hood_source']})"
    if record["reason"] is not None:
        text += f"; why: {record['reason']['message']}"
    if written:
        text += f"; {', '.join(str(p) for p in written)}"
    return text


def run_measure(args: argparse.Namespace) -> int:
    from freespace.io.images import png_bytes, read_rgb
    from freespace.predict.measure import draw_measurement, measure_free_space

    check_at_least("--threads", args.threads)
    if not args.corridor_m > 0 or args.corridor_m == float("inf"):
        raise FreespaceInputError(f"--corridor-m must be a positive number of metres, got {args.corridor_m}")
    if not args.max_distance_m > 0:  # NaN fails too
        raise FreespaceInputError(f"--max-distance-m must be a positive number of metres, got {args.max_distance_m}")
    max_distance_m = None if args.max_distance_m == float("inf") else args.max_distance_m
    measure_options = {"corridor_m": args.corridor_m, "hood_rows": args.hood_rows, "max_distance_m": max_distance_m}
    if args.depth_flip_average and args.depth_checkpoint is None:
        raise FreespaceInputError("--depth-flip-average applies to a depth network: give --depth-checkpoint too")
    videos = streams.videos_or_images(args)
    out = None if args.out is None else Path(args.out)
    if videos:  # outputs that exist are refused before the model loads
        streams.refuse_existing_video_outputs(args, videos, MEASURE_OUTPUTS)
    else:
        images = EachImage(args.images, out, MEASURE_IMAGE_SUFFIXES, args.overwrite, MEASURE_OUTPUTS)
    segment = _measure_segmenter(args)
    cameras = CalibrationCameras(args.calib)
    depth_model = None
    if args.depth_checkpoint is not None:
        from freespace.predict.depth import load_depth_model

        depth_model = load_depth_model(
            args.depth_checkpoint, device=torch_device(args), flip_average=args.depth_flip_average
        )
    if videos:
        return streams.measure_videos(args, videos, segment, cameras, depth_model, **measure_options)

    def measure(path: Path) -> tuple[tuple[bytes, ...], dict]:
        image = read_rgb(path)
        camera = cameras.for_size(image.shape[:2])
        class_map, ego, scheme = segment(image)
        depth_m = None if depth_model is None else depth_model.predict(image, camera)  # (H, W) metres
        measurement = measure_free_space(class_map, camera, ego_available=ego, depth_m=depth_m, **measure_options)
        record = {"path": str(path), **measurement.to_dict()}
        if images.out is None:
            return (), record
        picture = draw_measurement(image, class_map, measurement, camera, scheme)
        return (png_bytes(picture), (json.dumps(record, indent=2) + "\n").encode()), record

    records: list[dict] = []
    for path, targets, record in images.each(measure):
        records.append(record)
        if not args.json:
            print(_measure_line(path, record, targets), flush=True)
    code = images.exit_code()
    if args.json:
        print(json.dumps(records))
    return code


def run_generate(args: argparse.Namespace) -> int:
    check_at_least("--n", args.n)
    check_at_least("--workers", args.workers)
    check_at_least("--width", args.width)
    check_at_least("--height", args.height)
    check_at_least("--seed", args.seed, 0)
    if not 0.0 <= args.val_fraction < 1.0:
        raise FreespaceInputError(f"--val-fraction must be in [0, 1), got {args.val_fraction}")
    from freespace.synth.road_dataset import DATASET_CONFIG, generate_road_dataset

    sizes = {k: v for k, v in (("width", args.width), ("height", args.height)) if v is not None}
    base = DATASET_CONFIG if args.config is None else load_road_config(args.config)
    config = dataclasses.replace(base, **sizes)
    kwargs = {"val_fraction": args.val_fraction, "workers": args.workers, "progress": True, "config": config}
    kwargs["overwrite"] = args.overwrite
    root = generate_road_dataset(Path(args.out), args.n, args.seed, **kwargs)
    print(f"{args.n} road frames (seed {args.seed}) in {root}")
    return EXIT_OK
