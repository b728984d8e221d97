"""Left-right flip averaging of depth predictions (``flip_average``) with hand-made stand-in networks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from freespace.core.camera import PinholeIntrinsics
from freespace.geometry import RoadCamera, ground_inverse_depth
from freespace.predict.depth import DepthPredictor, predict_depth

pytestmark = pytest.mark.usefixtures("one_torch_thread")

H, W = 6, 8


class ColumnRamp(nn.Module):
    """Depth 1 + u metres in column u whatever the image: a network that is not mirror-symmetric."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u = torch.arange(x.shape[-1], dtype=torch.float32)
        return (1.0 + u).expand(x.shape[0], 1, x.shape[-2], x.shape[-1]) + 0.0 * x[:, :1]


class PerPixel(nn.Module):
    """Depth from each pixel's own colour (and ground prior): mirroring in and out changes nothing."""

    needs_ground_prior = False

    def forward(self, x: torch.Tensor, ground: torch.Tensor | None = None) -> torch.Tensor:
        depth = 1.0 + 10.0 * x.mean(dim=1, keepdim=True)
        return depth if ground is None else depth + 5.0 * ground


class PerPixelPrior(PerPixel):
    needs_ground_prior = True


def _image(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


def test_flip_average_is_the_harmonic_mean_of_a_column_and_its_mirror():
    depth = predict_depth(ColumnRamp(), _image(), flip_average=True)
    u = np.arange(W, dtype=np.float64)
    expected = 2.0 / (1.0 / (1.0 + u) + 1.0 / (W - u))  # column u and its mirror W - 1 - u: depths 1 + u, W - u
    np.testing.assert_allclose(depth, np.broadcast_to(expected, (H, W)), rtol=1e-6)
    np.testing.assert_allclose(predict_depth(ColumnRamp(), _image()), np.broadcast_to(1.0 + u, (H, W)), rtol=1e-6)


def test_a_mirror_equivariant_network_is_unchanged():
    image = _image(1)
    plain = predict_depth(PerPixel(), image)
    np.testing.assert_allclose(predict_depth(PerPixel(), image, flip_average=True), plain, rtol=1e-6)
    predictor = DepthPredictor(PerPixel(), flip_average=True)
    np.testing.assert_allclose(predictor.predict(image), plain, rtol=1e-6)


def test_the_ground_prior_is_mirrored_with_the_image():
    # a rolled camera: its prior is not symmetric, so a prior left unmirrored would change the answer
    k = PinholeIntrinsics(fx=10.0, fy=10.0, cx=3.5, cy=1.0, width=W, height=H)
    camera = RoadCamera(intrinsics=k, height_m=1.5, roll_rad=math.radians(8.0))
    prior = ground_inverse_depth(camera)
    assert not np.allclose(prior, prior[:, ::-1])
    image = _image(2)
    plain = predict_depth(PerPixelPrior(), image, camera=camera)
    np.testing.assert_allclose(
        predict_depth(PerPixelPrior(), image, camera=camera, flip_average=True), plain, rtol=1e-6
    )
