"""CGMNet: the collision classifier of Jo & Moon (2020), a small CNN over one Collision Grid Map.

As in the paper's network figure, for the default 150 x 100 grid (valid convolutions, no padding)::

    CGM (B, 2, 100, 150)   channel 0: hit count per cell (or fused log-odds), channel 1: mean depth z, metres
    normalise              count transform on channel 0, then (x - mean) / std per channel (buffers)
    conv 3x3, 20, ReLU     (B, 20, 98, 148)
    max-pool 2x2           (B, 20, 49, 74)
    conv 3x3, 40, ReLU     (B, 40, 47, 72)
    max-pool 2x2           (B, 40, 23, 36)
    flatten                (B, 33120)
    FC 1024, ReLU, dropout (B, 1024)      33120 * 1024 = 33.9 M weights, the paper's "34 M"
    FC 2                   (B, 2)         logits of ("no_collision", "collision")

``head="pool"`` replaces the flatten and FC 1024 (same grid)::

    conv 3x3 pad 1, 64, ReLU, max-pool 2x2   (B, 64, 11, 18)
    conv 3x3 pad 1, 64, ReLU, max-pool 2x2   (B, 64, 5, 9)
    conv 3x3 pad 1, 64, ReLU                 (B, 64, 5, 9)     receptive field 78 x 78 cells
    max and mean over the map, per channel   (B, 128)
    FC hidden, ReLU, dropout; FC 2           (B, 2)

The network returns logits; the softmax belongs to the loss (``cross_entropy``) or to ``predict_proba``.

Input normalisation is part of the model, so a checkpoint cannot be fed the wrong scaling: channel 0 first goes
through ``count_transform`` ("log1p" for hit counts, which span 1 to several hundred per cell, so that a near
object's dense cells do not dwarf the rest; "occupancy", 1 for a cell with a hit and 0 for one without, so that
the network sees where there is a surface and not how many of the sensor's pixels fell in the cell, which
depends on the camera's resolution and range; "none" for fused log-odds, which are already bounded), then both
channels are standardised with the config's ``mean`` and ``std``. The defaults (log1p, mean 0, std 1) take raw
CGMs straight from ``collision_grid_map`` to values of order 1 (log1p counts 0..6, depth 0..2 m); a training run
should set them to its training split's statistics (``channel_statistics``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import nn

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.grid.spec import GridSpec
from freespace.models._checks import ClassifierConfig, ConfiguredModel, check_input, check_model_size
from freespace.models.registry import register_model

InputKind = Literal["counts", "log_odds"]
CountTransform = Literal["none", "log1p", "occupancy"]
DepthReference = Literal["sensor", "frame_mean", "fence_plane"]
INPUT_KINDS: tuple[str, ...] = ("counts", "log_odds")
COUNT_TRANSFORMS: tuple[str, ...] = ("none", "log1p", "occupancy")
DEPTH_REFERENCES: tuple[str, ...] = ("sensor", "frame_mean", "fence_plane")
Head = Literal["fc", "pool"]
#: What follows the two conv + pool stages: "fc" (the paper's: the flattened map into FC ``hidden``) or "pool"
#: (three more 3x3 convolutions, two more max-pools, then the map's max and mean per channel into FC ``hidden``).
HEADS: tuple[str, ...] = ("fc", "pool")
#: A fence-plane CGMNet's default candidate planes (:attr:`CGMNetConfig.plane_candidates`): the fit's default.
PLANE_CANDIDATES: int = 2
#: The most candidate planes a CGMNet may ask for.
MAX_PLANE_CANDIDATES: int = 64


def cgm_features(
    x: torch.Tensor,
    count_transform: str,
    depth_reference: str = "sensor",
    grid: GridSpec | None = None,
    depth_clip: tuple[float, float] | None = None,
    reference: torch.Tensor | None = None,
    floor_slope: float | None = None,
    plane_candidates: int = PLANE_CANDIDATES,
) -> torch.Tensor:
    """What CGMNet standardises: (B, 2, H, W) raw CGMs -> (B, 2, H, W) features, in the input's dtype.

    Channel 0 goes through ``count_transform`` ("log1p": log(1 + max(x, 0)); "occupancy": 1 where x > 0, else 0;
    "none"). Channel 1 (mean depth z,
    metres) stays as it is for ``depth_reference`` "sensor" (the paper's CGM); "frame_mean" subtracts each map's
    mean depth over its cells with depth (> 0), each cell one vote, and leaves empty cells at 0, so that the
    channel holds depth relative to the scene (a fence 0.4 m or 1.5 m away looks alike) and an empty cell reads
    as "at the scene's depth" instead of as a surface at the sensor. "fence_plane" subtracts the depth of each
    map's fence plane at the cell (:func:`fence_plane_depth` on ``grid``; negative: in front of the fence,
    towards the sensor), empty cells at 0, so that the fence's distance and the sensor's yaw and pitch are gone
    and a head's protrusion is the channel's value itself.

    ``depth_clip`` (lo, hi), metres, then clamps channel 1 of every cell with depth to [lo, hi] (empty cells stay
    0). With a relative reference it keeps the band where a collision is decided: (-0.3, 0.1) around the fence
    plane keeps a head's protrusion to 30 cm and reads everything more than 10 cm behind the face (cow bodies, the
    back wall) as "behind", so that their depths neither dominate the channel's standardisation nor are there to
    be memorised.

    ``reference`` (B, 1, H, W), metres: the fence-plane depth of each map, computed before
    (:func:`fence_plane_depth` of these maps, or of the maps they were mirrored or shifted from, moved with them),
    so that a training run fits each plane once instead of once per epoch. Only "fence_plane" reads it.
    ``floor_slope``: what :func:`fence_plane_depth` is given when ``reference`` is None.

    Raises:
        FreespaceInputError: "fence_plane" without ``grid`` or ``reference``; a ``reference`` of the wrong shape.
    """
    c0, c1 = x[:, :1], x[:, 1:]
    if count_transform == "log1p":
        # clamp: a negative count is not a CGM; without it log1p would give NaN below -1
        c0 = torch.log1p(c0.clamp_min(0))
    elif count_transform == "occupancy":
        c0 = (c0 > 0).to(c0.dtype)
    if depth_reference == "sensor" and depth_clip is None:
        return torch.cat([c0, c1], dim=1)  # the paper's CGM
    seen = (c1 > 0).to(c1.dtype)  # cells with depth
    if depth_reference in ("frame_mean", "fence_plane"):
        if depth_reference == "frame_mean":
            ref = (c1 * seen).sum(dim=(2, 3), keepdim=True) / seen.sum(dim=(2, 3), keepdim=True).clamp_min(1.0)
        elif reference is not None:
            if tuple(reference.shape) != (x.shape[0], 1, *x.shape[2:]):
                raise FreespaceInputError(
                    f"reference must be (B, 1, H, W) = {(x.shape[0], 1, *x.shape[2:])}, got {tuple(reference.shape)}"
                )
            ref = reference.to(c1.dtype)
        elif grid is None:
            raise FreespaceInputError("depth_reference 'fence_plane' needs the CGMs' grid")
        else:
            ref = fence_plane_depth(x, grid, floor_slope, plane_candidates)
        c1 = (c1 - ref) * seen
    if depth_clip is not None:
        c1 = c1.clamp(depth_clip[0], depth_clip[1]) * seen
    return torch.cat([c0, c1], dim=1)


def fence_plane_depth(
    cgms: torch.Tensor, grid: GridSpec, floor_slope: float | None = None, candidates: int = PLANE_CANDIDATES
) -> torch.Tensor:
    """Depth of each map's fence plane at its cell centres: (B, 2, H, W) CGMs -> (B, 1, H, W), metres.

    The plane is :func:`freespace.grid.plane.fit_fence_plane` (a Hough vote over the cells, C++, then a choice
    among its candidates by the rows and columns they span), fitted
    to each map apart, outside autograd (it depends on the data only). A map without an occupied cell gets 0.
    With ``floor_slope`` (:attr:`CGMNetConfig.floor_slope`) the floor-like cells get their own depth minus
    :data:`~freespace.grid.plane.FLOOR_BEHIND_M` instead (:func:`freespace.grid.plane.reference_depth`).
    ``candidates``: the fit's candidate planes (:attr:`CGMNetConfig.plane_candidates`).
    """
    from freespace.grid.plane import fit_fence_plane, reference_depth

    maps = cgms.detach().to("cpu", torch.float32).numpy()
    out = np.zeros((maps.shape[0], 1, *maps.shape[2:]), dtype=np.float64)
    for i, cgm in enumerate(maps):
        out[i, 0] = reference_depth(cgm, grid, fit_fence_plane(cgm, grid, candidates=candidates), floor_slope)
    return torch.from_numpy(out).to(device=cgms.device, dtype=cgms.dtype)


def check_floor_slope(owner: str, value: object, depth_reference: str) -> float | None:
    """``value`` (``owner``'s floor_slope) as a float slope > 0, or None; a slope needs the fence plane.

    Raises:
        FreespaceInputError: anything else, or a slope with another depth reference.
    """
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
        raise FreespaceInputError(f"{owner}.floor_slope must be None or a slope > 0, got {value!r}")
    if depth_reference != "fence_plane":
        raise FreespaceInputError(f"{owner}.floor_slope needs the fence_plane depth reference, not {depth_reference!r}")
    return float(value)


def check_depth_clip(owner: str, value: object) -> tuple[float, float] | None:
    """``value`` (``owner``'s depth_clip) as a (lo, hi) pair of finite floats with lo < hi (metres), or None.

    Raises:
        FreespaceInputError: anything else.
    """
    if value is None:
        return None
    lo, hi = validate.numbers(owner, "depth_clip", value, 2)
    if not lo < hi:
        raise FreespaceInputError(f"{owner}.depth_clip must be lo < hi (metres), got {value!r}")
    return (lo, hi)


def _feature_size(n: int) -> int:
    """Cells left along one axis after conv3 (valid), pool2, conv3 (valid), pool2."""
    return ((n - 2) // 2 - 2) // 2


@dataclass(frozen=True)
class CGMNetConfig(ClassifierConfig):
    """What a CGMNet is and what it expects to be fed.

    Attributes:
        grid: the GridSpec of its input CGMs; (H, W) = (grid.height, grid.width). A dict is accepted (JSON form).
        input_kind: "counts" (single-frame CGM, channel 0 = hits per cell) or "log_odds" (fused CGM, channel 0 =
            clamped log-odds of occupancy).
        count_transform: applied to channel 0 before normalisation: "log1p" (log(1 + x)), "occupancy" (1 where
            x > 0: a cell with a hit, or fused log-odds above even; else 0) or "none". Default
            (None) resolves to "log1p" for counts and "none" for log-odds (log1p is refused there: log-odds
            go negative).
        mean, std: per-channel standardisation applied after the count transform, (channel 0, channel 1);
            channel 1 is in metres.
        conv1_channels, conv2_channels: filters of the two 3x3 convolutions (paper: 20 and 40).
        hidden: units of the first fully connected layer (paper: 1024).
        head: what reads the (conv2_channels, 23, 36) map of the second pool. "fc" (the paper's): the flattened
            map into FC ``hidden``, a weight per cell and channel, so that what it learns is tied to where in the
            grid the simulator put it. "pool": three more 3x3 convolutions of ``head_channels`` (padding 1, ReLU),
            a 2x2 max-pool after the first two (a receptive field of 78 cells, 0.78 m on the default grid), then
            each channel's maximum and mean over the whole map into FC ``hidden``: "is there a head through the
            fence anywhere", whatever the camera's pose puts it, with a few hundred thousand weights.
        head_channels: filters of the "pool" head's convolutions.
        dropout: dropout probability after FC 1024 during training. The paper names none; that layer holds 34 M
            of the 34 M weights and the data sets are a few thousand frames, so some is ours. 0.25 rather than
            AlexNet's 0.5: with the default recipe on the paper-sized nearest-depth set, seeds 0, 1
            and 2 each got 5-6 more of 1400 held-out frames right (its 400 test frames and 1000 of a set of
            another seed), 95.1 / 94.2 / 94.8 % against 94.8 / 93.8 / 94.4 %; 0.0 gave 94.4 % for seed 0.
            0.0 reproduces the paper's figure literally; inference is unaffected either way.
        classes: output class names, in logit order.
        depth_reference: what channel 1's depth is measured from before standardisation (:func:`cgm_features`):
            "sensor" (the paper's CGM, metres from the sensor), "frame_mean" (metres from the map's mean depth) or
            "fence_plane" (metres from the map's fitted fence plane; the plane is fitted outside the graph, so
            its ONNX file takes it as a second input, ``fence_plane_depth``).
        depth_clip: None, or (lo, hi) in metres: channel 1 of the cells with depth is clamped to [lo, hi] after
            the depth reference (:func:`cgm_features`). None (the paper's CGM) leaves it as it is.
        floor_slope: "fence_plane" only. None: every cell's depth is measured from the fence plane. A slope s
            (:data:`~freespace.grid.plane.FLOOR_CELLS_SLOPE` in ``freespace collision train``'s recipe): cells
            whose local dz/dy is below -s (the alley floor and feed heaped on it, seen from above;
            :func:`freespace.grid.plane.floor_cells`) read as 1 m behind the fence (with the clamp: its far
            end), so that the floor in front of the fence, which crosses every depth from the face to the
            clamp, does not look like a head a few centimetres out. Part of the side input
            (:func:`fence_plane_depth`), so the ONNX file's caller computes it the same way.
        plane_candidates: "fence_plane" only: how many of the vote's strongest planes the fit refines and scores
            (:func:`freespace.grid.plane.fit_fence_plane`'s ``candidates``). 2, the default and what a
            checkpoint without the field was made with, suits fences seen bare; clutter in front of the fence
            (a column, a trough, a person's legs) often outvotes the fence, and 8 finds the fence behind it
            more often (docs/collision-families-2026-12-24.md). Part of the side input, as ``floor_slope``.
    """

    grid: GridSpec = GridSpec()
    input_kind: InputKind = "counts"
    count_transform: CountTransform | None = None
    mean: tuple[float, float] = (0.0, 0.0)
    std: tuple[float, float] = (1.0, 1.0)
    conv1_channels: int = 20
    conv2_channels: int = 40
    hidden: int = 1024
    dropout: float = 0.25
    classes: tuple[str, ...] = ("no_collision", "collision")
    depth_reference: DepthReference = "sensor"
    depth_clip: tuple[float, float] | None = None
    floor_slope: float | None = None
    plane_candidates: int = PLANE_CANDIDATES
    head: Head = "fc"
    head_channels: int = 64

    def __post_init__(self) -> None:
        owner = "CGMNetConfig"
        if self.head not in HEADS:
            raise FreespaceInputError(f"{owner}.head must be one of {HEADS}, got {self.head!r}")
        validate.integer(owner, "head_channels", self.head_channels, 1, validate.MAX_CHANNELS, limit="MAX_CHANNELS")
        validate.integer(owner, "plane_candidates", self.plane_candidates, 1, MAX_PLANE_CANDIDATES)
        object.__setattr__(self, "floor_slope", check_floor_slope(owner, self.floor_slope, self.depth_reference))
        object.__setattr__(self, "depth_clip", check_depth_clip(owner, self.depth_clip))
        if self.depth_reference not in DEPTH_REFERENCES:
            raise FreespaceInputError(
                f"{owner}.depth_reference must be one of {DEPTH_REFERENCES}, got {self.depth_reference!r}"
            )
        grid = self.grid
        if isinstance(grid, dict):
            grid = GridSpec.from_dict(grid)
        if not isinstance(grid, GridSpec):
            raise FreespaceInputError(f"{owner}.grid must be a GridSpec or its dict, got {type(grid).__name__}")
        object.__setattr__(self, "grid", grid)
        if self.input_kind not in INPUT_KINDS:
            raise FreespaceInputError(f"{owner}.input_kind must be one of {INPUT_KINDS}, got {self.input_kind!r}")
        transform = self.count_transform
        if transform is None:
            transform = "log1p" if self.input_kind == "counts" else "none"
        if transform not in COUNT_TRANSFORMS:
            raise FreespaceInputError(f"{owner}.count_transform must be one of {COUNT_TRANSFORMS}, got {transform!r}")
        if transform == "log1p" and self.input_kind == "log_odds":
            raise FreespaceInputError(f"{owner}: count_transform 'log1p' needs counts; log-odds go below -1")
        object.__setattr__(self, "count_transform", transform)
        object.__setattr__(self, "mean", validate.numbers(owner, "mean", self.mean, 2))
        object.__setattr__(self, "std", validate.numbers(owner, "std", self.std, 2, positive=True))
        for name in ("conv1_channels", "conv2_channels", "hidden"):
            validate.integer(owner, name, getattr(self, name), 1, validate.MAX_CHANNELS, limit="MAX_CHANNELS")
        object.__setattr__(self, "dropout", validate.dropout(owner, "dropout", self.dropout))
        object.__setattr__(self, "classes", validate.class_names(owner, self.classes))
        if min(self.feature_shape) < 1:
            raise FreespaceInputError(
                f"{owner}: a {grid.height} x {grid.width} cell grid is too small for CGMNet's two conv + pool "
                "stages; it needs at least 10 x 10 cells"
            )
        if self.head == "pool" and min(self.feature_shape) < 4:
            raise FreespaceInputError(
                f"{owner}: a {grid.height} x {grid.width} cell grid is too small for the pool head's two further "
                "pools; it needs at least 22 x 22 cells"
            )
        c1, c2, (fh, fw) = self.conv1_channels, self.conv2_channels, self.feature_shape
        weights = 19 * c1 + (9 * c1 + 1) * c2 + (self.hidden + 1) * len(self.classes)
        if self.head == "fc":
            weights += (c2 * fh * fw + 1) * self.hidden
        else:
            c3 = self.head_channels
            weights += (9 * c2 + 1) * c3 + 2 * (9 * c3 + 1) * c3 + (2 * c3 + 1) * self.hidden
        check_model_size(
            owner,
            weights,
            c1 * (grid.height - 2) * (grid.width - 2),  # conv 1's output, the largest
            f"conv1_channels {c1}, conv2_channels {c2}, hidden {self.hidden} on a {grid.height} x {grid.width} grid",
        )

    @property
    def input_shape(self) -> tuple[int, int, int]:
        """(C, H, W) of one input CGM: (2, grid.height, grid.width)."""
        return self.grid.shape

    @property
    def feature_shape(self) -> tuple[int, int]:
        """(H', W') of the feature map entering FC 1024: (23, 36) for the paper's grid."""
        return (_feature_size(self.grid.height), _feature_size(self.grid.width))


@register_model("cgmnet", task="collision")
class CGMNet(ConfiguredModel):
    """CGMNet (Jo & Moon 2020): two valid 3x3 conv + 2x2 max-pool stages, FC 1024, FC 2 over a (2, H, W) CGM.

    Args:
        config: the architecture and its input contract; ``CGMNetConfig()`` is the paper's network.

    Buffers ``mean`` and ``std`` (1, 2, 1, 1) hold the normalisation of the channels after the count transform
    and the depth reference (:meth:`normalize`); they stay equal to the config
    (:class:`~freespace.models._checks.ConfiguredModel`).
    """

    Config = CGMNetConfig

    def __init__(self, config: CGMNetConfig = CGMNetConfig()) -> None:
        super().__init__(config, normalisation=(1, 2, 1, 1))
        c = self.config
        self.conv1 = nn.Conv2d(2, c.conv1_channels, kernel_size=3)
        self.conv2 = nn.Conv2d(c.conv1_channels, c.conv2_channels, kernel_size=3)
        self.pool = nn.MaxPool2d(2)
        fh, fw = c.feature_shape
        if c.head == "pool":
            c3 = c.head_channels
            self.conv3 = nn.Conv2d(c.conv2_channels, c3, kernel_size=3, padding=1)
            self.conv4 = nn.Conv2d(c3, c3, kernel_size=3, padding=1)
            self.conv5 = nn.Conv2d(c3, c3, kernel_size=3, padding=1)
            self.fc1 = nn.Linear(2 * c3, c.hidden)
        else:
            self.fc1 = nn.Linear(c.conv2_channels * fh * fw, c.hidden)
        self.dropout = nn.Dropout(c.dropout)
        self.fc2 = nn.Linear(c.hidden, c.num_classes)

    def side_input(self, x: torch.Tensor) -> torch.Tensor | None:
        """What ``forward`` derives from ``x`` outside autograd, for ``forward(x, side)`` to reuse; None if nothing.

        For ``depth_reference`` "fence_plane": the maps' fence-plane depths (B, 1, H, W), metres
        (:func:`fence_plane_depth`, under a millisecond a map in C++). A training run computes them once per
        frame and mirrors and shifts them with the frame, instead of fitting every plane again in every epoch
        (the fit was two thirds of an epoch's time). Other references cost nothing and return None.
        """
        c = self.config
        if c.depth_reference != "fence_plane":
            return None
        check_input("CGMNet", x, c.input_shape)
        return fence_plane_depth(x.to(self.mean.dtype), c.grid, c.floor_slope, c.plane_candidates)

    def normalize(self, x: torch.Tensor, side: torch.Tensor | None = None) -> torch.Tensor:
        """:func:`cgm_features`, then per-channel (x - mean) / std; (B, 2, H, W) -> (B, 2, H, W).

        The input is cast to the model's float dtype (float32 unless ``.double()``/``.half()`` was called).
        ``side`` is :meth:`side_input` of ``x`` (None: computed here).
        """
        c = self.config
        x = cgm_features(
            x.to(self.mean.dtype),
            c.count_transform,
            c.depth_reference,
            c.grid,
            c.depth_clip,
            reference=side,
            floor_slope=c.floor_slope,
            plane_candidates=c.plane_candidates,
        )
        return (x - self.mean) / self.std

    def forward(self, x: torch.Tensor, side: torch.Tensor | None = None) -> torch.Tensor:
        """Logits (B, num_classes) of raw CGMs ``x`` (B, 2, H, W) float (channel 1 in metres).

        ``side`` (B, 1, H, W): :meth:`side_input` of ``x``, computed before (None: computed here when needed).
        """
        check_input("CGMNet", x, self.config.input_shape)
        # Channels-last: the same values, but max-pooling a (B, 20, 98, 148) map is 3x faster in this layout on a
        # CPU (1.3 of the 3.4 ms of a batch-1 forward on one core were the first pool in NCHW).
        x = self.normalize(x, side).contiguous(memory_format=torch.channels_last)
        x = self.pool(torch.relu(self.conv1(x)))  # (B, 20, (H-2)/2, (W-2)/2)
        x = self.pool(torch.relu(self.conv2(x)))  # (B, 40, H', W')
        if self.config.head == "pool":
            x = self.pool(torch.relu(self.conv3(x)))  # (B, C3, H'/2, W'/2)
            x = self.pool(torch.relu(self.conv4(x)))  # (B, C3, H'/4, W'/4)
            x = torch.relu(self.conv5(x))
            x = torch.cat([torch.amax(x, dim=(2, 3)), torch.mean(x, dim=(2, 3))], dim=1)  # (B, 2 C3)
        else:
            x = torch.flatten(x, 1)  # (B, 40 * H' * W')
        x = self.dropout(torch.relu(self.fc1(x)))  # (B, 1024)
        return self.fc2(x)  # (B, num_classes)

    def predict_proba(self, x: torch.Tensor) -> torch.Tensor:
        """Class probabilities (B, num_classes), softmax of ``forward``; the caller chooses eval mode / no_grad."""
        return torch.softmax(self.forward(x), dim=1)


def channel_statistics(
    cgms: torch.Tensor,
    count_transform: CountTransform = "log1p",
    depth_reference: DepthReference = "sensor",
    grid: GridSpec | None = None,
    depth_clip: tuple[float, float] | None = None,
    reference: torch.Tensor | None = None,
    floor_slope: float | None = None,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Per-channel (mean, std) of a training set of CGMs after :func:`cgm_features`, for ``CGMNetConfig``.

    Args:
        cgms: (N, 2, H, W) float CGMs (every cell counts, empty ones included, as the network sees them).
        count_transform: "log1p", "occupancy" or "none", as the config will use.
        depth_reference: "sensor", "frame_mean" or "fence_plane", as the config will use.
        grid: the CGMs' grid ("fence_plane" needs it).
        depth_clip: channel 1's clamp (metres) or None, as the config will use.
        reference: (N, 1, H, W) fence-plane depths of ``cgms`` (metres), fitted before; None fits them here.
        floor_slope: the config's :attr:`CGMNetConfig.floor_slope`, for the fit here (``reference`` None).

    Returns:
        ((mean0, mean1), (std0, std1)); a std of 0 (a constant channel) is returned as 1.
    """
    if not isinstance(cgms, torch.Tensor) or cgms.ndim != 4 or cgms.shape[1] != 2 or len(cgms) == 0:
        got = tuple(cgms.shape) if isinstance(cgms, torch.Tensor) else type(cgms).__name__
        raise FreespaceInputError(f"cgms must be a non-empty (N, 2, H, W) tensor, got {got}")
    if count_transform not in COUNT_TRANSFORMS:
        raise FreespaceInputError(f"count_transform must be one of {COUNT_TRANSFORMS}, got {count_transform!r}")
    if depth_reference not in DEPTH_REFERENCES:
        raise FreespaceInputError(f"depth_reference must be one of {DEPTH_REFERENCES}, got {depth_reference!r}")
    depth_clip = check_depth_clip("channel_statistics", depth_clip)
    x = cgm_features(cgms.to(torch.float64), count_transform, depth_reference, grid, depth_clip, reference, floor_slope)
    mean = x.mean(dim=(0, 2, 3))
    std = x.std(dim=(0, 2, 3), correction=0)
    if not bool(torch.isfinite(mean).all() and torch.isfinite(std).all()):
        raise FreespaceInputError("cgms hold NaN or infinite values; their statistics are not finite")
    std = torch.where(std > 0, std, torch.ones_like(std))
    return (float(mean[0]), float(mean[1])), (float(std[0]), float(std[1]))
