"""The D435 model's parts fitted to real frames: flying pixels, correlated noise, disparity steps, tuned_to_real;
and the defaults, which must give the frames they gave before those parts existed, to the byte."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.eval.sensor_stats import sensor_stats
from freespace.synth.depth_camera import TUNED_TO_REAL, D435Config, render_depth

H, W = 480, 848
#: Everything random or lossy off, depth units of 0.1 mm: what is left is what a test switches on.
BARE = D435Config(
    subpixel=0.0, edge_dropout_prob=0.0, dropout_fraction=0.0, stereo_shadow=False, depth_scale=0.0001, max_range_m=6.0
)


def step(near: float = 1.0, far: float = 2.0) -> np.ndarray:
    ideal = np.full((H, W), far)
    ideal[:, : W // 2] = near
    return ideal


def metres(config: D435Config, ideal: np.ndarray, seed: int = 0) -> np.ndarray:
    return render_depth(ideal, config, np.random.default_rng(seed)).astype(np.float64) * config.depth_scale


def test_the_defaults_are_the_frames_of_before() -> None:
    """The new settings are off by default; the frame's bytes were recorded before they existed, and the default
    model still draws exactly three (H, W) arrays."""
    cfg = D435Config()
    assert (cfg.flying_pixel_prob, cfg.correlated_subpixel, cfg.disparity_step_px) == (0.0, 0.0, 0.0)
    ideal = step()
    ideal[200:260, 300:500] = 0.6
    ideal[:40] = np.inf
    rng = np.random.default_rng(0)
    out = render_depth(ideal, cfg, rng)
    assert hashlib.sha256(out.tobytes()).hexdigest() == (
        "95b71c078211d2d9e721dbab02ec80fb8151725d00dc02e2e97a78fdb16e13c5"
    )
    ref = np.random.default_rng(0)
    ref.standard_normal((H, W))
    ref.random((H, W))
    ref.random((H, W))
    assert rng.random() == ref.random()


def test_each_feature_draws_one_more_array_and_a_seed_fixes_the_bytes() -> None:
    cfg = dataclasses.replace(BARE, flying_pixel_prob=0.5, correlated_subpixel=0.03)
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    assert render_depth(step(), cfg, a).tobytes() == render_depth(step(), cfg, b).tobytes()
    ref = np.random.default_rng(3)
    ref.standard_normal((H, W))
    ref.random((H, W))
    ref.random((H, W))
    ref.random((H, W))  # flying pixels
    ref.standard_normal((H, W))  # correlated noise
    assert a.random() == ref.random()


def test_flying_pixels_are_the_windows_mean_disparity() -> None:
    """With probability 1 and radius 2, the two columns either side of the jump read 1 / mean(1 / z) over their
    5 x 5 window: a ramp 1.0 | 1.111 1.25 | 1.429 1.667 | 2.0 between the 1 m and 2 m halves."""
    out = metres(dataclasses.replace(BARE, flying_pixel_prob=1.0, flying_radius_px=2), step())
    row = out[240, W // 2 - 4 : W // 2 + 4]
    expected = [1.0, 1.0, 5 / 4.5, 5 / 4, 5 / 3.5, 5 / 3, 2.0, 2.0]
    np.testing.assert_allclose(row, expected, atol=1e-4)
    np.testing.assert_allclose(out[:, : W // 2 - 2], 1.0, atol=1e-9)
    np.testing.assert_allclose(out[:, W // 2 + 2 :], 2.0, atol=1e-9)
    half = metres(dataclasses.replace(BARE, flying_pixel_prob=0.5, flying_radius_px=2), step(), seed=1)
    changed = np.abs(half - step()) > 1e-6
    assert changed[:, W // 2 - 2 : W // 2 + 2].mean() == pytest.approx(0.5, abs=0.05)
    assert np.count_nonzero(changed) == np.count_nonzero(changed[:, W // 2 - 2 : W // 2 + 2])  # only near the jump
    # A flat scene has no jump, so nothing flies; a smaller jump than edge_jump_m neither.
    flat = metres(dataclasses.replace(BARE, flying_pixel_prob=1.0), np.full((H, W), 1.5))
    np.testing.assert_allclose(flat, 1.5, atol=1e-9)
    small = metres(dataclasses.replace(BARE, flying_pixel_prob=1.0), step(1.0, 1.04))
    np.testing.assert_allclose(small, step(1.0, 1.04), atol=1e-9)


def test_sensor_stats_sees_the_flying_pixels() -> None:
    plain = sensor_stats(metres(D435Config(), step()))
    flying = sensor_stats(metres(dataclasses.replace(D435Config(), flying_pixel_prob=0.95), step()))
    assert plain.flying_pixels == 0
    assert flying.flying_edge_fraction > 0.2


def test_correlated_noise_has_its_rms_and_is_shared_by_neighbours() -> None:
    cfg = dataclasses.replace(BARE, correlated_subpixel=0.08, correlation_radius_px=3)
    out = metres(cfg, np.full((H, W), 1.0))
    error = out - 1.0
    assert error.std() == pytest.approx(cfg.correlated_noise_sigma(1.0), rel=0.1)
    # a 7 x 7 mean: horizontal neighbours share 6 of 7 columns of their squares
    assert np.corrcoef(error[:, :-1].ravel(), error[:, 1:].ravel())[0, 1] == pytest.approx(6 / 7, abs=0.03)
    white = metres(dataclasses.replace(BARE, subpixel=0.08), np.full((H, W), 1.0)) - 1.0
    assert abs(np.corrcoef(white[:, :-1].ravel(), white[:, 1:].ravel())[0, 1]) < 0.02
    # the frame-to-frame change sees all of it, a 5 x 5 plane residual about half (neighbours err together)
    frames = np.stack([metres(cfg, np.full((H, W), 1.0), seed=s) for s in range(2)])
    stats = sensor_stats(frames)
    assert stats.fitted_temporal_subpixel == pytest.approx(0.08, rel=0.15)
    assert 0.3 * stats.fitted_temporal_subpixel < stats.fitted_subpixel < 0.6 * stats.fitted_temporal_subpixel


def test_disparity_steps() -> None:
    """At 2.4 m, 1/32 px of disparity is 8 mm of depth: every depth sits on the disparity grid."""
    cfg = dataclasses.replace(BARE, subpixel=0.05, disparity_step_px=1 / 32)
    out = metres(cfg, np.full((H, W), 2.4))
    fb = cfg.intrinsics.fx * cfg.baseline_m
    steps = fb / out * 32
    np.testing.assert_allclose(steps, np.rint(steps), atol=0.01)  # 0.1 mm depth units round a little
    levels = np.unique(out)
    assert 3 <= levels.size <= 20  # +-4 sigma of 13 mm in steps of 8 mm
    assert np.diff(levels).min() == pytest.approx(2.4**2 / fb / 32, rel=0.05)


def test_tuned_to_real() -> None:
    cfg = D435Config.tuned_to_real()
    for name, value in TUNED_TO_REAL.items():
        assert getattr(cfg, name) == pytest.approx(value)
    assert cfg.resolution == "848x480" and cfg.baseline_m == 0.05 and cfg.stereo_shadow
    assert D435Config.tuned_to_real("1280x720").intrinsics.width == 1280
    assert cfg.subpixel < D435Config().subpixel and cfg.flying_pixel_prob > 0 and cfg.disparity_step_px == 1 / 32
    with pytest.raises(TypeError):
        TUNED_TO_REAL["subpixel"] = 0.1  # type: ignore[index]
    out = render_depth(step(), cfg, np.random.default_rng(0))
    assert out.dtype == np.uint16 and 0.8 < np.mean(out > 0) < 0.99


@pytest.mark.parametrize(
    "kwargs",
    [
        {"flying_pixel_prob": 1.5},
        {"flying_pixel_prob": -0.1},
        {"flying_pixel_prob": "0.5"},
        {"flying_radius_px": 0},
        {"flying_radius_px": 2.0},
        {"correlated_subpixel": -0.01},
        {"correlated_subpixel": float("inf")},
        {"correlation_radius_px": 33},
        {"correlation_radius_px": True},
        {"disparity_step_px": -1 / 32},
    ],
)
def test_bad_new_settings_are_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(FreespaceInputError, match=next(iter(kwargs))):
        D435Config(**kwargs)  # type: ignore[arg-type]
