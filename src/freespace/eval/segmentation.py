"""Drivable-space segmentation scores on a data set (segmenting one image: :mod:`freespace.predict.segmentation`).

``evaluate_segmentation`` runs a model over a :class:`~freespace.drive.datasets.RoadDataset` and counts a pixel
confusion matrix at the labels' resolution: per-class IoU, mIoU, pixel accuracy, the binary drivable IoU (every
drivable class as one) and the same split by frame condition (night, rain, ...). Frames per second time only the
model's forward pass at batch 1 (the first frame, a warm-up, is left out when there are more), synchronised on
CUDA, so resizing and file decoding do not count.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.drive.datasets import RoadDataset, RoadSample
from freespace.drive.labels import CAMVID_OBSTACLE_IDS, IDD_LITE_OBSTACLE_IDS, SCHEMES, LabelScheme
from freespace.drive.pictures import labels_and_prediction
from freespace.eval.metrics.segmentation import ALL, ConfusionMatrix, binary_drivable_iou
from freespace.io.images import png_bytes
from freespace.predict.segmentation import Segmenter, drivable_ids, predict_timed
from freespace.synth.dataset_files import progress_bar

PathLike = str | os.PathLike[str]


#: The source label ids of vehicles and people, by source (for the obstacle IoU where a source labels them).
SOURCE_OBSTACLE_IDS: dict[str, tuple[int, ...]] = {"camvid": CAMVID_OBSTACLE_IDS, "idd": IDD_LITE_OBSTACLE_IDS}


def evaluation_scheme(scheme: LabelScheme) -> LabelScheme:
    """The scheme to read evaluation data in for a model of ``scheme``: its own, or, when it has no partial labels
    (a checkpoint saved before they existed), the built-in scheme of the same classes, in which CamVid's and IDD's
    road surface is a partial label the binary drivable IoU counts (in the old one it is ignored)."""
    if scheme.partial:
        return scheme
    same = [s for s in SCHEMES.values() if (s.classes, s.ignore_index) == (scheme.classes, scheme.ignore_index)]
    return same[0] if same else scheme


def _clean(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


@dataclass
class SegEvalResult:
    """What ``evaluate_segmentation`` found.

    Attributes:
        classes: class names by id.
        confusion: the whole set's pixel confusion matrix (rows target, columns prediction).
        conditions: condition tag -> the confusion matrix of the frames carrying it.
        condition_frames: condition tag -> number of frames.
        frames: frames evaluated.
        forward_seconds: seconds of forward passes counted in ``frames_per_second``.
        timed_frames: frames those seconds cover.
        drivable: the class ids the binary drivable IoU merges.
        overlays: overlay pictures written, if any.
        overlay_conditions: the condition tags of each overlay's frame.
        flip_average: whether each frame was averaged with its mirror (frames/s then counts both passes).
        scales: the factors of the input size each frame was segmented at (frames/s counts every pass).
        binary: the whole set's 2 x 2 matrix of drivable (1) against the rest (0): predicted drivable classes
            against the labels' drivable classes, or road surface where a source labels only that (CamVid, IDD:
            their partial labels, which the class matrix leaves out).
        condition_binary: condition tag -> its frames' binary matrix.
        obstacle: where the source labels its own vehicles and people (CamVid, IDD: ``RoadSample.source_ids``),
            the 2 x 2 matrix of the obstacle class against them; None elsewhere. BDD100K's obstacle is a vehicle
            or person on the drivable area, theirs any vehicle or person: a parked car beside the road is theirs
            and not ours, so this IoU is bounded well below 1 by the definitions.
        frame_binary_iou: frame name -> its binary drivable IoU (NaN where it has no drivable pixel either way).
    """

    classes: tuple[str, ...]
    confusion: ConfusionMatrix
    conditions: dict[str, ConfusionMatrix] = field(default_factory=dict)
    condition_frames: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    forward_seconds: float = 0.0
    timed_frames: int = 0
    drivable: tuple[int, ...] = ()
    overlays: list[Path] = field(default_factory=list)
    overlay_conditions: list[tuple[str, ...]] = field(default_factory=list)
    flip_average: bool = False
    scales: tuple[float, ...] = (1.0,)
    binary: ConfusionMatrix | None = None
    condition_binary: dict[str, ConfusionMatrix] = field(default_factory=dict)
    obstacle: ConfusionMatrix | None = None
    frame_binary_iou: dict[str, float] = field(default_factory=dict)

    @property
    def frames_per_second(self) -> float:
        """Model forward passes per second at batch 1 (NaN when nothing was timed)."""
        return self.timed_frames / self.forward_seconds if self.forward_seconds > 0 else float("nan")

    def _binary(self, cm: ConfusionMatrix, binary: ConfusionMatrix | None = None) -> float:
        if binary is not None:
            return binary_drivable_iou(binary, (1,))
        return binary_drivable_iou(cm, self.drivable) if self.drivable else float("nan")

    def summary(self, cm: ConfusionMatrix, binary: ConfusionMatrix | None = None) -> dict[str, Any]:
        """Per-class IoU, mIoU, pixel accuracy and binary drivable IoU of one matrix (NaN as None); the binary
        figure from ``binary`` when given (partial labels), else from merging the drivable classes of ``cm``."""
        return {
            "iou": {n: _clean(v) for n, v in zip(self.classes, cm.iou(), strict=True)},
            "miou": _clean(cm.miou()),
            "pixel_accuracy": _clean(cm.pixel_accuracy()),
            "binary_drivable_iou": _clean(self._binary(cm, binary)),
            "pixels": cm.total,
            **({} if binary is None else {"binary_pixels": binary.total}),
        }

    @property
    def miou(self) -> float:
        return self.confusion.miou()

    @property
    def pixel_accuracy(self) -> float:
        return self.confusion.pixel_accuracy()

    @property
    def binary_drivable_iou(self) -> float:
        return self._binary(self.confusion, self.binary)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary: the whole set's scores, frames/s, then per condition (NaN as None)."""
        return {
            "frames": self.frames,
            "classes": list(self.classes),
            **self.summary(self.confusion, self.binary),
            "drivable_classes": [self.classes[i] for i in self.drivable],
            "obstacle_iou": None if self.obstacle is None else _clean(float(self.obstacle.iou()[1])),
            "frames_per_second": _clean(self.frames_per_second),
            "flip_average": self.flip_average,
            "scales": list(self.scales),
            "conditions": {
                tag: {"frames": self.condition_frames.get(tag, 0), **self.summary(cm, self.condition_binary.get(tag))}
                for tag, cm in sorted(self.conditions.items())
            },
            "confusion": self.confusion.matrix.tolist(),
            "overlays": [str(p) for p in self.overlays],
        }

    def _passes(self) -> str:
        """How each frame was segmented when not by one plain pass, e.g. ", flipped, scales 0.75/1/1.25"."""
        text = ", flipped" if self.flip_average else ""
        if tuple(self.scales) != (1.0,):
            text += ", scales " + "/".join(f"{s:g}" for s in self.scales)
        return text

    def to_text(self) -> str:
        """A few readable lines: per-class IoU, the whole set's scores, per condition, frames/s."""

        def pct(x: float | None) -> str:
            return "  n/a" if x is None else f"{100 * x:5.1f}"

        d = self.to_dict()
        width = max(len(c) for c in self.classes)
        lines = [f"{self.frames} frames, {d['pixels']} labelled pixels"]
        lines += [f"  IoU {name:<{width}}  {pct(v)} %" for name, v in d["iou"].items()]
        lines.append(
            f"mIoU {pct(d['miou'])} %, pixel accuracy {pct(d['pixel_accuracy'])} %, "
            f"binary drivable IoU {pct(d['binary_drivable_iou'])} % ({' + '.join(d['drivable_classes']) or 'none'})"
        )
        if d["obstacle_iou"] is not None:
            lines.append(
                f"obstacle IoU {pct(d['obstacle_iou'])} % (against every vehicle and person the source labels)"
            )
        for tag, c in d["conditions"].items():
            lines.append(
                f"  {tag}: {c['frames']} frames, mIoU {pct(c['miou'])} %, pixel accuracy {pct(c['pixel_accuracy'])} "
                f"%, binary drivable IoU {pct(c['binary_drivable_iou'])} %"
            )
        fps = d["frames_per_second"]
        lines.append(f"{'n/a' if fps is None else f'{fps:.1f}'} frames/s (model forward, batch 1{self._passes()})")
        return "\n".join(lines)

    def to_markdown(self) -> str:
        """The report's tables: per class, then per condition."""
        d = self.to_dict()

        def pct(x: float | None) -> str:
            return "n/a" if x is None else f"{100 * x:.1f}"

        fps = "n/a" if d["frames_per_second"] is None else f"{d['frames_per_second']:.1f}"
        out = [
            "# Drivable-space segmentation",
            "",
            f"{self.frames} frames; {pct(d['miou'])} % mIoU, {pct(d['pixel_accuracy'])} % pixel accuracy, "
            f"{pct(d['binary_drivable_iou'])} % binary drivable IoU; "
            f"{fps} frames/s{self._passes()}.",
            "",
            "| class | IoU % |",
            "|---|---:|",
            *(f"| {n} | {pct(v)} |" for n, v in d["iou"].items()),
            "",
            "| condition | frames | mIoU % | pixel accuracy % | binary drivable IoU % |",
            "|---|---:|---:|---:|---:|",
            *(
                f"| {t} | {c['frames']} | {pct(c['miou'])} | {pct(c['pixel_accuracy'])} | "
                f"{pct(c['binary_drivable_iou'])} |"
                for t, c in d["conditions"].items()
            ),
        ]
        if self.overlays:
            out += ["", "Overlays (left: labels, right: prediction):", ""]
            tags = self.overlay_conditions or [()] * len(self.overlays)
            for p, t in zip(self.overlays, tags, strict=True):
                out += [f"{p.stem}: {', '.join(t) or 'no condition tag'}", "", f"![{p.stem}](overlays/{p.name})", ""]
        return "\n".join(out) + "\n"


def _write_bytes(path: Path, data: bytes) -> None:
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)


def evaluate_segmentation(
    segmenter: Segmenter,
    dataset: RoadDataset,
    *,
    report_dir: PathLike | None = None,
    overlays: int = 4,
    limit: int | None = None,
    log: Callable[[str], None] | None = None,
    progress: bool = True,
    on_frame: Callable[[RoadSample, np.ndarray], None] | None = None,
) -> SegEvalResult:
    """Score a segmenter on a road data set split; optionally write a report folder.

    Args:
        segmenter: the model and its scheme; the data set's scheme must have the same classes and ignore index.
        dataset: the frames, labels (H, W) uint8 in the scheme's ids with ``ignore_index`` not counted.
        report_dir: when given, ``report.json``, ``report.md`` and ``overlays/<name>.png`` (labels | prediction
            blended over the image, titled, with a legend of the class colours) for the first ``overlays`` frames
            are written there.
        overlays: overlay pictures of the first frames (0: none); with any, the first frame of every condition
            (night, glare, rain, unmarked, construction...) is pictured as well.
        limit: evaluate only the first ``limit`` frames (None: all).
        log: progress lines (None: silent).
        progress: a tqdm bar of the frames on stderr (only on a terminal).
        on_frame: called with each frame and its prediction ((H, W) uint8 class ids of the model's scheme), for
            a caller that uses the prediction further (measuring it, drawing it) without segmenting again.

    Raises:
        FreespaceInputError: schemes that disagree, an empty data set, or a frame that cannot be read.
    """
    scheme = segmenter.scheme
    ds = dataset.scheme
    if ds.classes != scheme.classes or ds.ignore_index != scheme.ignore_index:
        raise FreespaceInputError(
            f"the data set's scheme {ds.name!r} ({list(ds.classes)}, ignore {ds.ignore_index}) differs from the "
            f"model's {scheme.name!r} ({list(scheme.classes)}, ignore {scheme.ignore_index})"
        )
    n = len(dataset) if limit is None else min(len(dataset), max(int(limit), 0))
    if n == 0:
        raise FreespaceInputError("nothing to evaluate: the data set is empty")
    result = SegEvalResult(
        classes=scheme.classes,
        confusion=ConfusionMatrix(scheme.num_classes, scheme.ignore_index),
        drivable=drivable_ids(scheme),
        frames=n,
        flip_average=segmenter.flip_average,
        scales=segmenter.scales,
    )
    counter = _FrameCounter(result, scheme, ds)
    out = None if report_dir is None else Path(report_dir)
    pictured: set[str] = set()
    with progress_bar(n, "segmentation eval", progress) as bar:
        for i in range(n):
            sample = dataset[i]
            pred, seconds = predict_timed(
                segmenter.model, sample.image, segmenter.input_size, segmenter.flip_average, segmenter.scales
            )
            if i > 0 or n == 1:  # the first forward pass warms up (allocations, kernel selection)
                result.forward_seconds += seconds
                result.timed_frames += 1
            counter.count(sample, pred)
            # The first ``overlays`` frames, then the first frame of each condition not pictured yet (the thesis's
            # figures: night, glare, rain, unmarked roads, construction...).
            new_tags = sorted(t for t in sample.conditions if t != ALL and t not in pictured)
            if out is not None and overlays > 0 and (i < overlays or new_tags):
                _picture(result, out, sample, pred, scheme)
                pictured.update(new_tags)
            if on_frame is not None:
                on_frame(sample, pred)
            bar.update(1)
            if log is not None and (i + 1) % 100 == 0:
                log(f"evaluated {i + 1}/{n} frames")
    if out is not None:
        _write_bytes(out / "report.json", (json.dumps(result.to_dict(), indent=2) + "\n").encode())
        _write_bytes(out / "report.md", result.to_markdown().encode())
    return result


class _FrameCounter:
    """Adds one frame's prediction to a :class:`SegEvalResult`: the class matrix, the binary drivable matrix of
    a data set with partial labels (road surface only), the frame's binary IoU, the obstacle matrix where the
    source labels its own vehicles and people, and the matrices of the frame's conditions."""

    def __init__(self, result: SegEvalResult, scheme: LabelScheme, ds: LabelScheme) -> None:
        self.result, self.scheme = result, scheme
        self.partial = bool(ds.partial)
        if self.partial:  # partial labels (road surface only): the binary figure from its own matrix
            result.binary = ConfusionMatrix(2, 255)
            self.binary_target = ds.drivable_target_lut()  # (256,) 1 drivable / road surface, 0 not, 255 unknown
            self.binary_pred = np.zeros(256, dtype=np.uint8)
            self.binary_pred[list(result.drivable)] = 1

    def count(self, sample: RoadSample, pred: np.ndarray) -> None:
        """Count ``pred`` (H, W) uint8 class ids against ``sample``'s labels (H, W)."""
        result, scheme = self.result, self.scheme
        c, ign = scheme.num_classes, scheme.ignore_index
        labels = sample.labels
        frame_binary = None
        if self.partial:
            frame_binary = ConfusionMatrix(2, 255).update(self.binary_pred[pred], self.binary_target[labels])
            result.binary += frame_binary
            labels = np.where(labels >= c, np.uint8(ign), labels)  # sets are no class: out of the class matrix
        frame = ConfusionMatrix(c, ign).update(pred, labels)
        result.confusion += frame
        result.frame_binary_iou[sample.name] = result._binary(frame, frame_binary)
        obstacle_ids = SOURCE_OBSTACLE_IDS.get(sample.source)
        if sample.source_ids is not None and obstacle_ids is not None:
            if result.obstacle is None:
                result.obstacle = ConfusionMatrix(2, 255)
            target = np.isin(sample.source_ids, obstacle_ids).astype(np.uint8)
            target[sample.labels == ign] = 255  # the source's unlabelled pixels
            result.obstacle.update((pred == scheme.obstacle).astype(np.uint8), target)
        for tag in sorted(sample.conditions):
            if tag == ALL:
                continue
            if tag not in result.conditions:
                result.conditions[tag] = ConfusionMatrix(c, ign)
                result.condition_frames[tag] = 0
                if self.partial:
                    result.condition_binary[tag] = ConfusionMatrix(2, 255)
            result.conditions[tag] += frame
            result.condition_frames[tag] += 1
            if frame_binary is not None:
                result.condition_binary[tag] += frame_binary


def _picture(result: SegEvalResult, out: Path, sample: RoadSample, pred: np.ndarray, scheme: LabelScheme) -> None:
    """Write ``overlays/<name>.png`` (labels | prediction, each blended over the image with its legend, under a
    strip titling the panels) and list it in ``result`` with the frame's condition tags."""
    picture = labels_and_prediction(sample.image, sample.labels, pred, scheme)
    path = out / "overlays" / f"{sample.name}.png"
    _write_bytes(path, png_bytes(picture))
    result.overlays.append(path)
    result.overlay_conditions.append(tuple(sorted(t for t in sample.conditions if t != ALL)))
