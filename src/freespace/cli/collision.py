"""``freespace collision train | eval | predict``: the paper's collision classifiers on barn data sets."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from freespace.cli import EXIT_OK, EXIT_USAGE, error
from freespace.cli.options import (
    INPUT,
    INPUT_CLOUDS,
    INPUT_TREE,
    OUTPUT_DIR,
    OUTPUT_RUN,
    add_depth_options,
    add_overwrite_option,
    add_seed_option,
    add_training_data,
    checkpoint_or_shipped,
    command_group,
    expand_inputs,
    input_failed,
    path_roles,
    staged_output,
)
from freespace.cli.streams import add_bag_options
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.models.variants import DEFAULT_COLLISION_MODEL

if TYPE_CHECKING:
    from freespace.grid.pose import SensorPose

MODELS = ("cgmnet", "voxnet", "rule")
#: CGMNet's recipe values that have a ``--no-`` option, switching them off (argparse destinations).
SWITCHABLE = ("depth_clip", "floor_slope")


def add_engine_option(p: argparse.ArgumentParser) -> None:
    """``--engine``: what runs a CGMNet checkpoint (VoxNet and the rule run as they are)."""
    from freespace.predict.collision import ENGINES

    p.add_argument(
        "--engine",
        default="native",
        choices=ENGINES,
        help="what runs a CGMNet: the C++ batch-1 kernel (native, the default: the torch module's results to "
        "float rounding, faster a frame), the same with the paper head's FC 1 in int8 (native-int8: the fastest "
        "for that head; bench predict reports its accuracy), or the torch module (torch); VoxNet and the rule "
        "run as they are",
    )


def register(sub: argparse._SubParsersAction) -> None:
    parts = (_add_train, _add_eval, _add_predict, _add_robustness)
    command_group(sub, "collision", "collision prediction: train, evaluate, predict", parts=parts)


def _add_train(cs: argparse._SubParsersAction) -> None:
    t = cs.add_parser("train", help="train CGMNet or VoxNet, or tune the geometric rule, on a barn data set")
    t.add_argument("--model", required=True, choices=MODELS, help="the classifier (required)")
    add_training_data(
        t,
        "a data set from `freespace barn generate`; several (of one grid) train on all their training frames and "
        "score the learning curve on all their test frames (required)",
    )
    t.add_argument(
        "--out",
        required=True,
        metavar="RUN_DIR",
        help="the checkpoint (or rule.json) lands here: an absent or empty folder, made at the first checkpoint "
        "(required)",
    )
    t.add_argument(
        "--config",
        metavar="FILE",
        help="training config, .toml or .json: TrainConfig fields (epochs, batch_size, lr, lr_schedule, "
        "weight_decay, seed, threads, hflip, shift, fused_adam, eval_train, ema) and CGMNet's depth_reference, "
        "depth_clip ([lo, hi] or false), floor_slope (a slope or false); the flags below override it (default: "
        "the model's recipe)",
    )
    _add_schedule_options(t)
    _add_cgmnet_options(t)
    add_seed_option(t, "seeds initialisation, order, augmentation (default 0)")
    t.add_argument("--threads", metavar="N", type=int, default=None, help="torch threads (default: torch's choice)")
    t.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR (default: a fresh run)")
    add_overwrite_option(t, "RUN_DIR (an earlier run)")
    t.set_defaults(run=run_train)
    path_roles(t, out=OUTPUT_RUN, config=INPUT)


def _add_schedule_options(t: argparse.ArgumentParser) -> None:
    """Epochs, batch, learning rate and its schedule, augmentation, the Adam kernel, the learning curve."""
    t.add_argument(
        "--epochs",
        metavar="N",
        type=int,
        default=None,
        help="passes over the training split (default: CGMNet 16, VoxNet 12)",
    )
    t.add_argument("--batch-size", metavar="N", type=int, default=None, help="frames per step (default 32)")
    t.add_argument("--lr", metavar="LR", type=float, default=None, help="Adam learning rate (default 0.001)")
    t.add_argument(
        "--weight-decay",
        metavar="DECAY",
        type=float,
        default=None,
        help="Adam L2 term (default: CGMNet 1e-4, VoxNet 5e-4)",
    )
    t.add_argument(
        "--lr-schedule",
        default=None,
        choices=("cosine", "constant"),
        help="learning rate per epoch (default cosine: from --lr down to 0)",
    )
    t.add_argument(
        "--shift",
        type=float,
        default=None,
        metavar="FRACTION",
        help="shift augmentation: up to this share of the grid per batch (default 0.05; 0 = off)",
    )
    t.add_argument("--no-hflip", action="store_true", help="no left-right mirror augmentation")
    t.add_argument(
        "--reference-jitter",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="fence-plane CGMNet: move each training frame's fence plane away from the sensor by U(LO, HI) metres "
        "(negative: towards it), so that the network does not take the fit to the centimetre (default 0 0: off)",
    )
    t.add_argument(
        "--ema",
        type=float,
        default=None,
        metavar="DECAY",
        help="keep an exponential moving average of the weights, decay DECAY per step, and save it (default 0: off)",
    )
    t.add_argument(
        "--fused-adam",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Adam as one fused kernel (default; CGMNet steps about 2.5x faster on a CPU); --no-fused-adam: the loop",
    )
    t.add_argument(
        "--eval-train",
        action="store_true",
        help="learning curve: evaluate the whole training split after each epoch (costs a third of an epoch); "
        "default: the mean over the epoch's training batches",
    )


def _add_cgmnet_options(t: argparse.ArgumentParser) -> None:
    """CGMNet's input (depth reference, clamp, floor cells) and its fully connected width."""
    t.add_argument(
        "--depth-reference",
        choices=("sensor", "frame_mean", "fence_plane"),
        default=None,
        help="CGMNet: depth channel from each map's fitted fence plane (default; its ONNX file takes the plane as "
        "a second input), from the sensor (the paper's CGM) or from each map's mean depth",
    )
    _add_switchable(
        t,
        "--depth-clip",
        "CGMNet: no clamp of the depth channel",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="CGMNet: clamp the depth channel to [LO, HI] metres after its reference (default -0.3 0.1 with "
        "fence_plane: heads up to 30 cm out, everything 10 cm behind the face alike; none with the others)",
    )
    _add_switchable(
        t,
        "--floor-slope",
        "CGMNet: measure every cell from the fence plane, floor included",
        type=float,
        metavar="SLOPE",
        help="CGMNet with fence_plane: cells whose local dz/dy is below -SLOPE (the floor and feed on it, seen from "
        "above) read as behind the fence (default 1.3)",
    )
    t.add_argument(
        "--hidden",
        type=int,
        default=None,
        metavar="N",
        help="CGMNet: units of the first fully connected layer (default 1024, the paper's: 135 MB; 32: 4 MB)",
    )
    t.add_argument(
        "--head",
        choices=("fc", "pool"),
        default=None,
        help="CGMNet: what reads the second pool's map, fc: the flattened map into the fully connected layer (the "
        "paper's; a weight per cell, tied to where the training scenes put things); pool: three more convolutions, "
        "then each channel's maximum and mean over the map (wherever the pose puts the head; the shipped model's) "
        "(default fc)",
    )
    t.add_argument(
        "--count-transform",
        choices=("log1p", "occupancy"),
        default=None,
        help="CGMNet on hit counts: what channel 0 reads, log1p: log(1 + hits per cell) (the default); occupancy: 1 "
        "for a cell with a hit, 0 without (the same map from any camera's resolution and range; the shipped model's)",
    )
    t.add_argument(
        "--plane-candidates",
        type=int,
        default=None,
        metavar="N",
        help="CGMNet with fence_plane: planes of the fence-plane vote that are refined and scored, at inference and "
        "on the test split (default 2; 8 finds the fence behind a column, a trough or a person's legs more often; "
        "the shipped model's)",
    )
    t.add_argument(
        "--train-plane-candidates",
        type=int,
        default=None,
        metavar="N",
        help="CGMNet with fence_plane: the same for the training split's references (default: --plane-candidates; "
        "the shipped model trained on 2)",
    )


def _add_switchable(t: argparse.ArgumentParser, option: str, off_help: str, **value: Any) -> None:
    """A recipe value of CGMNet that can be switched off: ``option VALUE`` (``value``: its ``add_argument``
    settings) and ``--no-<name>`` (:data:`SWITCHABLE`), which exclude each other."""
    t.add_argument(option, default=None, **value)
    t.add_argument(f"--no-{option[2:]}", action="store_true", help=off_help)


def _add_eval(cs: argparse._SubParsersAction) -> None:
    e = cs.add_parser("eval", help="accuracy (95 %% interval), Figure 13 confusion matrix, calibration")
    e.add_argument(
        "--checkpoint",
        nargs="+",
        default=None,
        metavar="PATH",
        help="run folders or checkpoint files (default: the shipped model collision/default)",
    )
    e.add_argument("--data", required=True, metavar="DIR", help="a barn data set folder (required)")
    e.add_argument(
        "--split",
        default="test",
        choices=("test", "train", "all"),
        help="frames to evaluate (default test; all: both splits, for a set generated only to evaluate on)",
    )
    e.add_argument("--json", action="store_true", help="print one JSON array")
    e.add_argument(
        "--report", metavar="DIR", help="also write the report (Tables 1-2, Figures 6-13) into DIR (default: no report)"
    )
    e.add_argument(
        "--pose",
        action="store_true",
        help="give a fence-plane CGMNet each frame's sensor pose from the data set (pitch, roll, height above the "
        "floor): the floor is then known, not guessed",
    )
    add_overwrite_option(e, "the --report folder")
    add_engine_option(e)
    e.set_defaults(run=run_eval)
    path_roles(e, checkpoint=INPUT, data=INPUT_TREE, report=OUTPUT_DIR)


def add_pose_options(parser: argparse.ArgumentParser) -> None:
    """``--pitch``, ``--roll``, ``--height``: the sensor's pose, as the robot's kinematics give it."""
    g = parser.add_argument_group("sensor pose (from the robot's kinematics; optional)")
    g.add_argument(
        "--pitch",
        type=float,
        metavar="DEGREES",
        help="sensor pitch, degrees (> 0 looks down; default: none, the floor is guessed)",
    )
    g.add_argument("--roll", type=float, default=0.0, metavar="DEGREES", help="sensor roll, degrees (default 0)")
    g.add_argument(
        "--height",
        type=float,
        metavar="METRES",
        help="sensor height above the floor, metres (default: none, with --pitch)",
    )


def pose_from_args(args: argparse.Namespace) -> SensorPose | None:
    """The pose the options give (None without ``--pitch`` and ``--height``); FreespaceInputError for half a pose."""
    from freespace.grid.pose import SensorPose

    if args.pitch is None and args.height is None:
        return None
    if args.pitch is None or args.height is None:
        raise FreespaceInputError("a sensor pose needs both --pitch and --height (and --roll if the sensor is rolled)")
    return SensorPose(pitch_deg=args.pitch, height_m=args.height, roll_deg=args.roll)


def _add_predict(cs: argparse._SubParsersAction) -> None:
    r = cs.add_parser("predict", help="label and P(collision) per frame, and the nearest intruding point")
    r.add_argument(
        "inputs",
        nargs="*",
        metavar="INPUT",
        help="clouds, depth images or folders of them; or bags: ROS 1 .bag files (RealSense recordings too) and "
        "ROS 2 bag folders, one result per frame",
    )
    r.add_argument(
        "--checkpoint", default=None, metavar="PATH", help="run folder or checkpoint (default: the shipped model)"
    )
    r.add_argument(
        "--json",
        action="store_true",
        help="print one JSON array with an object per frame (bags, --realsense: one JSON object a line, per frame)",
    )
    add_engine_option(r)
    add_depth_options(r, "; else the D435 preset of the frames the checkpoint was trained on (barn data)")
    add_pose_options(r)
    add_bag_options(r)
    r.set_defaults(run=run_predict)
    path_roles(r, inputs=INPUT_CLOUDS, checkpoint=INPUT)


def _add_robustness(cs: argparse._SubParsersAction) -> None:
    from freespace.cli.barn import add_scene_options
    from freespace.eval.robustness import SWEEPS

    s = cs.add_parser(
        "robustness",
        help="accuracy against sensor noise (or fence distance) on freshly generated frames, one data set per level",
    )
    s.add_argument(
        "--checkpoint", required=True, nargs="+", metavar="PATH", help="run folders or checkpoint files (required)"
    )
    s.add_argument(
        "--sweep",
        default="subpixel",
        choices=tuple(SWEEPS),
        help="the setting fixed at each level (default subpixel: the D435 depth noise)",
    )
    s.add_argument(
        "--levels",
        type=float,
        nargs="+",
        default=[0.05, 0.1, 0.2, 0.3],
        metavar="VALUE",
        help="values of the setting (default 0.05 0.1 0.2 0.3; training draws subpixel in 0.05..0.1)",
    )
    s.add_argument("--per-class", type=int, default=100, metavar="N", help="frames per class per level (default 100)")
    add_seed_option(s, "seed of the first level's frames, level k: SEED + k (default 90000)", default=90_000)
    s.add_argument("--workers", type=int, default=1, metavar="N", help="processes generating frames (default 1)")
    s.add_argument(
        "--out", metavar="DIR", help="also write robustness.md and robustness.json into DIR (default: print only)"
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    add_overwrite_option(s, "the --out folder")
    add_scene_options(s)
    s.set_defaults(run=run_robustness)
    path_roles(s, checkpoint=INPUT, out=OUTPUT_DIR)


def run_train(args: argparse.Namespace) -> int:
    from freespace.train.classifier import subnormals_flushed

    with subnormals_flushed():  # before torch starts its worker threads, so that they flush too
        return _run_train(args)


def _refused_train_options(args: argparse.Namespace, file_recipe: dict) -> str | None:
    """Why the training options do not go together (CGMNet's options for another model, a flag and its
    negation), or None."""
    if args.model != "cgmnet" and args.hidden is not None:
        return f"--hidden is CGMNet's option; {args.model} has no such layer"
    if args.model != "cgmnet" and args.head is not None:
        return f"--head is CGMNet's option; {args.model} has no such layer"
    if args.model != "cgmnet" and args.count_transform is not None:
        return f"--count-transform is CGMNet's option; {args.model} reads no hit counts"
    from freespace.models.cgmnet import MAX_PLANE_CANDIDATES

    for option in ("plane_candidates", "train_plane_candidates"):
        value, flag = getattr(args, option), "--" + option.replace("_", "-")
        if value is not None and args.model != "cgmnet":
            return f"{flag} is CGMNet's option; {args.model} fits no fence plane"
        if value is not None and not 1 <= value <= MAX_PLANE_CANDIDATES:
            return f"{flag} must be in [1, {MAX_PLANE_CANDIDATES}], got {value}"
    depth_options = (args.depth_reference, args.depth_clip, args.floor_slope)
    if args.model != "cgmnet" and (
        any(v is not None for v in depth_options) or args.no_depth_clip or args.no_floor_slope or file_recipe
    ):
        return (
            f"--depth-reference, --depth-clip and --floor-slope are CGMNet's options; {args.model} has no depth channel"
        )
    for name in SWITCHABLE:
        if getattr(args, name) is not None and getattr(args, f"no_{name}"):
            option = name.replace("_", "-")
            return f"--{option} and --no-{option} exclude each other"
    return None


def _switchable(args: argparse.Namespace, name: str, file_recipe: dict, auto: Any) -> Any:
    """A :data:`SWITCHABLE` recipe value: None with ``--no-<name>``, else the flag's (a tuple of several), else
    the config file's, else ``auto``."""
    if getattr(args, f"no_{name}"):
        return None
    value = getattr(args, name)
    if value is None:
        return file_recipe.get(name, auto)
    return tuple(value) if isinstance(value, list) else value


def _train_flags(args: argparse.Namespace) -> dict:
    """TrainConfig fields the flags give (None: not given)."""
    return {
        "epochs": args.epochs,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "seed": args.seed,
        "threads": args.threads,
        "weight_decay": args.weight_decay,
        "hflip": False if args.no_hflip else None,
        "fused_adam": args.fused_adam,
        "lr_schedule": args.lr_schedule,
        "shift": args.shift,
        "eval_train": True if args.eval_train else None,
        "ema": args.ema,
        "reference_jitter": None if args.reference_jitter is None else tuple(args.reference_jitter),
    }


def _run_train(args: argparse.Namespace) -> int:
    from freespace.cli.options import refuse_repeated_folders
    from freespace.io.barn import concat_barn_datasets, load_barn_dataset
    from freespace.io.configfile import read_config_file
    from freespace.train.classifier import TrainConfig
    from freespace.train.collision import AUTO, read_collision_config, resolve_recipe, train_collision_model
    from freespace.train.engine import check_run_folder

    if args.model != "rule" or not args.resume:  # a rule has nothing to resume: train_collision_model says so
        check_run_folder(Path(args.out), args.resume, args.overwrite)  # before the data loads
    settings, file_recipe = {}, {}
    if args.config:
        settings, file_recipe = read_collision_config(read_config_file(args.config, "training config"), args.config)
    refused = _refused_train_options(args, file_recipe)
    if refused:
        error(refused)
        return EXIT_USAGE
    settings.update({k: v for k, v in _train_flags(args).items() if v is not None})  # a flag wins over the file
    recipe = resolve_recipe(
        args.model,
        args.out,
        resume=args.resume,
        epochs=settings.pop("epochs", None),
        weight_decay=settings.pop("weight_decay", None),
        depth_reference=args.depth_reference or file_recipe.get("depth_reference"),
        depth_clip=_switchable(args, "depth_clip", file_recipe, AUTO),
        floor_slope=_switchable(args, "floor_slope", file_recipe, AUTO),
    )
    if args.reference_jitter is not None and recipe.get("depth_reference") != "fence_plane":  # a resumed run's too
        error("--reference-jitter moves the fence plane a fence-plane CGMNet reads; this model reads none")
        return EXIT_USAGE
    roots = [Path(d) for d in args.data]
    refuse_repeated_folders(roots)
    data = concat_barn_datasets([load_barn_dataset(r) for r in roots])
    config = TrainConfig.from_dict(
        {**settings, "epochs": recipe["epochs"], "weight_decay": recipe["weight_decay"]}, args.config
    )
    history = train_collision_model(
        args.model,
        data,
        args.out,
        config,
        resume=args.resume,
        log=lambda line: print(line, file=sys.stderr, flush=True),
        depth_reference=recipe.get("depth_reference"),
        depth_clip=recipe.get("depth_clip", AUTO),
        floor_slope=recipe.get("floor_slope", AUTO),
        hidden=args.hidden,
        count_transform=args.count_transform,
        overwrite=args.overwrite,
        plane_candidates=args.plane_candidates,
        train_plane_candidates=args.train_plane_candidates,
        head=args.head,
    )
    if history is None:
        print(f"rule tuned on the training split -> {Path(args.out) / 'rule.json'}")
    else:
        print(
            f"{args.model}: {history.epoch[-1]} epochs, test accuracy {100 * history.test_accuracy[-1]:.1f} %, "
            f"checkpoint in {args.out}/"
        )
    return EXIT_OK


def run_eval(args: argparse.Namespace) -> int:
    from freespace.eval.collision import evaluate
    from freespace.eval.metrics import markdown_confusion
    from freespace.io.barn import load_barn_dataset
    from freespace.predict.collision import load_collision_model

    data = load_barn_dataset(args.data)
    split = data.split(args.split)
    results, models = [], {}
    for path in args.checkpoint or [checkpoint_or_shipped(None, DEFAULT_COLLISION_MODEL)]:
        model = load_collision_model(path, engine=args.engine)
        name = model.kind if model.kind not in models else f"{model.kind} ({path})"
        models[name] = model
        results.append(evaluate(model, split, name=name, pose=args.pose))
    if args.report:
        from freespace.eval.report_collision import write_report

        view = data if args.split == "test" else replace(data, test=split)  # the report shows what was evaluated
        where = {"test": "test split", "train": "training split", "all": "whole set (test and training splits)"}
        with staged_output(args.report, args.overwrite) as folder:  # the report appears whole, or not at all
            report = write_report(folder, view, models, {r.name: r for r in results}, split_name=where[args.split])
        print(f"report: {Path(args.report) / report.relative_to(folder)}", file=sys.stderr)
    if args.json:
        print(json.dumps([r.to_dict() for r in results]))
        return EXIT_OK
    for r in results:
        print(f"{r.name}: accuracy {r.accuracy}, ECE {r.ece:.3f}, {1000 * r.seconds_per_frame:.2f} ms/frame")
        print(markdown_confusion(r.confusion))
    return EXIT_OK


def run_predict(args: argparse.Namespace) -> int:
    from freespace.cli.cgm import _depth_encoding
    from freespace.cli.streams import collision_result, predict_streams, split_bags
    from freespace.io import DEPTH_SUFFIXES, intrinsics_sidecar, read_points
    from freespace.predict.collision import load_collision_model, same_camera_preset, trained_sensor

    bags, files = split_bags(args)
    if files and (bags or args.realsense is not None):
        raise FreespaceInputError(f"give bags (or --realsense) or files, not both in one call: {files[0]}")
    model = load_collision_model(checkpoint_or_shipped(args.checkpoint, DEFAULT_COLLISION_MODEL), engine=args.engine)
    pose = pose_from_args(args)
    if not files:
        return predict_streams(args, bags, model, pose)  # a result per frame, as the frames come
    sensor, noted = trained_sensor(model.info), False
    rows, failed = [], 0
    for path in expand_inputs(files):
        try:
            intrinsics = args.intrinsics
            # a RealSense CSV without intrinsics reads as the D435 preset of its own size, whatever the model
            raw_image = path.suffix.lower() in DEPTH_SUFFIXES and path.suffix.lower() != ".csv"
            if intrinsics is None and sensor and raw_image and not intrinsics_sidecar(path):
                intrinsics = same_camera_preset(sensor, path)  # the camera the model's frames came from
                if not noted:
                    print(
                        "freespace: note: depth images without intrinsics are read as frames of the camera this "
                        f"model was trained on ({sensor}, or its preset of the image's size; --intrinsics to "
                        "choose)",
                        file=sys.stderr,
                    )
                    noted = True
            cloud = read_points(path, intrinsics=intrinsics, depth_encoding=_depth_encoding(args))
            if cloud.frame == "kitti_velodyne":
                raise FreespaceInputError("a KITTI LiDAR cloud is not a depth-camera frame of the fence", path)
            p, hit = collision_result(model, cloud.points, pose)
        except FreespaceError as exc:
            input_failed(path, exc)
            failed += 1
            continue
        rows.append(
            {
                "path": str(path),
                "label": "collision" if p >= 0.5 else "no_collision",
                "probability": p,
                "nearest": None if hit is None else hit.to_dict(),
            }
        )
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            near = r["nearest"]
            where = (
                ""
                if near is None
                else (
                    f", nearest intruding point x {near['x']:+.3f} y {near['y']:+.3f} "
                    f"z {near['z']:.3f} m ({near['distance']:.3f} m away)"
                )
            )
            print(f"{r['path']}: {r['label']} (P(collision) {r['probability']:.3f}){where}")
    return EXIT_USAGE if failed else EXIT_OK


def run_robustness(args: argparse.Namespace) -> int:
    from freespace.cli.barn import scene_config
    from freespace.core.atomic import atomic_write
    from freespace.eval.robustness import markdown_sweep, sweep
    from freespace.predict.collision import load_collision_model

    models = {}
    for path in args.checkpoint:
        model = load_collision_model(path)
        card = (model.info.get("metadata") or {}).get("data_card") or {}
        if card.get("seed") is not None and int(card["seed"]) in range(args.seed, args.seed + len(args.levels)):
            raise FreespaceInputError(
                f"--seed {args.seed} overlaps the seed {card['seed']} of the data this model "
                "was trained on; choose another",
                path,
            )
        models[model.kind if model.kind not in models else f"{model.kind} ({path})"] = model
    rows = sweep(
        models,
        args.sweep,
        args.levels,
        args.per_class,
        args.seed,
        config=scene_config(args),
        workers=args.workers,
        log=lambda line: print(line, file=sys.stderr, flush=True),
    )
    table = markdown_sweep(args.sweep, rows)
    result = {"sweep": args.sweep, "per_class": args.per_class, "seed": args.seed, "rows": [r.to_dict() for r in rows]}
    if args.out:
        with staged_output(args.out, args.overwrite) as out:  # both files appear together, or neither
            with atomic_write(out / "robustness.md") as tmp:
                tmp.write_text(f"# Robustness: accuracy against {args.sweep}\n\n{table}\n", encoding="utf-8")
            with atomic_write(out / "robustness.json") as tmp:
                tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(result) if args.json else table)
    return EXIT_OK
