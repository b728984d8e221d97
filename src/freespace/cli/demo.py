"""``freespace demo``: the main job on built-in data, end to end.

1. Collision Grid Maps of generated D435 frames of a feed fence (with and without a cow's head through it,
   single frames and fused over several frames) and of real RGB-D frames from the sample data
   (``../shared/data/rgbd``, when present), each saved with its picture, plus a table of bytes per frame.
2. The collision slice on a reduced data set: generate barn frames, train CGMNet and VoxNet, tune the geometric
   rule, evaluate all three on held-out frames and write the report (``collision/report/report.md``).
   ``--full`` runs the paper-sized reproduction instead (2000 frames per class).
3. The drive slice (``drive/``; ``--skip-drive`` leaves it out): simulate road frames in the BDD100K layout
   (``--drive-frames``, 1 in 7 for validation, at ``--drive-size``), train the light DeepLabV3+ (the
   ``deeplabv3plus_light`` variant of :data:`~freespace.models.variants.VARIANTS`) for ``--drive-iterations`` seeded
   iterations, score it on the simulated validation frames (per-class IoU, mIoU, binary drivable IoU, per condition;
   overlays in ``drive/report/``) and measure the free distance ahead of one validation frame with the simulator's
   calibration (``drive/measure_<frame>.png``, beside the same measurement on its labels). When the real BDD100K sample
   is there (``bdd100k/`` in the sample data), the shipped real-road model (``weights/drive/default``,
   :mod:`freespace.models.variants`) segments and measures those frames, with the assumed dashcam
   :meth:`~freespace.geometry.camera.RoadCamera.bdd_default` (``drive/bdd/``: scores, 4 overlays, a measurement picture
   per frame); it never trained on them.
   ``drive/summary.json`` holds every score and measurement. Default size: 56 frames at 320 x 180 and 150
   iterations of batch 8, about 2 minutes on 2 idle cores; ``--full``: 700 frames at 640 x 360 and 2000
   iterations (a checkpoint at the real input size, hours on 2 cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from freespace.cli import EXIT_OK
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.grid import FusedCGM, GridSpec, LogOddsConfig, depth_to_cgm, save_cgm
from freespace.grid.storage import SUFFIX, encode_cgm

if TYPE_CHECKING:
    from freespace.eval.segmentation import SegEvalResult
    from freespace.geometry import RoadCamera
    from freespace.predict.segmentation import Segmenter

#: Grid for room-sized RGB-D frames (the real samples are 2-4 m away, beyond the paper's 2 m grid).
ROOM_SPEC = GridSpec(x_min=-2.0, x_max=2.0, y_min=-1.5, y_max=1.5, z_min=0.0, z_max=5.0, resolution=0.02)


@dataclasses.dataclass(frozen=True)
class DriveSize:
    """How big the drive slice is.

    Attributes:
        frames: simulated frames, >= 2; one in seven (at least one) are the validation split.
        width, height: image size of the simulated frames and the model's input, pixels.
        iterations: SGD steps of the training (batch ``batch``).
        batch: crops per step.
    """

    frames: int = 56
    width: int = 320
    height: int = 180
    iterations: int = 150
    batch: int = 8


#: The drive slice's default: 48 training and 8 validation frames at 320 x 180, 150 steps of batch 8: about
#: 2 minutes on 2 idle cores (5 to 10 s to simulate, 100 s to train, 6 s to score and draw, measured once).
DRIVE_DEFAULT = DriveSize()
#: ``--full``: 600 training and 100 validation frames at 640 x 360 (the light model's real input size), 2000 steps:
#: about 1.5 hours on 2 cores (4x the default's pixels: 2 to 3 s a step), minutes on a GPU.
DRIVE_FULL = DriveSize(frames=700, width=640, height=360, iterations=2000, batch=8)
#: Learning rate of the short drive training (DeepLab's 0.01 is for 30 000 steps from ImageNet weights). At the
#: default size 0.05 reached 39 % mIoU on the 8 validation frames, 0.02 36 %, 0.1 38 %; 200 steps, or batch 4 for
#: 300 steps, did no better (38 %, 37 %): differences of that size are noise on 8 frames.
DRIVE_LR = 0.05
#: Share of the bottom rows skipped as the car's hood in the BDD100K sample: the hood and dashboard cover the bottom
#: 10 to 25 % of its frames and are labelled background, which would end the free space a few metres ahead. With
#: the assumed camera (1.3 m high, level) the nearest ground seen is then about 7 m ahead.
BDD_HOOD_FRACTION = 0.25
#: Rows the simulated frame's hood mask grows upwards before measuring (one cell of the decoder's stride-4 map).
HOOD_MARGIN_PX = 4


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job on built-in data: CGMs of generated and real frames, pictures")
    p.add_argument("--out", default="demo_out", metavar="DIR", help="output folder (default demo_out)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generated scenes")
    p.add_argument("--data", metavar="DIR", help="sample data folder (default: ../shared/data if found)")
    p.add_argument("--per-class", type=int, default=150, metavar="N", help="barn frames per class (default 150)")
    p.add_argument("--epochs", type=int, default=8, metavar="N", help="training epochs (default 8)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="processes generating frames (default 2)")
    p.add_argument(
        "--full",
        action="store_true",
        help="the paper-sized run: 2000 frames per class, each model's default epochs (CGMNet 16, VoxNet 12); "
        "drive slice 700 frames at 640x360, 2000 "
        "iterations (the --drive-* sizes are then ignored)",
    )
    d = DRIVE_DEFAULT
    p.add_argument("--skip-drive", action="store_true", help="leave out the drive slice (road segmentation)")
    p.add_argument(
        "--drive-frames", type=int, default=d.frames, metavar="N", help=f"simulated road frames (default {d.frames})"
    )
    p.add_argument(
        "--drive-size",
        type=_size,
        default=(d.width, d.height),
        metavar="WxH",
        help=f"road frame and model input size (default {d.width}x{d.height})",
    )
    p.add_argument(
        "--drive-iterations",
        type=int,
        default=d.iterations,
        metavar="N",
        help=f"training steps of the drive model (default {d.iterations})",
    )
    p.add_argument(
        "--drive-batch", type=int, default=d.batch, metavar="N", help=f"crops per training step (default {d.batch})"
    )
    p.set_defaults(run=run)


def _size(text: str) -> tuple[int, int]:
    """``"320x180"`` -> (320, 180)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 320x180, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"the road frames need at least 16 x 16 pixels, got {text!r}")
    return w, h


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


def collision_slice(out: Path, seed: int, per_class: int, epochs: int | None, workers: int) -> list[str]:
    """Generate, train, evaluate and report; returns the lines of the summary table.

    Each model trains with ``freespace collision train``'s defaults (:data:`freespace.train.collision.RECIPES`),
    ``epochs`` (None: the model's default) and ``seed``.
    """
    from freespace.eval.collision import evaluate
    from freespace.eval.report_collision import write_report
    from freespace.io.barn import load_barn_dataset
    from freespace.predict.collision import load_collision_model
    from freespace.synth.barn_dataset import generate_barn_dataset
    from freespace.train.classifier import TrainConfig
    from freespace.train.collision import resolve_recipe, train_collision_model

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = load_barn_dataset(generate_barn_dataset(out / "data", per_class, seed, workers=workers))
    print(
        f"barn data set: {len(data.train)} training and {len(data.test)} test frames ({time.perf_counter() - t0:.0f} s)"
    )
    models, evaluations = {}, {}
    for kind in ("cgmnet", "voxnet", "rule"):
        t0 = time.perf_counter()
        recipe = resolve_recipe(kind, epochs=epochs)
        config = TrainConfig(epochs=recipe["epochs"], weight_decay=recipe["weight_decay"], seed=seed)
        train_collision_model(kind, data, out / kind, config, log=None)
        models[kind] = load_collision_model(out / kind)
        evaluations[kind] = evaluate(models[kind], data.test, name=kind)
        print(f"{kind}: trained in {time.perf_counter() - t0:.0f} s, test accuracy {evaluations[kind].accuracy}")
        if kind == "cgmnet":  # the real-time path: the C++ kernel, FC 1 in int8, one map at a time
            fast = evaluate(load_collision_model(out / kind, engine="native-int8"), data.test, name=kind)
            print(
                f"cgmnet, C++ kernel with int8 FC 1 (collision predict --engine native-int8): test accuracy "
                f"{fast.accuracy}, {1e3 * fast.seconds_per_frame:.1f} ms a map (plane fit included, CGM build not)"
            )
    report = write_report(out / "report", data, models, evaluations)
    return [f"collision report: {report}"]


def _write(path: Path, data: bytes) -> Path:
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)
    return path


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}"


def _scores(result: SegEvalResult) -> dict[str, Any]:
    """A SegEvalResult's scores without what changes from run to run (frames/s, the overlay paths)."""
    skip = ("confusion", "frames_per_second", "overlays")
    return {k: v for k, v in result.to_dict().items() if k not in skip}


def _score_rows(label: str, summary: dict[str, Any]) -> list[tuple[str, int, dict[str, Any]]]:
    """(row label, frames, scores) of a data set and of each of its conditions."""
    rows = [(label, summary["frames"], summary)]
    rows += [(f"  {tag}", c["frames"], c) for tag, c in summary["conditions"].items()]
    return rows


def _score_table(rows: list[tuple[str, int, dict[str, Any]]], classes: tuple[str, ...]) -> list[str]:
    """The summary table: frames, mIoU, binary drivable IoU and per-class IoU (percent) per row."""
    head = f"{'':<20}{'frames':>7}{'mIoU %':>8}{'drivable IoU %':>16}" + "".join(f"{c + ' %':>15}" for c in classes)
    lines = [head]
    for label, frames, c in rows:
        lines.append(
            f"{label:<20}{frames:>7}{_pct(c['miou']):>8}{_pct(c['binary_drivable_iou']):>16}"
            + "".join(f"{_pct(c['iou'][name]):>15}" for name in classes)
        )
    return lines


def _measure(
    segmenter: Segmenter,
    image: np.ndarray,
    labels: np.ndarray,
    camera: RoadCamera,
    *,
    draw_labels: bool,
    **options: Any,
) -> dict[str, dict[str, Any]]:
    """Free space measured on the model's class map and on the labels (metres, ``measure_free_space``'s record).

    Args:
        segmenter: the model.
        image: (H, W, 3) uint8 RGB at the camera's size.
        labels: (H, W) uint8 ids of the segmenter's scheme (its ignore index counts as not free).
        camera: the road camera.
        draw_labels: also draw the labels' measurement (the prediction's is always drawn).
        options: for :func:`~freespace.predict.measure.measure_free_space` (``ignore_mask``, ``bottom_ignore_rows``).

    Returns:
        ``{"prediction": {"record", "picture"}, "labels": {"record"[, "picture"]}}``; pictures (H, W, 3) uint8.
    """
    from freespace.drive import SCHEMES
    from freespace.predict.measure import draw_measurement, measure_free_space, standard_class_map

    out: dict[str, dict[str, Any]] = {}
    for key, ids in (("prediction", segmenter.segment(image)), ("labels", labels)):
        class_map, ego = standard_class_map(ids, segmenter.scheme)
        measurement = measure_free_space(class_map, camera, ego_available=ego, **options)
        out[key] = {"record": measurement.to_dict()}
        if key == "prediction" or draw_labels:
            scheme = SCHEMES["default"] if ego else SCHEMES["binary"]
            out[key]["picture"] = draw_measurement(image, class_map, measurement, camera, scheme)
    return out


def _ahead(record: dict[str, Any]) -> str:
    from freespace.predict.measure import format_free_ahead

    return format_free_ahead(record["free_ahead_m"], record["free_ahead_ended"])


def check_drive_size(size: DriveSize) -> DriveSize:
    """``size`` when the drive slice can run it.

    Raises:
        FreespaceInputError: fewer than 2 frames, iterations or batch below 1, an image side below 16 pixels.
    """
    if size.frames < 2:
        raise FreespaceInputError(f"--drive-frames must be at least 2 (training and validation), got {size.frames}")
    for name, value in (("--drive-iterations", size.iterations), ("--drive-batch", size.batch)):
        if value < 1:
            raise FreespaceInputError(f"{name} must be at least 1, got {value}")
    if min(size.width, size.height) < 16:
        raise FreespaceInputError(f"--drive-size must be at least 16x16 pixels, got {size.width}x{size.height}")
    return size


def drive_slice(out: Path, seed: int, size: DriveSize, workers: int, data: Path | None) -> list[str]:
    """Simulate road frames, train the light DeepLabV3+, score it, measure free space; returns summary lines.

    Args:
        out: the slice's folder (``data/``, ``model/``, ``report/``, ``measure_*``, ``bdd/``).
        seed: seeds the simulated frames and the training (same seed, same pictures).
        size: frames, image size, iterations and batch.
        workers: processes simulating frames.
        data: the sample data folder (its ``bdd100k/`` is segmented and measured when present), or None.

    Raises:
        FreespaceInputError: a size :func:`check_drive_size` refuses.
    """
    from freespace.eval.segmentation import evaluate_segmentation

    check_drive_size(size)
    out.mkdir(parents=True, exist_ok=True)
    root, train, val = _simulate_roads(out, seed, size, workers)
    segmenter = _train_light_model(out, seed, size, root, train)

    t0 = time.perf_counter()
    sim = evaluate_segmentation(segmenter, val, report_dir=out / "report", overlays=min(4, len(val)))
    rows = _score_rows("simulated val", sim.to_dict())
    records: dict[str, Any] = {"simulated_val": _scores(sim)}
    records["measurement"], measure_line = _measure_simulated(out, root, segmenter, val[0], size)
    bdd = None if data is None else data / "bdd100k"
    if bdd is not None and bdd.is_dir():
        segmenter, bdd_rows, bdd_records, bdd_lines = _bdd_sample(out, bdd)
        rows += bdd_rows
        records.update(bdd_records)
    else:
        bdd_lines = ["BDD100K sample: not found (looked for bdd100k/ in the sample data); skipped"]
    lines = [f"scored and measured in {time.perf_counter() - t0:.0f} s (pixel IoU at the labels' resolution):"]
    lines += _score_table(rows, segmenter.scheme.classes)
    lines.append(measure_line)
    lines += bdd_lines
    _write(out / "summary.json", (json.dumps(records, indent=2) + "\n").encode())
    lines.append(f"drive report: {out / 'report' / 'report.md'}, summary: {out / 'summary.json'}")
    return lines


def _simulate_roads(out: Path, seed: int, size: DriveSize, workers: int) -> tuple[Path, Any, Any]:
    """Simulate ``size.frames`` road frames (1 in 7 for validation) into ``out/data``; returns the data set's
    folder and its train and val RoadDatasets."""
    from freespace.drive import load_road_dataset
    from freespace.synth.road_dataset import DATASET_CONFIG, generate_road_dataset

    t0 = time.perf_counter()
    n_val = max(1, round(size.frames / 7))
    config = dataclasses.replace(DATASET_CONFIG, width=size.width, height=size.height)
    root = generate_road_dataset(
        out / "data",
        size.frames,
        seed,
        val_fraction=n_val / size.frames,
        config=config,
        workers=workers,
        progress=False,
    )
    train, val = (load_road_dataset(root, "bdd100k", split) for split in ("train", "val"))
    print(
        f"road data set: {len(train)} training and {len(val)} validation frames at {size.width}x{size.height} "
        f"({time.perf_counter() - t0:.0f} s)",
        flush=True,
    )
    return root, train, val


def _train_light_model(out: Path, seed: int, size: DriveSize, root: Path, train: Any) -> Segmenter:
    """Train the light DeepLabV3+ afresh in ``out/model`` on the simulated ``train`` frames at their size
    (:data:`DRIVE_LR`, ``size.iterations`` of ``size.batch``); returns it loaded as a Segmenter."""
    from freespace.predict.segmentation import load_segmenter
    from freespace.train.segmentation import SegTrainConfig, train_segmentation

    t0 = time.perf_counter()
    hw = (size.height, size.width)
    train_config = SegTrainConfig(
        base_size=hw,
        crop_size=hw,
        batch_size=size.batch,
        iterations=size.iterations,
        lr=DRIVE_LR,
        seed=seed,
        workers=0,  # frames decode and augment in this process: no worker start-up for a short run
        log_every=max(1, size.iterations // 5),
        checkpoint_every=size.iterations,
    )
    run_dir = out / "model"
    for name in ("model.json", "model.safetensors", "optimizer.json", "optimizer.safetensors"):
        (run_dir / name).unlink(missing_ok=True)  # a fresh run each time the demo runs
    result = train_segmentation(
        train, train_config, run_dir, metadata={"data": str(root), "format": "bdd100k"}, log=None
    )
    segmenter = load_segmenter(run_dir)
    m = train_config.model
    params = sum(p.numel() for p in segmenter.model.parameters()) / 1e6
    print(
        f"light model (mobilenetv2 x{m.width:g}, ASPP {m.aspp_channels}, decoder {m.decoder_channels}, "
        f"{params:.2f} M parameters): {result.iteration} iterations of batch {size.batch} in "
        f"{time.perf_counter() - t0:.0f} s, final loss {result.metrics['train_loss']:.3f}",
        flush=True,
    )
    return segmenter


def _measure_simulated(
    out: Path, root: Path, segmenter: Segmenter, sample: Any, size: DriveSize
) -> tuple[dict[str, Any], str]:
    """One validation frame measured with the simulator's own calibration (pictures ``measure_<frame>.png`` and
    ``measure_<frame>_labels.png``); returns its summary record and its summary line.

    Its hood is skipped, as a real system masks its car: the pixels without depth (0 in the depth PNG) in the
    lower half of the image (above, they are sky), grown by HOOD_MARGIN_PX rows upwards: the model's stride-4
    logits blur the hood's edge over about 4 pixels, and one blurred background pixel in the corridor would end
    the free space at the hood.
    """
    from freespace.geometry import RoadCamera
    from freespace.io import read_depth_raw
    from freespace.io.images import png_bytes

    calib = root / "calib" / "val" / f"{sample.name}.json"
    camera_dict = json.loads(calib.read_text())
    camera_dict.pop("seed", None)  # the frame's seed, provenance the camera reader does not take
    camera = RoadCamera.from_dict(camera_dict, calib)
    hood = read_depth_raw(root / "depth" / "val" / f"{sample.name}_depth.png") == 0  # (H, W) bool
    hood[: size.height // 2] = False
    for k in range(1, HOOD_MARGIN_PX + 1):
        hood[:-k] |= hood[k:]
    measured = _measure(segmenter, sample.image, sample.labels, camera, draw_labels=True, ignore_mask=hood)
    for key, stem in (("prediction", f"measure_{sample.name}"), ("labels", f"measure_{sample.name}_labels")):
        _write(out / f"{stem}.png", png_bytes(measured[key]["picture"]))
    record = {"frame": sample.name, **{k: v["record"] for k, v in measured.items()}}
    line = (
        f"free ahead in ego lane ({sample.name}, simulator calibration): {_ahead(measured['prediction']['record'])} "
        f"predicted, {_ahead(measured['labels']['record'])} from the labels; drive/measure_{sample.name}.png"
    )
    return record, line


def _bdd_sample(
    out: Path, bdd: Path
) -> tuple[Segmenter, list[tuple[str, int, dict[str, Any]]], dict[str, Any], list[str]]:
    """The real BDD100K sample in ``bdd`` scored and measured by the shipped real-road model (not the toy one
    trained on simulated frames), with the assumed dashcam and its hood skipped (``out/bdd/``).

    Returns:
        The shipped segmenter, its score rows, the summary's ``bdd100k_sample`` and ``bdd100k_measurements``,
        and the summary lines.
    """
    from freespace.drive import load_road_dataset
    from freespace.eval.segmentation import evaluate_segmentation
    from freespace.geometry import RoadCamera
    from freespace.io.images import png_bytes
    from freespace.models.variants import DEFAULT_SEGMENTER, pretrained_path
    from freespace.predict.segmentation import load_segmenter

    segmenter = load_segmenter(pretrained_path(DEFAULT_SEGMENTER))
    real = load_road_dataset(bdd, "bdd100k", "train", segmenter.scheme)
    scored = evaluate_segmentation(segmenter, real, report_dir=out / "bdd", overlays=min(4, len(real)))
    rows = _score_rows(f"BDD100K sample, shipped {DEFAULT_SEGMENTER}", scored.to_dict())
    measurements = []
    lines = [
        f"BDD100K sample, the shipped model {DEFAULT_SEGMENTER}, assumed dashcam (RoadCamera.bdd_default, bottom "
        f"{BDD_HOOD_FRACTION:.0%} of the rows skipped as the hood); pictures in {out / 'bdd'}/:"
    ]
    for sample in real:
        h, w = sample.image.shape[:2]
        hood_rows = round(BDD_HOOD_FRACTION * h)
        camera = RoadCamera.bdd_default(w, h)
        measured = _measure(
            segmenter, sample.image, sample.labels, camera, draw_labels=False, bottom_ignore_rows=hood_rows
        )
        _write(out / "bdd" / f"{sample.name}_measure.png", png_bytes(measured["prediction"]["picture"]))
        measurements.append(
            {"frame": sample.name, "bottom_ignore_rows": hood_rows, **{k: v["record"] for k, v in measured.items()}}
        )
        lines.append(
            f"  {sample.name}: free ahead {_ahead(measured['prediction']['record'])} predicted, "
            f"{_ahead(measured['labels']['record'])} from the labels"
        )
    return segmenter, rows, {"bdd100k_sample": _scores(scored), "bdd100k_measurements": measurements}, lines


def run(args: argparse.Namespace) -> int:
    from freespace.train.classifier import subnormals_flushed

    with subnormals_flushed():  # before torch starts its worker threads (CGMNet's training keeps its speed)
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    w, h = args.drive_size
    size = DRIVE_FULL if args.full else DriveSize(args.drive_frames, w, h, args.drive_iterations, args.drive_batch)
    if not args.skip_drive:
        check_drive_size(size)  # before minutes of the other slices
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
    per_class, epochs = (2000, None) if args.full else (args.per_class, args.epochs)
    for line in collision_slice(out / "collision", args.seed, per_class, epochs, args.workers):
        print(line)
    if args.skip_drive:
        print(f"demo done in {time.perf_counter() - start:.0f} s (drive slice skipped)")
        return EXIT_OK
    drive_start = time.perf_counter()
    print(
        f"drive slice: {size.frames} simulated road frames at {size.width}x{size.height}, light DeepLabV3+ "
        f"trained {size.iterations} iterations of batch {size.batch}"
    )
    for line in drive_slice(out / "drive", args.seed, size, args.workers, data):
        print(line)
    drive_s = time.perf_counter() - drive_start
    total = time.perf_counter() - start
    print(f"demo done in {total:.0f} s (drive slice {drive_s:.0f} s, {100 * drive_s / total:.0f} %)")
    return EXIT_OK
