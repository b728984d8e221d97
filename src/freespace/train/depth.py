"""Resumable, deterministic training of DepthNet on simulated (or KITTI-encoded) metric depth maps.

**Loss** (:func:`silog_loss`): the scale-invariant log loss of Eigen et al. (NIPS 2014, Eq. 4), per image over its
valid pixels (ground truth > 0 and finite), with g_i = ln d_i - ln d*_i and n valid pixels::

    L = (1/n) sum g_i^2  -  lambda (1/n^2) (sum g_i)^2   (+ w_L1 (1/n) sum |g_i|)

then the mean over the batch's images that have a valid pixel. ``lambda = 0.85`` (as BTS and AdaBins use): at
lambda = 1 the loss is blind to a global scale (the variance of g); at 0.85 it is 0.85 var(g) + 0.15 mean(g)^2,
mostly about the shape of the scene but still pulling the scale to the metric one the simulator knows. The optional
L1 term on log depth (``l1_log_weight``, 0 by default) adds a robust per-pixel pull; BerHu was not chosen because it
mixes metres into a loss that is otherwise relative. Ground truth is clipped to the model's
[min_depth_m, max_depth_m] first: a 150 m pixel teaches "as far as the output goes" rather than an error the
bounded output could never remove, and the loss stays finite.

**Augmentation** (:func:`augment_depth_sample`), per frame, all of it metric-preserving::

    frame (H, W, 3) uint8, depth (H, W) metres
    resize the whole frame to input_size         image bilinear, depth nearest (no invented depths at edges, 0 stays
                                                 0); the field of view is kept, so depths stay true. Inference does
                                                 the same resize, so the network always sees one pixel scale.
    random crop of crop_size (optional)          WITHOUT rescaling: a zoom (DeepLab's random scale) would make
                                                 things look nearer than their label says; a crop moves the
                                                 principal point only. Padding, where the frame is smaller:
                                                 the model's mean colour, depth 0 (no loss there)
    colour jitter (image only)                   brightness, contrast, saturation x U(1 - j, 1 + j)
    horizontal flip with probability 1/2         both arrays: a mirrored scene is as deep

**Ground prior** (a DepthNet with ``ground_prior``): each frame's camera comes from ``calib/<split>/<name>.json``
(:meth:`freespace.drive.depth_maps.DepthFrame.camera`); its flat-ground inverse depth is evaluated at the resized
frame's pixel centres (:func:`freespace.geometry.ground_inverse_depth`) and cropped (padding 0: no ground) and
mirrored with the image, which keeps it exact (it is affine in the pixel coordinates). With
``prior_pitch_jitter_deg`` / ``prior_height_jitter`` the prior is computed from a camera whose pitch is off by
U(-j, j) degrees and whose height is off by a factor U(1 - k, 1 + k), drawn per sample from its own stream
(seed, slot): the network then learns when the image contradicts the calibration, as it must for a hill or a
braking car; with both 0 (the default) it may trust the calibration fully. ``gate_weight`` > 0 adds a supervised
gate: a binary cross-entropy, weighted so, between the gate logit and "the prior is right here" (valid ground truth
within ``gate_tolerance`` (2 %) of the prior's depth, i.e. visible flat road), over the valid pixels; without it
the free branch and the gate both learn the road and the gate opens only slowly.

**Optimiser**: AdamW (decoupled weight decay on convolution weights only; BatchNorm and biases not decayed), the
learning rate on a cosine schedule ``lr * (1 + cos(pi i / max_iter)) / 2`` (or DeepLab's ``poly``).

**Determinism**: as in :mod:`freespace.train.segmentation`, every random draw is a function of (seed, iteration,
slot): frames come from an endless stream of per-epoch permutations seeded by (seed, epoch), iteration i takes
stream slots ``i * B .. i * B + B - 1``, each slot's augmentation has its own generator seeded by (seed, slot), and
the initial weights are seeded by ``seed`` (in a forked generator). DepthNet has no dropout. So ``resume``
continues bit for bit (the run folder holds weights, BatchNorm statistics, AdamW's moments and the iteration).

After every ``checkpoint_every`` iterations and at the end, the run folder holds (each file atomically):

* ``model.safetensors`` + ``model.json``: weights and config (the depth range and parametrisation included); the
  metadata carries ``input_size``, the normalisation, the depth range and encoding, the backbone, the training
  config, the iteration, the loss / learning-rate history and ``metrics`` (training loss; validation AbsRel and
  the other Eigen metrics, metric and median-scaled, when a validation split was given);
* ``optimizer.safetensors`` + ``optimizer.json``: AdamW's state and the iteration reached.

Starting points (``init``): a DepthNet checkpoint of the same architecture (fine-tuning), or a DeepLabV3+
segmentation checkpoint whose backbone matches: its ``backbone.*`` weights fill the encoder (the decoder starts
fresh), so the drivable-space network's features can be shared.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.drive.depth_maps import DepthDataset, DepthFrame, load_depth_dataset
from freespace.geometry.ground import ground_inverse_depth
from freespace.io.images import resize_image, resize_nearest
from freespace.models.depthnet import DepthNet, DepthNetConfig, road_depth
from freespace.models.registry import config_to_dict
from freespace.train._common import _check_same_config, _config_from_table, _initial_model, _read_init, _seed
from freespace.train.augment import crop_offsets, jitter_color, pad_to
from freespace.train.engine import (
    IterationRun,
    RunOptions,
    TrainResult,
    check_run_settings,
    cosine_lr,
    param_groups,
    poly_lr,
    prepare_cuda,
    resolve_device,
    run_iterations,
    set_lr,
)

if TYPE_CHECKING:
    from freespace.geometry.camera import RoadCamera

PathLike = str | os.PathLike[str]

SCHEDULES: tuple[str, ...] = ("cosine", "poly")
#: Training-config keys that may change when a run is resumed (the rest must be as saved).
RESUMABLE_CHANGES: tuple[str, ...] = ("iterations", "checkpoint_every", "log_every", "eval_every")
#: Random streams: SeedSequence([seed, stream, ...]) keeps them independent.
_INIT, _SHUFFLE, _AUGMENT, _PRIOR = 0, 1, 2, 3
_MODEL_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(DepthNetConfig))
#: Frames kept decoded (and resized) in memory by a run; 1000 frames of 320 x 180 are about 400 MB.
FRAME_CACHE = 1000


# --------------------------------------------------------------------------------------------------- config


@dataclass(frozen=True)
class DepthTrainConfig:
    """How to train a DepthNet; JSON through :meth:`to_dict` / :meth:`from_dict` (``model`` a table)."""

    model: DepthNetConfig = field(default_factory=DepthNetConfig)
    """The architecture and its depth range (:class:`~freespace.models.depthnet.DepthNetConfig`)."""
    input_size: tuple[int, int] | None = (180, 320)
    """(height, width) pixels every frame is resized to, whole (training and inference); None: each frame at its own
    size (then every frame of a batch must have one size, or ``crop_size`` set)."""
    crop_size: tuple[int, int] | None = None
    """(height, width) pixels of random crops of the resized frame, without rescaling; None: the whole frame."""
    hflip: bool = True
    """Mirror half the frames left-right."""
    color_jitter: float = 0.2
    """j in [0, 1): brightness, contrast and saturation each scaled by U(1 - j, 1 + j); 0 for none."""
    batch_size: int = 8
    """Frames per iteration (1 to MAX_BATCH)."""
    iterations: int = 2000
    """Optimiser steps, the schedule's max_iter (1 to MAX_STEPS)."""
    lr: float = 1e-3
    """AdamW's base learning rate, > 0: the schedule's value at iteration 0, falling to 0 at ``iterations``
    (:func:`learning_rate`)."""
    weight_decay: float = 1e-4
    """AdamW's decoupled weight decay on convolution weights, >= 0 (BatchNorm scale / shift and biases: none)."""
    schedule: str = "cosine"
    """The learning-rate schedule, one of :data:`SCHEDULES`: "cosine" (default) or "poly" (power 0.9)."""
    si_lambda: float = 0.85
    """Lambda of the scale-invariant log loss, in [0, 1] (0.85; 1: blind to a global scale)."""
    l1_log_weight: float = 0.0
    """Weight of the extra L1 loss on log depth, >= 0 (0: none)."""
    backbone_weights: str | None = None
    """A LOCAL ``.safetensors`` of ImageNet backbone weights (torchvision names), or None: the backbone starts from
    its seeded initialisation."""
    seed: int = 0
    """Seeds initialisation, frame order and augmentation (0 to 2**63 - 1)."""
    checkpoint_every: int = 500
    """Write the checkpoint every this many iterations (and at the end)."""
    log_every: int = 50
    """Record the mean loss in the history (and log a line) every this many iterations."""
    eval_every: int = 0
    """Score the validation split every this many iterations (0: only at the end)."""
    prior_pitch_jitter_deg: float = 0.0
    """j, degrees in [0, 10]: a ground-prior model's training prior comes from a camera pitched off by U(-j, j)
    degrees (0: the true calibration)."""
    prior_height_jitter: float = 0.0
    """k: ... and at a height off by a factor U(1 - k, 1 + k), 0 <= k < 1 (0: the true one)."""
    gate_weight: float = 0.0
    """Weight of the supervised gate loss of a ground-prior model, >= 0 (0: none; module docstring)."""
    gate_tolerance: float = 0.02
    """Relative depth difference in (0, 1) within which the prior counts as right, for that loss."""

    def __post_init__(self) -> None:
        o = "DepthTrainConfig"
        if not isinstance(self.model, DepthNetConfig):
            raise FreespaceInputError(f"{o}.model must be a DepthNetConfig, got {type(self.model).__name__}")
        for name in ("input_size", "crop_size"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, validate.size(o, name, getattr(self, name)))
        validate.boolean(o, "hflip", self.hflip)
        validate.number_field(self, o, "color_jitter", 0.0, 1.0, lo_open=False, hi_open=True)
        validate.integer(o, "batch_size", self.batch_size, 1, validate.MAX_BATCH, limit="MAX_BATCH")
        for name in ("crop_size", "input_size"):
            if getattr(self, name) is not None:
                validate.batch_pixels(o, self.batch_size, getattr(self, name), name)
        validate.integer(o, "iterations", self.iterations, 1, validate.MAX_STEPS, limit="MAX_STEPS")
        validate.number_field(self, o, "lr", 0.0, math.inf, lo_open=True, hi_open=True)
        validate.number_field(self, o, "weight_decay", 0.0, math.inf, lo_open=False, hi_open=True)
        if self.schedule not in SCHEDULES:
            raise FreespaceInputError(f"{o}.schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        validate.number_field(self, o, "si_lambda", 0.0, 1.0, lo_open=False, hi_open=False)
        validate.number_field(self, o, "l1_log_weight", 0.0, math.inf, lo_open=False, hi_open=True)
        check_run_settings(o, self)
        validate.number_field(self, o, "prior_pitch_jitter_deg", 0.0, 10.0, lo_open=False, hi_open=False)
        validate.number_field(self, o, "prior_height_jitter", 0.0, 1.0, lo_open=False, hi_open=True)
        validate.number_field(self, o, "gate_weight", 0.0, math.inf, lo_open=False, hi_open=True)
        validate.number_field(self, o, "gate_tolerance", 0.0, 1.0, lo_open=True, hi_open=True)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (``model`` a dict, tuples as lists) that :meth:`from_dict` reads back."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["model"] = config_to_dict(self.model)
        return json.loads(json.dumps(out))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: PathLike | None = None) -> DepthTrainConfig:
        """A config from a dict (a parsed JSON or TOML file, or a checkpoint's ``train_config``).

        Keys left out keep their defaults; ``input_size = []`` or ``crop_size = []`` stand for None (TOML).

        Raises:
            FreespaceInputError: naming ``path`` when given: unknown keys (listing the known ones) or bad values.
        """
        return _config_from_table(cls, data, path, ("input_size", "crop_size"), ("DepthNet", "depthnet"))


# --------------------------------------------------------------------------------------------------- loss


def silog_loss(
    pred: torch.Tensor,
    gt: torch.Tensor,
    *,
    si_lambda: float = 0.85,
    l1_log_weight: float = 0.0,
    clip: tuple[float, float] | None = None,
) -> torch.Tensor:
    """Scale-invariant log loss (Eigen et al. 2014, Eq. 4) per image over valid pixels, mean over images.

    Args:
        pred: (B, 1, H, W) or (B, H, W) predicted depth, metres, > 0 (a DepthNet's output is).
        gt: ground truth of the same shape, metres; 0, negative or non-finite = no depth (not counted).
        si_lambda: lambda in [0, 1].
        l1_log_weight: weight of an added mean |ln pred - ln gt|.
        clip: (min, max) metres the ground truth is clipped to before the log (None: none).

    Returns:
        A scalar: the mean over the images that have a valid pixel (0, still attached to ``pred``'s graph, when
        none has).

    Raises:
        FreespaceInputError: shapes differ or are not (B, [1,] H, W).
    """
    if pred.shape != gt.shape or pred.ndim not in (3, 4) or (pred.ndim == 4 and pred.shape[1] != 1):
        raise FreespaceInputError(
            f"pred and gt must both be (B, 1, H, W) or (B, H, W) depth maps, got {tuple(pred.shape)} and "
            f"{tuple(gt.shape)}"
        )
    gt = gt.to(pred.dtype)
    valid = torch.isfinite(gt) & (gt > 0)
    target = torch.where(valid, gt, torch.ones_like(gt))
    if clip is not None:
        target = target.clamp(clip[0], clip[1])
    g = torch.where(valid, torch.log(pred) - torch.log(target), torch.zeros_like(pred))
    dims = tuple(range(1, g.ndim))
    n = valid.sum(dim=dims).to(pred.dtype)  # (B,)
    has = n > 0
    n = n.clamp_min(1.0)
    mean_g = g.sum(dim=dims) / n
    per_image = (g * g).sum(dim=dims) / n - si_lambda * mean_g * mean_g
    if l1_log_weight:
        per_image = per_image + l1_log_weight * g.abs().sum(dim=dims) / n
    if not bool(has.any()):
        return (pred * 0.0).sum()
    return per_image[has].mean()


def gate_loss(
    gate_logits: torch.Tensor,
    ground: torch.Tensor,
    target: torch.Tensor,
    *,
    tolerance: float = 0.02,
    clip: tuple[float, float] = (0.5, 80.0),
) -> torch.Tensor:
    """Binary cross-entropy of a ground-prior DepthNet's gate against "the prior is right here".

    Args:
        gate_logits: (B, 1, H, W) the head's gate channel (``DepthNet.logits(x, ground)[:, 1:2]``).
        ground: (B, 1, H, W) the prior fed, 1 / metres (0: no ground).
        target: (B, 1, H, W) ground-truth depth, metres; 0 or non-finite = no depth (no loss there).
        tolerance: the prior counts as right where ``|gt - d_ground| <= tolerance * gt``, with d_ground the
            prior's depth clipped to ``clip`` (as the model clips it).
        clip: the model's (min_depth_m, max_depth_m).

    Returns:
        Scalar: mean over the valid pixels (0, still differentiable, when there is none).
    """
    if gate_logits.shape != target.shape or ground.shape != target.shape:
        raise FreespaceInputError(
            f"gate logits, ground and target must match, got {tuple(gate_logits.shape)}, {tuple(ground.shape)}, "
            f"{tuple(target.shape)}"
        )
    gt = target.to(gate_logits.dtype)
    valid = torch.isfinite(gt) & (gt > 0)
    road = road_depth(ground.to(gate_logits.dtype), *clip)
    right = (torch.abs(torch.where(valid, gt, road) - road) <= tolerance * torch.where(valid, gt, road)).to(gt.dtype)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(gate_logits, right, reduction="none")
    n = valid.sum()
    return torch.where(valid, bce, torch.zeros_like(bce)).sum() / torch.clamp(n, min=1)


def learning_rate(config: DepthTrainConfig, iteration: int) -> float:
    """The config's schedule at ``iteration`` (0-based)."""
    if config.schedule == "poly":
        return poly_lr(config.lr, iteration, config.iterations, 0.9)
    return cosine_lr(config.lr, iteration, config.iterations)


# --------------------------------------------------------------------------------------------------- augmentation


def resize_depth(depth: np.ndarray, size: Sequence[int]) -> np.ndarray:
    """(H, W) float32 metres -> (h, w), nearest neighbour: no depth is invented between a car and the sky."""
    size = (int(size[0]), int(size[1]))
    return resize_nearest(depth, size, np.float32, "depth must be an (H, W) float32 map of metres")


def resize_frame(image: np.ndarray, depth: np.ndarray, size: Sequence[int] | None) -> tuple[np.ndarray, np.ndarray]:
    """The whole frame at ``size`` (h, w): image bilinear, depth nearest; None: as it is."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise FreespaceInputError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    if depth.shape != image.shape[:2]:
        raise FreespaceInputError(f"depth must be the image's size {image.shape[:2]}, got {depth.shape}")
    if size is None:
        return image, depth
    return resize_image(image, size), resize_depth(depth, size)


def augment_depth_sample(
    image: np.ndarray,
    depth: np.ndarray,
    rng: np.random.Generator,
    *,
    crop_size: Sequence[int] | None = None,
    hflip: bool = True,
    color_jitter: float = 0.0,
    fill: Sequence[float] = (0.485, 0.456, 0.406),
    ground: np.ndarray | None = None,
) -> tuple[np.ndarray, ...]:
    """One training sample of a (resized) frame: crop without rescaling, colour jitter, mirror.

    Args:
        image: (H, W, 3) uint8 RGB, already at the input size (:func:`resize_frame`).
        depth: (H, W) float32 metres, 0 = no depth.
        rng: the sample's generator (crop offsets, jitter factors, flip are drawn from it in that order).
        crop_size: (h, w) of the crop, or None (the whole frame).
        hflip: mirror left-right with probability 1/2.
        color_jitter: brightness, contrast, saturation factors drawn from U(1 - j, 1 + j).
        fill: RGB in [0, 1] of image padding where the frame is smaller than the crop (depth padding is 0).
        ground: (H, W) float32 flat-ground inverse depth (1 / metres) of the resized frame, cropped (padding 0)
            and mirrored with it; None: none.

    Returns:
        (image (3, h, w) float32 in [0, 1], depth (1, h, w) float32 metres), aligned pixel for pixel; with
        ``ground``, a third array, the ground prior (1, h, w) float32.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise FreespaceInputError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    if depth.shape != image.shape[:2] or depth.dtype != np.float32:
        raise FreespaceInputError(f"depth must be (H, W) float32 of the image's size, got {depth.shape} {depth.dtype}")
    if ground is not None and (ground.shape != depth.shape or ground.dtype != np.float32):
        raise FreespaceInputError(
            f"ground must be (H, W) float32 of the image's size, got {ground.shape} {ground.dtype}"
        )
    x = image.astype(np.float32) / 255.0  # (H, W, 3)
    d, gp = depth, ground
    if crop_size is not None:
        ch, cw = int(crop_size[0]), int(crop_size[1])
        y0, x0 = crop_offsets(rng, d.shape, (ch, cw))
        x, d = x[y0 : y0 + ch, x0 : x0 + cw], d[y0 : y0 + ch, x0 : x0 + cw]
        if gp is not None:
            gp = gp[y0 : y0 + ch, x0 : x0 + cw]
        if d.shape != (ch, cw):  # the frame is smaller than the crop: pad bottom / right
            x, d = pad_to(x, (ch, cw), fill), pad_to(d, (ch, cw), 0.0)
            if gp is not None:
                gp = pad_to(gp, (ch, cw), 0.0)
    x = jitter_color(x, rng, color_jitter)
    if hflip and rng.random() < 0.5:
        x, d = x[:, ::-1], d[:, ::-1]
        if gp is not None:
            gp = gp[:, ::-1]
    out = (
        np.ascontiguousarray(x.transpose(2, 0, 1), dtype=np.float32),
        np.ascontiguousarray(d[None], dtype=np.float32),
    )
    return out if gp is None else (*out, np.ascontiguousarray(gp[None], dtype=np.float32))


class DepthSlots:
    """The training stream: slot ``k`` is the augmented sample of frame ``perm_e[k % n]`` of epoch ``k // n``.

    Frames are decoded and resized once and kept (up to :data:`FRAME_CACHE`); that changes no value.

    Args:
        frames: the training frames.
        config: input size, crop, flip, jitter and seed.
        fill: RGB padding colour in [0, 1].
        ground_prior: also give each sample its flat-ground prior (module docstring); every frame then needs its
            camera (:meth:`DepthFrame.camera`).
    """

    def __init__(
        self, frames: Sequence[DepthFrame], config: DepthTrainConfig, fill: Sequence[float], ground_prior: bool = False
    ) -> None:
        self.frames = frames
        self.config = config
        self.fill = tuple(float(v) for v in fill)
        self.ground_prior = bool(ground_prior)
        self._perm: tuple[int, np.ndarray] | None = None
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, RoadCamera | None]] = {}

    def frame_of(self, slot: int) -> int:
        """Index in ``frames`` of the frame slot ``slot`` shows."""
        epoch, pos = divmod(int(slot), len(self.frames))
        if self._perm is None or self._perm[0] != epoch:
            rng = np.random.default_rng(_seed(self.config.seed, _SHUFFLE, epoch))
            self._perm = (epoch, rng.permutation(len(self.frames)))
        return int(self._perm[1][pos])

    def _frame(self, index: int) -> tuple[np.ndarray, np.ndarray, RoadCamera | None]:
        hit = self._cache.get(index)
        if hit is None:
            f = self.frames[index]
            try:
                image, depth = resize_frame(f.image, f.depth, self.config.input_size)
            except FreespaceInputError as exc:
                raise FreespaceInputError(exc.reason, getattr(f, "depth_path", None)) from None
            camera = None
            if self.ground_prior:
                if not isinstance(f, DepthFrame):
                    raise FreespaceInputError(f"a ground-prior model trains on DepthFrames with cameras, got {f!r}")
                camera = f.camera()
            hit = (image, depth, camera)
            if len(self._cache) < FRAME_CACHE:
                self._cache[index] = hit
        return hit

    def ground(self, camera: RoadCamera, slot: int, size: tuple[int, int]) -> np.ndarray:
        """(h, w) float32 flat-ground inverse depth of ``camera`` at ``size``, with slot ``slot``'s calibration
        noise (``prior_pitch_jitter_deg``, ``prior_height_jitter``)."""
        c = self.config
        if c.prior_pitch_jitter_deg > 0 or c.prior_height_jitter > 0:
            rng = np.random.default_rng(_seed(c.seed, _PRIOR, int(slot)))
            pitch, scale = rng.uniform(-1.0, 1.0, size=2)
            camera = dataclasses.replace(
                camera,
                pitch_rad=camera.pitch_rad + math.radians(c.prior_pitch_jitter_deg * pitch),
                height_m=camera.height_m * (1.0 + c.prior_height_jitter * scale),
            )
        return ground_inverse_depth(camera, size)

    def sample(self, slot: int) -> tuple[np.ndarray, ...]:
        """(image (3, h, w) float32 in [0, 1], depth (1, h, w) float32 metres[, ground (1, h, w) float32
        1 / metres]) of stream slot ``slot``."""
        c = self.config
        image, depth, camera = self._frame(self.frame_of(slot))
        ground = None if camera is None else self.ground(camera, slot, depth.shape)
        rng = np.random.default_rng(_seed(c.seed, _AUGMENT, int(slot)))
        return augment_depth_sample(
            image,
            depth,
            rng,
            crop_size=c.crop_size,
            hflip=c.hflip,
            color_jitter=c.color_jitter,
            fill=self.fill,
            ground=ground,
        )

    def batch(self, iteration: int) -> tuple[torch.Tensor, ...]:
        """(images (B, 3, h, w), depths (B, 1, h, w)[, grounds (B, 1, h, w)]) of iteration ``iteration`` (slots
        i * B .. i * B + B - 1); the grounds only with ``ground_prior``."""
        b = self.config.batch_size
        samples = [self.sample(iteration * b + j) for j in range(b)]
        shapes = {s[1].shape for s in samples}
        if len(shapes) > 1:
            raise FreespaceInputError(
                f"frames of different sizes {sorted(shapes)} cannot share a batch; set input_size or crop_size"
            )
        return tuple(torch.from_numpy(np.stack([s[k] for s in samples])) for k in range(len(samples[0])))


# --------------------------------------------------------------------------------------------------- model


_BACKBONE_FIELDS = {
    "mobilenetv2": ("backbone", "width", "output_stride"),
    "resnet": ("backbone", "resnet_depth", "resnet_layers", "output_stride"),
}


def _load_init(model: DepthNet, path: PathLike) -> str:
    """Copy checkpoint ``path`` into ``model``: all of a DepthNet's, or a DeepLabV3+'s backbone; returns which."""
    saved, info = _read_init(path, "init")
    arch = info.get("architecture")
    want = model.config
    if arch == "depthnet":
        what = "the checkpoint's DepthNet differs from the training config's model"
        _check_same_config(saved.config, want, (f.name for f in dataclasses.fields(want)), what, path)
        model.load_state_dict(saved.state_dict())
        return "depthnet"
    if arch == "deeplabv3plus":
        what = "the segmentation checkpoint's backbone differs from the DepthNet's"
        _check_same_config(saved.config, want, _BACKBONE_FIELDS[want.backbone], what, path)
        model.backbone.load_state_dict(saved.backbone.state_dict())
        return "deeplabv3plus backbone"
    raise FreespaceInputError(f"init needs a depthnet or deeplabv3plus checkpoint, got {arch!r}", path)


def build_model(config: DepthTrainConfig, *, init: PathLike | None = None) -> DepthNet:
    """The network a run starts from: seeded initialisation, then ImageNet backbone weights and / or ``init``.

    Raises:
        FreespaceInputError: a checkpoint or weights file that is missing, malformed, or does not fit.
    """
    return _initial_model(lambda: DepthNet(config.model), config, _INIT, init, _load_init)


# --------------------------------------------------------------------------------------------------- the loop


@dataclass
class DepthTrainResult(TrainResult):
    """What a DepthNet run reached (:class:`~freespace.train.engine.TrainResult`); ``metrics["val"]``: the metric
    and median-scaled Eigen metrics."""

    model: DepthNet


def _as_frames(data: DepthDataset | Sequence[DepthFrame] | PathLike, split: str) -> Sequence[DepthFrame]:
    if isinstance(data, str | os.PathLike):
        return load_depth_dataset(data, split)
    if not isinstance(data, Sequence):
        raise FreespaceInputError(f"training data must be a data set folder or a sequence of frames, got {data!r}")
    return data


def _run_metadata(
    metadata: Mapping[str, Any] | None, config: DepthTrainConfig, mc: DepthNetConfig, frames: int, run: IterationRun
) -> dict[str, Any]:
    """What a depth checkpoint records of its run beside the weights: the caller's provenance, the input size and
    normalisation, the depth range and encoding, the backbone, the loss, the ground prior and the schedule (of
    ``run``, with the checkpoint it started from)."""
    return {
        **(metadata or {}),
        "input_size": None if config.input_size is None else list(config.input_size),
        "normalisation": {"input": "RGB float in [0, 1] (uint8 / 255)", "mean": list(mc.mean), "std": list(mc.std)},
        "depth": {
            "unit": "metres",
            "min_depth_m": mc.min_depth_m,
            "max_depth_m": mc.max_depth_m,
            "output": mc.output,
            "png_encoding": "uint16, metres * 256, 0 = no depth",
        },
        "backbone": {
            "name": mc.backbone,
            **({"width": mc.width} if mc.backbone == "mobilenetv2" else {"depth": mc.resnet_depth}),
            "output_stride": mc.output_stride,
        },
        "loss": {"name": "silog", "lambda": config.si_lambda, "l1_log_weight": config.l1_log_weight},
        "ground_prior": (
            {
                "input": "flat-ground inverse depth, 1 / metres (freespace.geometry.ground_inverse_depth)",
                "calibration": "calib/<split>/<name>.json per frame",
                "pitch_jitter_deg": config.prior_pitch_jitter_deg,
                "height_jitter": config.prior_height_jitter,
                "gate_weight": config.gate_weight,
                "gate_tolerance": config.gate_tolerance,
            }
            if mc.ground_prior
            else None
        ),
        "frames": frames,
        "max_iterations": run.max_iter,
        "init": run.init,
    }


def train_depth(
    train: DepthDataset | Sequence[DepthFrame] | PathLike,
    config: DepthTrainConfig,
    run_dir: PathLike,
    *,
    val: DepthDataset | PathLike | None = None,
    **options: Any,
) -> DepthTrainResult:
    """Train a DepthNet; checkpoints land in ``run_dir`` (see the module docstring).

    Args:
        train: the training frames: a :class:`DepthDataset`, any sequence of :class:`DepthFrame`, or a data set
            folder (its ``train`` split).
        config: the recipe.
        run_dir: folder of the checkpoint; a fresh run refuses a folder that already holds one.
        val: frames to score at the end (and every ``eval_every`` iterations): a DepthDataset or a folder (its
            ``val`` split).
        options: how the run goes (:class:`~freespace.train.engine.RunOptions`): ``resume`` (the same config but
            for :data:`RESUMABLE_CHANGES`), ``init`` (a local DepthNet checkpoint to fine-tune, or a DeepLabV3+
            checkpoint: its backbone; ignored when resuming), ``device``, ``stop_after``, ``metadata`` (data set
            root, splits...), ``log``, ``progress``, ``overwrite``.

    Raises:
        FreespaceInputError: empty training data, nothing to resume, a run folder already in use, a resumed run
            of another config, a checkpoint that does not fit, an unreadable frame.
    """
    opts = RunOptions(**options)
    if not isinstance(config, DepthTrainConfig):
        raise FreespaceInputError(f"config must be a DepthTrainConfig, got {type(config).__name__}")
    frames = _as_frames(train, "train")
    if len(frames) == 0:
        raise FreespaceInputError("the training data holds no frame")
    val_data = None if val is None else (val if isinstance(val, DepthDataset) else load_depth_dataset(val, "val"))
    dev = resolve_device(opts.device)
    max_iter = config.iterations
    run = IterationRun.from_options(run_dir, config, RESUMABLE_CHANGES, max_iter, opts)
    log = opts.log
    prepare_cuda(dev, deterministic=True)

    # weights channels-last like the activations (DepthNet.logits)
    model = build_model(config, init=None if opts.resume else opts.init).to(dev, memory_format=torch.channels_last)
    optimizer = torch.optim.AdamW(param_groups(model, config.weight_decay), lr=config.lr)
    start = run.restore(model, optimizer)
    slots = DepthSlots(frames, config, model.config.mean, ground_prior=model.config.ground_prior)
    run_meta = _run_metadata(opts.metadata, config, model.config, len(frames), run)

    def evaluate() -> dict[str, Any]:
        return _score_val(model, val_data, config, log)

    def step(it: int, batch: Sequence[torch.Tensor]) -> tuple[float, float]:
        lr = learning_rate(config, it)
        set_lr(optimizer, lr)
        return _depth_step(model, optimizer, batch, config, dev), lr

    if log is not None:
        log(
            f"training depthnet ({model.config.backbone}) on {len(frames)} frames, iterations {start}..{run.end} "
            f"of {max_iter}, batch {config.batch_size}, {dev}"
        )
    model.train()
    batches = (slots.batch(it) for it in range(start, run.end))
    it = run_iterations(
        run, batches, step, model=model, optimizer=optimizer, run_meta=run_meta,
        evaluate=None if val_data is None else evaluate,
    )  # fmt: skip
    model.eval()
    return DepthTrainResult(model, it, max_iter, run.history, run.metrics)


def _depth_step(
    model: DepthNet,
    optimizer: torch.optim.Optimizer,
    batch: Sequence[torch.Tensor],
    config: DepthTrainConfig,
    device: torch.device,
) -> float:
    """One AdamW step on a batch (images (B, 3, h, w), depths (B, 1, h, w) metres[, grounds (B, 1, h, w)
    1 / metres], :meth:`DepthSlots.batch`): the SILog loss (and the gate's, with a ground prior and
    ``gate_weight``), backward, the step; returns the loss."""
    images, depths, *grounds = batch
    images, depths = images.to(device), depths.to(device)
    ground = grounds[0].to(device) if grounds else None
    mc = model.config
    clip = (mc.min_depth_m, mc.max_depth_m)
    out = model.logits(images, ground)  # (B, 1 or 2, h, w)
    pred = model.decode(out, ground)  # (B, 1, h, w) metres
    loss = silog_loss(pred, depths, si_lambda=config.si_lambda, l1_log_weight=config.l1_log_weight, clip=clip)
    if ground is not None and config.gate_weight > 0:
        loss = loss + config.gate_weight * gate_loss(
            out[:, 1:2], ground, depths, tolerance=config.gate_tolerance, clip=clip
        )
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def _score_val(
    model: DepthNet, val: DepthDataset, config: DepthTrainConfig, log: Callable[[str], None] | None
) -> dict[str, Any]:
    """The validation scores (:func:`~freespace.eval.depth.evaluate_depth_model` at the training input size:
    frames, metric and median-scaled means, the depth range), logged; the model is back in training mode after."""
    from freespace.eval.depth import evaluate_depth_model

    result = evaluate_depth_model(model, val, input_size=config.input_size, max_depth=model.config.max_depth_m)
    summary = {k: result.to_dict()[k] for k in ("frames", "metric", "median_scaled", "min_depth", "max_depth")}
    model.train()
    if log is not None:
        m, s = result.metric.mean, result.median_scaled.mean
        log(f"val: AbsRel {m.abs_rel:.4f}, RMSE {m.rmse:.3f} m, d1 {m.a1:.3f} (median-scaled AbsRel {s.abs_rel:.4f})")
    return summary


__all__ = [
    "RESUMABLE_CHANGES",
    "SCHEDULES",
    "DepthSlots",
    "DepthTrainConfig",
    "DepthTrainResult",
    "augment_depth_sample",
    "build_model",
    "cosine_lr",
    "gate_loss",
    "learning_rate",
    "resize_depth",
    "resize_frame",
    "silog_loss",
    "train_depth",
]
