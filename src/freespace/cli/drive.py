"""``freespace drive train | eval | segment | generate``: drivable-space segmentation of road images (DeepLabV3+).

Training configs are TOML or JSON files with :class:`~freespace.train.segmentation.SegTrainConfig`'s fields (a
``[model]`` table for the network); without ``--config`` the built-in default trains (MobileNetV2 1.0, output
stride 16, 360 x 640 frames). Under ``torchrun`` the same ``train`` command runs data-parallel on every process.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import sys
import tomllib
from pathlib import Path

from freespace.cli import EXIT_OK, EXIT_USAGE, error
from freespace.core.errors import FreespaceError, FreespaceInputError

FORMATS = ("bdd100k", "kitti", "cityscapes")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".tif", ".tiff", ".webp")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("drive", help="drivable-space segmentation of road images: train, evaluate, segment, generate")
    ds = p.add_subparsers(dest="drive_command", metavar="SUBCOMMAND")
    ds.required = True

    t = ds.add_parser("train", help="train DeepLabV3+ on a road data set (resumable; data-parallel under torchrun)")
    t.add_argument("--config", metavar="FILE", help="training config, .toml or .json (default: the built-in one)")
    t.add_argument("--data", required=True, metavar="DIR", help="the data set's root folder")
    t.add_argument("--format", default="bdd100k", choices=FORMATS, help="data set layout (default bdd100k)")
    t.add_argument("--split", default="train", help="training split (default train)")
    t.add_argument(
        "--val-split",
        default="val",
        help="split scored at the end when the data set has it (default val; KITTI road has none)",
    )
    t.add_argument("--no-val", action="store_true", help="do not score a validation split")
    t.add_argument("--out", required=True, metavar="RUN_DIR", help="the checkpoint lands here")
    t.add_argument("--init", metavar="CKPT", help="start from this local checkpoint (fine-tuning, same classes)")
    t.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR exactly")
    t.add_argument("--iterations", type=int, metavar="N", help="SGD steps (overrides the config's iterations/epochs)")
    t.add_argument("--batch-size", type=int, metavar="B", help="global batch (overrides the config)")
    t.add_argument("--seed", type=int, metavar="S", help="overrides the config's seed")
    t.add_argument("--workers", type=int, metavar="W", help="DataLoader workers (overrides the config)")
    t.add_argument("--threads", type=int, metavar="T", help="torch CPU threads per process (default: torch's choice)")
    t.add_argument("--device", metavar="DEV", help="cpu, cuda or cuda:N (default: cuda when there is one)")
    t.set_defaults(run=run_train)

    e = ds.add_parser("eval", help="per-class IoU, mIoU, pixel accuracy, binary drivable IoU, per condition, frames/s")
    e.add_argument("--checkpoint", required=True, metavar="PATH", help="run folder or checkpoint file")
    e.add_argument("--data", required=True, metavar="DIR", help="the data set's root folder")
    e.add_argument("--format", default="bdd100k", choices=FORMATS, help="data set layout (default bdd100k)")
    e.add_argument("--split", default="val", help="split to score (default val)")
    e.add_argument("--limit", type=int, metavar="N", help="only the first N frames")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--report", metavar="DIR", help="also write report.json, report.md and overlay pictures into DIR")
    e.add_argument("--overlays", type=int, default=4, metavar="N", help="overlay pictures in the report (default 4)")
    e.add_argument("--device", metavar="DEV", help="cpu, cuda or cuda:N (default: cuda when there is one)")
    e.add_argument("--threads", type=int, metavar="T", help="torch CPU threads (default: torch's choice)")
    e.set_defaults(run=run_eval)

    s = ds.add_parser("segment", help="class map and overlay of each image, at the image's size")
    s.add_argument("images", nargs="+", metavar="IMAGE", help="road images (or folders of them)")
    s.add_argument("--checkpoint", required=True, metavar="PATH", help="run folder or checkpoint file")
    s.add_argument(
        "--out", required=True, metavar="DIR", help="<stem>.png (class ids) and <stem>_overlay.png land here"
    )
    s.add_argument("--device", metavar="DEV", help="cpu, cuda or cuda:N (default: cuda when there is one)")
    s.add_argument("--threads", type=int, metavar="T", help="torch CPU threads (default: torch's choice)")
    s.set_defaults(run=run_segment)

    g = ds.add_parser("generate", help="simulated road frames with drivable labels, in the BDD100K 2018 layout")
    g.add_argument("--n", required=True, type=int, metavar="N", help="number of frames")
    g.add_argument("--out", required=True, metavar="DIR", help="the data set's root folder")
    g.add_argument("--seed", type=int, default=0, metavar="S")
    g.add_argument("--val-fraction", type=float, default=0.1, metavar="F", help="share of frames in val (0.1)")
    g.add_argument("--workers", type=int, default=1, metavar="W", help="processes rendering frames")
    g.add_argument("--width", type=int, metavar="PX", help="image width (default: the simulator's)")
    g.add_argument("--height", type=int, metavar="PX", help="image height (default: the simulator's)")
    g.set_defaults(run=run_generate)


# --------------------------------------------------------------------------------------------------- helpers


def load_train_config(path: str | Path):
    """A :class:`SegTrainConfig` from a ``.toml`` or ``.json`` file; errors name the file."""
    from freespace.train.segmentation import SegTrainConfig

    p = Path(path)
    if p.suffix.lower() not in (".toml", ".json"):
        raise FreespaceInputError("a training config is a .toml or .json file", p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise FreespaceInputError(f"cannot read the training config ({exc.strerror or exc})", p) from exc
    except UnicodeDecodeError as exc:
        raise FreespaceInputError(f"the training config is not UTF-8 text ({exc})", p) from exc
    try:
        data = tomllib.loads(text) if p.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise FreespaceInputError(f"not valid {p.suffix[1:].upper()}: {exc}", p) from exc
    return SegTrainConfig.from_dict(data, p)


def _positive(name: str, value: int | None, lo: int = 1) -> None:
    if value is not None and value < lo:
        raise FreespaceInputError(f"{name} must be >= {lo}, got {value}")


def _has_split(root: Path, fmt: str, split: str) -> bool:
    """Whether a data set folder has images of a split (KITTI road has only 'training', with labels)."""
    if fmt == "bdd100k":
        return (root / "images" / "100k" / split).is_dir()
    if fmt == "cityscapes":
        return (root / "leftImg8bit" / split).is_dir()
    return False


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _eval_device(args: argparse.Namespace):
    """The device of ``--device`` (after ``--threads``, which sets torch's CPU threads)."""
    import torch

    from freespace.train.segmentation import resolve_device

    _positive("--threads", args.threads)
    if args.threads:
        torch.set_num_threads(args.threads)
    return resolve_device(args.device)


# --------------------------------------------------------------------------------------------------- commands


def run_train(args: argparse.Namespace) -> int:
    import torch

    from freespace.drive import get_scheme, load_road_dataset
    from freespace.train.segmentation import SegTrainConfig, distributed_env, train_segmentation

    config = load_train_config(args.config) if args.config else SegTrainConfig()
    for name in ("iterations", "batch_size", "threads"):
        _positive(f"--{name.replace('_', '-')}", getattr(args, name))
    _positive("--workers", args.workers, 0)
    _positive("--seed", args.seed, 0)
    changes = {}
    if args.iterations is not None:
        changes.update(iterations=args.iterations, epochs=None)
    if args.batch_size is not None:
        changes["batch_size"] = args.batch_size
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.workers is not None:
        changes["workers"] = args.workers
    config = dataclasses.replace(config, **changes)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.init is not None and not Path(args.init).exists():
        raise FreespaceInputError("--init checkpoint not found", args.init)

    scheme = get_scheme(config.scheme)
    root = Path(args.data)
    train = load_road_dataset(root, args.format, args.split, scheme)
    val = None
    if not args.no_val and _has_split(root, args.format, args.val_split):
        val = load_road_dataset(root, args.format, args.val_split, scheme)
    env = distributed_env()
    log = _stderr if env.is_main else None
    if log is not None and val is None and not args.no_val:
        log(f"no {args.val_split!r} split in {root}: the checkpoint records the training loss only")
    metadata = {
        "data": {
            "root": str(root),
            "format": args.format,
            "split": args.split,
            "frames": len(train),
            "val_split": None if val is None else args.val_split,
            "val_frames": 0 if val is None else len(val),
        },
        "config_file": args.config,
    }
    result = train_segmentation(
        train,
        config,
        args.out,
        val=val,
        resume=args.resume,
        init=args.init,
        device=args.device,
        metadata=metadata,
        log=log,
    )
    if env.is_main:
        val_metrics = result.metrics.get("val") or {}
        miou = val_metrics.get("miou")
        score = "" if miou is None else f", val mIoU {100 * miou:.1f} %"
        loss = result.metrics.get("train_loss")
        loss_text = "" if loss is None else f", loss {loss:.4f}"
        print(
            f"deeplabv3plus: {result.iteration}/{result.max_iterations} iterations{loss_text}{score}, "
            f"checkpoint in {args.out}/"
        )
    return EXIT_OK


def run_eval(args: argparse.Namespace) -> int:
    from freespace.drive import load_road_dataset
    from freespace.eval.segmentation import evaluate_segmentation, load_segmenter

    _positive("--limit", args.limit)
    _positive("--overlays", args.overlays, 0)
    segmenter = load_segmenter(args.checkpoint, device=_eval_device(args))
    data = load_road_dataset(args.data, args.format, args.split, segmenter.scheme)
    result = evaluate_segmentation(
        segmenter,
        data,
        report_dir=args.report,
        overlays=args.overlays if args.report else 0,
        limit=args.limit,
        log=None if args.json else _stderr,
    )
    if args.report:
        _stderr(f"report: {Path(args.report) / 'report.md'}")
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(result.to_text())
    return EXIT_OK


def _expand_images(items: list[str]) -> list[Path]:
    paths: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            paths.extend(sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES))
        else:
            paths.append(p)
    return paths


def run_segment(args: argparse.Namespace) -> int:
    from freespace.core.atomic import atomic_write
    from freespace.drive import overlay, read_rgb
    from freespace.eval.segmentation import load_segmenter, png_bytes

    segmenter = load_segmenter(args.checkpoint, device=_eval_device(args))
    out = Path(args.out)
    failed, done, stems = 0, 0, set()
    for path in _expand_images(args.images):
        try:
            if path.stem in stems:
                raise FreespaceInputError(f"another input is also named {path.stem!r}; its outputs would collide", path)
            targets = (out / f"{path.stem}.png", out / f"{path.stem}_overlay.png")
            if any(t.resolve() == path.resolve() for t in targets):
                raise FreespaceInputError("the output would overwrite this input; choose another --out", path)
            image = read_rgb(path)
            classes = segmenter.segment(image)  # (H, W) uint8, the image's size
            blobs = (png_bytes(classes), png_bytes(overlay(image, classes, segmenter.scheme)))
        except FreespaceError as exc:
            message = str(exc)
            error(message if str(path) in message else f"{path}: {message}")
            failed += 1
            continue
        stems.add(path.stem)
        for target, blob in zip(targets, blobs, strict=True):
            with atomic_write(target) as tmp:
                tmp.write_bytes(blob)
        done += 1
        print(f"{path}: {targets[0]} ({image.shape[1]} x {image.shape[0]}), {targets[1].name}")
    if done == 0 and failed == 0:
        raise FreespaceInputError("no images found", " ".join(args.images))
    return EXIT_USAGE if failed else EXIT_OK


def run_generate(args: argparse.Namespace) -> int:
    _positive("--n", args.n)
    _positive("--workers", args.workers)
    _positive("--width", args.width)
    _positive("--height", args.height)
    _positive("--seed", args.seed, 0)
    if not 0.0 <= args.val_fraction < 1.0:
        raise FreespaceInputError(f"--val-fraction must be in [0, 1), got {args.val_fraction}")
    try:
        road_dataset = importlib.import_module("freespace.synth.road_dataset")
    except ImportError as exc:
        raise FreespaceError(f"the road simulator is not available (freespace.synth.road_dataset: {exc})") from exc
    kwargs = {"val_fraction": args.val_fraction, "workers": args.workers, "progress": True}
    sizes = {k: v for k, v in (("width", args.width), ("height", args.height)) if v is not None}
    if sizes:
        config_cls = getattr(road_dataset, "RoadConfig", None)
        if config_cls is None:
            try:
                config_cls = importlib.import_module("freespace.synth.road_scene").RoadConfig
            except (ImportError, AttributeError) as exc:
                raise FreespaceError(
                    f"the road simulator has no RoadConfig to set --width / --height on: {exc}"
                ) from exc
        try:
            kwargs["config"] = dataclasses.replace(config_cls(), **sizes)
        except TypeError as exc:
            raise FreespaceError(f"the road simulator's RoadConfig takes no {sorted(sizes)}: {exc}") from exc
    root = road_dataset.generate_road_dataset(Path(args.out), args.n, args.seed, **kwargs)
    print(f"{args.n} road frames (seed {args.seed}) in {root}")
    return EXIT_OK
