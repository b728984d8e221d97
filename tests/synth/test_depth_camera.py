"""The D435 model: noise law, quantisation, range gating, holes, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.camera import PRESETS
from freespace.core.errors import FreespaceInputError
from freespace.synth.depth_camera import D435Config, depth_edges, render_depth, stereo_occlusion

H, W = 480, 848
QUIET = D435Config(edge_dropout_prob=0.0, dropout_fraction=0.0)  # noise and shadows only
EXACT = D435Config(subpixel=0.0, edge_dropout_prob=0.0, dropout_fraction=0.0, stereo_shadow=False)


def wall(z: float) -> np.ndarray:
    return np.full((H, W), z)


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_defaults_are_a_d435_at_848x480() -> None:
    cfg = D435Config()
    assert cfg.intrinsics == PRESETS["d435-848x480"]
    assert cfg.horizontal_fov_deg == pytest.approx(87.0)
    assert (cfg.min_range_m, cfg.baseline_m, cfg.depth_scale) == (0.28, 0.05, 0.001)
    hd = D435Config(resolution="1280x720")
    assert (hd.intrinsics.width, hd.intrinsics.height) == (1280, 720)
    assert hd.horizontal_fov_deg == pytest.approx(87.0)
    # sigma = subpixel z^2 / (f B): 0.08 / (446.9 * 0.05) = 3.6 mm at 1 m.
    assert cfg.noise_sigma(1.0) == pytest.approx(0.08 / (cfg.intrinsics.fx * 0.05))
    assert cfg.noise_sigma(1.0) == pytest.approx(0.00358, abs=1e-5)


def test_output_is_z16() -> None:
    out = render_depth(wall(1.0), D435Config(), rng())
    assert out.shape == (H, W) and out.dtype == np.uint16
    out_hd = render_depth(np.full((720, 1280), 1.0), D435Config(resolution="1280x720"), rng())
    assert out_hd.shape == (720, 1280)


def test_noise_follows_the_z_squared_law() -> None:
    stds = {}
    for z in (1.0, 2.0):
        out = render_depth(wall(z), QUIET, rng(1))
        metres = out[out > 0].astype(np.float64) * 0.001
        assert metres.size > 0.9 * H * W  # only the left border band (stereo) is missing
        assert abs(metres.mean() - z) < 1e-4
        stds[z] = metres.std()
        # Measured over ~400k pixels; 1 mm rounding adds only 0.3 mm rms in quadrature.
        expected = math.hypot(QUIET.noise_sigma(z), 0.001 / math.sqrt(12))
        assert stds[z] == pytest.approx(expected, rel=0.03)
    assert stds[2.0] / stds[1.0] == pytest.approx(4.0, rel=0.06)


def test_quantised_to_one_millimetre() -> None:
    assert np.all(render_depth(wall(1.0004), EXACT, rng()) == 1000)
    assert np.all(render_depth(wall(1.0006), EXACT, rng()) == 1001)
    ideal = rng(3).uniform(0.5, 3.0, size=(H, W))
    out = render_depth(ideal, EXACT, rng())
    assert np.all(out > 0)
    assert np.max(np.abs(out * 0.001 - ideal)) <= 0.0005 + 1e-12
    coarse = render_depth(wall(1.0), D435Config(depth_scale=0.01, subpixel=0.0, stereo_shadow=False), rng())
    assert np.all((coarse == 100) | (coarse == 0))  # 1 cm units


def test_range_gating() -> None:
    assert np.all(render_depth(wall(0.2), D435Config(), rng()) == 0)  # nearer than 0.28 m
    assert np.mean(render_depth(wall(0.3), D435Config(), rng()) > 0) > 0.85
    assert np.all(render_depth(wall(12.0), D435Config(), rng()) == 0)
    assert np.all(render_depth(wall(6.0), D435Config(max_range_m=5.0), rng()) == 0)
    assert np.all(
        render_depth(
            wall(0.2), D435Config(min_range_m=0.1, stereo_shadow=False, subpixel=0.0, dropout_fraction=0.0), rng()
        )
        == 200
    )


def test_no_surface_gives_no_depth() -> None:
    ideal = wall(1.0)
    ideal[:, 500:] = np.inf
    ideal[:10] = np.nan
    ideal[10:20] = -1.0
    out = render_depth(ideal, EXACT, rng())
    assert np.all(out[:, 500:] == 0) and np.all(out[:20] == 0)
    assert np.all(out[20:, :500] == 1000)


def test_same_seed_same_bytes_other_seed_other_bytes() -> None:
    ideal = rng(9).uniform(0.5, 4.0, size=(H, W))
    a = render_depth(ideal, D435Config(), rng(42))
    b = render_depth(ideal, D435Config(), rng(42))
    c = render_depth(ideal, D435Config(), rng(43))
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_dropout_fraction() -> None:
    cfg = D435Config(dropout_fraction=0.1, stereo_shadow=False, edge_dropout_prob=0.0)
    dropped = np.mean(render_depth(wall(1.0), cfg, rng(5)) == 0)
    assert dropped == pytest.approx(0.1, abs=0.005)  # binomial sd over 407k pixels: 0.0005
    none = D435Config(dropout_fraction=0.0, stereo_shadow=False, edge_dropout_prob=0.0)
    assert np.all(render_depth(wall(1.0), none, rng(5)) > 0)


def test_stereo_shadow_left_of_a_near_object_and_at_the_left_border() -> None:
    fx = PRESETS["d435-848x480"].fx
    ideal = wall(2.0)
    ideal[:, 400:500] = 1.0
    occluded = stereo_occlusion(ideal, fx, 0.05)
    shadow = fx * 0.05 * (1 / 1.0 - 1 / 2.0)  # 11.2 px of wall hidden from the right imager
    border = fx * 0.05 / 2.0  # right image column u - 11.2 < -0.5 for u < 10.7
    expected = np.zeros(W, dtype=bool)
    expected[math.floor(400 - shadow) + 1 : 400] = True
    expected[: math.ceil(border - 0.5)] = True
    np.testing.assert_array_equal(occluded[0], expected)
    assert np.all(occluded == occluded[0])
    out = render_depth(ideal, D435Config(edge_dropout_prob=0.0, dropout_fraction=0.0), rng())
    assert np.all(out[:, expected] == 0) and np.all(out[:, ~expected] > 0)


def test_holes_at_depth_discontinuities() -> None:
    ideal = wall(2.0)
    ideal[:, 400:] = 1.0  # one vertical jump of 1 m between columns 399 and 400
    edges = depth_edges(ideal, 0.05, 1)
    assert set(np.flatnonzero(edges[0])) == {398, 399, 400, 401}
    assert not depth_edges(wall(1.0), 0.05, 2).any()
    cfg = D435Config(edge_dropout_prob=1.0, edge_radius_px=1, dropout_fraction=0.0, stereo_shadow=False)
    out = render_depth(ideal, cfg, rng())
    assert np.all(out[:, 398:402] == 0) and np.all(out[:, :398] > 0) and np.all(out[:, 402:] > 0)
    half = D435Config(edge_dropout_prob=0.5, edge_radius_px=1, dropout_fraction=0.0, stereo_shadow=False)
    share = np.mean(render_depth(ideal, half, rng())[:, 398:402] == 0)
    assert share == pytest.approx(0.5, abs=0.05)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"resolution": "640x480"},
        {"subpixel": -0.1},
        {"dropout_fraction": 1.5},
        {"edge_dropout_prob": -0.1},
        {"min_range_m": 2.0, "max_range_m": 1.0},
        {"max_range_m": 100.0},  # does not fit z16 at 1 mm
        {"baseline_m": 0.0},
        {"edge_radius_px": 1.5},
        {"stereo_shadow": 1},
        {"depth_scale": math.nan},
    ],
)
def test_bad_config_is_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(FreespaceInputError):
        D435Config(**kwargs)  # type: ignore[arg-type]


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(FreespaceInputError, match=r"\(480, 848\)"):
        render_depth(np.ones((720, 1280)), D435Config(), rng())
    with pytest.raises(FreespaceInputError):
        render_depth(np.ones((H, W, 1)), D435Config(), rng())
    with pytest.raises(FreespaceInputError, match="Generator"):
        render_depth(wall(1.0), D435Config(), 0)  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="D435Config"):
        render_depth(wall(1.0), None, rng())  # type: ignore[arg-type]
