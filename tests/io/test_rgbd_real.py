"""Integration: the real RGB-D frames in ../shared/data/rgbd, each with its own encoding.

Medians from the data README: TUM about 2.4 m, SUN about 2.7 m, NYU about 3.3 m. Each frame is also decoded
with a wrong encoding, which must give an implausible result, so these tests can fail.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from freespace.core.camera import PRESETS
from freespace.io import DEPTH_ENCODINGS, DepthEncoding, decode_depth, read_depth_raw, read_points

pytestmark = pytest.mark.shared

FRAMES = [
    # file, preset encoding, README median (m), a plausible wrong encoding
    ("TUM_depth.png", "tum", 2.4, DEPTH_ENCODINGS["z16"]),
    ("SUN_depth.png", "sun", 2.7, DEPTH_ENCODINGS["z16"]),  # without the bit rotation
    ("NYU_depth.pgm", "nyu-raw", 3.3, DepthEncoding(model="inverse", a=351.3, b=1092.5, invalid=(2047,))),
]


def _stats(metres: np.ndarray) -> tuple[float, float, float]:
    valid = np.isfinite(metres) & (metres > 0)
    values = metres[valid]
    median = float(np.median(values)) if values.size else float("nan")
    in_range = float(np.mean((values >= 0.3) & (values <= 10.0))) if values.size else 0.0
    return median, float(valid.mean()), in_range


@pytest.mark.parametrize(("name", "encoding", "median", "wrong"), FRAMES, ids=[f[0] for f in FRAMES])
def test_frame_decodes_to_plausible_depths(shared_data: Path, name: str, encoding: str, median: float,
                                           wrong: DepthEncoding) -> None:  # fmt: skip
    path = shared_data / "rgbd" / name
    enc = DEPTH_ENCODINGS[encoding]
    raw = read_depth_raw(path, byte_order=enc.byte_order)
    assert raw.shape == (480, 640) and raw.dtype == np.uint16
    got_median, valid_fraction, in_range = _stats(decode_depth(raw, enc))
    assert abs(got_median - median) <= 0.4, got_median
    assert valid_fraction > 0.5, valid_fraction
    assert in_range > 0.95, in_range

    # The wrong encoding (no rotation for SUN, big-endian for NYU, millimetres for TUM) is far off.
    wrong_raw = read_depth_raw(path, byte_order=wrong.byte_order)
    wrong_median, wrong_valid, _ = _stats(decode_depth(wrong_raw, wrong))
    assert not (abs(wrong_median - median) <= 1.0 and wrong_valid > 0.5), (wrong_median, wrong_valid)


@pytest.mark.parametrize(("name", "encoding", "median", "wrong"), FRAMES, ids=[f[0] for f in FRAMES])
def test_frame_back_projects_with_primesense(shared_data: Path, name: str, encoding: str, median: float,
                                             wrong: DepthEncoding) -> None:  # fmt: skip
    cloud = read_points(shared_data / "rgbd" / name, intrinsics="primesense", depth_encoding=encoding)
    assert cloud.frame == "sensor" and cloud.points.dtype == np.float64
    assert cloud.points.shape[0] > 0.5 * 640 * 480
    z = cloud.points[:, 2]
    assert abs(float(np.median(z)) - median) <= 0.4
    # Inside the PrimeSense field of view (about 62 x 49 degrees): |x| / z <= cx / fx, |y| / z <= cy / fy.
    camera = PRESETS["primesense"]
    assert np.all(np.abs(cloud.points[:, 0] / z) <= (camera.cx + 1) / camera.fx)
    assert np.all(np.abs(cloud.points[:, 1] / z) <= (camera.cy + 1) / camera.fy)
