"""Metric monocular depth scores on a data set (predicting one image: :mod:`freespace.predict.depth`).

:func:`evaluate_depth_model` scores a model on a depth data set split (:func:`freespace.drive.depth_maps.
load_depth_dataset`) at the ground truth's resolution with the Eigen et al. metrics of
:mod:`freespace.eval.metrics.depth`, twice: as metric depth (no scaling: what a metric network is for) and with
per-image median scaling (monodepth2's protocol for scale-less methods: what the network knows about shape alone).
Valid ground truth is ``min_depth < gt < max_depth`` (defaults 1e-3 and 80 m, KITTI's), so 0 (sky, hood) never
counts. Optionally it writes a report folder with pictures: image | ground truth | prediction | AbsRel error.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.drive.depth_maps import DepthDataset, load_depth_dataset
from freespace.eval.metrics.depth import (
    METRIC_NAMES,
    DepthEvaluation,
    DepthMetrics,
    depth_metrics,
    format_depth_metrics,
    mean_depth_metrics,
)
from freespace.io.images import check_image_size, write_png
from freespace.predict.depth import ERROR_MAX, DepthPredictor, depth_picture, needs_ground_prior, predict_depth_timed
from freespace.synth.dataset_files import progress_bar

PathLike = str | os.PathLike[str]


def _clean(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else float(x)


def _metrics_dict(m: DepthMetrics) -> dict[str, Any]:
    return {
        **{k: _clean(v) for k, v in m.as_dict().items()},
        "n_valid": m.n_valid,
        "n_images": m.n_images,
        "scale": _clean(m.scale),
    }


@dataclass
class DepthEvalResult:
    """What :func:`evaluate_depth_model` found.

    Attributes:
        metric: Eigen metrics of the depth as predicted (metres), mean over frames.
        median_scaled: the same after per-frame median scaling (``scale_std``: how stable the scale is).
        names: the frames scored, in order.
        min_depth, max_depth: the valid ground-truth range, metres.
        forward_seconds, timed_frames: the forward passes timed (the first, a warm-up, left out when there are
            more), for frames per second.
        pictures: the pictures written.
    """

    metric: DepthEvaluation
    median_scaled: DepthEvaluation
    names: tuple[str, ...]
    min_depth: float
    max_depth: float | None
    forward_seconds: float = 0.0
    timed_frames: int = 0
    pictures: list[Path] = field(default_factory=list)

    @property
    def frames_per_second(self) -> float:
        """Forward passes per second at batch 1 (NaN when none was timed)."""
        return self.timed_frames / self.forward_seconds if self.forward_seconds > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary: ``metric`` and ``median_scaled`` (the seven metrics, n_valid, scale), frames..."""
        return {
            "frames": len(self.names),
            "min_depth": self.min_depth,
            "max_depth": self.max_depth,
            "metric": _metrics_dict(self.metric.mean),
            "median_scaled": {
                **_metrics_dict(self.median_scaled.mean),
                "scale_std": _clean(self.median_scaled.scale_std),
            },
            "frames_per_second": _clean(self.frames_per_second),
            "per_frame": [
                {"name": n, "metric": _metrics_dict(a), "median_scaled": _metrics_dict(b)}
                for n, a, b in zip(self.names, self.metric.per_image, self.median_scaled.per_image, strict=True)
            ],
            "pictures": [str(p) for p in self.pictures],
        }

    def to_text(self) -> str:
        """The two tables (metric, median-scaled) as papers print them, and the frame rate."""
        m, s = self.median_scaled.mean, self.median_scaled
        return (
            f"{len(self.names)} frames, valid depth {self.min_depth:g}..{self.max_depth} m, "
            f"{self.frames_per_second:.1f} frames/s (forward, batch 1)\n"
            f"metric depth (no scaling):\n{format_depth_metrics(self.metric.mean)}\n"
            f"median scaling (scale {m.scale:.3f} +- {s.scale_std:.3f}):\n{format_depth_metrics(m)}"
        )

    def to_markdown(self) -> str:
        """A Markdown report: both tables and the pictures."""
        head = "| | " + " | ".join(METRIC_NAMES) + " |\n|---|" + "---|" * len(METRIC_NAMES) + "\n"
        rows = "".join(
            f"| {label} | " + " | ".join(f"{getattr(ev.mean, k):.3f}" for k in METRIC_NAMES) + " |\n"
            for label, ev in (("metric", self.metric), ("median scaled", self.median_scaled))
        )
        pics = "".join(f"![{p.stem}](pictures/{p.name})\n" for p in self.pictures)
        return (
            f"# Depth evaluation\n\n{len(self.names)} frames; valid ground truth {self.min_depth:g} .. "
            f"{self.max_depth} m; {self.frames_per_second:.1f} frames/s (forward, batch 1).\n\n{head}{rows}\n"
            + (f"Image, ground truth, prediction, AbsRel error (0 .. {ERROR_MAX}):\n\n{pics}" if pics else "")
        )


def evaluate_depth_model(
    model: nn.Module | DepthPredictor,
    data: DepthDataset | PathLike,
    split: str = "val",
    *,
    input_size: Sequence[int] | None = None,
    min_depth: float = 1e-3,
    max_depth: float | None = 80.0,
    limit: int | None = None,
    report_dir: PathLike | None = None,
    pictures: int = 4,
    log: Callable[[str], None] | None = None,
    progress: bool = True,
) -> DepthEvalResult:
    """Score a depth model on a split, at the ground truth's resolution, with and without median scaling.

    Args:
        model: a depth network (then ``input_size`` applies) or a :class:`DepthPredictor` (its own input size
            unless ``input_size`` is given).
        data: a :class:`DepthDataset`, or a data set folder whose ``split`` is read with ``load_depth_dataset``.
        split: the split of a folder (ignored for a DepthDataset).
        input_size: (h, w) frames are resized to for the model; None: the predictor's, or each frame's own size.
        min_depth, max_depth: valid ground truth lies strictly between them (metres; max None: no cap); the
            prediction is clipped to the same range (monodepth2's protocol).
        limit: only the first ``limit`` frames (None: all).
        report_dir: when given, ``report.json``, ``report.md`` and ``pictures/<name>.png`` for the first
            ``pictures`` frames are written there.
        pictures: number of pictures (0: none).
        log: progress lines (None: silent).
        progress: a tqdm bar of the frames on stderr (only on a terminal).

    Raises:
        FreespaceInputError: an empty data set, a frame that cannot be read, or no valid ground-truth pixel.
    """
    net, size, depth_range, flip = _resolve_model(model, input_size)
    dataset = data if isinstance(data, DepthDataset) else load_depth_dataset(data, split)
    n = len(dataset) if limit is None else min(len(dataset), max(int(limit), 0))
    if n == 0:
        raise FreespaceInputError("nothing to evaluate: the data set is empty")
    lo_c, hi_c = depth_range if depth_range is not None else (0.5, 80.0)
    out = None if report_dir is None else Path(report_dir)
    metric, scaled, names, pics = [], [], [], []
    seconds, timed = 0.0, 0
    with progress_bar(n, "depth eval", progress) as bar:
        for i in range(n):
            frame = dataset[i]
            camera = frame.camera() if needs_ground_prior(net) else None
            pred, dt = predict_depth_timed(net, frame.image, size, camera, flip)
            if i > 0 or n == 1:  # the first forward pass warms up
                seconds += dt
                timed += 1
            kwargs = {"min_depth": min_depth, "max_depth": max_depth}
            try:
                metric.append(depth_metrics(pred, frame.depth, **kwargs))
                scaled.append(depth_metrics(pred, frame.depth, median_scaling=True, **kwargs))
            except FreespaceInputError as exc:
                raise FreespaceInputError(f"frame {frame.name}: {exc.reason}", frame.depth_path) from None
            names.append(frame.name)
            if out is not None and i < pictures:
                picture = depth_picture(frame.image, pred, frame.depth, min_depth=lo_c, max_depth=hi_c)
                pics.append(write_png(out / "pictures" / f"{frame.name}.png", picture))
            if log is not None and (i + 1) % 100 == 0:
                log(f"evaluated {i + 1}/{n} frames")
            bar.update(1)
    result = DepthEvalResult(
        metric=_summary(metric),
        median_scaled=_summary(scaled),
        names=tuple(names),
        min_depth=float(min_depth),
        max_depth=None if max_depth is None else float(max_depth),
        forward_seconds=seconds,
        timed_frames=timed,
        pictures=pics,
    )
    if out is not None:
        _write_report(out, result)
    return result


def _resolve_model(
    model: nn.Module | DepthPredictor, input_size: Sequence[int] | None
) -> tuple[nn.Module, tuple[int, int] | None, tuple[float, float] | None, bool]:
    """(the network, the (h, w) frames are resized to (None: each at its own size), its output range in metres
    (None: unbounded), whether each frame is averaged with its mirror) of a network or a predictor."""
    if isinstance(model, DepthPredictor):
        size = model.input_size if input_size is None else check_image_size(input_size, "input_size")
        return model.model, size, model.depth_range, model.flip_average
    size = None if input_size is None else check_image_size(input_size, "input_size")
    return model, size, DepthPredictor(model).depth_range, False


def _summary(per_image: list[DepthMetrics]) -> DepthEvaluation:
    """The per-image metrics, their mean and the spread of the median scales over the images with valid pixels."""
    scales = [m.scale for m in per_image if m.n_valid > 0]
    return DepthEvaluation(tuple(per_image), mean_depth_metrics(per_image), float(np.std(scales)) if scales else 0.0)


def _write_report(out: Path, result: DepthEvalResult) -> None:
    """``report.json`` and ``report.md`` in ``out``, each atomically."""
    write_bytes = (json.dumps(result.to_dict(), indent=2) + "\n").encode("utf-8")
    with atomic_write(out / "report.json") as tmp:
        tmp.write_bytes(write_bytes)
    with atomic_write(out / "report.md") as tmp:
        tmp.write_text(result.to_markdown(), encoding="utf-8")


__all__ = ["DepthEvalResult", "evaluate_depth_model"]
