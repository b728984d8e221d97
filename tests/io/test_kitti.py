"""KITTI velodyne reader: layout, frame tag, and malformed files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from freespace.io.kitti import read_kitti_bin

RECORDS = np.array([[10.0, 1.0, -1.5, 0.3], [5.5, -2.0, 0.2, 0.0], [-3.0, 0.5, 1.0, 1.0]], dtype="<f4")


def test_read(tmp_path: Path) -> None:
    path = tmp_path / "000000.bin"
    path.write_bytes(RECORDS.tobytes())
    cloud = read_kitti_bin(path)
    assert cloud.points.dtype == np.float32 and cloud.points.flags.c_contiguous
    # Returned as stored, in KITTI's frame (x forward, y left, z up): not re-axed.
    np.testing.assert_array_equal(cloud.points, RECORDS[:, :3])
    np.testing.assert_array_equal(cloud.fields["reflectance"], RECORDS[:, 3])
    assert cloud.frame == "kitti_velodyne"


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        (b"", "empty"),
        (RECORDS.tobytes()[:-1], "multiple of 16"),
        (RECORDS.tobytes() + bytes(4), "multiple of 16"),
        (np.zeros((3, 5), "<f4").tobytes(), "multiple of 16"),  # nuScenes-like 5 floats per point
        (np.full((2, 4), np.nan, "<f4").tobytes(), "non-finite"),
        (np.array([[1e9, 0, 0, 0]], "<f4").tobytes(), "m away"),
        (np.random.default_rng(0).bytes(1600), "not float32 point data"),  # binary garbage
    ],
    ids=["empty", "short", "long", "five-floats", "nan", "far", "garbage"],
)
def test_malformed(tmp_path: Path, rejects, data: bytes, fragment: str) -> None:
    path = tmp_path / "bad.bin"
    path.write_bytes(data)
    rejects(read_kitti_bin, path, fragment)


def test_missing_and_directory(tmp_path: Path, rejects) -> None:
    rejects(read_kitti_bin, tmp_path / "nope.bin", "no such file")
    (tmp_path / "dir.bin").mkdir()
    rejects(read_kitti_bin, tmp_path / "dir.bin", "directory")
