"""NumPy readers: .npy and .npz clouds, plain and structured, and malformed files."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from freespace.io.npy import read_npy

THREE = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 4.0], [0.0, -1.0, 2.5]])


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int16, np.float16, ">f8", ">f4"])
def test_plain_array(tmp_path: Path, dtype: object) -> None:
    path = tmp_path / "a.npy"
    np.save(path, THREE.astype(dtype))
    cloud = read_npy(path)
    assert cloud.points.dtype == (np.float64 if np.dtype(dtype) == np.float64 else np.float32)
    assert cloud.points.flags.c_contiguous and cloud.points.dtype.isnative
    np.testing.assert_array_equal(cloud.points, THREE.astype(dtype).astype(cloud.points.dtype))
    assert cloud.fields == {} and cloud.frame == "file"


def test_extra_columns_become_fields(tmp_path: Path) -> None:
    path = tmp_path / "a.npy"
    np.save(path, np.hstack([THREE, [[7, 8], [9, 10], [11, 12]]]).astype(np.float32))
    cloud = read_npy(path)
    np.testing.assert_array_equal(cloud.points, THREE.astype(np.float32))
    np.testing.assert_array_equal(cloud.fields["column_3"], [7, 9, 11])
    np.testing.assert_array_equal(cloud.fields["column_4"], [8, 10, 12])


def test_fortran_order(tmp_path: Path) -> None:
    path = tmp_path / "f.npy"
    np.save(path, np.asfortranarray(THREE))
    np.testing.assert_array_equal(read_npy(path).points, THREE)


def test_structured(tmp_path: Path) -> None:
    dtype = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("intensity", "u1"), ("normal", "<f4", (3,))])
    array = np.zeros(3, dtype=dtype)
    array["x"], array["y"], array["z"] = THREE.T
    array["intensity"] = [1, 2, 3]
    array["normal"] = 0.5
    path = tmp_path / "s.npy"
    np.save(path, array)
    cloud = read_npy(path)
    assert cloud.points.dtype == np.float64
    np.testing.assert_array_equal(cloud.points, THREE)
    np.testing.assert_array_equal(cloud.fields["intensity"], [1, 2, 3])
    assert cloud.fields["normal"].shape == (3, 3)


def test_npz_points_key_and_fields(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    np.savez_compressed(path, points=THREE.astype(np.float32), label=np.array([4, 5, 6]), other=np.zeros(7))
    cloud = read_npy(path)
    np.testing.assert_array_equal(cloud.points, THREE.astype(np.float32))
    np.testing.assert_array_equal(cloud.fields["label"], [4, 5, 6])
    assert "other" not in cloud.fields  # not one row per point


def test_npz_single_array(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    np.savez(path, cloud=THREE)
    np.testing.assert_array_equal(read_npy(path).points, THREE)


def test_empty_cloud(tmp_path: Path) -> None:
    path = tmp_path / "e.npy"
    np.save(path, np.zeros((0, 3), np.float32))
    assert read_npy(path).points.shape == (0, 3)


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


_GOOD = _npy_bytes(THREE)


def _zip(tmp_path: Path, members: dict[str, bytes], compression: int = zipfile.ZIP_STORED) -> Path:
    path = tmp_path / "bad.npz"
    with zipfile.ZipFile(path, "w", compression=compression) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


_MALFORMED = [
    (b"", "empty"),
    (b"not numpy at all" * 10, "not a NumPy"),
    (_GOOD[:-1], "truncated"),
    (_GOOD[:-24], "truncated"),
    (_GOOD + bytes(8), "extra bytes"),
    (_GOOD.replace(b"(3, 3)", b"(1000000000000, 3)"), "truncated"),  # absurd size, fails fast
    (_GOOD[:12], "malformed"),
    (_GOOD.replace(b"'<f8'", b"'<q8'"), "malformed"),
    (_npy_bytes(np.array([{"a": 1}], dtype=object)), "objects"),
    (_npy_bytes(np.zeros((3, 2))), "(N, >=3)"),
    (_npy_bytes(np.zeros((3, 3, 3))), "(N, >=3)"),
    (_npy_bytes(np.zeros(3)), "(N, >=3)"),
    (_npy_bytes(np.zeros((3, 3), dtype=bool)), "(N, >=3)"),
    (_npy_bytes(np.zeros((3, 3), dtype=complex)), "(N, >=3)"),
    (_npy_bytes(np.zeros((3, 3), dtype="U3")), "(N, >=3)"),
    (_npy_bytes(np.zeros(3, dtype=[("x", "f4"), ("y", "f4")])), "fields x, y, z"),
    (_npy_bytes(np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "U2")])), "numeric scalar"),
    (_npy_bytes(np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4", (2,))])), "numeric scalar"),
]


@pytest.mark.parametrize(
    ("data", "fragment"), _MALFORMED, ids=[f"{k}-{fragment}" for k, (_, fragment) in enumerate(_MALFORMED)]
)
def test_malformed_npy(tmp_path: Path, rejects, data: bytes, fragment: str) -> None:
    path = tmp_path / "bad.npy"
    path.write_bytes(data)
    rejects(read_npy, path, fragment)


def test_malformed_npz(tmp_path: Path, rejects) -> None:
    rejects(read_npy, _zip(tmp_path, {"readme.txt": b"hi"}), "no .npy arrays")
    rejects(read_npy, _zip(tmp_path, {"a.npy": _GOOD, "b.npy": _GOOD}), "none is named 'points'")
    rejects(read_npy, _zip(tmp_path, {"points.npy": _GOOD[:-8]}), "truncated")
    rejects(read_npy, _zip(tmp_path, {"points.npy": _GOOD.replace(b"(3, 3)", b"(1000000000000, 3)")}), "truncated")
    rejects(read_npy, _zip(tmp_path, {"points.npy": _npy_bytes(np.array([None]))}), "objects")
    rejects(read_npy, _zip(tmp_path, {"points.npy": _GOOD}, zipfile.ZIP_BZIP2), "compression")
    path = _zip(tmp_path, {"points.npy": _GOOD})
    data = bytearray(path.read_bytes())
    data[data.index(b"\x00\x00\xf0?")] ^= 0xFF  # flip a payload byte: the CRC check fails
    path.write_bytes(bytes(data))
    rejects(read_npy, path, "corrupt")
    path.write_bytes(b"PK\x03\x04" + bytes(100))
    rejects(read_npy, path, "corrupt")


def test_zip_bomb_claim_fails_fast(tmp_path: Path, rejects) -> None:
    path = _zip(tmp_path, {"points.npy": _npy_bytes(np.zeros((100_000, 3)))}, zipfile.ZIP_DEFLATED)
    data = path.read_bytes()
    size = (len(_npy_bytes(np.zeros((100_000, 3))))).to_bytes(4, "little")
    # Claim 4 GiB of uncompressed bytes in both the local and the central directory headers.
    path.write_bytes(data.replace(size, b"\xff\xff\xff\xf0"))
    rejects(read_npy, path, "impossible")


def test_missing_and_directory(tmp_path: Path, rejects) -> None:
    rejects(read_npy, tmp_path / "nope.npy", "no such file")
    (tmp_path / "dir.npz").mkdir()
    rejects(read_npy, tmp_path / "dir.npz", "directory")
