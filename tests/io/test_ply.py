"""PLY reader and writer: hand-written files, round trips, and malformed files."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.io.ply import read_ply, write_ply

THREE = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 4.0], [0.0, -1.0, 2.5]], dtype=np.float32)


def _header(fmt: str, *lines: str) -> bytes:
    return ("\n".join(["ply", f"format {fmt} 1.0", *lines, "end_header"]) + "\n").encode()


def _write(tmp_path: Path, data: bytes, name: str = "cloud.ply") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


VERTEX_XYZ = ("element vertex 3", "property float x", "property float y", "property float z")


# --- hand-written files -----------------------------------------------------------------------------------


def test_ascii_by_hand(tmp_path: Path) -> None:
    data = _header("ascii", "comment by hand", "obj_info tiny", *VERTEX_XYZ, "property uchar red") + (
        b"1 2 3 255\n-0.5 0.25 4 0\n0 -1 2.5 7\n"
    )
    cloud = read_ply(_write(tmp_path, data))
    assert cloud.points.dtype == np.float32 and cloud.points.flags.c_contiguous
    np.testing.assert_array_equal(cloud.points, THREE)
    assert cloud.fields["red"].dtype == np.uint8
    np.testing.assert_array_equal(cloud.fields["red"], [255, 0, 7])
    assert cloud.path.endswith("cloud.ply") and cloud.frame == "file" and len(cloud) == 3


def test_binary_little_endian_by_hand(tmp_path: Path) -> None:
    body = b"".join(struct.pack("<fff", *row) for row in THREE.tolist())
    cloud = read_ply(_write(tmp_path, _header("binary_little_endian", *VERTEX_XYZ) + body))
    np.testing.assert_array_equal(cloud.points, THREE)
    assert cloud.fields == {}


def test_binary_big_endian_double_by_hand(tmp_path: Path) -> None:
    lines = (
        "element vertex 3",
        "property double x",
        "property double y",
        "property double z",
        "property int i",
    )
    body = b"".join(struct.pack(">dddi", *row, k) for k, row in enumerate(THREE.tolist()))
    cloud = read_ply(_write(tmp_path, _header("binary_big_endian", *lines) + body))
    assert cloud.points.dtype == np.float64
    np.testing.assert_array_equal(cloud.points, THREE.astype(np.float64))
    assert cloud.fields["i"].dtype == np.int32 and cloud.fields["i"].dtype.isnative
    np.testing.assert_array_equal(cloud.fields["i"], [0, 1, 2])


def test_face_element_before_vertex_binary(tmp_path: Path) -> None:
    header = _header(
        "binary_little_endian",
        "element face 2",
        "property list uchar int vertex_indices",
        *VERTEX_XYZ,
    )
    faces = struct.pack("<B3i", 3, 0, 1, 2) + struct.pack("<B4i", 4, 0, 1, 2, 0)  # mixed list lengths
    body = b"".join(struct.pack("<fff", *row) for row in THREE.tolist())
    cloud = read_ply(_write(tmp_path, header + faces + body))
    np.testing.assert_array_equal(cloud.points, THREE)


def test_face_element_before_vertex_ascii(tmp_path: Path) -> None:
    header = _header("ascii", "element face 1", "property list uchar int vertex_indices", *VERTEX_XYZ)
    cloud = read_ply(_write(tmp_path, header + b"3 0 1 2\n1 2 3\n-0.5 0.25 4\n0 -1 2.5\n"))
    np.testing.assert_array_equal(cloud.points, THREE)


@pytest.mark.parametrize("uniform", [True, False], ids=["triangles", "mixed"])
def test_face_element_after_vertex_is_checked(tmp_path: Path, uniform: bool) -> None:
    header = _header("binary_big_endian", *VERTEX_XYZ, "element face 2", "property list uchar uint vertex_indices")
    body = b"".join(struct.pack(">fff", *row) for row in THREE.tolist())
    faces = struct.pack(">B3I", 3, 0, 1, 2) + (
        struct.pack(">B3I", 3, 2, 1, 0) if uniform else struct.pack(">B2I", 2, 2, 1)
    )
    path = _write(tmp_path, header + body + faces)
    np.testing.assert_array_equal(read_ply(path).points, THREE)
    # One byte less: the face list runs past the end.
    short = _write(tmp_path, header + body + faces[:-1], "short.ply")
    with pytest.raises(FreespaceInputError, match=r"short\.ply"):
        read_ply(short)


def test_vertex_with_list_property_keeps_scalars(tmp_path: Path) -> None:
    header = _header(
        "binary_little_endian",
        "element vertex 3",
        "property float x",
        "property list uchar float extra",
        "property float y",
        "property float z",
        "property ushort tag",
    )
    rows = [
        struct.pack("<fB", 1.0, 0) + struct.pack("<ffH", 2.0, 3.0, 10),
        struct.pack("<fB2f", -0.5, 2, 9.0, 9.0) + struct.pack("<ffH", 0.25, 4.0, 11),
        struct.pack("<fBf", 0.0, 1, 9.0) + struct.pack("<ffH", -1.0, 2.5, 12),
    ]
    cloud = read_ply(_write(tmp_path, header + b"".join(rows)))
    np.testing.assert_array_equal(cloud.points, THREE)
    np.testing.assert_array_equal(cloud.fields["tag"], [10, 11, 12])
    assert "extra" not in cloud.fields


def test_ascii_vertex_with_list_property(tmp_path: Path) -> None:
    header = _header("ascii", "element vertex 2", "property float x", "property list uchar int n",
                     "property float y", "property float z")  # fmt: skip
    cloud = read_ply(_write(tmp_path, header + b"1 2 5 6 2 3\n4 0 5 6\n"))
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6]])


def test_all_scalar_type_names(tmp_path: Path) -> None:
    names = ["char", "uchar", "short", "ushort", "int", "uint", "float", "double",
             "int8", "uint8", "int16", "uint16", "int32", "uint32", "float32", "float64"]  # fmt: skip
    lines = [*VERTEX_XYZ[:1], *VERTEX_XYZ[1:], *(f"property {n} p_{n}" for n in names)]
    lines[0] = "element vertex 2"
    data = _header("ascii", *lines) + b"1 2 3 " + b"1 " * 16 + b"\n4 5 6 " + b"2 " * 16 + b"\n"
    cloud = read_ply(_write(tmp_path, data))
    expected = {"char": np.int8, "uchar": np.uint8, "short": np.int16, "ushort": np.uint16, "int": np.int32,
                "uint": np.uint32, "float": np.float32, "double": np.float64}  # fmt: skip
    for name in names:
        values = cloud.fields[f"p_{name}"]
        np.testing.assert_array_equal(values, [1, 2])
        if name in expected:
            assert values.dtype == expected[name]


def test_integer_xyz_give_float32(tmp_path: Path) -> None:
    lines = ("element vertex 1", "property short x", "property short y", "property short z")
    cloud = read_ply(_write(tmp_path, _header("binary_little_endian", *lines) + struct.pack("<3h", -1, 2, 300)))
    assert cloud.points.dtype == np.float32
    np.testing.assert_array_equal(cloud.points, [[-1, 2, 300]])


def test_zero_vertices(tmp_path: Path) -> None:
    cloud = read_ply(_write(tmp_path, _header("binary_little_endian", "element vertex 0", *VERTEX_XYZ[1:])))
    assert cloud.points.shape == (0, 3)


def test_crlf_header_and_ascii(tmp_path: Path) -> None:
    data = _header("ascii", *VERTEX_XYZ).replace(b"\n", b"\r\n") + b"1 2 3\r\n-0.5 0.25 4\r\n0 -1 2.5\r\n"
    np.testing.assert_array_equal(read_ply(_write(tmp_path, data)).points, THREE)


# --- round trips ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_round_trip(tmp_path: Path, fmt: str, dtype: type) -> None:
    rng = np.random.default_rng(0)
    points = (rng.normal(size=(50, 3)) * 10).astype(dtype)
    points[3] = np.nan
    points[4, 0] = 1e-30
    fields = {
        "intensity": rng.random(50).astype(np.float32),
        "label": rng.integers(0, 255, 50).astype(np.uint8),
        "ring": rng.integers(-100, 100, 50).astype(np.int16),
        "t": rng.random(50),
        "id": rng.integers(0, 2**32 - 1, 50, dtype=np.uint32),
    }
    path = tmp_path / f"rt_{fmt}.ply"
    write_ply(path, points, fields, format=fmt)  # type: ignore[arg-type]
    cloud = read_ply(path)
    assert cloud.points.dtype == dtype
    np.testing.assert_array_equal(cloud.points, points)
    assert set(cloud.fields) == set(fields)
    for name, values in fields.items():
        assert cloud.fields[name].dtype == values.dtype
        np.testing.assert_array_equal(cloud.fields[name], values)


def test_writer_leaves_no_temporary_files(tmp_path: Path) -> None:
    write_ply(tmp_path / "a.ply", THREE)
    assert [p.name for p in tmp_path.iterdir()] == ["a.ply"]


@pytest.mark.parametrize(
    ("points", "fields", "fragment"),
    [
        (np.zeros((3, 2), np.float32), None, "(N, 3)"),
        (np.zeros((3, 3), np.int32), None, "float32 or float64"),
        (THREE, {"x": np.zeros(3, np.float32)}, "reserved"),
        (THREE, {"bad name": np.zeros(3, np.float32)}, "without spaces"),
        (THREE, {"i": np.zeros(3, np.int64)}, "cannot store"),
        (THREE, {"i": np.zeros(4, np.float32)}, "must be (3,)"),
        (THREE, {"i": np.zeros((3, 2), np.float32)}, "must be (3,)"),
    ],
)
def test_writer_rejects_bad_input(tmp_path: Path, points: np.ndarray, fields: dict | None, fragment: str) -> None:
    with pytest.raises(FreespaceInputError, match=re.escape(fragment)):
        write_ply(tmp_path / "x.ply", points, fields)
    assert not list(tmp_path.iterdir())


def test_writer_rejects_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(FreespaceInputError, match="format"):
        write_ply(tmp_path / "x.ply", THREE, format="binary")  # type: ignore[arg-type]


# --- malformed files --------------------------------------------------------------------------------------

_GOOD_BINARY = _header("binary_little_endian", *VERTEX_XYZ) + THREE.astype("<f4").tobytes()
_GOOD_ASCII = _header("ascii", *VERTEX_XYZ) + b"1 2 3\n-0.5 0.25 4\n0 -1 2.5\n"


_MALFORMED = [
    (b"", "empty"),
    (b"\x00\x01garbage\xff" * 50, "not a PLY"),
    (b"PLY\nformat ascii 1.0\n", "not a PLY"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\n", "end_header"),
    (_header("ascii", *VERTEX_XYZ).replace(b"format ascii 1.0\n", b""), "no 'format'"),
    (_header("binary_middle_endian", *VERTEX_XYZ), "format"),
    (_header("ascii", *VERTEX_XYZ).replace(b"1.0", b"2.0"), "format"),
    (_header("ascii", "comment cafe", *VERTEX_XYZ).replace(b"cafe", b"caf\xe9"), "not UTF-8"),
    (_header("ascii", *VERTEX_XYZ[:3], "property float128 z"), "unknown property type"),
    (_header("ascii", *VERTEX_XYZ[:3], "property list float int z"), "count type"),
    (_header("ascii", *VERTEX_XYZ[:3], "property list uchar quad z"), "item type"),
    (_header("ascii", *VERTEX_XYZ[:3], "property float"), "expected 'property"),
    (_header("ascii", *VERTEX_XYZ[:3]), "lacks scalar properties z"),
    (_header("ascii", *VERTEX_XYZ[:3], "property list uchar float z"), "lacks scalar properties z"),
    (_header("ascii", "element face 1", "property list uchar int vertex_indices"), "no 'vertex'"),
    (_header("ascii", "property float x", *VERTEX_XYZ), "before any 'element'"),
    (_header("ascii", "element vertex -3", *VERTEX_XYZ[1:]), "element <name> <count>"),
    (_header("ascii", "element vertex many", *VERTEX_XYZ[1:]), "element <name> <count>"),
    (_header("ascii", *VERTEX_XYZ, "property float x"), "twice"),
    (_header("ascii", *VERTEX_XYZ, "element vertex 1", "property float x"), "twice"),
    (_header("ascii", *VERTEX_XYZ, "element empty 1"), "no properties"),
    (_header("ascii", *VERTEX_XYZ, "vertex_count 3"), "unknown keyword"),
    (_GOOD_BINARY[:-1], "needs 36 bytes"),  # truncated payload
    (_GOOD_BINARY[:-12], "truncated"),  # one row too few
    (_GOOD_BINARY + b"\x01" * 12, "unexpected bytes"),  # one row too many
    (_GOOD_BINARY.replace(b"vertex 3", b"vertex 1000000000000"), "truncated"),  # absurd count, fast
    (_GOOD_ASCII[:-10], "only 2 data lines"),  # one row too few
    (_GOOD_ASCII + b"1 1 1\n", "1 data lines after"),  # one row too many
    (_GOOD_ASCII.replace(b"vertex 3", b"vertex 1000000000000"), "declares 1000000000000 rows"),
    (_GOOD_ASCII.replace(b"0.25", b"abc"), "non-numeric"),
    (_GOOD_ASCII.replace(b"0.25", b"0.25 9"), "has 4 values, expected 3"),
    (_GOOD_ASCII.replace(b"0.25 4", b"0.25"), "has 2 values, expected 3"),
    (_GOOD_ASCII.replace(b"0 -1 2.5", b"0 -1 \xff\xfe"), "not text"),
    (_header("ascii", *VERTEX_XYZ, "property uchar c") + b"1 2 3 1\n1 2 3 256\n1 2 3 0\n", "not an integer"),
    (_header("ascii", *VERTEX_XYZ, "property int c") + b"1 2 3 1\n1 2 3 1.5\n1 2 3 0\n", "not an integer"),
    (_header("ascii", *VERTEX_XYZ, "property int c") + b"1 2 3 1\n1 2 3 nan\n1 2 3 0\n", "not an integer"),
]


@pytest.mark.parametrize(
    ("data", "fragment"), _MALFORMED, ids=[f"{k}-{fragment}" for k, (_, fragment) in enumerate(_MALFORMED)]
)
def test_malformed(tmp_path: Path, rejects, data: bytes, fragment: str) -> None:
    rejects(read_ply, _write(tmp_path, data, "bad.ply"), fragment)


def test_face_counts_that_overrun(tmp_path: Path, rejects) -> None:
    header = _header("binary_little_endian", "element face 1000000000", "property list uchar int v", *VERTEX_XYZ)
    rejects(read_ply, _write(tmp_path, header + b"\x03" + bytes(12), "bad.ply"), "at least 1 bytes")
    header = _header("binary_little_endian", "element face 1", "property list uchar int v", *VERTEX_XYZ)
    rejects(read_ply, _write(tmp_path, header + b"\xff" + bytes(12), "bad2.ply"), "truncated")
    header = _header("binary_little_endian", "element face 1", "property list char int v", *VERTEX_XYZ)
    rejects(read_ply, _write(tmp_path, header + b"\xff" + THREE.tobytes(), "bad3.ply"), "negative list length")


def test_missing_and_directory(tmp_path: Path, rejects) -> None:
    rejects(read_ply, tmp_path / "nope.ply", "no such file")
    (tmp_path / "dir.ply").mkdir()
    rejects(read_ply, tmp_path / "dir.ply", "directory")
