"""Drivable-space segmentation at inference: one road image in, one class map out.

A model is fed the way it was trained (``freespace.train.segmentation``)::

    image (H, W, 3) uint8 RGB
    resize to the model's input size (h, w)      bilinear (Pillow: antialiased when shrinking), as in training
    (1, 3, h, w) float in [0, 1]                 the model normalises inside
    logits (1, C, h, w)
    resize logits to (H, W), argmax              bilinear on the logits (DeepLab's way), then class ids (H, W)

so the class map is always at the input image's size, whatever the model was trained at. The input size comes
from the checkpoint (``metadata["input_size"]``, the training's ``base_size``); a model without one sees every
image at its own size. Scores on a data set: :mod:`freespace.eval.segmentation`.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from freespace.core.errors import FreespaceInputError
from freespace.drive.labels import SCHEMES, LabelScheme
from freespace.io.images import check_image_size, check_rgb, resize_image

PathLike = str | os.PathLike[str]


def _device_of(model: nn.Module) -> torch.device:
    for p in model.parameters():
        return p.device
    return torch.device("cpu")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def check_scales(scales: object, what: str = "scales") -> tuple[float, ...]:
    """``scales`` as a tuple of 1-8 finite factors in [0.25, 4]; else FreespaceInputError saying what came."""
    try:
        values = tuple(float(v) for v in scales)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise FreespaceInputError(f"{what} must be a list of numbers, got {scales!r}") from None
    if isinstance(scales, str | bytes) or not 1 <= len(values) <= 8:
        raise FreespaceInputError(f"{what} must be 1 to 8 numbers, got {scales!r}")
    for v in values:
        if not (math.isfinite(v) and 0.25 <= v <= 4.0):
            raise FreespaceInputError(f"{what}: each scale must be a number in [0.25, 4], got {v!r}")
    return values


def _scaled(size: tuple[int, int], scale: float) -> tuple[int, int]:
    """(h, w) times ``scale``, rounded, at least 1 pixel each."""
    return max(1, round(size[0] * scale)), max(1, round(size[1] * scale))


@torch.no_grad()
def predict_timed(
    model: nn.Module,
    image: np.ndarray,
    input_size: tuple[int, int] | None,
    flip_average: bool = False,
    scales: tuple[float, ...] = (1.0,),
) -> tuple[np.ndarray, float]:
    """(class map (H, W) uint8 at the image's size, seconds of the forward pass(es)): :func:`segment_image`
    with the forward pass timed (synchronised on CUDA; resizing is not timed), for evaluation and benchmarks.

    One plain pass (``scales`` (1.0,), no flip) argmaxes the logits; otherwise the class probabilities of every
    pass (each scale of the input size, each mirrored too with ``flip_average``), resized to the input size,
    are summed: DeepLab's multi-scale and flipped inference.
    """
    h, w = image.shape[:2]
    base = (h, w) if input_size is None else input_size
    device = _device_of(model)

    def tensor(size: tuple[int, int]) -> torch.Tensor:
        x = resize_image(image, size)
        if not x.flags.writeable:  # torch wants writable memory (read-only arrays come from np.asarray(PIL image))
            x = x.copy()
        return torch.from_numpy(np.ascontiguousarray(x)).to(device).permute(2, 0, 1)[None].float().div_(255.0)

    inputs = [tensor(_scaled(base, s)) for s in scales]  # resizing is not timed
    model.eval()
    _sync(device)
    t0 = time.perf_counter()
    if len(inputs) == 1 and not flip_average:
        logits = model(inputs[0])  # (1, C, h, w)
    else:
        logits = None
        for t in inputs:
            passes = [torch.softmax(model(t), dim=1)]
            if flip_average:  # the mirror's probabilities, mirrored back
                passes.append(torch.flip(torch.softmax(model(torch.flip(t, dims=[-1])), dim=1), dims=[-1]))
            for prob in passes:
                if prob.shape[-2:] != base:
                    prob = F.interpolate(prob, size=base, mode="bilinear", align_corners=False)
                logits = prob if logits is None else logits + prob
        logits = logits / (len(inputs) * (2 if flip_average else 1))
    _sync(device)
    seconds = time.perf_counter() - t0
    if logits.shape[-2:] != (h, w):  # boundaries at the image's resolution, not the model's
        logits = F.interpolate(logits, size=(h, w), mode="bilinear", align_corners=False)
    pred = logits[0].argmax(0).to(torch.uint8).cpu().numpy()  # (H, W)
    return pred, seconds


def segment_image(
    model: nn.Module,
    image: np.ndarray,
    input_size: Sequence[int] | None = None,
    flip_average: bool = False,
    scales: Sequence[float] = (1.0,),
) -> np.ndarray:
    """The class map of one road image, at the image's size.

    Args:
        model: a segmentation network taking (B, 3, h, w) RGB floats in [0, 1] and giving logits (B, C, h, w),
            e.g. a DeepLabV3Plus; it is put in eval mode and run on its own device.
        image: (H, W, 3) uint8 RGB.
        input_size: (h, w) the model was trained at (the image is resized to it, bilinear, and the prediction
            back, nearest); None: the image's own size.
        flip_average: also run the left-right mirrored image and take the class of the mean of the two
            softmaxes (the mirror's mirrored back): test-time flipping, twice the forward cost. A road mirrored
            is still a road (training mirrors too), and ego and other lanes keep their meaning.
        scales: factors of the input size to segment at (DeepLab's multi-scale inference, e.g. 0.75, 1, 1.25,
            1.5): the class probabilities of every scale (and of every mirror) are resized to the input size and
            averaged; one forward pass per scale (two with ``flip_average``). (1.0,): one pass.

    Returns:
        (H, W) uint8 class ids 0..C-1.

    Raises:
        FreespaceInputError: ``image`` is not (H, W, 3) uint8, ``input_size`` is not two integers >= 1, or
            ``scales`` not 1-8 numbers in [0.25, 4].
    """
    check_rgb(image)
    size = None if input_size is None else check_image_size(input_size, "input_size")
    return predict_timed(model, image, size, bool(flip_average), check_scales(scales))[0]


@dataclass(frozen=True)
class Segmenter:
    """A segmentation model with what feeding it and reading its output need.

    Attributes:
        model: the network (eval mode), logits in ``scheme``'s class order.
        scheme: the label scheme of its classes (ids, palette, ignore index).
        input_size: (h, w) images are resized to, or None (each image at its own size).
        info: the checkpoint's JSON card (empty for a model not loaded from one).
        path: the checkpoint it came from, or None.
        flip_average: segment each image and its mirror and average (:func:`segment_image`).
        scales: factors of the input size each image is segmented at, probabilities averaged (:func:`segment_image`).
    """

    model: nn.Module
    scheme: LabelScheme
    input_size: tuple[int, int] | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = None
    flip_average: bool = False
    scales: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        classes = tuple(getattr(getattr(self.model, "config", None), "classes", ()) or ())
        if classes and classes != self.scheme.classes:
            raise FreespaceInputError(
                f"the model's classes {list(classes)} differ from scheme {self.scheme.name!r}'s "
                f"{list(self.scheme.classes)}",
                self.path,
            )
        if self.input_size is not None:
            object.__setattr__(self, "input_size", check_image_size(self.input_size, "input_size"))
        if not isinstance(self.flip_average, bool):
            raise FreespaceInputError(f"flip_average must be true or false, got {self.flip_average!r}")
        object.__setattr__(self, "scales", check_scales(self.scales))

    def segment(self, image: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class ids of an (H, W, 3) uint8 RGB image; see :func:`segment_image`."""
        return segment_image(self.model, image, self.input_size, self.flip_average, self.scales)


def load_segmenter(
    path: PathLike,
    *,
    device: str | torch.device = "cpu",
    flip_average: bool = False,
    scales: Sequence[float] = (1.0,),
) -> Segmenter:
    """Load a segmentation checkpoint (a run folder, its ``model.json`` or ``model.safetensors``).

    The label scheme is the one training recorded (``metadata["scheme"]``); a checkpoint without one is matched
    with the built-in scheme of the same classes. The input size is ``metadata["input_size"]`` (None when absent).
    ``flip_average``: the segmenter averages each image with its mirror; ``scales``: it segments each image at
    these factors of the input size and averages (:func:`segment_image`).

    Raises:
        FreespaceInputError: naming the file: missing or malformed checkpoint, not a segmentation model, a
            scheme that does not describe its classes.
    """
    from freespace.models.checkpoint import load_task_checkpoint

    model, info, json_path = load_task_checkpoint(path, "segmentation", device=device)
    meta = info.get("metadata") or {}
    classes = tuple(info.get("classes") or ())
    if isinstance(meta.get("scheme"), Mapping):
        scheme = LabelScheme.from_dict(meta["scheme"], json_path)
    else:
        matches = [s for s in SCHEMES.values() if s.classes == classes]
        if not matches:
            raise FreespaceInputError(
                f"the checkpoint records no label scheme and no built-in scheme has its classes {list(classes)}",
                json_path,
            )
        scheme = matches[0]
    size = meta.get("input_size")
    model = model.to(memory_format=torch.channels_last)  # the layout DeepLabV3Plus computes in (faster on a CPU)
    try:
        return Segmenter(
            model, scheme, None if size is None else tuple(size), info, json_path, flip_average, tuple(scales)
        )
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, json_path) from exc


def drivable_ids(scheme: LabelScheme) -> tuple[int, ...]:
    """The classes that are drivable: those BDD100K's ``direct`` and ``alternative`` areas map to (ignore left out).

    ``default``: (1, 2), ego lane and other lanes; ``binary`` and ``drivable_obstacles``: (1,).
    """
    ids = {scheme.bdd_drivable["direct"], scheme.bdd_drivable["alternative"]} - {scheme.ignore_index}
    return tuple(sorted(ids))
