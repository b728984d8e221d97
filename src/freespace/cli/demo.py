"""``freespace demo``: the shipped models at work on built-in and real frames, and training at small scale, on one
HTML page (``<out>/index.html``, with its PNG pictures beside it).

1. **Road camera**, the shipped real-road segmenter ``drive/default`` (:data:`~freespace.models.variants.
   DEFAULT_SEGMENTER`): simulated frames in the BDD100K layout (``--road-frames``, 640 x 360, the simulator's own
   calibration) segmented, scored against their labels and measured (the free distance ahead in the ego lane,
   beside the same measurement on the labels); and, with the real samples, the 7 BDD100K frames scored against
   their official drivable maps (the figure of the README's results table is on the same frames) and measured
   with an assumed dash camera (the ``bdd100k`` preset of :meth:`~freespace.geometry.camera.RoadCamera.preset`,
   its hood skipped).
2. **Depth camera**, the shipped collision model ``collision/default`` (:data:`~freespace.models.variants.
   DEFAULT_COLLISION_MODEL`): simulated D435 frames of a feed fence with and without a cow's head through it
   (single frames and 5 fused), a barn set of classic scenes (``--per-class`` frames a class; its test half
   scored), and with the real samples the RealSense D435 frames of a cow in a chute (outside what the model
   knows: no fence) and a real Kinect frame as a CGM; the bytes per frame of each (the paper's Table 1).
3. **Training at small scale**, labelled as such: the shipped model's recipe (CGMNet whose head pools over
   the map) trained on the barn set's training half for ``--epochs`` and scored on the same test frames
   as the shipped model; the light DeepLabV3+ trained for ``--drive-iterations`` on
   ``--drive-frames`` simulated frames and scored beside the model of the full recipe. ``--full`` trains the
   collision models at the paper's size instead (2000 frames a class: CGMNet, VoxNet and the rule, with their
   report in ``training/collision/report/``).

The real samples are the sample data folder (``--data``, ``$FREESPACE_DATA`` or ``shared/data`` beside the
project); without them the page says they were not found and shows the built-in frames. Every figure on the page
stands beside the figure of the full evaluation (:data:`REFERENCES`, from the README's results tables and the
model cards). ``summary.json`` holds the figures as numbers. Default size: 2 to 3 minutes on 2 cores (about 100
CPU seconds; 140 s measured with the cores shared with other jobs, load 2 to 5).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from freespace.cli import EXIT_OK
from freespace.cli.options import (
    INPUT_TREE,
    OUTPUT_DIR,
    add_overwrite_option,
    add_seed_option,
    path_roles,
    staged_output,
)
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.eval.html_page import Figure, Figures, Gallery, Page, Picture, Section, Table, write_page
from freespace.grid import FusedCGM, GridSpec, LogOddsConfig
from freespace.grid.storage import SUFFIX, encode_cgm, save_cgm

if TYPE_CHECKING:
    from freespace.drive.datasets import RoadDataset, RoadSample
    from freespace.geometry import RoadCamera
    from freespace.io.barn import BarnDataset
    from freespace.predict.collision import CollisionModel
    from freespace.predict.segmentation import Segmenter

#: Grid for room-sized RGB-D frames (the real samples are 2-4 m away, beyond the paper's 2 m grid).
ROOM_SPEC = GridSpec(x_min=-2.0, x_max=2.0, y_min=-1.5, y_max=1.5, z_min=0.0, z_max=5.0, resolution=0.02)
#: Share of the bottom rows skipped as the car's hood in the BDD100K sample, at least: the hood and dashboard cover
#: the bottom 10 to 25 % of its frames and are labelled background, which would end the free space a few metres
#: ahead. The camera preset ``bdd100k`` also finds the hood in each class map; the larger of the two is skipped.
#: With the assumed camera (1.3 m high, pitched 4 deg down) the nearest ground seen is then about 5 m ahead.
BDD_HOOD_FRACTION = 0.25
#: Rows the simulated frame's hood mask grows upwards before measuring (one cell of the decoder's stride-4 map).
HOOD_MARGIN_PX = 4
#: Width of a pair of pictures side by side on the page, pixels (each half is scaled to half of it).
PAIR_WIDTH = 1280
#: A free distance agrees with the labels' when within this share of it, or within :data:`AGREE_M` metres.
AGREE_SHARE = 0.10
AGREE_M = 1.0
#: Learning rate of the short road training (DeepLab's 0.01 is for thousands of steps): 0.05 learnt fastest of
#: 0.02 / 0.05 / 0.1 in 150-step runs.
DRIVE_LR = 0.05
#: Barn frames a class and test share of ``--full``: the paper's data set size (README, "at the paper's size").
FULL_PER_CLASS, FULL_TEST_FRACTION = 2000, 0.1
#: Fully connected width of the shipped collision model (``cgmnet_pool``), which the reduced run trains.
SHIPPED_HIDDEN = 32
#: The shipped collision model's head (three more convolutions, max and mean over the map), which the reduced run
#: trains.
SHIPPED_HEAD = "pool"
#: The shipped collision model's count transform (channel 0 as occupancy), which the reduced run trains with.
SHIPPED_COUNT_TRANSFORM = "occupancy"
#: The shipped collision model's fence-plane candidates: 8 at inference, its training references fitted with 2.
SHIPPED_PLANE_CANDIDATES, SHIPPED_TRAIN_PLANE_CANDIDATES = 8, 2
#: Test share of the default barn set: half, so that the shipped model is scored on as many frames as can be.
TEST_FRACTION = 0.5


@dataclasses.dataclass(frozen=True)
class Reference:
    """A figure of the full evaluation that a demo figure stands beside.

    Attributes:
        figure: the figure as the docs print it (``"62.8 %"``).
        on: what it was measured on.
        source: where it is written (README section, model card).
        command: how to run the full evaluation or training, or "".
        row: texts of which one shares the figure's line in every document it names (its table row: a figure
            found only on an earlier model's row is stale); () to skip that check.
    """

    figure: str
    on: str
    source: str
    command: str = ""
    row: tuple[str, ...] = ()

    def text(self) -> str:
        """One line for the page: figure, what it is on, where it is written (and the command)."""
        command = f"; `{self.command}`" if self.command else ""
        return f"{self.figure} on {self.on} ({self.source}{command})"


#: The full evaluations' figures (``tests/cli/test_demo_page.py`` checks each against its source).
REFERENCES: dict[str, Reference] = {
    "bdd_iou": Reference(
        "64.4 %",
        "the 7 BDD100K frames",
        "README, drivable space on real roads; docs/models/drive-default.md",
        "python benchmarks/real_roads.py --checkpoint weights/drive/default",
        row=("`weights/drive/default`", "BDD100K, 7 frames"),
    ),
    "sim_miou": Reference(
        "85.3 %",
        "100 held-out simulated frames (segtest)",
        "docs/models/drive-default.md; the simulator-only w1_320 reaches 85.6 % there",
        row=("`segtest` val",),
    ),
    "distance": Reference(
        "98.1 %",
        "200 simulated frames: the flat-ground free distance from the labels within 5 % of the scene's truth up "
        "to 40 m",
        "README, drivable space on real roads",
        "python benchmarks/eval_distance.py --n 200 --workers 2",
    ),
    "collision_classic": Reference(
        "96.5 %",
        "400 classic test frames (table2/data)",
        "docs/models/collision-default.md",
        "freespace collision eval --data table2/data",
        row=("classic scenes, test split",),
    ),
    "collision_mesh": Reference(
        "91.0 %",
        "400 frames of the mesh barns, a second simulator written apart",
        "README, collision prediction on barns it never saw",
        "freespace collision eval --data meshbarn",
        row=("`collision/default`",),
    ),
    "predict_speed": Reference(
        "2.0 ms",
        "a frame, CGM build included, one core of an AMD EPYC, the C++ kernel at batch 1",
        "docs/models/collision-default.md",
        "freespace bench predict --checkpoint weights/collision/default",
    ),
    "shipped_recipe": Reference(
        "96.5 %",
        "400 classic test frames, with CGMNet (pool head, FC 32, channel 0 as occupancy) trained on 6300 frames of "
        "the scene families and classic scenes for 48 epochs: the shipped model",
        "docs/models/collision-default.md",
        "freespace collision train --model cgmnet --data barn_all table2/data --out runs/collision_default "
        "--hidden 32 --epochs 48 --threads 2 --count-transform occupancy --plane-candidates 8 "
        "--train-plane-candidates 2 --head pool",
    ),
    "cgmnet_full": Reference(
        "96.0 %",
        "400 test frames, CGMNet trained on 3600 frames for 16 epochs",
        "README, collision prediction at the paper's size",
        "freespace collision train --model cgmnet --data table2/data --out table2/cgmnet --threads 2",
    ),
    "voxnet_full": Reference(
        "81.0 %", "400 test frames, VoxNet trained on 3600 frames", "README, collision prediction at the paper's size"
    ),
    "rule_full": Reference(
        "75.8 %", "400 test frames, the rule tuned on 3600 frames", "README, collision prediction at the paper's size"
    ),
    "light_full": Reference(
        "83.9 %",
        "segtest's 100 held-out simulated frames, the light DeepLabV3+ trained on 1080 frames for 20,000 "
        "iterations (about 4 hours on 2 cores)",
        "docs/models/drive-light320_long.md",
        "freespace drive train --config configs/drive/light_320.toml --data seg1k --out light320_long "
        "--iterations 20000 --threads 2",
    ),
    "table1": Reference(
        "5.7 KB", "a CGM, against 4508.9 KB for its raw cloud", "the paper's Table 1, quoted in docs/collision.md"
    ),
}


@dataclasses.dataclass(frozen=True)
class DriveSize:
    """How big the reduced road training is.

    Attributes:
        frames: simulated frames, >= 2; one in seven (at least one) are the validation split.
        width, height: image size of the simulated frames and the model's input, pixels.
        iterations: SGD steps of the training (batch ``batch``).
        batch: crops per step.
    """

    frames: int = 28
    width: int = 320
    height: int = 180
    iterations: int = 24
    batch: int = 4


@dataclasses.dataclass(frozen=True)
class DemoSize:
    """How big the demo is.

    Attributes:
        per_class: barn frames a class (:data:`TEST_FRACTION` of them the test frames), >= 2.
        road_frames: simulated road frames the shipped segmenter measures, >= 1.
        real_frames: at most this many real frames of each sample folder (None: all).
        epochs: epochs of the reduced CGMNet run, >= 1.
        drive: the reduced road training.
    """

    per_class: int = 100
    road_frames: int = 6
    real_frames: int | None = None
    epochs: int = 6
    drive: DriveSize = DriveSize()


DEMO_DEFAULT = DemoSize()


def register(sub: argparse._SubParsersAction) -> None:
    d, r = DEMO_DEFAULT, DEMO_DEFAULT.drive
    p = sub.add_parser(
        "demo",
        help="the main job: the shipped models on built-in and real frames, training at small scale, one HTML page",
    )
    p.add_argument("--out", default="demo_out", metavar="DIR", help="output folder (default demo_out)")
    add_seed_option(p, "seed of every simulated frame and both training runs (default 0)", default=0)
    p.add_argument("--data", metavar="DIR", help="sample data folder (default: ../shared/data if found)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="processes generating frames (default 2)")
    sizes = (  # (flag, default, help): the step sizes, each a count
        (
            "--per-class",
            d.per_class,
            f"barn frames a class, half of them the test frames (default {d.per_class}; --full: {FULL_PER_CLASS})",
        ),
        (
            "--road-frames",
            d.road_frames,
            f"simulated road frames the shipped segmenter measures (default {d.road_frames})",
        ),
        (
            "--real-frames",
            None,
            "at most N real frames of each sample folder (default: all, 7 BDD100K and 6 RealSense frames)",
        ),
        ("--epochs", d.epochs, f"epochs of the reduced CGMNet run (default {d.epochs})"),
        (
            "--drive-frames",
            r.frames,
            f"simulated road frames of the reduced road training, 1 in 7 for validation (default {r.frames})",
        ),
    )
    for flag, default, text in sizes:
        p.add_argument(flag, type=int, default=default, metavar="N", help=text)
    p.add_argument(
        "--drive-size",
        type=_size,
        default=(r.width, r.height),
        metavar="SIZE",
        help=f"their size and the model's input, WIDTHxHEIGHT pixels (default {r.width}x{r.height})",
    )
    p.add_argument(
        "--drive-iterations",
        type=int,
        default=r.iterations,
        metavar="N",
        help=f"training steps of the reduced road training (default {r.iterations})",
    )
    p.add_argument(
        "--drive-batch", type=int, default=r.batch, metavar="N", help=f"crops per training step (default {r.batch})"
    )
    p.add_argument("--skip-drive", action="store_true", help="leave out the road camera (shipped model and training)")
    p.add_argument("--skip-training", action="store_true", help="leave out both training runs")
    p.add_argument(
        "--full",
        action="store_true",
        help=f"train the collision models at the paper's size: {FULL_PER_CLASS} barn frames a class (10 %% test), "
        "CGMNet, VoxNet and the rule with each one's default epochs, and their report (about 30 minutes on 2 "
        "cores; --per-class and --epochs are then ignored; the road training stays reduced)",
    )
    add_overwrite_option(p, "the --out folder (an earlier demo)")
    p.set_defaults(run=run)
    path_roles(p, out=OUTPUT_DIR, data=INPUT_TREE)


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


def find_repository_weights(name: str) -> Path | None:
    """``weights/<name>`` of the repository the package runs from (or of the working folder), if it is there:
    weights shipped in the repository but not inside the package."""
    for base in (Path.cwd(), *Path(__file__).resolve().parents):
        if (base / "weights" / name / "model.json").is_file():
            return base / "weights" / name
    return None


def check_size(size: DemoSize) -> DemoSize:
    """``size`` when the demo can run it.

    Raises:
        FreespaceInputError: naming the option out of range.
    """
    r = size.drive
    for name, value, low in (
        ("--per-class", size.per_class, 2),
        ("--road-frames", size.road_frames, 1),
        ("--epochs", size.epochs, 1),
        ("--drive-frames", r.frames, 2),
        ("--drive-iterations", r.iterations, 1),
        ("--drive-batch", r.batch, 1),
    ):
        if value < low:
            raise FreespaceInputError(f"{name} must be at least {low}, got {value}")
    if size.real_frames is not None and size.real_frames < 1:
        raise FreespaceInputError(f"--real-frames must be at least 1, got {size.real_frames}")
    if min(r.width, r.height) < 16:
        raise FreespaceInputError(f"--drive-size must be at least 16x16 pixels, got {r.width}x{r.height}")
    return size


# --------------------------------------------------------------------------------------------------- helpers


def _write(path: Path, data: bytes) -> Path:
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)
    return path


def _png(path: Path, picture: np.ndarray) -> Path:
    from freespace.io.images import png_bytes

    return _write(path, png_bytes(picture))


def _n(count: int, word: str) -> str:
    """``"1 frame"``, ``"3 frames"``."""
    return f"{count} {word}{'' if count == 1 else 's'}"


def _pct(x: float | None) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def _pair(left: np.ndarray, right: np.ndarray, width: int = PAIR_WIDTH) -> np.ndarray:
    """Two (H, W, 3) uint8 pictures of one size side by side, scaled to ``width`` pixels in all."""
    from freespace.io.images import resize_image

    h, w = left.shape[:2]
    half = min(w, width // 2)
    size = (max(1, round(h * half / w)), half)
    return np.concatenate([resize_image(left, size), resize_image(right, size)], axis=1)


def _bar(total: int, desc: str, unit: str = "frame") -> Any:
    from freespace.train.engine import progress_bar

    return progress_bar(total, desc, unit=unit)


def _fresh(run_dir: Path) -> Path:
    """``run_dir`` with no checkpoint left from an earlier demo run (each run trains afresh)."""
    for name in ("model.json", "model.safetensors", "optimizer.json", "optimizer.safetensors", "rule.json"):
        (run_dir / name).unlink(missing_ok=True)
    return run_dir


def _ahead(record: dict[str, Any]) -> str:
    from freespace.predict.measure import format_free_ahead

    return format_free_ahead(record["free_ahead_m"], record["free_ahead_ended"])


def _ahead_why(record: dict[str, Any]) -> str:
    """:func:`_ahead`, with the measurement's reason where it found nothing free."""
    reason = record.get("reason") or {}
    why = f" ({reason['message']})" if record["free_ahead_m"] is None and reason.get("message") else ""
    return _ahead(record) + why


def _agrees(predicted: float | None, labels: float | None) -> bool:
    """Whether a free distance agrees with the labels' (:data:`AGREE_SHARE` or :data:`AGREE_M`); None is 0 m."""
    p, t = predicted or 0.0, labels or 0.0
    return abs(p - t) <= max(AGREE_SHARE * t, AGREE_M)


def _cpu_seconds() -> float:
    """CPU seconds used so far by this process and its finished children (the frame generators' workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class _Clock:
    """Wall and CPU seconds per step of the demo, for the console and the page."""

    def __init__(self) -> None:
        self.start, self.cpu_start = time.perf_counter(), _cpu_seconds()
        self.steps: list[tuple[str, float, float]] = []
        self._cpu = self.cpu_start

    def step(self, name: str, t0: float) -> float:
        """Close the step ``name`` begun at ``t0`` (``time.perf_counter()``); returns its wall seconds."""
        seconds, cpu = time.perf_counter() - t0, _cpu_seconds()
        self.steps.append((name, seconds, cpu - self._cpu))
        self._cpu = cpu
        print(f"  {name}: {seconds:.0f} s (CPU {self.steps[-1][2]:.0f} s)", flush=True)
        return seconds

    @property
    def total(self) -> float:
        """Wall seconds since the start."""
        return time.perf_counter() - self.start

    @property
    def cpu_total(self) -> float:
        """CPU seconds since the start."""
        return _cpu_seconds() - self.cpu_start


# --------------------------------------------------------------------------------------------------- the road


def _measure_pair(
    image: np.ndarray,
    pred: np.ndarray,
    labels: np.ndarray,
    scheme: Any,
    camera: RoadCamera,
    **options: Any,
) -> tuple[dict[str, Any], np.ndarray]:
    """Free space measured on the model's class map and on the labels (metres, ``measure_free_space``'s record),
    and the picture of both side by side (labels left).

    Args:
        image: (H, W, 3) uint8 RGB at the camera's size.
        pred: (H, W) uint8 class ids of ``scheme`` (the model's).
        labels: (H, W) uint8 ids of ``scheme`` (its ignore index counts as not free).
        scheme: the label scheme of both.
        camera: the road camera.
        options: for :func:`~freespace.predict.measure.measure_free_space` (``ignore_mask``, ``bottom_ignore_rows``).
    """
    from freespace.drive import SCHEMES
    from freespace.predict.measure import draw_measurement, measure_free_space, standard_class_map

    records, pictures = {}, {}
    for key, ids in (("prediction", pred), ("labels", labels)):
        class_map, ego = standard_class_map(ids, scheme)
        measurement = measure_free_space(class_map, camera, ego_available=ego, **options)
        records[key] = measurement.to_dict()
        pictures[key] = draw_measurement(
            image, class_map, measurement, camera, SCHEMES["default"] if ego else SCHEMES["binary"]
        )
    return records, _pair(pictures["labels"], pictures["prediction"])


def _simulated_camera(root: Path, split: str, name: str) -> tuple[RoadCamera, np.ndarray]:
    """A simulated frame's camera (its calibration file) and hood mask.

    The hood is what a real system masks as its car: the pixels without depth (0 in the depth PNG) in the lower
    half of the image (above, they are sky), grown by HOOD_MARGIN_PX rows upwards: the model's stride-4 logits
    blur the hood's edge over about 4 pixels, and one blurred background pixel in the corridor would end the free
    space at the hood.
    """
    from freespace.geometry import RoadCamera
    from freespace.io import read_depth_raw

    calib = root / "calib" / split / f"{name}.json"
    camera_dict = json.loads(calib.read_text())
    camera_dict.pop("seed", None)  # the frame's seed, provenance the camera reader does not take
    camera = RoadCamera.from_dict(camera_dict, calib)
    hood = read_depth_raw(root / "depth" / split / f"{name}_depth.png") == 0  # (H, W) bool
    hood[: hood.shape[0] // 2] = False
    for k in range(1, HOOD_MARGIN_PX + 1):
        hood[:-k] |= hood[k:]
    return camera, hood


def _scored(
    segmenter: Segmenter,
    data: RoadDataset,
    limit: int | None,
    measure: Callable[[RoadSample, np.ndarray], dict[str, Any]],
) -> tuple[Any, list[dict[str, Any]]]:
    """``data`` scored by ``segmenter`` (:func:`~freespace.eval.segmentation.evaluate_segmentation`, a progress
    bar of the frames) and each frame measured by ``measure(sample, prediction)`` on the same prediction; returns
    the scores and the frames' records, each with its binary drivable IoU added."""
    from freespace.eval.segmentation import evaluate_segmentation

    records: list[dict[str, Any]] = []
    result = evaluate_segmentation(
        segmenter, data, limit=limit, on_frame=lambda sample, pred: records.append(measure(sample, pred))
    )
    for record in records:
        record["binary_drivable_iou"] = result.frame_binary_iou.get(record["frame"])
    return result, records


def road_showcase(
    out: Path, seed: int, size: DemoSize, workers: int, data: Path | None, clock: _Clock
) -> tuple[Section, dict[str, Any]]:
    """The shipped segmenter on simulated frames and the real BDD100K sample (module docstring, 1); pictures in
    ``out/road/``. Returns the page's section and the summary's figures. Long because it is the page's script:
    one step after another, each writing its picture and its lines."""
    from freespace.drive import load_road_dataset
    from freespace.eval.segmentation import evaluation_scheme
    from freespace.geometry import RoadCamera
    from freespace.models.variants import DEFAULT_SEGMENTER, pretrained_path
    from freespace.predict.segmentation import load_segmenter
    from freespace.synth.road_dataset import generate_road_dataset

    road = out / "road"
    segmenter = load_segmenter(pretrained_path(DEFAULT_SEGMENTER))
    scheme = evaluation_scheme(segmenter.scheme)

    t0 = time.perf_counter()
    root = generate_road_dataset(road / "data", size.road_frames, seed, val_fraction=0.0, workers=workers)
    sim = load_road_dataset(root, "bdd100k", "train", scheme)
    clock.step(f"{_n(len(sim), 'simulated road frame')}", t0)

    def measure_simulated(sample: RoadSample, pred: np.ndarray) -> dict[str, Any]:
        camera, hood = _simulated_camera(root, "train", sample.name)
        records, picture = _measure_pair(sample.image, pred, sample.labels, segmenter.scheme, camera, ignore_mask=hood)
        _png(road / f"sim_{sample.name}.png", picture)
        return {"frame": sample.name, **records}

    t0 = time.perf_counter()
    sim_scores, sim_frames = _scored(segmenter, sim, None, measure_simulated)
    clock.step(f"{DEFAULT_SEGMENTER} on the simulated frames", t0)
    agree = sum(_agrees(f["prediction"]["free_ahead_m"], f["labels"]["free_ahead_m"]) for f in sim_frames)
    summary: dict[str, Any] = {
        "model": DEFAULT_SEGMENTER,
        "simulated": {**_seg_scores(sim_scores), "frames_agreeing": agree, "measurements": sim_frames},
    }
    figures = [
        Figure(
            f"4-class mIoU, {_n(len(sim), 'simulated frame')}",
            _pct(sim_scores.miou),
            "the mean over background, ego lane, other lanes and obstacle of each class's IoU (the pixels both the "
            "model and the labels give the class, over those either gives it)",
            REFERENCES["sim_miou"].text(),
        ),
        Figure(
            f"free distance ahead in the ego lane, {_n(len(sim), 'simulated frame')}",
            f"{agree} of {len(sim)} agree",
            f"metres of ego lane free ahead of the car, from the class map on flat ground with the simulator's "
            f"calibration; a frame agrees when the model's distance is within {AGREE_SHARE:.0%} (or {AGREE_M:g} m) "
            "of the same measurement on the labels",
            REFERENCES["distance"].text(),
        ),
    ]
    pictures = [
        Picture(
            f"road/sim_{f['frame']}.png",
            f"{f['frame']} (simulated): left the labels, right {DEFAULT_SEGMENTER}'s segmentation; free ahead "
            f"{_ahead_why(f['prediction'])} predicted, {_ahead(f['labels'])} from the labels",
        )
        for f in sim_frames
    ]
    blocks: list[Any] = [
        f"The shipped real-road segmenter `{DEFAULT_SEGMENTER}` (DeepLabV3+ on EfficientNet-Lite0, trained on "
        "simulated frames, CamVid and IDD-Lite) segments each frame into ego lane (green), other lanes, obstacles "
        "and background; flat-ground camera geometry turns the free ego lane into metres (the white rings are "
        "10 m apart, the line is the free-space boundary). Its card: `docs/models/drive-default.md`.",
    ]
    bdd = None if data is None else data / "bdd100k"
    if bdd is not None and bdd.is_dir():
        t0 = time.perf_counter()
        real = load_road_dataset(bdd, "bdd100k", "train", scheme)

        def measure_bdd(sample: RoadSample, pred: np.ndarray) -> dict[str, Any]:
            h, w = sample.image.shape[:2]
            hood_rows = round(BDD_HOOD_FRACTION * h)
            records, picture = _measure_pair(
                sample.image,
                pred,
                sample.labels,
                segmenter.scheme,
                RoadCamera.preset("bdd100k", (h, w)),
                bottom_ignore_rows=hood_rows,
            )
            _png(road / f"bdd_{sample.name}.png", picture)
            return {"frame": sample.name, "bottom_ignore_rows": hood_rows, **records}

        bdd_scores, bdd_frames = _scored(segmenter, real, size.real_frames, measure_bdd)
        clock.step(f"{DEFAULT_SEGMENTER} on {_n(bdd_scores.frames, 'real BDD100K frame')}", t0)
        summary["bdd100k"] = {**_seg_scores(bdd_scores), "measurements": bdd_frames}
        on = "the 7" if bdd_scores.frames == len(real) else f"{bdd_scores.frames} of the {len(real)}"
        figures.insert(
            0,
            Figure(
                f"binary drivable IoU, {on} real BDD100K frames",
                _pct(bdd_scores.binary_drivable_iou),
                "the pixels both the model and BDD100K's official drivable map call drivable (ego lane and other "
                "lanes; direct and alternative), over those either calls drivable: 100 % is the same area. BDD's "
                "drivable area is where this car may drive, not all road surface",
                REFERENCES["bdd_iou"].text(),
            ),
        )
        pictures = [
            Picture(
                f"road/bdd_{f['frame']}.png",
                f"{f['frame']} (BDD100K, real): left the official drivable map, right the model; drivable IoU "
                f"{_pct(f['binary_drivable_iou'])}; free ahead {_ahead_why(f['prediction'])} predicted, "
                f"{_ahead(f['labels'])} from the map (assumed camera: 1.3 m high, pitched 4 deg down; at least the "
                f"bottom {BDD_HOOD_FRACTION:.0%} of the rows skipped as the hood, more where a class map shows more)",
            )
            for f in bdd_frames
        ] + pictures
        blocks.append(
            "On the real frames the camera is not calibrated (BDD100K publishes no calibration): the metres use an "
            "assumed phone camera 1.3 m high pitched 4 deg down (the horizon above the drivable area of 90 % of real "
            "BDD100K maps), so they are approximate and err short; the drivable IoU needs no calibration."
        )
    else:
        blocks.append(_not_found("bdd100k", data))
    blocks += [Figures(tuple(figures)), Gallery(tuple(pictures), wide=True)]
    return Section(f"Road camera: drivable space and free distance ({DEFAULT_SEGMENTER})", tuple(blocks)), summary


def _seg_scores(result: Any) -> dict[str, Any]:
    """A SegEvalResult's scores without what changes from run to run (frames/s, the overlay paths)."""
    skip = ("confusion", "frames_per_second", "overlays")
    return {k: v for k, v in result.to_dict().items() if k not in skip}


def _not_found(folder: str, data: Path | None) -> str:
    where = "no sample data folder was found" if data is None else f"`{data}` has no `{folder}/`"
    return (
        f"The real samples (`{folder}/`) were not found: {where} (it is looked for as `../shared/data` beside the "
        "project, or given with `--data DIR`); this part shows the built-in frames only."
    )


# --------------------------------------------------------------------------------------------------- the barn


def _table1_row(name: str, cgm: np.ndarray, spec: GridSpec, cgm_path: Path, raw_points: int) -> tuple[str, ...]:
    """A row of the bytes-per-frame table: points in the grid, cells hit, CGM KB (float32, float16), raw KB."""
    kb = cgm_path.stat().st_size / 1000
    raw = 12 * raw_points / 1000  # float32 x, y, z of every valid pixel
    return (
        name,
        f"{int(cgm[0].sum())}",
        f"{int((cgm[0] > 0).sum())}",
        f"{kb:.1f}",
        f"{len(encode_cgm(cgm, spec, float16=True)) / 1000:.1f}",
        f"{raw:.1f}",
        f"{raw / kb:.0f}x",
    )


def fence_frames(out: Path, seed: int, model: CollisionModel) -> tuple[list[Picture], list[tuple[str, ...]]]:
    """Simulated D435 frames of a feed fence with and without a cow's head through it: the depth image, the CGM
    of one frame with the shipped model's P(collision), and 5 frames fused (log-odds); returns the pictures and
    the bytes-per-frame rows."""
    from freespace.core.camera import PRESETS
    from freespace.eval.figures import plot_cgm, plot_depth
    from freespace.io.depth import depth_to_points
    from freespace.synth.depth_camera import D435Config, render_depth
    from freespace.synth.fence import fence_scene
    from freespace.synth.raycast import render_scene

    intr, camera, spec = PRESETS["d435-848x480"], D435Config(), model.spec
    pictures, rows = [], []
    with _bar(10, "fence frames") as bar:
        for head in (True, False):
            name = "fence_with_head" if head else "fence_no_head"
            ideal = render_scene(fence_scene(seed, head=head), intr)
            fused = FusedCGM(spec, LogOddsConfig(decay=0.2))
            for frame in range(5):
                z16 = render_depth(ideal, camera, np.random.default_rng([seed, int(head), frame]))
                fused.integrate_depth(z16, intr, camera.depth_scale)
                if frame == 0:
                    depth_m = z16 * camera.depth_scale
                    cgm = model.inputs_from_points(depth_to_points(depth_m, intr))
                    p = float(model.predict_proba(cgm[None])[0])
                    path = save_cgm(out / f"{name}{SUFFIX}", cgm, spec, meta={"source": "generated", "seed": seed})
                    plot_depth(depth_m, out / f"{name}_depth.png", title=f"{name}: D435 depth (m)")
                    plot_cgm(cgm, spec, out / f"{name}.png", title=f"{name}: P(collision) {p:.2f}", count_scale="log")
                    rows.append(_table1_row(name, cgm, spec, path, int((z16 > 0).sum())))
                    truth = "a cow's head through the fence" if head else "no head through the fence"
                    pictures += [
                        Picture(f"collision/{name}_depth.png", f"simulated D435 depth frame, {truth} (metres)"),
                        Picture(
                            f"collision/{name}.png",
                            f"its CGM (left: points per cell, right: depth per cell); collision/default: "
                            f"P(collision) {p:.2f}, {'collision' if p >= 0.5 else 'no collision'}",
                        ),
                    ]
                bar.update(1)
            fused_cgm = fused.cgm()
            save_cgm(out / f"{name}_fused{SUFFIX}", fused_cgm, spec, meta={"source": "generated", "frames": 5})
            plot_cgm(fused_cgm, spec, out / f"{name}_fused.png", title=f"{name}: 5 frames fused (log-odds)")
            pictures.append(
                Picture(f"collision/{name}_fused.png", "5 frames fused (log-odds occupancy): noise averages out")
            )
    return pictures, rows


def _test_pictures(out: Path, test: Any, spec: GridSpec, p: np.ndarray) -> list[Picture]:
    """CGMs of the test split with the model's P(collision): the first collision and clear frame it gets right,
    and the first miss and false alarm if it makes them."""
    from freespace.eval.figures import plot_cgm

    y = np.asarray(test.labels)
    called = p >= 0.5
    kinds = (
        ("collision, caught", (y == 1) & called),
        ("no collision, passed", (y == 0) & ~called),
        ("collision, missed", (y == 1) & ~called),
        ("no collision, false alarm", (y == 0) & called),
    )
    chosen = [(label, int(np.flatnonzero(mask)[0])) for label, mask in kinds if mask.any()]
    pictures = []
    with _bar(len(chosen), "test frame pictures") as bar:
        for label, i in chosen:
            name = f"test_{i}_{label.split(',')[1].strip().replace(' ', '_')}"
            title = f"{label}: P(collision) {p[i]:.2f}"
            plot_cgm(test.cgm[i], spec, out / f"{name}.png", title=title, count_scale="log")
            pictures.append(Picture(f"collision/{name}.png", f"test frame {i}: {label} (P(collision) {p[i]:.2f})"))
            bar.update(1)
    return pictures


def real_depth_frames(
    out: Path, data: Path, model: CollisionModel, limit: int | None
) -> tuple[list[Picture], list[tuple[str, ...]], list[str], dict[str, Any]]:
    """The real RealSense D435 frames of a cow (P(collision) of each, the first one's depth and CGM) and the CGMs
    of the TUM and SUN RGB-D frames on :data:`ROOM_SPEC`; returns pictures, bytes-per-frame rows, paragraphs and
    the summary's record."""
    from freespace.core.camera import PRESETS
    from freespace.eval.figures import plot_cgm, plot_depth
    from freespace.grid import depth_to_cgm
    from freespace.io import DEPTH_ENCODINGS, read_depth_raw, read_points, to_z16
    from freespace.io.realsense_csv import read_realsense_csv

    pictures, rows, text = [], [], []
    record: dict[str, Any] = {}
    csvs = sorted((data / "realsense-cow").glob("_Depth_*.csv"))[:limit]
    if csvs:
        probabilities = []
        with _bar(len(csvs), "RealSense frames") as bar:
            for i, path in enumerate(csvs):
                cloud = read_points(path)  # the D435 preset of the frame's size
                cgm = model.inputs_from_points(cloud.points)
                probabilities.append(float(model.predict_proba(cgm[None])[0]))
                if i == 0:
                    plot_depth(read_realsense_csv(path), out / "real_cow_depth.png", title=f"{path.name} (m)")
                    plot_cgm(
                        cgm, model.spec, out / "real_cow.png", title=f"P(collision) {probabilities[0]:.2f}",
                        count_scale="log",
                    )  # fmt: skip
                    cgm_path = save_cgm(out / f"real_cow{SUFFIX}", cgm, model.spec, meta={"source": str(path)})
                    rows.append(_table1_row("real_cow (D435)", cgm, model.spec, cgm_path, len(cloud.points)))
                bar.update(1)
        record["realsense_cow"] = {"frames": [p.name for p in csvs], "p_collision": probabilities}
        pictures += [
            Picture("collision/real_cow_depth.png", "a real RealSense D435 frame: a cow in a chute, from above"),
            Picture("collision/real_cow.png", f"its CGM on the model's grid; P(collision) {probabilities[0]:.2f}"),
        ]
        text.append(
            f"Real RealSense D435 frames of a cow in a squeeze chute, seen from above ({_n(len(csvs), 'frame')}): no "
            "feed fence, so outside what the model learnt; its P(collision): "
            + ", ".join(f"{p:.2f}" for p in probabilities)
            + ". Its card says as much: frames of a real barn are what it still needs."
        )
    for stem, encoding, camera in (("TUM", "tum", "Kinect"), ("SUN", "sun", "SUN RGB-D")):
        path = data / "rgbd" / f"{stem}_depth.png"
        if not path.is_file():
            continue
        enc = DEPTH_ENCODINGS[encoding]
        z16, scale = to_z16(read_depth_raw(path, byte_order=enc.byte_order), enc)
        cgm = depth_to_cgm(z16, PRESETS["primesense"], ROOM_SPEC, scale)
        name = f"real_{encoding}"
        cgm_path = save_cgm(out / f"{name}{SUFFIX}", cgm, ROOM_SPEC, meta={"source": str(path)})
        plot_cgm(cgm, ROOM_SPEC, out / f"{name}.png", title=f"{path.name} ({camera}): CGM", count_scale="log")
        rows.append(_table1_row(f"{name} ({camera})", cgm, ROOM_SPEC, cgm_path, int((z16 > 0).sum())))
        pictures.append(
            Picture(f"collision/{name}.png", f"a real RGB-D frame ({path.name}) as a CGM on a 4 m x 3 m grid")
        )
    return pictures, rows, text, record


def collision_showcase(
    out: Path, seed: int, size: DemoSize, workers: int, data: Path | None, full: bool, clock: _Clock
) -> tuple[Section, dict[str, Any], BarnDataset]:
    """The shipped collision model on simulated and real depth frames (module docstring, 2); pictures in
    ``out/collision/``. Returns the page's section, the summary's figures and the barn set (for the training).
    Long because it is the page's script: one step after another, each writing its picture and its lines."""
    from freespace.eval.collision import evaluate
    from freespace.io.barn import load_barn_dataset
    from freespace.models.variants import DEFAULT_COLLISION_MODEL, pretrained_path
    from freespace.predict.collision import load_collision_model
    from freespace.synth.barn_dataset import generate_barn_dataset

    folder = out / "collision"
    folder.mkdir(parents=True, exist_ok=True)
    model = load_collision_model(pretrained_path(DEFAULT_COLLISION_MODEL), engine="native")
    t0 = time.perf_counter()
    fence_pictures, table1 = fence_frames(folder, seed, model)
    clock.step("fence frames", t0)

    t0 = time.perf_counter()
    per_class, test_fraction = (FULL_PER_CLASS, FULL_TEST_FRACTION) if full else (size.per_class, TEST_FRACTION)
    barn = load_barn_dataset(generate_barn_dataset(folder / "data", per_class, seed, test_fraction=test_fraction,
                                                   workers=workers))  # fmt: skip
    clock.step(f"barn set: {len(barn.train)} training and {len(barn.test)} test frames", t0)
    t0 = time.perf_counter()
    scored = evaluate(model, barn.test, name=DEFAULT_COLLISION_MODEL)
    test_pictures = _test_pictures(folder, barn.test, barn.spec, scored.probabilities)
    alarms, clear = scored.false_alarms
    summary: dict[str, Any] = {"model": DEFAULT_COLLISION_MODEL, "barn_test": _collision_scores(scored)}
    (tp, fp), (fn, tn) = scored.confusion.tolist()
    figures = [
        Figure(
            f"accuracy, {_n(scored.accuracy.total, 'simulated barn test frame')} (classic scenes)",
            f"{_pct(scored.accuracy.value)} ({_pct(scored.accuracy.interval[0])}-{_pct(scored.accuracy.interval[1])})",
            f"the share of frames called right, collision (a head 5 cm or more in front of the fence) or not, with "
            f"its 95 % interval; caught {tp}, missed {fn}, false alarms {fp}, passed {tn}",
            REFERENCES["collision_classic"].text(),
        ),
        Figure(
            "the network's time a map, here",
            f"{1e3 * scored.seconds_per_frame:.1f} ms",
            "the fence plane fit and the network in the C++ kernel over the test maps (the CGM build not), timed "
            "on this machine with whatever else it runs",
            REFERENCES["predict_speed"].text(),
        ),
        Figure(
            "what counts: barns its simulator did not make",
            "not run here",
            "the frames above come from the simulator the model learnt from; a second simulator written apart is "
            "the harder test",
            REFERENCES["collision_mesh"].text(),
        ),
    ]
    blocks: list[Any] = [
        f"The shipped collision model `{DEFAULT_COLLISION_MODEL}` (CGMNet whose head pools over the map, 0.44 MB) "
        "reads a Collision Grid Map (CGM: points per cell and depth per cell over a 1.5 m x 1 m grid in "
        "front of the robot's D435 camera) and gives P(collision): a cow's head through the feed fence, in the "
        "robot's way. Its card: `docs/models/collision-default.md`.",
        Figures(tuple(figures)),
        Gallery(tuple(fence_pictures)),
        Gallery(tuple(test_pictures)),
    ]
    if data is not None and (data / "realsense-cow").is_dir():
        real_pictures, real_rows, real_text, real_record = real_depth_frames(folder, data, model, size.real_frames)
        table1 += real_rows
        summary.update(real_record)
        blocks += [*real_text, Gallery(tuple(real_pictures))]
    else:
        blocks.append(_not_found("realsense-cow", data))
    clock.step(f"{DEFAULT_COLLISION_MODEL} on the depth frames", t0)
    blocks.append(
        Table(
            ("frame", "points in the grid", "cells hit", "CGM KB", "float16 KB", "raw cloud KB", "raw / CGM"),
            tuple(table1),
            caption=f"Bytes per frame: a CGM is what a robot stores or sends instead of its cloud (KB = 1000 bytes, "
            f"compressed .cgm.npz; raw = float32 x, y, z of every valid pixel). {REFERENCES['table1'].text()}.",
        )
    )
    title = f"Depth camera: collision prediction ({DEFAULT_COLLISION_MODEL})"
    summary["false_alarms"] = {"frames": alarms, "clear_frames": clear}
    return Section(title, tuple(blocks)), summary, barn


def _collision_scores(scored: Any) -> dict[str, Any]:
    """An Evaluation's figures without its timing (which changes from run to run)."""
    return {k: v for k, v in scored.to_dict().items() if k != "seconds_per_frame"}


# --------------------------------------------------------------------------------------------------- training


def cgmnet_reduced(
    out: Path, seed: int, epochs: int, barn: BarnDataset, shipped_accuracy: float, clock: _Clock
) -> tuple[list[Any], dict[str, Any]]:
    """The shipped model's recipe (CGMNet with the pool head and a 32-unit FC layer, :data:`SHIPPED_HEAD`,
    :data:`SHIPPED_HIDDEN`) for ``epochs`` on the
    barn set's training split, scored on its test split (the frames the shipped model was scored on); returns the
    page's blocks and the summary's record."""
    from freespace.eval.collision import evaluate
    from freespace.eval.figures_training import plot_learning_curves
    from freespace.predict.collision import load_collision_model
    from freespace.train.classifier import TrainConfig
    from freespace.train.collision import resolve_recipe, train_collision_model

    t0 = time.perf_counter()
    recipe = resolve_recipe("cgmnet")
    config = TrainConfig(epochs=epochs, weight_decay=recipe["weight_decay"], seed=seed)
    history = train_collision_model(
        "cgmnet",
        barn,
        _fresh(out / "cgmnet"),
        config,
        log=None,
        hidden=SHIPPED_HIDDEN,
        count_transform=SHIPPED_COUNT_TRANSFORM,
        plane_candidates=SHIPPED_PLANE_CANDIDATES,
        train_plane_candidates=SHIPPED_TRAIN_PLANE_CANDIDATES,
        head=SHIPPED_HEAD,
    )
    scored = evaluate(load_collision_model(out / "cgmnet"), barn.test, name="cgmnet")
    assert history is not None  # a network has a learning curve
    plot_learning_curves({"cgmnet": history.to_dict()}, out / "cgmnet_curves.png", title="CGMNet: a reduced run")
    clock.step(f"CGMNet trained {_n(epochs, 'epoch')} on {_n(len(barn.train), 'frame')}", t0)
    figure = Figure(
        f"CGMNet (pool head, FC {SHIPPED_HIDDEN}) accuracy, {_n(scored.accuracy.total, 'test frame')}",
        _pct(scored.accuracy.value),
        f"a reduced run of the shipped model's recipe: {_n(len(barn.train), 'training frame')} of classic scenes, "
        f"{_n(epochs, 'epoch')}: what training at this size gets, not the product's figure (the shipped model "
        f"scored {_pct(shipped_accuracy)} on the same test frames above)",
        f"the full recipe reaches {REFERENCES['shipped_recipe'].text()}",
    )
    blocks = [
        Figures((figure,)),
        Gallery((Picture("training/cgmnet_curves.png", "loss and accuracy per epoch of the reduced run"),)),
    ]
    return blocks, {"cgmnet": {"train_frames": len(barn.train), "epochs": epochs, **_collision_scores(scored)}}


def collision_full(out: Path, seed: int, barn: BarnDataset, clock: _Clock) -> tuple[list[Any], dict[str, Any]]:
    """CGMNet, VoxNet and the rule with each one's default recipe on the paper-sized barn set, scored on its test
    split, with the report (``out/collision/report/report.md``); returns the page's blocks and the record."""
    from freespace.eval.collision import evaluate
    from freespace.eval.report_collision import write_report
    from freespace.predict.collision import load_collision_model
    from freespace.train.classifier import TrainConfig
    from freespace.train.collision import resolve_recipe, train_collision_model

    folder = out / "collision"
    models, evaluations, figures, record = {}, {}, [], {}
    for kind in ("cgmnet", "voxnet", "rule"):
        t0 = time.perf_counter()
        recipe = resolve_recipe(kind)
        config = TrainConfig(epochs=recipe["epochs"], weight_decay=recipe["weight_decay"], seed=seed)
        train_collision_model(kind, barn, _fresh(folder / kind), config, log=None)
        models[kind] = load_collision_model(folder / kind)
        evaluations[kind] = evaluate(models[kind], barn.test, name=kind)
        clock.step(f"{kind} at the paper's size", t0)
        record[kind] = _collision_scores(evaluations[kind])
        figures.append(
            Figure(
                f"{kind} accuracy, {_n(evaluations[kind].accuracy.total, 'test frame')}",
                _pct(evaluations[kind].accuracy.value),
                f"the paper's size: {len(barn.train)} training frames, the default recipe",
                REFERENCES[f"{kind}_full"].text() + "; the paper: CGMNet 93.1 %, VoxNet 73.9 %",
            )
        )
    report = write_report(folder / "report", barn, models, evaluations)
    blocks = [Figures(tuple(figures)), f"The report with the paper's tables: `{report.relative_to(out.parent)}`."]
    return blocks, record


def road_reduced(out: Path, seed: int, drive: Any, workers: int, clock: _Clock) -> tuple[list[Any], dict[str, Any]]:
    """The light DeepLabV3+ trained afresh on simulated frames for ``drive.iterations`` and scored on their
    validation split beside the full recipe's model (``weights/drive/light320_long``, when the repository's
    weights are there); returns the page's blocks and the summary's record. Long because it is the page's script:
    train, score, picture, one after another."""
    from freespace.drive import load_road_dataset
    from freespace.drive.pictures import overlay_picture
    from freespace.eval.segmentation import evaluate_segmentation
    from freespace.predict.segmentation import load_segmenter
    from freespace.synth.road_dataset import DATASET_CONFIG, generate_road_dataset
    from freespace.train.segmentation import SegTrainConfig, train_segmentation

    t0 = time.perf_counter()
    n_val = max(1, round(drive.frames / 7))
    config = dataclasses.replace(DATASET_CONFIG, width=drive.width, height=drive.height)
    root = generate_road_dataset(
        out / "road" / "data", drive.frames, seed, val_fraction=n_val / drive.frames, config=config, workers=workers
    )
    train, val = (load_road_dataset(root, "bdd100k", split) for split in ("train", "val"))
    clock.step(f"{_n(drive.frames, 'simulated road frame')} at {drive.width}x{drive.height}", t0)

    t0 = time.perf_counter()
    hw = (drive.height, drive.width)
    train_config = SegTrainConfig(
        base_size=hw,
        crop_size=hw,
        batch_size=drive.batch,
        iterations=drive.iterations,
        lr=DRIVE_LR,
        seed=seed,
        workers=0,  # frames decode and augment in this process: no worker start-up for a short run
        log_every=max(1, drive.iterations // 5),
        checkpoint_every=drive.iterations,
    )
    run_dir = _fresh(out / "road" / "model")
    trained = train_segmentation(
        train,
        train_config,
        run_dir,
        metadata={"data": str(root.relative_to(out.parent)), "format": "bdd100k"},
        log=None,
    )
    losses = trained.history["loss"]
    clock.step(f"light DeepLabV3+ trained {_n(drive.iterations, 'iteration')} of batch {drive.batch}", t0)

    t0 = time.perf_counter()
    reduced = load_segmenter(run_dir)
    scores = {"reduced": evaluate_segmentation(reduced, val)}
    full_path = find_repository_weights("drive/light320_long")
    models = {"reduced": reduced}
    if full_path is not None:
        models["full"] = load_segmenter(full_path)
        scores["full"] = evaluate_segmentation(models["full"], val)
    sample = val[0]
    panels = [overlay_picture(sample.image, sample.labels, val.scheme)]
    panels += [overlay_picture(sample.image, m.segment(sample.image), m.scheme) for m in models.values()]
    _png(out / "road_overlay.png", np.concatenate(panels, axis=1))
    clock.step("light DeepLabV3+ scored", t0)
    record = {
        "frames": drive.frames,
        "validation_frames": len(val),
        "iterations": drive.iterations,
        "batch": drive.batch,
        "loss": {"first": losses[0], "last": losses[-1]},
        **{name: _seg_scores(s) for name, s in scores.items()},
    }
    full_figure = (
        f"; the full recipe's model (`{full_path.relative_to(full_path.parents[2])}`) scores "
        f"{_pct(scores['full'].miou)} on the same {_n(len(val), 'frame')}"
        if "full" in scores
        else ""
    )
    figure = Figure(
        f"light DeepLabV3+ 4-class mIoU, {_n(len(val), 'simulated validation frame')}",
        _pct(scores["reduced"].miou),
        f"a reduced run: {_n(len(train), 'frame')}, {_n(drive.iterations, 'iteration')} of batch {drive.batch}, from "
        f"scratch (training loss {losses[0]:.2f} at first, {losses[-1]:.2f} at the end): what training at this size "
        f"gets, not the product's figure{full_figure}",
        f"the full recipe reaches {REFERENCES['light_full'].text()}",
    )
    names = "labels | reduced run" + (" | full recipe" if "full" in models else "")
    caption = f"{sample.name} (simulated, validation): {names}"
    return [Figures((figure,)), Gallery((Picture("training/road_overlay.png", caption),), wide=True)], record


def training_showcase(
    out: Path,
    seed: int,
    size: DemoSize,
    workers: int,
    barn: BarnDataset,
    shipped_accuracy: float,
    options: tuple[bool, bool],
    clock: _Clock,
) -> tuple[Section, dict[str, Any]]:
    """The training runs (module docstring, 3) in ``out/training/``: the page's section and the summary's
    record. ``shipped_accuracy``: the shipped collision model's on the barn set's test split; ``options``:
    (``--full``, with the road training)."""
    full, drive = options
    folder = out / "training"
    folder.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {}
    if full:
        collision_blocks, record["collision_full"] = collision_full(folder, seed, barn, clock)
        intro = (
            "The collision models trained at the paper's size (2000 frames a class, each model's default recipe), "
            "scored on the barn set's test frames."
        )
    else:
        collision_blocks, record["collision_reduced"] = cgmnet_reduced(
            folder, seed, size.epochs, barn, shipped_accuracy, clock
        )
        intro = (
            "Both training runs here are reduced to take a minute or two on a CPU: their figures show that the "
            "training works and where it stands at this size, and each stands beside what the full recipe reaches. "
            "The shipped models above are the product."
        )
    blocks: list[Any] = [intro, *collision_blocks]
    if drive:
        road_blocks, record["road_reduced"] = road_reduced(folder, seed, size.drive, workers, clock)
        blocks += road_blocks
    badge = "paper-sized collision run" if full else "reduced runs"
    return Section("Training, at small scale", tuple(blocks), badge=badge), record


# --------------------------------------------------------------------------------------------------- the run


def run(args: argparse.Namespace) -> int:
    from freespace.train.classifier import subnormals_flushed

    with subnormals_flushed():  # before torch starts its worker threads (CGMNet's training keeps its speed)
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    w, h = args.drive_size
    size = check_size(
        DemoSize(
            args.per_class,
            args.road_frames,
            args.real_frames,
            args.epochs,
            DriveSize(args.drive_frames, w, h, args.drive_iterations, args.drive_batch),
        )
    )  # before minutes of work
    clock = _Clock()
    final = Path(args.out)
    data = find_sample_data(args.data)
    print(f"freespace demo -> {final}/index.html")
    if data is None:
        print("real samples: not found (looked for shared/data beside the project; pass --data DIR); built-in only")
    with staged_output(final, args.overwrite) as out:  # the page and its pictures appear together, or not at all
        page, sections = _run_into(out, args, size, data, clock)
    page = final / page.relative_to(out)
    for line in _figure_lines(sections):
        print(line)
    print(f"demo done in {clock.total:.0f} s ({clock.cpu_total:.0f} CPU seconds); open {page} in a browser")
    return EXIT_OK


def _run_into(
    out: Path, args: argparse.Namespace, size: DemoSize, data: Path | None, clock: _Clock
) -> tuple[Path, list[Section]]:
    """Every part of the demo written into ``out``: (the page's path, its sections)."""
    sections, summary = [], {"seed": args.seed, "sample_data": None if data is None else str(data)}
    if not args.skip_drive:
        section, summary["road"] = road_showcase(out, args.seed, size, args.workers, data, clock)
        sections.append(section)
    section, summary["collision"], barn = collision_showcase(out, args.seed, size, args.workers, data, args.full, clock)
    sections.append(section)
    if not args.skip_training:
        shipped = summary["collision"]["barn_test"]["accuracy"]
        options = (args.full, not args.skip_drive)
        # the checkpoints name their frames relative to the demo's folder: it is written aside, then renamed
        barn = dataclasses.replace(barn, path=barn.path.relative_to(out))
        section, summary["training"] = training_showcase(
            out, args.seed, size, args.workers, barn, shipped, options, clock
        )
        sections.append(section)
    _write(out / "summary.json", (json.dumps(summary, indent=2, default=float) + "\n").encode())
    return write_page(_page(args, data, sections, clock), out / "index.html"), sections


def _page(args: argparse.Namespace, data: Path | None, sections: list[Section], clock: _Clock) -> Page:
    """The whole page: what ran, on what, in how long, and the sections."""
    found = (
        f"Real samples: `{data}`."
        if data is not None
        else "The real samples (`../shared/data`: BDD100K frames, RealSense D435 frames of a cow, an RGB-D frame) "
        "were not found; the page shows built-in, simulated frames only. Pass `--data DIR` where they are."
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    steps = ", ".join(f"{name} {seconds:.0f} s" for name, seconds, _ in clock.steps)
    intro = (
        "What freespace's shipped models do on frames they never saw, measured now on this machine, with what each "
        "figure means and the figure of the full evaluation beside it.",
        f"`freespace demo --seed {args.seed}{' --full' if args.full else ''}`: {clock.total:.0f} s on "
        f"{os.cpu_count()} cores ({clock.cpu_total:.0f} CPU seconds; load average {load:.1f} at the end). {found}",
        f"Where the time went: {steps}.",
    )
    return Page("freespace demo", intro, (*sections,))


def _figure_lines(sections: list[Section]) -> Iterator[str]:
    """The figures of the page, one console line each."""
    for section in sections:
        yield f"{section.title}{f' ({section.badge})' if section.badge else ''}:"
        for block in section.blocks:
            if isinstance(block, Figures):
                for f in block.rows:
                    yield f"  {f.name}: {f.value} (full evaluation: {f.reference.rsplit(' (', 1)[0]})"
