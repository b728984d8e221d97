"""Metric monocular depth at inference: one road image in, one depth map in metres out; depth pictures.

A depth network is fed the way it was trained (``freespace.train.depth``)::

    image (H, W, 3) uint8 RGB
    resize to the model's input size (h, w)      bilinear (Pillow: antialiased when shrinking), as in training
    (1, 3, h, w) float in [0, 1]                 the model normalises inside
    depth (1, 1, h, w) metres                    bounded to [min_depth_m, max_depth_m] by the model
    resize back to (H, W)                        bilinear (torch, align_corners=False): stays inside the bounds

Resizing the whole frame keeps the field of view, so metric depth is unchanged: every pixel still sees what it saw,
only coarser. The input size comes from the checkpoint (``metadata["input_size"]``); a model without one sees each
image at its own size. Scores on a data set: :mod:`freespace.eval.depth`.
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

from freespace.core.annotate import colour_bar, font_size, titled_panels
from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import RoadCamera
from freespace.geometry.ground import ground_inverse_depth
from freespace.io.images import check_image_size, check_rgb, resize_image

PathLike = str | os.PathLike[str]


#: Colour map of the depth pictures (matplotlib's name); near is bright.
DEPTH_CMAP = "magma"


#: Colour map of the AbsRel error picture, and the error shown at its top colour.
ERROR_CMAP = "inferno"


ERROR_MAX = 0.5


def _device_of(model: nn.Module) -> torch.device:
    for p in model.parameters():
        return p.device
    return torch.device("cpu")


def needs_ground_prior(model: nn.Module) -> bool:
    """Whether a depth model takes the flat-ground prior of a calibrated camera as a second input."""
    return bool(getattr(model, "needs_ground_prior", False))


def _ground_input(
    model: nn.Module, camera: RoadCamera | None, shape: tuple[int, int], size: tuple[int, int], device: torch.device
) -> torch.Tensor | None:
    """The (1, 1, h, w) ground prior a ground-prior model needs for an image of ``shape`` fed at ``size``."""
    if not needs_ground_prior(model):
        return None
    if camera is None:
        raise FreespaceInputError(
            "this depth model takes the flat-ground prior of a calibrated camera (ground_prior); give the camera "
            "calibration (--calib FILE, or calib/<split>/<name>.json beside the depth maps)"
        )
    camera = camera.for_image_size(shape)
    g = ground_inverse_depth(camera, size)
    return torch.from_numpy(g).to(device)[None, None]


def _forward(model: nn.Module, t: torch.Tensor, ground: torch.Tensor | None, flip_average: bool) -> torch.Tensor:
    """(1, 1, h, w) metres; with ``flip_average`` the harmonic mean of the image's and its mirror's depth."""
    depth = model(t) if ground is None else model(t, ground)
    if not flip_average:
        return depth
    t_m = torch.flip(t, dims=[-1])
    mirrored = model(t_m) if ground is None else model(t_m, torch.flip(ground, dims=[-1]))
    if mirrored.shape != depth.shape:
        raise FreespaceInputError(f"a depth model must return (B, 1, h, w) metres, got {tuple(mirrored.shape)}")
    return 2.0 / (1.0 / depth + 1.0 / torch.flip(mirrored, dims=[-1]))


@torch.no_grad()
def predict_depth_timed(
    model: nn.Module,
    image: np.ndarray,
    input_size: tuple[int, int] | None,
    camera: RoadCamera | None = None,
    flip_average: bool = False,
) -> tuple[np.ndarray, float]:
    """(depth (H, W) float32 metres at the image's size, seconds of the forward pass(es))."""
    h, w = image.shape[:2]
    x = image if input_size is None else resize_image(image, input_size)
    if not x.flags.writeable:
        x = x.copy()
    device = _device_of(model)
    t = torch.from_numpy(np.ascontiguousarray(x)).to(device).permute(2, 0, 1)[None].float().div_(255.0)
    ground = _ground_input(model, camera, (h, w), x.shape[:2], device)
    model.eval()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    t0 = time.perf_counter()
    depth = _forward(model, t, ground, flip_average)  # (1, 1, h, w) metres
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    seconds = time.perf_counter() - t0
    if depth.ndim != 4 or depth.shape[:2] != (1, 1):
        raise FreespaceInputError(f"a depth model must return (B, 1, h, w) metres, got {tuple(depth.shape)}")
    if depth.shape[-2:] != (h, w):
        depth = F.interpolate(depth.float(), size=(h, w), mode="bilinear", align_corners=False)
    return depth[0, 0].float().cpu().numpy().astype(np.float32), seconds


def predict_depth(
    model: nn.Module,
    image: np.ndarray,
    input_size: Sequence[int] | None = None,
    camera: RoadCamera | None = None,
    flip_average: bool = False,
) -> np.ndarray:
    """The metric depth map of one road image, at the image's size.

    Args:
        model: a depth network taking (B, 3, h, w) RGB floats in [0, 1] and giving (B, 1, h, w) metres, e.g. a
            DepthNet; it is put in eval mode and run on its own device.
        image: (H, W, 3) uint8 RGB.
        input_size: (h, w) the model was trained at (the image is resized to it, bilinear, and the depth back,
            bilinear); None: the image's own size.
        camera: the image's road camera (rescaled to the image when it has the same aspect ratio); required by a
            ground-prior model, ignored by others.
        flip_average: also run the left-right mirrored image (and mirrored ground prior) and average the two
            predictions in inverse depth, ``2 / (1 / d + 1 / mirror(d_mirrored))`` (the disparity averaging of
            Godard et al.'s post-processing, without its edge ramp): twice the cost.

    Returns:
        (H, W) float32 metres.

    Raises:
        FreespaceInputError: ``image`` is not (H, W, 3) uint8, ``input_size`` is not two integers >= 1, or a
            ground-prior model has no camera (or one of another aspect ratio).
    """
    check_rgb(image)
    size = None if input_size is None else check_image_size(input_size, "input_size")
    return predict_depth_timed(model, image, size, camera, bool(flip_average))[0]


@dataclass(frozen=True)
class DepthPredictor:
    """A depth model with what feeding it needs.

    Attributes:
        model: the network (eval mode), depth in metres.
        input_size: (h, w) images are resized to, or None (each image at its own size).
        info: the checkpoint's JSON card (empty for a model not loaded from one).
        path: the checkpoint it came from, or None.
        flip_average: average each prediction with its left-right mirror's (:func:`predict_depth`).
    """

    model: nn.Module
    input_size: tuple[int, int] | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = None
    flip_average: bool = False

    def __post_init__(self) -> None:
        if self.input_size is not None:
            object.__setattr__(self, "input_size", check_image_size(self.input_size, "input_size"))

    @property
    def depth_range(self) -> tuple[float, float] | None:
        """(min_depth_m, max_depth_m) of the model's bounded output, or None when its config has none."""
        c = getattr(self.model, "config", None)
        if c is None or not hasattr(c, "min_depth_m"):
            return None
        return float(c.min_depth_m), float(c.max_depth_m)

    @property
    def needs_camera(self) -> bool:
        """Whether :meth:`predict` needs the image's camera (a ground-prior model)."""
        return needs_ground_prior(self.model)

    def predict(self, image: np.ndarray, camera: RoadCamera | None = None) -> np.ndarray:
        """(H, W) float32 metres of an (H, W, 3) uint8 RGB image (and its camera, for a ground-prior model); see
        :func:`predict_depth`."""
        return predict_depth(self.model, image, self.input_size, camera, self.flip_average)


def load_depth_model(
    path: PathLike, *, device: str | torch.device = "cpu", flip_average: bool = False
) -> DepthPredictor:
    """Load a depth checkpoint (a run folder, its ``model.json`` or ``model.safetensors``).

    The input size is ``metadata["input_size"]`` (None when absent); ``flip_average`` as in
    :func:`predict_depth`.

    Raises:
        FreespaceInputError: naming the file: missing or malformed checkpoint, or not a depth model.
    """
    import freespace.models.depthnet  # noqa: F401  (registers "depthnet" for the loader)
    from freespace.models.checkpoint import load_task_checkpoint

    model, info, json_path = load_task_checkpoint(path, "depth", device=device)
    size = (info.get("metadata") or {}).get("input_size")
    try:
        return DepthPredictor(model, None if size is None else tuple(size), info, json_path, bool(flip_average))
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, json_path) from exc


def _lut(name: str) -> np.ndarray:
    from matplotlib import colormaps

    return (colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255.0 + 0.5).astype(np.uint8)  # (256, 3)


def colorize_depth(depth: np.ndarray, min_depth: float = 0.5, max_depth: float = 80.0) -> np.ndarray:
    """A depth map as colours: log-depth over [min_depth, max_depth] through :data:`DEPTH_CMAP`, near bright.

    Args:
        depth: (H, W) metres; 0, negative or non-finite = no depth (black).
        min_depth, max_depth: metres at the bright and the dark end (0 < min < max); depths beyond are clipped.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        got = f"{depth.shape}" if isinstance(depth, np.ndarray) else type(depth).__name__
        raise FreespaceInputError(f"depth must be an (H, W) array of metres, got {got}")
    if not 0 < min_depth < max_depth < math.inf:
        raise FreespaceInputError(f"colour range needs 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
    d = depth.astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        valid = np.isfinite(d) & (d > 0)
        t = (math.log(max_depth) - np.log(np.clip(np.where(valid, d, max_depth), min_depth, max_depth))) / (
            math.log(max_depth) - math.log(min_depth)
        )  # 1 near, 0 far
    out = _lut(DEPTH_CMAP)[np.clip(np.rint(t * 255), 0, 255).astype(np.intp)]
    out[~valid] = 0
    return out


def _colorize_error(err: np.ndarray) -> np.ndarray:
    """AbsRel errors (..., N) -> (..., N, 3) uint8 through :data:`ERROR_CMAP`, 0 dark .. :data:`ERROR_MAX` bright."""
    return _lut(ERROR_CMAP)[np.clip(np.rint(err / ERROR_MAX * 255), 0, 255).astype(np.intp)]


#: What the depth colours mean, for colour bars (the scale is added: log).
DEPTH_BAR_LABEL = "depth [m], near bright"
ERROR_BAR_LABEL = "AbsRel error |pred - gt| / gt"


def depth_colour_bar(width: int, min_depth: float, max_depth: float, font_px: int | None = None) -> np.ndarray:
    """A colour bar strip ``width`` wide for :func:`colorize_depth` over [min_depth, max_depth]: log-spaced
    metres, labelled "depth [m], near bright, log scale" (:func:`~freespace.core.annotate.colour_bar`).

    Returns:
        (h, width, 3) uint8 RGB.
    """
    strip, _ = colour_bar(
        width,
        lambda v: colorize_depth(v, min_depth, max_depth),
        min_depth,
        max_depth,
        DEPTH_BAR_LABEL,
        scale="log",
        font_px=font_px or 10,
    )
    return strip


def depth_color_picture(depth: np.ndarray, min_depth: float = 0.5, max_depth: float = 80.0) -> np.ndarray:
    """:func:`colorize_depth` with its colour bar under it (metres, log scale): what ``<stem>_depth_color.png``
    shows.

    Args:
        depth: (H, W) metres; 0, negative or non-finite = no depth (black).
        min_depth, max_depth: metres at the bright and the dark end (0 < min < max).

    Returns:
        (H + h, W, 3) uint8 RGB, h the colour bar's height.
    """
    colours = colorize_depth(depth, min_depth, max_depth)
    bar = depth_colour_bar(depth.shape[1], min_depth, max_depth, font_size(depth.shape[0]))
    return np.ascontiguousarray(np.concatenate([colours, bar], axis=0))


def depth_picture(
    image: np.ndarray,
    pred: np.ndarray,
    gt: np.ndarray | None = None,
    *,
    min_depth: float = 0.5,
    max_depth: float = 80.0,
) -> np.ndarray:
    """Side by side: image | ground truth | prediction | AbsRel error (0 black .. :data:`ERROR_MAX` bright),
    under a strip titling each panel and over colour bars (depth in metres, log scale, under ground truth and
    prediction; the AbsRel error, linear, under the error).

    Ground truth and prediction share one colour scale (:func:`colorize_depth`), so equal colours are equal
    depths. Without ``gt`` the picture is image | prediction.

    Args:
        image: (H, W, 3) uint8 RGB.
        pred: (H, W) metres.
        gt: (H, W) metres, 0 = no depth (black, and black in the error panel), or None.
        min_depth, max_depth: the colour range, metres.

    Returns:
        (T + H + B, 4 W, 3) uint8 RGB ((T + H + B, 2 W, 3) without ``gt``), T the title strip's and B the colour
        bars' height.
    """
    check_rgb(image)
    shape = image.shape[:2]
    for name, arr in (("pred", pred), ("gt", gt)):
        if arr is not None and (not isinstance(arr, np.ndarray) or arr.shape != shape):
            got = arr.shape if isinstance(arr, np.ndarray) else type(arr).__name__
            raise FreespaceInputError(f"{name} must be an {shape} depth map (the image's size), got {got}")
    height, width = shape
    font_px = font_size(height)
    panels, titles = [image], ["image"]
    if gt is not None:
        panels.append(colorize_depth(gt, min_depth, max_depth))
        titles.append("ground truth depth")
    panels.append(colorize_depth(pred, min_depth, max_depth))
    titles.append("predicted depth")
    depth_bar = depth_colour_bar(width * (len(panels) - 1), min_depth, max_depth, font_px)
    bars = [np.full((depth_bar.shape[0], width, 3), 255, dtype=np.uint8), depth_bar]
    if gt is not None:
        g = gt.astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            valid = np.isfinite(g) & (g > 0)
            err = np.where(valid, np.abs(pred - g) / np.where(valid, g, 1.0), 0.0)
        panel = _colorize_error(err)
        panel[~valid] = 0
        panels.append(panel)
        titles.append("AbsRel error")
        bars.append(colour_bar(width, _colorize_error, 0.0, ERROR_MAX, ERROR_BAR_LABEL, font_px=font_px)[0])
    body = titled_panels(panels, titles, font_px)
    return np.ascontiguousarray(np.concatenate([body, np.concatenate(bars, axis=1)], axis=0))


__all__ = [
    "DEPTH_BAR_LABEL",
    "DEPTH_CMAP",
    "ERROR_BAR_LABEL",
    "ERROR_CMAP",
    "ERROR_MAX",
    "DepthPredictor",
    "colorize_depth",
    "depth_color_picture",
    "depth_colour_bar",
    "depth_picture",
    "load_depth_model",
    "needs_ground_prior",
    "predict_depth",
    "predict_depth_timed",
]
