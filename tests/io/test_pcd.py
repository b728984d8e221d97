"""PCD reader and writer: hand-written files, PCL's layouts, round trips, and malformed files."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.io.lzf import lzf_compress
from freespace.io.pcd import read_pcd, write_pcd

THREE = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 4.0], [0.0, -1.0, 2.5]], dtype=np.float32)


def _header(data: str, *, fields: str = "x y z", size: str = "4 4 4", type_: str = "F F F",
            count: str | None = "1 1 1", width: int = 3, height: int = 1, points: int | None = 3,
            version: str = "0.7") -> bytes:  # fmt: skip
    lines = ["# .PCD v0.7 - Point Cloud Data file format", f"VERSION {version}", f"FIELDS {fields}",
             f"SIZE {size}", f"TYPE {type_}"]  # fmt: skip
    if count is not None:
        lines.append(f"COUNT {count}")
    lines += [f"WIDTH {width}", f"HEIGHT {height}", "VIEWPOINT 0 0 0 1 0 0 0"]
    if points is not None:
        lines.append(f"POINTS {points}")
    lines.append(f"DATA {data}")
    return ("\n".join(lines) + "\n").encode()


def _write(tmp_path: Path, data: bytes, name: str = "cloud.pcd") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


# --- hand-written files -----------------------------------------------------------------------------------


def test_ascii_by_hand(tmp_path: Path) -> None:
    data = _header("ascii", fields="x y z intensity", size="4 4 4 2", type_="F F F U", count="1 1 1 1")
    cloud = read_pcd(_write(tmp_path, data + b"1 2 3 10\n-0.5 0.25 4 11\n0 -1 2.5 12\n"))
    assert cloud.points.dtype == np.float32 and cloud.points.flags.c_contiguous
    np.testing.assert_array_equal(cloud.points, THREE)
    assert cloud.fields["intensity"].dtype == np.uint16
    np.testing.assert_array_equal(cloud.fields["intensity"], [10, 11, 12])
    assert cloud.organized is None and cloud.frame == "file"


def test_binary_by_hand_with_padding(tmp_path: Path) -> None:
    # PCL's PointXYZ is x y z plus 4 padding bytes, written as a "_" field.
    data = _header("binary", fields="x y z _", size="4 4 4 1", type_="F F F U", count="1 1 1 4")
    body = b"".join(struct.pack("<fff", *row) + b"\xaa\xbb\xcc\xdd" for row in THREE.tolist())
    cloud = read_pcd(_write(tmp_path, data + body))
    np.testing.assert_array_equal(cloud.points, THREE)
    assert cloud.fields == {}


def test_binary_compressed_by_hand(tmp_path: Path) -> None:
    # Column by column: all x, then all y, then all z, then the (N, 2) field, then the uint8 field.
    data = _header("binary_compressed", fields="x y z normal label", size="4 4 4 4 1", type_="F F F F U",
                   count="1 1 1 2 1")  # fmt: skip
    columns = THREE.T.astype("<f4").tobytes() + np.arange(6, dtype="<f4").tobytes() + bytes([5, 6, 7])
    packed = lzf_compress(columns)
    cloud = read_pcd(_write(tmp_path, data + struct.pack("<II", len(packed), len(columns)) + packed))
    np.testing.assert_array_equal(cloud.points, THREE)
    np.testing.assert_array_equal(cloud.fields["normal"], [[0, 1], [2, 3], [4, 5]])
    np.testing.assert_array_equal(cloud.fields["label"], [5, 6, 7])


def test_binary_compressed_ignores_padding_fields(tmp_path: Path) -> None:
    # PCL's compressed layout has no column for "_" fields.
    data = _header("binary_compressed", fields="x _ y z", size="4 1 4 4", type_="F U F F", count="1 4 1 1")
    columns = THREE.T.astype("<f4").tobytes()
    packed = lzf_compress(columns)
    cloud = read_pcd(_write(tmp_path, data + struct.pack("<II", len(packed), len(columns)) + packed))
    np.testing.assert_array_equal(cloud.points, THREE)


def test_pcl_page_padding_is_accepted(tmp_path: Path) -> None:
    body = THREE.astype("<f4").tobytes()
    path = _write(tmp_path, _header("binary") + body + bytes(4096 - 36))
    np.testing.assert_array_equal(read_pcd(path).points, THREE)


def test_organized_cloud_with_nan(tmp_path: Path) -> None:
    data = _header("ascii", width=2, height=2, points=4) + b"1 2 3\nnan nan nan\n4 5 6\nNaN 0 1\n"
    cloud = read_pcd(_write(tmp_path, data))
    assert cloud.organized == (2, 2)
    assert np.isnan(cloud.points[1]).all() and np.isnan(cloud.points[3, 0])
    np.testing.assert_array_equal(cloud.points[2], [4, 5, 6])
    assert cloud.points.reshape(2, 2, 3).shape == (2, 2, 3)


def test_v06_header_without_count_and_points(tmp_path: Path) -> None:
    data = _header("ascii", count=None, points=None, version=".6")
    np.testing.assert_array_equal(read_pcd(_write(tmp_path, data + b"1 2 3\n-0.5 0.25 4\n0 -1 2.5\n")).points, THREE)


def test_double_and_integer_xyz(tmp_path: Path) -> None:
    data = _header("binary", size="8 8 8", type_="F F F")
    cloud = read_pcd(_write(tmp_path, data + THREE.astype("<f8").tobytes()))
    assert cloud.points.dtype == np.float64
    data = _header("ascii", size="2 2 2", type_="I I I")
    cloud = read_pcd(_write(tmp_path, data + b"1 2 3\n-4 5 6\n7 8 -9\n", "int.pcd"))
    assert cloud.points.dtype == np.float32
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [-4, 5, 6], [7, 8, -9]])


def test_ascii_padding_field_tokens_are_skipped(tmp_path: Path) -> None:
    data = _header("ascii", fields="x _ y z", size="4 1 4 4", type_="F U F F", count="1 2 1 1")
    cloud = read_pcd(_write(tmp_path, data + b"1 0 0 2 3\n-0.5 0 0 0.25 4\n0 9 9 -1 2.5\n"))
    np.testing.assert_array_equal(cloud.points, THREE)


def test_ascii_64_bit_integers_are_exact(tmp_path: Path) -> None:
    data = _header("ascii", fields="x y z id", size="4 4 4 8", type_="F F F U", count="1 1 1 1", width=1, points=1)
    cloud = read_pcd(_write(tmp_path, data + b"1 2 3 18446744073709551615\n"))
    assert cloud.fields["id"].dtype == np.uint64 and int(cloud.fields["id"][0]) == 2**64 - 1


def test_zero_points(tmp_path: Path) -> None:
    for data in ("ascii", "binary", "binary_compressed"):
        path = _write(tmp_path, _header(data, width=0, points=0), f"empty_{data}.pcd")
        assert read_pcd(path).points.shape == (0, 3)


# --- round trips ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_round_trip(tmp_path: Path, data: str, dtype: type) -> None:
    rng = np.random.default_rng(1)
    n = 60
    points = (rng.normal(size=(n, 3)) * 5).astype(dtype)
    points[7] = np.nan
    fields = {
        "intensity": rng.random(n).astype(np.float32),
        "normal": rng.normal(size=(n, 3)).astype(np.float32),
        "ring": rng.integers(0, 64, n).astype(np.uint16),
        "t": rng.random(n),
        "id": rng.integers(-(2**62), 2**62, n, dtype=np.int64),
        "flag": rng.integers(-128, 127, n).astype(np.int8),
    }
    path = tmp_path / f"rt_{data}.pcd"
    write_pcd(path, points, fields, data=data, organized=(6, 10))  # type: ignore[arg-type]
    cloud = read_pcd(path)
    assert cloud.points.dtype == dtype and cloud.organized == (6, 10)
    np.testing.assert_array_equal(cloud.points, points)
    assert set(cloud.fields) == set(fields)
    for name, values in fields.items():
        assert cloud.fields[name].dtype == values.dtype and cloud.fields[name].shape == values.shape
        np.testing.assert_array_equal(cloud.fields[name], values)


def test_compressed_is_smaller_for_redundant_clouds(tmp_path: Path) -> None:
    points = np.zeros((2000, 3), np.float32)
    points[:, 2] = 1.5
    write_pcd(tmp_path / "a.pcd", points, data="binary")
    write_pcd(tmp_path / "b.pcd", points, data="binary_compressed")
    assert (tmp_path / "b.pcd").stat().st_size < (tmp_path / "a.pcd").stat().st_size / 10
    np.testing.assert_array_equal(read_pcd(tmp_path / "b.pcd").points, points)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"data": "lzf"}, "data must be"),
        ({"organized": (2, 2)}, "organized"),
        ({"fields": {"_": np.zeros(3, np.float32)}}, "reserved"),
        ({"fields": {"b": np.zeros(3, bool)}}, "cannot store"),
        ({"fields": {"c": np.zeros((3, 2, 2), np.float32)}}, "must be"),
    ],
)
def test_writer_rejects_bad_input(tmp_path: Path, kwargs: dict, fragment: str) -> None:
    with pytest.raises(FreespaceInputError, match=fragment):
        write_pcd(tmp_path / "x.pcd", THREE, **kwargs)
    assert not list(tmp_path.iterdir())


# --- malformed files --------------------------------------------------------------------------------------

_BINARY = _header("binary") + THREE.astype("<f4").tobytes()
_ASCII = _header("ascii") + b"1 2 3\n-0.5 0.25 4\n0 -1 2.5\n"
_COLUMNS = THREE.T.astype("<f4").tobytes()
_PACKED = lzf_compress(_COLUMNS)
_COMPRESSED = _header("binary_compressed") + struct.pack("<II", len(_PACKED), len(_COLUMNS)) + _PACKED


_MALFORMED = [
    (b"", "empty"),
    (b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 10, "not utf-8"),
    (b"hello world\n", "unknown entry"),
    (b"# only a comment\n", "no DATA"),
    (_BINARY.replace(b"VERSION 0.7", b"VERSION 0.9"), "not supported"),
    (_BINARY.replace(b"FIELDS x y z\n", b""), "no FIELDS"),
    (_BINARY.replace(b"FIELDS x y z", b"FIELDS x y w"), "lacks fields z"),
    (_BINARY.replace(b"FIELDS x y z", b"FIELDS x y y"), "twice"),
    (_BINARY.replace(b"SIZE 4 4 4", b"SIZE 4 4"), "SIZE has 2 entries"),
    (_BINARY.replace(b"COUNT 1 1 1", b"COUNT 1 1 1 1"), "COUNT has 4 entries"),
    (_BINARY.replace(b"COUNT 1 1 1", b"COUNT 1 1 0"), "COUNT 0"),
    (_BINARY.replace(b"COUNT 1 1 1", b"COUNT 1 1 2"), "must be 1"),
    (_BINARY.replace(b"TYPE F F F", b"TYPE F F Q"), "not one of"),
    (_BINARY.replace(b"SIZE 4 4 4", b"SIZE 4 4 2"), "not one of"),
    (_BINARY.replace(b"SIZE 4 4 4", b"SIZE 4 4 four"), "not a non-negative integer"),
    (_BINARY.replace(b"WIDTH 3", b"WIDTH -3"), "not a non-negative integer"),
    (_BINARY.replace(b"WIDTH 3", b"WIDTH 2"), "does not match POINTS"),
    (_BINARY.replace(b"HEIGHT 1", b"HEIGHT 1 2"), "must be one integer"),
    (_BINARY.replace(b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 0 0 0"), "VIEWPOINT"),
    (_BINARY.replace(b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 0 0 0 1 0 0 x"), "VIEWPOINT"),
    (_BINARY.replace(b"WIDTH 3", b"WIDTH 3\nWIDTH 3"), "a second WIDTH"),
    (_BINARY.replace(b"DATA binary", b"DATA binary_lzma"), "DATA must be"),
    (_BINARY.replace(b"DATA binary", b"DATA"), "DATA has no value"),
    (_BINARY.replace(b"WIDTH 3", b"W\xffDTH 3"), "not utf-8"),
    (_BINARY[:-1], "truncated"),
    (_BINARY[:-12], "truncated"),
    (_BINARY + b"\x01" * 12, "unexpected bytes"),
    (_BINARY + bytes(100_000), "unexpected bytes"),  # more zeros than any page padding
    (
        _BINARY.replace(b"WIDTH 3", b"WIDTH 1000000000000").replace(b"POINTS 3", b"POINTS 1000000000000"),
        "truncated",
    ),
    (_ASCII[:-9], "has 2 rows"),
    (_ASCII + b"1 1 1\n", "has 4 rows"),
    (
        _ASCII.replace(b"WIDTH 3", b"WIDTH 1000000000000").replace(b"POINTS 3", b"POINTS 1000000000000"),
        "POINTS 1000000000000",
    ),
    (_ASCII.replace(b"0.25", b"abc"), "not a number"),
    (_ASCII.replace(b"0.25", b"0.25 1"), "has 4 values"),
    (_ASCII.replace(b"0 -1 2.5", b"0 -1 \xff"), "not text"),
    (_header("ascii", size="4 4 1", type_="F F U") + b"1 2 3\n1 2 256\n1 2 0\n", "outside"),
    (_header("ascii", size="4 4 1", type_="F F I") + b"1 2 3\n1 2 1.5\n1 2 0\n", "not a number"),
    (_header("ascii", size="4 4 8", type_="F F U") + b"1 2 3\n1 2 -1\n1 2 0\n", "outside [0, 18446744073709551615]"),
    (_COMPRESSED[:-1], "corrupt"),
    (_COMPRESSED[: len(_header("binary_compressed")) + 5], "truncated"),
    (_COMPRESSED + b"\x07" * 3, "unexpected bytes"),
    (
        _COMPRESSED.replace(
            struct.pack("<II", len(_PACKED), len(_COLUMNS)),
            struct.pack("<II", len(_PACKED) + 1, len(_COLUMNS)),
        ),
        "truncated",
    ),
    (
        _COMPRESSED.replace(
            struct.pack("<II", len(_PACKED), len(_COLUMNS)),
            struct.pack("<II", len(_PACKED), len(_COLUMNS) + 4),
        ),
        "need 36",
    ),
    (
        _header("binary_compressed", width=10**9, points=10**9)
        + struct.pack("<II", 4, 12 * 10**9 % 2**32)
        + b"\x00abc",
        "need 12000000000",
    ),
    (
        _header("binary_compressed", width=100, points=100) + struct.pack("<II", 2, 1200) + b"\x00a",
        "cannot expand",
    ),
    (_header("binary_compressed") + struct.pack("<II", 4, 36) + b"\x20\x05ab", "corrupt"),
]


@pytest.mark.parametrize(
    ("data", "fragment"), _MALFORMED, ids=[f"{k}-{fragment}" for k, (_, fragment) in enumerate(_MALFORMED)]
)
def test_malformed(tmp_path: Path, rejects, data: bytes, fragment: str) -> None:
    rejects(read_pcd, _write(tmp_path, data, "bad.pcd"), fragment)


def test_missing_and_directory(tmp_path: Path, rejects) -> None:
    rejects(read_pcd, tmp_path / "nope.pcd", "no such file")
    (tmp_path / "dir.pcd").mkdir()
    rejects(read_pcd, tmp_path / "dir.pcd", "directory")
