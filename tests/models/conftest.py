"""Small models and inputs for fast tests: a CGMNet on a 20 x 16 cell grid, CGM-like random batches."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from freespace.grid import GridSpec
from freespace.models import CGMNet, create_model

#: 20 x 16 cells of 1 cm: the conv/pool stages leave a 3 x 2 (W' x H') feature map.
SMALL_GRID = GridSpec(x_min=-0.1, x_max=0.1, y_min=-0.08, y_max=0.08)


@pytest.fixture(params=["cpu", "cuda"])
def device(request) -> torch.device:
    """Each test that takes it runs on the CPU and, when one is present, on a CUDA device (skipped otherwise)."""
    if request.param == "cuda" and not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    return torch.device(request.param)


@pytest.fixture
def small_grid() -> GridSpec:
    return SMALL_GRID


@pytest.fixture
def make_cgms() -> Callable[..., torch.Tensor]:
    """make_cgms(n, seed=0): (n, 2, 16, 20) float32 CGM-like maps on ``SMALL_GRID``: hit counts 1..50 on about
    30 % of the cells, their mean depth 0.2..2 m, zeros elsewhere."""

    def make(n: int, seed: int = 0) -> torch.Tensor:
        g = torch.Generator().manual_seed(seed)
        _, h, w = SMALL_GRID.shape
        hit = torch.rand(n, h, w, generator=g) < 0.3
        counts = torch.randint(1, 51, (n, h, w), generator=g).float() * hit
        depth = (0.2 + 1.8 * torch.rand(n, h, w, generator=g)) * hit
        return torch.stack([counts, depth], dim=1)

    return make


@pytest.fixture
def make_cgmnet() -> Callable[..., CGMNet]:
    """make_cgmnet(**overrides): a seeded CGMNet on ``SMALL_GRID`` with a 32-unit FC layer."""

    def make(**overrides) -> CGMNet:
        torch.manual_seed(0)
        return create_model("cgmnet", **{"grid": SMALL_GRID, "hidden": 32, **overrides})

    return make
