"""read_points: dispatch by suffix, depth images with intrinsics and sidecars, and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.io import (
    CLOUD_READERS,
    DEPTH_ENCODINGS,
    DepthEncoding,
    decode_depth,
    depth_to_points,
    read_points,
    write_pcd,
    write_ply,
)

THREE = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 4.0], [0.0, -1.0, 2.5]], dtype=np.float32)
CAMERA = PinholeIntrinsics(fx=2.0, fy=2.0, cx=1.0, cy=0.5, width=3, height=2)
RAW = np.array([[0, 1000, 2000], [3000, 0, 500]], dtype=np.uint16)


def _depth_png(path: Path, raw: np.ndarray = RAW) -> Path:
    Image.fromarray(raw).save(path)
    return path


def test_clouds_by_suffix(tmp_path: Path) -> None:
    write_ply(tmp_path / "a.ply", THREE)
    write_pcd(tmp_path / "a.PCD", THREE)
    np.save(tmp_path / "a.npy", THREE)
    np.savez(tmp_path / "a.npz", points=THREE)
    (tmp_path / "a.bin").write_bytes(np.hstack([THREE, np.zeros((3, 1), np.float32)]).astype("<f4").tobytes())
    for name in ("a.ply", "a.PCD", "a.npy", "a.npz", "a.bin"):
        cloud = read_points(tmp_path / name)
        np.testing.assert_array_equal(cloud.points, THREE)
        assert cloud.path.endswith(name)
    assert read_points(tmp_path / "a.bin").frame == "kitti_velodyne"
    assert set(CLOUD_READERS) == {".ply", ".pcd", ".npy", ".npz", ".bin", ".las", ".laz"}


def test_depth_with_explicit_intrinsics_and_encoding(tmp_path: Path) -> None:
    path = _depth_png(tmp_path / "frame.png")
    cloud = read_points(path, intrinsics=CAMERA, depth_encoding="z16")
    expected = depth_to_points(decode_depth(RAW, DEPTH_ENCODINGS["z16"], dtype=np.float64), CAMERA)
    np.testing.assert_array_equal(cloud.points, expected)
    assert cloud.points.dtype == np.float64 and cloud.frame == "sensor"
    np.testing.assert_array_equal(cloud.fields["u"], [1, 2, 0, 2])
    np.testing.assert_array_equal(cloud.fields["v"], [0, 0, 1, 1])
    np.testing.assert_allclose(cloud.points[:, 2], [1.0, 2.0, 3.0, 0.5])


def test_depth_with_preset_names_and_encoding_object(tmp_path: Path) -> None:
    raw = np.full((480, 640), 5000, dtype=np.uint16)
    path = _depth_png(tmp_path / "tum.png", raw)
    cloud = read_points(path, intrinsics="primesense", depth_encoding=DEPTH_ENCODINGS["tum"])
    assert cloud.points.shape == (480 * 640, 3)
    np.testing.assert_array_equal(cloud.points[:, 2], 1.0)


def test_depth_sidecar_named_after_the_image(tmp_path: Path) -> None:
    path = _depth_png(tmp_path / "frame.png")
    (tmp_path / "frame.json").write_text(json.dumps({**CAMERA.to_dict(), "depth_scale": 0.01}))
    cloud = read_points(path)
    np.testing.assert_allclose(cloud.points[:, 2], [10.0, 20.0, 30.0, 5.0])
    # An explicit encoding wins over the sidecar's depth_scale.
    np.testing.assert_allclose(read_points(path, depth_encoding="z16").points[:, 2], [1.0, 2.0, 3.0, 0.5])


def test_depth_sidecar_intrinsics_json_and_default_z16(tmp_path: Path) -> None:
    raw = RAW.astype(">u2").tobytes()
    path = tmp_path / "frame.pgm"
    path.write_bytes(b"P5\n3 2\n65535\n" + raw)
    (tmp_path / "intrinsics.json").write_text(json.dumps({"intrinsics": CAMERA.to_dict()}))
    np.testing.assert_allclose(read_points(path).points[:, 2], [1.0, 2.0, 3.0, 0.5])


def test_depth_intrinsics_from_json_path_and_byte_order(tmp_path: Path) -> None:
    path = tmp_path / "nyu.pgm"
    raw = np.array([[2047, 800, 1000], [0, 2047, 900]], dtype=np.uint16)
    path.write_bytes(b"P5\n3 2\n65535\n" + raw.astype("<u2").tobytes())
    camera_json = tmp_path / "elsewhere" / "cam.json"
    camera_json.parent.mkdir()
    camera_json.write_text(json.dumps(CAMERA.to_dict()))
    cloud = read_points(path, intrinsics=str(camera_json), depth_encoding="nyu-raw")
    np.testing.assert_allclose(cloud.points[:, 2], 351.3 / (1092.5 - np.array([800, 1000, 0, 900])))


@pytest.mark.parametrize(
    ("setup", "kwargs", "fragment"),
    [
        ("none", {}, "needs intrinsics"),
        ("none", {"intrinsics": "kinect-v9"}, "neither a preset"),
        ("none", {"intrinsics": 525.0}, "intrinsics must be"),
        ("none", {"intrinsics": CAMERA, "depth_encoding": "mm"}, "unknown depth encoding"),
        ("none", {"intrinsics": CAMERA, "depth_encoding": 0.001}, "depth_encoding must be"),
        ("none", {"intrinsics": PRESETS["primesense"]}, "intrinsics are for 640 x 480"),
        ("bad-sidecar", {}, "frame.json"),
    ],
)
def test_depth_errors(tmp_path: Path, setup: str, kwargs: dict, fragment: str) -> None:
    path = _depth_png(tmp_path / "frame.png")
    if setup == "bad-sidecar":
        (tmp_path / "frame.json").write_text("{")
    with pytest.raises(FreespaceInputError) as info:
        read_points(path, **kwargs)
    assert fragment in str(info.value)
    if setup != "bad-sidecar":
        assert "frame.png" in str(info.value)


def test_file_errors(tmp_path: Path, rejects) -> None:
    rejects(read_points, tmp_path / "missing.ply", "no such file")
    (tmp_path / "folder.pcd").mkdir()
    rejects(read_points, tmp_path / "folder.pcd", "directory")
    (tmp_path / "cloud.xyz").write_text("1 2 3\n")
    rejects(read_points, tmp_path / "cloud.xyz", "unknown point cloud suffix '.xyz'")
    (tmp_path / "noext").write_text("1 2 3\n")
    rejects(read_points, tmp_path / "noext", "unknown point cloud suffix")
    (tmp_path / "empty.ply").write_bytes(b"")
    rejects(read_points, tmp_path / "empty.ply", "empty")


def test_encoding_objects_are_usable_directly(tmp_path: Path) -> None:
    path = _depth_png(tmp_path / "frame.png")
    cloud = read_points(path, intrinsics=CAMERA, depth_encoding=DepthEncoding(scale=0.002, invalid=(0, 500)))
    np.testing.assert_allclose(cloud.points[:, 2], [2.0, 4.0, 6.0])
