"""LAS / LAZ reader through laspy: scaled coordinates, fields, and malformed files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from freespace.io.las import read_las

laspy = pytest.importorskip("laspy")

XYZ = np.array([[1.001, 2.002, 3.003], [-4.5, 5.25, 6.0], [700000.123, -0.001, 0.0]])


def _write(path: Path) -> Path:
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([0.0, 0.0, 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = XYZ[:, 0], XYZ[:, 1], XYZ[:, 2]
    las.intensity = np.array([10, 20, 30], dtype=np.uint16)
    las.classification = np.array([2, 6, 2], dtype=np.uint8)
    las.write(path)
    return path


def test_las(tmp_path: Path) -> None:
    cloud = read_las(_write(tmp_path / "a.las"))
    assert cloud.points.dtype == np.float64 and cloud.points.flags.c_contiguous
    np.testing.assert_allclose(cloud.points, XYZ, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(cloud.fields["intensity"], [10, 20, 30])
    np.testing.assert_array_equal(cloud.fields["classification"], [2, 6, 2])
    assert "X" not in cloud.fields and "x" not in cloud.fields


def test_laz(tmp_path: Path) -> None:
    pytest.importorskip("lazrs")
    cloud = read_las(_write(tmp_path / "a.laz"))
    np.testing.assert_allclose(cloud.points, XYZ, rtol=0, atol=1e-9)


def test_malformed(tmp_path: Path, rejects) -> None:
    good = _write(tmp_path / "good.las").read_bytes()
    cases = {
        "empty.las": (b"", "empty"),
        "garbage.las": (np.random.default_rng(0).bytes(2000), "not a LAS/LAZ file"),
        "short.las": (good[:-1], "truncated"),
        "header.las": (good[:100], "not a LAS/LAZ file"),
        "version.las": (good[:24] + bytes([2, 0]) + good[26:], "version 2.0"),
        "offset.las": (good[:96] + (10**6).to_bytes(4, "little") + good[100:], "does not fit"),
        # A corrupt VLR count that would keep laspy looping for hours: rejected from the header.
        "vlrs.las": (good[:100] + (4 * 10**9).to_bytes(4, "little") + good[104:], "claims 4000000000 VLRs"),
        "pointformat.las": (good[:104] + bytes([20]) + good[105:], "not a readable"),
        "lazbits.las": (good[:104] + bytes([0x83]) + good[105:], "no laszip VLR"),
    }
    record = 34  # point format 3
    claim = bytearray(good)
    claim[107:111] = (10**9).to_bytes(4, "little")  # legacy point count (LAS 1.2 header offset 107)
    cases["claim.las"] = (bytes(claim), "claims 1000000000 points")
    assert len(good) > record
    for name, (data, fragment) in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        rejects(read_las, path, fragment)


def test_missing_laspy_says_how_to_install(tmp_path: Path, rejects, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path / "a.las")
    monkeypatch.setitem(sys.modules, "laspy", None)  # makes `import laspy` raise ImportError
    rejects(read_las, path, "install freespace[las]")


def test_corrupt_laz_tables_fail_before_lazrs_reads_them(tmp_path: Path, rejects) -> None:
    pytest.importorskip("lazrs")
    good = _write(tmp_path / "good.laz").read_bytes()
    point_offset = int.from_bytes(good[96:100], "little")
    table = int.from_bytes(good[point_offset : point_offset + 8], "little")
    # A chunk count of 2e9 made lazrs allocate 32 GiB and abort the whole process.
    data = bytearray(good)
    data[table + 4 : table + 8] = (2 * 10**9).to_bytes(4, "little")
    (tmp_path / "chunks.laz").write_bytes(bytes(data))
    rejects(read_las, tmp_path / "chunks.laz", "chunk table")
    # A chunk size of 4e8 points made lazrs spend half a minute on 3 points.
    vlr_body = 227 + 54  # the laszip VLR is the first one after the LAS 1.2 header
    data = bytearray(good)
    data[vlr_body + 12 : vlr_body + 16] = (4 * 10**8).to_bytes(4, "little")
    (tmp_path / "chunksize.laz").write_bytes(bytes(data))
    rejects(read_las, tmp_path / "chunksize.laz", "chunk size")
    data = bytearray(good)
    data[point_offset : point_offset + 8] = (10**9).to_bytes(8, "little")
    (tmp_path / "offset.laz").write_bytes(bytes(data))
    rejects(read_las, tmp_path / "offset.laz", "outside")
