"""VoxNet (Maturana & Scherer, IROS 2015): a 3D CNN over a voxel occupancy grid, here as a collision classifier.

For the paper's 32^3 grid (valid convolutions, no padding)::

    hit grid (B, 1, 32, 32, 32)    1 where a voxel holds a point, 0 elsewhere (the paper's "hit grid")
    normalise                      (x - mean) / std (buffers; default 0 and 1: a hit grid is fed as is)
    conv3d 5^3 stride 2, 32        (B, 32, 14, 14, 14)   LeakyReLU 0.1, dropout 0.2
    conv3d 3^3, 32                 (B, 32, 12, 12, 12)   LeakyReLU 0.1
    max-pool 2^3                   (B, 32, 6, 6, 6)      dropout 0.3
    FC 128                         (B, 128)              ReLU, dropout 0.4
    FC 2                           (B, 2)                logits of ("no_collision", "collision")

The second dropout follows the pool, as in the authors' code (``voxnet/models``: conv, drop, conv, pool, drop, fc,
drop, fc). The network returns logits; the softmax belongs to the loss or to ``predict_proba``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.models._checks import ClassifierConfig, ConfiguredModel, check_input, check_model_size
from freespace.models.registry import register_model

#: Voxels per edge of the largest VoxNet input grid (the paper's is 32).
MAX_GRID_SIZE = 512


def _feature_size(n: int) -> int:
    """Voxels left along one axis after conv 5 stride 2, conv 3, pool 2 (all valid)."""
    return ((n - 5) // 2 + 1 - 2) // 2


@dataclass(frozen=True)
class VoxNetConfig(ClassifierConfig):
    """What a VoxNet is and what it expects to be fed."""

    grid_size: int = 32
    """Voxels per edge of the cubic input grid (paper: 32; at least 11)."""
    conv_channels: int = 32
    """Filters of both 3D convolutions (paper: 32)."""
    hidden: int = 128
    """Units of the first fully connected layer (paper: 128)."""
    dropout: tuple[float, float, float] = (0.2, 0.3, 0.4)
    """The three dropout probabilities, each in [0, 1): after conv 1, after the pool and after FC 128 (paper: 0.2,
    0.3, 0.4)."""
    mean: float = 0.0
    """Scalar standardisation of the input, applied in ``forward``: subtracted from every voxel first."""
    std: float = 1.0
    """Then every voxel divided by it (> 0)."""
    classes: tuple[str, ...] = ("no_collision", "collision")
    """Output class names, in logit order."""

    def __post_init__(self) -> None:
        owner = "VoxNetConfig"
        validate.integer(owner, "grid_size", self.grid_size, 1, MAX_GRID_SIZE, limit="MAX_GRID_SIZE")
        for name in ("conv_channels", "hidden"):
            validate.integer(owner, name, getattr(self, name), 1, validate.MAX_CHANNELS, limit="MAX_CHANNELS")
        if self.grid_size < 11:
            raise FreespaceInputError(
                f"{owner}.grid_size must be >= 11 for two convolutions and a pool, got {self.grid_size}"
            )
        c, n, f = self.conv_channels, self.grid_size, self.feature_size
        conv1 = (n - 5) // 2 + 1
        check_model_size(
            owner,
            (125 + 1) * c + (27 * c + 1) * c + (c * f**3 + 1) * self.hidden + (self.hidden + 1) * 2,
            c * conv1**3,  # conv 1's output, the largest
            f"conv_channels {c}, hidden {self.hidden} on a {n}^3 voxel grid",
        )
        d = self.dropout
        if not isinstance(d, tuple | list) or len(d) != 3:
            raise FreespaceInputError(f"{owner}.dropout must be three probabilities in [0, 1), got {d!r}")
        object.__setattr__(self, "dropout", tuple(validate.dropout(owner, f"dropout[{i}]", p) for i, p in enumerate(d)))
        object.__setattr__(self, "mean", validate.finite(owner, "mean", self.mean))
        object.__setattr__(self, "std", validate.finite(owner, "std", self.std, positive=True))
        object.__setattr__(self, "classes", validate.class_names(owner, self.classes))

    @property
    def input_shape(self) -> tuple[int, int, int, int]:
        """(C, D, H, W) of one input grid: (1, n, n, n)."""
        n = self.grid_size
        return (1, n, n, n)

    @property
    def feature_size(self) -> int:
        """Voxels per edge entering FC 128: 6 for the paper's 32."""
        return _feature_size(self.grid_size)


@register_model("voxnet", task="collision")
class VoxNet(ConfiguredModel):
    """VoxNet (Maturana & Scherer 2015): conv3d 5^3/2, conv3d 3^3, max-pool, FC 128, FC 2 over a (1, n, n, n) grid.

    Args:
        config: the architecture and its input contract; ``VoxNetConfig()`` is the paper's network.
    """

    Config = VoxNetConfig

    def __init__(self, config: VoxNetConfig = VoxNetConfig()) -> None:
        super().__init__(config, normalisation=())  # scalar buffers mean and std, kept equal to the config
        c = self.config
        self.conv1 = nn.Conv3d(1, c.conv_channels, kernel_size=5, stride=2)
        self.drop1 = nn.Dropout(c.dropout[0])
        self.conv2 = nn.Conv3d(c.conv_channels, c.conv_channels, kernel_size=3)
        self.pool = nn.MaxPool3d(2)
        self.drop2 = nn.Dropout(c.dropout[1])
        self.fc1 = nn.Linear(c.conv_channels * c.feature_size**3, c.hidden)
        self.drop3 = nn.Dropout(c.dropout[2])
        self.fc2 = nn.Linear(c.hidden, c.num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, num_classes) of voxel grids ``x`` (B, 1, n, n, n) float."""
        check_input("VoxNet", x, self.config.input_shape)
        x = (x.to(self.mean.dtype) - self.mean) / self.std  # the model's float dtype, float32 by default
        x = self.drop1(nn.functional.leaky_relu(self.conv1(x), 0.1))  # (B, 32, 14, 14, 14)
        x = nn.functional.leaky_relu(self.conv2(x), 0.1)  # (B, 32, 12, 12, 12)
        x = self.drop2(self.pool(x))  # (B, 32, 6, 6, 6)
        x = torch.flatten(x, 1)  # (B, 6912)
        x = self.drop3(torch.relu(self.fc1(x)))  # (B, 128)
        return self.fc2(x)  # (B, num_classes)

    def predict_proba(self, x: torch.Tensor) -> torch.Tensor:
        """Class probabilities (B, num_classes), softmax of ``forward``; the caller chooses eval mode / no_grad."""
        return torch.softmax(self.forward(x), dim=1)
