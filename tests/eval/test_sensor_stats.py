"""Depth-frame statistics on synthetic frames whose answer is known: noise, flying pixels, edge holes, ranges."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from freespace.core.camera import PRESETS
from freespace.core.errors import FreespaceInputError
from freespace.eval.sensor_stats import RANGE_EDGES_M, intel_sigma, markdown_stats, robust_rms, sensor_stats

H, W = 120, 160
FX = PRESETS["d435-848x480"].fx


def plane(z0: float = 1.0, du: float = 0.004, dv: float = 0.002, shape: tuple[int, int] = (H, W)) -> np.ndarray:
    """A tilted plane, metres: z0 at the top-left pixel, +du a column, +dv a row."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    return z0 + du * u + dv * v


def step(near: float = 1.0, far: float = 2.0) -> np.ndarray:
    """Left half at ``near``, right half at ``far`` (the jump between columns W/2 - 1 and W/2)."""
    depth = np.full((H, W), far)
    depth[:, : W // 2] = near
    return depth


def test_intel_sigma() -> None:
    assert intel_sigma(1.0, 0.08, FX, 0.05) == pytest.approx(0.00358, abs=1e-5)
    np.testing.assert_allclose(intel_sigma(np.array([1.0, 2.0]), 0.08, FX, 0.05), [0.00358, 0.01432], atol=2e-5)


def test_exact_small_case() -> None:
    depth = np.full((6, 6), 1.2)
    depth[0, 0] = 0.0
    depth[5, 5] = np.nan
    depth[2, 3] = -1.0  # negative: no depth
    s = sensor_stats(depth)
    assert (s.frames, s.pixels, s.valid_pixels) == (1, 36, 33)
    assert s.valid_fraction == pytest.approx(33 / 36) and s.hole_fraction == pytest.approx(3 / 36)
    assert s.median_depth_m == pytest.approx(1.2)
    assert s.edge_zone_fraction == 0 and s.flying_pixels == 0 and math.isnan(s.edge_hole_fraction)
    assert s.other_hole_fraction == pytest.approx(3 / 36)
    one_m = next(b for b in s.bins if b.lo_m == 1.0)
    assert (one_m.valid_pixels, one_m.hole_pixels) == (33, 3) and one_m.hole_fraction == pytest.approx(3 / 36)
    assert sum(b.valid_pixels + b.hole_pixels for b in s.bins) == 36
    assert [(b.lo_m, b.hi_m) for b in s.bins] == list(itertools.pairwise(RANGE_EDGES_M))


def test_plane_with_known_noise_gives_the_noise_back() -> None:
    """White noise of Intel's law at subpixel 0.08 on a tilted plane from 1.0 to 2.0 m: every bin's sigma and the
    fitted subpixel come back within 15 % (the plane fit takes the tilt out)."""
    rng = np.random.default_rng(0)
    ideal = plane(1.0, du=0.0025, dv=0.0025, shape=(240, 160))
    sigma = intel_sigma(ideal, 0.08, FX, 0.05)
    frames = ideal + sigma * rng.standard_normal((2, *ideal.shape))
    s = sensor_stats(frames)
    assert s.fitted_subpixel == pytest.approx(0.08, rel=0.15)
    assert s.fitted_temporal_subpixel == pytest.approx(0.08, rel=0.15)
    checked = 0
    for b in s.bins:
        if b.noise_patches < 2000:
            continue
        assert b.noise_sigma_m == pytest.approx(intel_sigma(b.median_depth_m, 0.08, FX, 0.05), rel=0.15)
        assert b.implied_subpixel == pytest.approx(0.08, rel=0.15)
        assert b.temporal_sigma_m == pytest.approx(intel_sigma(b.median_depth_m, 0.08, FX, 0.05), rel=0.15)
        checked += 1
    assert checked >= 2
    assert s.flying_pixels == 0 and s.edge_zone_fraction == 0  # noise is neither a jump nor a flying pixel


def test_constant_noise_and_one_frame() -> None:
    rng = np.random.default_rng(1)
    s = sensor_stats(plane(1.6, 0.0005, 0.0005) + 0.004 * rng.standard_normal((H, W)))
    (b,) = [b for b in s.bins if b.noise_patches]
    assert b.noise_sigma_m == pytest.approx(0.004, rel=0.15)
    assert b.temporal_pairs == 0 and math.isnan(b.temporal_sigma_m) and math.isnan(s.fitted_temporal_subpixel)


def test_step_edge_with_injected_flying_pixels_is_counted() -> None:
    rng = np.random.default_rng(2)
    rows = rng.choice(H, size=17, replace=False)
    for noise in (0.0, 0.002):
        depth = step() + noise * rng.standard_normal((H, W))
        assert sensor_stats(depth).flying_pixels == 0  # a clean step has none
        depth[rows, W // 2] = rng.uniform(1.3, 1.7, rows.size)  # between the two levels, clear of both
        depth[rows[:5], W // 2 - 1] = 1.5  # a flying pair across the jump still counts twice
        s = sensor_stats(depth)
        assert s.flying_pixels == 22
        assert s.flying_fraction == pytest.approx(22 / (H * W))
        # every pixel is valid: flying / edge-zone pixels; the zone is columns W/2 - 3 .. W/2 + 2, and a little
        # more around the flying pixels (their depth makes a jump with either level)
        assert s.flying_edge_fraction * s.edge_zone_fraction * H * W == pytest.approx(22)
        assert 6 / W < s.edge_zone_fraction < 8 / W
    # Beside a surface (within the margin) is not flying: the far surface's own noise, or a pixel 5 % off it.
    depth = step()
    depth[rows, W // 2] = 1.95
    assert sensor_stats(depth).flying_pixels == 0


def test_edge_holes_against_holes_elsewhere() -> None:
    """Holes in the two columns at the jump: the edge zone is those and one column either side (radius 3 sees both
    levels only from there), so half of it is holes; elsewhere there are none, then 2 % at random."""
    depth = step()
    depth[:, W // 2 - 1 : W // 2 + 1] = 0.0
    s = sensor_stats(depth)
    assert s.edge_zone_fraction == pytest.approx(4 / W)
    assert s.edge_hole_fraction == pytest.approx(0.5)
    assert s.other_hole_fraction == 0.0
    rng = np.random.default_rng(3)
    away = np.abs(np.arange(W) - W // 2) > 8
    random_holes = (rng.random((H, W)) < 0.02) & away[None, :]
    depth[random_holes] = 0.0
    s = sensor_stats(depth)
    assert s.edge_hole_fraction == pytest.approx(0.5)
    assert s.other_hole_fraction == pytest.approx(0.02, abs=0.006)
    assert s.unassigned_hole_fraction == 0.0


def test_holes_by_range() -> None:
    """Top half at 1.2 m with 10 % holes, bottom half at 2.7 m with 30 %: each bin gets its own rate."""
    rng = np.random.default_rng(4)
    depth = np.full((200, W), 1.2)
    depth[100:] = 2.7
    depth[:100][rng.random((100, W)) < 0.10] = 0.0
    depth[100:][rng.random((100, W)) < 0.30] = 0.0
    s = sensor_stats(depth)
    by_lo = {b.lo_m: b for b in s.bins}
    assert by_lo[1.0].hole_fraction == pytest.approx(0.10, abs=0.02)
    assert by_lo[2.5].hole_fraction == pytest.approx(0.30, abs=0.02)
    assert by_lo[1.0].other_hole_fraction == pytest.approx(0.10, abs=0.02)
    assert by_lo[0.5].valid_pixels == 0 and math.isnan(by_lo[0.5].hole_fraction)


def test_a_large_empty_region_is_unassigned() -> None:
    depth = plane(1.5)
    depth[:, :40] = 0.0  # columns 0..39: more than hole_radius_px (5) from any depth up to column 34
    s = sensor_stats(depth)
    assert s.unassigned_hole_fraction == pytest.approx(35 / W)
    assert s.other_hole_fraction == pytest.approx(5 * H / (H * (W - 35)))


def test_quantised_noise_is_not_lost_to_the_mad() -> None:
    """Depths in 1 mm steps with 0.4 mm noise: most differences are 0, so the MAD is 0; the RMS is not."""
    rng = np.random.default_rng(5)
    values = np.round((1.0 + 0.0004 * rng.standard_normal(20000)) * 1000) / 1000
    assert 1.4826 * np.median(np.abs(values - np.median(values))) == 0
    assert robust_rms(values) == pytest.approx(np.std(values), rel=0.05)
    gauss = rng.standard_normal(20000)
    gauss[:100] = 1000.0  # outliers are clipped away
    assert robust_rms(gauss) == pytest.approx(1.0, rel=0.03)
    assert math.isnan(robust_rms(np.array([])))


def test_real_size_frame_is_fast() -> None:
    rng = np.random.default_rng(6)
    depth = plane(1.0, 0.002, 0.003, (480, 848)) + 0.003 * rng.standard_normal((480, 848))
    depth[rng.random((480, 848)) < 0.1] = 0.0
    depth[:, 400:] += 1.0
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        sensor_stats(depth)
        best = min(best, time.perf_counter() - start)
    assert best < 1.0, best


def test_markdown_table() -> None:
    a = sensor_stats(step())
    b = sensor_stats(plane(1.0))
    table = markdown_stats({"real": a, "sim": b})
    lines = table.splitlines()
    assert lines[0] == "| quantity | real | sim |" and lines[1] == "|---|---:|---:|"
    assert "| valid pixels | 100.0 % | 100.0 % |" in lines
    assert any(line.startswith("| noise sigma, plane residual (mm), 1-1.5 m |") for line in lines)
    assert a.to_dict()["bins"][0]["noise_sigma_m"] is None  # NaN -> JSON null
    with pytest.raises(FreespaceInputError, match="range bins"):
        markdown_stats({"a": a, "b": sensor_stats(step(), range_edges_m=(0.5, 3.0))})
    with pytest.raises(FreespaceInputError, match="at least one"):
        markdown_stats({})


@pytest.mark.parametrize(
    ("depth", "kwargs", "fragment"),
    [
        (np.zeros(10), {}, "(H, W) or (N, H, W)"),
        ([[1.0]], {}, "list"),
        (np.zeros((3, 3)), {}, "at least 5 x 5"),
        (np.zeros((0, 8, 8)), {}, "at least 5 x 5"),
        (np.ones((8, 8), dtype=bool), {}, "bool"),
        (np.ones((8, 8)), {"range_edges_m": (2.0, 1.0)}, "increasing"),
        (np.ones((8, 8)), {"range_edges_m": (1.0,)}, "at least 2"),
        (np.ones((8, 8)), {"edge_radius_px": 0}, "edge_radius_px"),
        (np.ones((8, 8)), {"flying_radius_px": 2.0}, "flying_radius_px"),
        (np.ones((8, 8)), {"jump_rel": -0.1}, "jump_rel"),
        (np.ones((8, 8)), {"fx": float("nan")}, "fx"),
        (np.ones((8, 8)), {"flying_margin": 0.5}, "flying_margin"),
    ],
)
def test_bad_arguments(depth, kwargs: dict, fragment: str) -> None:
    with pytest.raises(FreespaceInputError) as info:
        sensor_stats(depth, **kwargs)
    assert fragment in str(info.value)
