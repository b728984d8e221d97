"""RealSense Viewer depth CSVs: round trips, every malformed file refused naming it, read_points, the real frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.io import (
    DEPTH_SUFFIXES,
    depth_to_points,
    read_points,
    read_realsense_csv,
    read_realsense_csv_z16,
    write_realsense_csv,
)
from freespace.io import realsense_csv as rs

DEPTH = np.array([[0.0, 1.304, 2.5], [0.701, 0.0, 1.0]], dtype=np.float32)


def _write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text.encode("ascii") if isinstance(text, str) else text)
    return path


def test_reads_the_viewers_format_exactly(tmp_path: Path) -> None:
    path = _write(tmp_path / "_Depth_1.csv", "0,1.304,2.5\n0.701,0,1\n")
    depth = read_realsense_csv(path)
    assert depth.shape == (2, 3) and depth.dtype == np.float32
    np.testing.assert_array_equal(depth, DEPTH)
    exact = read_realsense_csv(path, dtype=np.float64)
    assert exact.dtype == np.float64 and exact[0, 1] == 1.304  # the decimal as written, not float32's
    z16 = read_realsense_csv_z16(path)
    assert z16.dtype == np.uint16
    np.testing.assert_array_equal(z16, [[0, 1304, 2500], [701, 0, 1000]])
    np.testing.assert_array_equal(
        read_realsense_csv_z16(path, depth_scale=0.0001), [[0, 13040, 25000], [7010, 0, 10000]]
    )


@pytest.mark.parametrize(
    "text",
    [
        "0,1.304,2.5\r\n0.701,0,1\r\n",  # CRLF
        "0,1.304,2.5\n0.701,0,1",  # no final line end
        "0,1.304,2.5,\n0.701,0,1,\n",  # a comma after every value
        "\ufeff0,1.304,2.5\n0.701,0,1\n",  # a spreadsheet's byte-order mark
        "0,1.304,2.5\n0.701,0,1\n\n\n",  # blank lines at the end
        "0.0,1304e-3,+2.50\n.701,0.,1.000\n",  # other spellings of the same numbers
    ],
    ids=["crlf", "no-final-newline", "trailing-commas", "bom", "blank-tail", "spellings"],
)
def test_tolerated_variants(tmp_path: Path, text: str) -> None:
    path = _write(tmp_path / "d.csv", text.encode("utf-8"))
    np.testing.assert_array_equal(read_realsense_csv(path), DEPTH)


def test_write_round_trips_float32_and_float64(tmp_path: Path) -> None:
    path = tmp_path / "out" / "frame.csv"
    write_realsense_csv(path, DEPTH)
    assert path.read_text() == "0,1.304,2.5\n0.701,0,1\n"  # as the Viewer writes it
    np.testing.assert_array_equal(read_realsense_csv(path), DEPTH)
    noisy = np.random.default_rng(0).uniform(0.0, 9.0, (7, 11))
    noisy[2, 3] = 0.0
    noisy[4, 5] = 1e-7
    write_realsense_csv(path, noisy.astype(np.float32))
    np.testing.assert_array_equal(read_realsense_csv(path), noisy.astype(np.float32))
    write_realsense_csv(path, noisy)
    np.testing.assert_array_equal(read_realsense_csv(path, dtype=np.float64), noisy)
    with_nan = DEPTH.copy()
    with_nan[0, 0] = np.nan  # no depth
    write_realsense_csv(path, with_nan)
    np.testing.assert_array_equal(read_realsense_csv(path), DEPTH)
    assert not list(path.parent.glob(".*"))  # no temporary file left behind


def test_z16_round_trip(tmp_path: Path) -> None:
    z16 = np.random.default_rng(1).integers(0, 12000, (48, 85)).astype(np.uint16)
    write_realsense_csv(tmp_path / "z.csv", z16.astype(np.float64) * 0.001)
    np.testing.assert_array_equal(read_realsense_csv_z16(tmp_path / "z.csv"), z16)


@pytest.mark.parametrize(
    ("name", "content", "fragments"),
    [
        ("empty.csv", b"", ["empty"]),
        ("newlines.csv", b"\n\n\r\n", ["no depth values"]),
        ("ragged.csv", b"1,2,3\n1,2\n", ["ragged", "line 2 has 2 values, line 1 has 3"]),
        ("blank.csv", b"1,2\n\n1,2\n", ["line 2 is empty"]),
        ("header.csv", b"depth,depth\n1,2\n", ["line 1, value 1", "'depth'", "header"]),
        ("word.csv", b"1,2\n1,abc\n", ["line 2, value 2", "'abc'"]),
        ("nan.csv", b"1,2,3\n1,nan,3\n", ["line 2, value 2", "'nan'"]),
        ("inf.csv", b"1,2\ninf,2\n", ["line 2, value 1", "'inf'"]),
        ("space.csv", b"1, 2\n", ["line 1, value 2", "' 2'"]),
        ("double.csv", b"1,,2\n3,4,5\n", ["line 1, value 2", "empty"]),
        ("mixed-trailing.csv", b"1,2,\n3,4\n", ["ragged", "line 2 has 2 values, line 1 has 3"]),
        ("badnumber.csv", b"1,2\n1.2.3,2\n", ["line 2, value 1", "'1.2.3'", "not a number"]),
        ("negative.csv", b"1,2\n1,-0.5\n", ["line 2, value 2", "-0.5", "negative"]),
        ("overflow.csv", b"1,1e999\n", ["line 1, value 2", "infinity"]),
        ("millimetres.csv", b"1304,0\n0,2500\n", ["line 1, value 1", "1304", "millimetres"]),
        ("latin1.csv", "1,2\n1,\u00e9\n".encode("latin-1"), ["line 2, value 2", "unexpected character"]),
        ("cr-only.csv", b"1,2\r1,2\r", ["line 1, value 2", "unexpected character '\\r'"]),
    ],
)
def test_bad_files_are_refused_naming_file_line_and_value(
    tmp_path: Path, rejects, name: str, content: bytes, fragments: list[str]
) -> None:
    path = _write(tmp_path / name, content)
    rejects(read_realsense_csv, path, *fragments)
    rejects(read_realsense_csv_z16, path, *fragments)
    rejects(read_points, path, *fragments)


def test_missing_and_directory(tmp_path: Path, rejects) -> None:
    rejects(read_realsense_csv, tmp_path / "none.csv", "no such file")
    (tmp_path / "dir.csv").mkdir()
    rejects(read_realsense_csv, tmp_path / "dir.csv", "directory")


def test_sizes_over_the_limit_are_refused_before_parsing(
    tmp_path: Path, rejects, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FREESPACE_MAX_DEPTH_PIXELS", "8")
    wide = _write(tmp_path / "wide.csv", ",".join(["0"] * 9) + "\n")
    rejects(read_realsense_csv, wide, "9 x 1 depth frame of 9 pixels", "over the limit of 8", "FREESPACE_MAX_DEPTH")
    rejects(read_realsense_csv, _write(tmp_path / "many.csv", "0,0,0\n" * 3), "3 x 3 depth frame")
    big = _write(tmp_path / "big.csv", "0" * (rs.MAX_CSV_BYTES_PER_VALUE * 8) + "0\n")
    rejects(read_realsense_csv, big, f"{rs.MAX_CSV_BYTES_PER_VALUE * 8 + 2} bytes", "too large")
    monkeypatch.setenv("FREESPACE_MAX_DEPTH_PIXELS", "9")
    assert read_realsense_csv(wide).shape == (1, 9)


def test_z16_overflow_and_bad_arguments(tmp_path: Path, rejects) -> None:
    path = _write(tmp_path / "far.csv", "1,70\n")
    rejects(read_realsense_csv_z16, path, "line 1, value 2", "does not fit z16")
    for scale in (0, -0.001, float("nan"), "0.001", True):
        with pytest.raises(FreespaceInputError, match="depth_scale"):
            read_realsense_csv_z16(path, depth_scale=scale)  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="max_depth_m"):
        read_realsense_csv(path, max_depth_m=0)
    assert read_realsense_csv(path, max_depth_m=70)[0, 1] == 70
    with pytest.raises(FreespaceInputError, match="dtype"):
        read_realsense_csv(path, dtype=np.int32)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("depth", "fragment"),
    [
        (np.zeros((2, 2), np.uint16), "float32 or float64"),
        (np.zeros(4), "(H, W)"),
        (np.zeros((0, 3)), "empty"),
        (np.array([[1.0, -1.0]]), "[0, 1]"),
        (np.array([[1.0, np.inf]]), "inf"),
        ([[1.0]], "list"),
    ],
)
def test_writer_refuses_bad_arrays(tmp_path: Path, depth, fragment: str) -> None:
    with pytest.raises(FreespaceInputError, match="depth_m") as info:
        write_realsense_csv(tmp_path / "x.csv", depth)
    assert fragment in str(info.value)
    assert not (tmp_path / "x.csv").exists()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    data=st.binary(min_size=1, max_size=120)
    | st.text(alphabet="0123456789.,-+eE\n\r n", min_size=1, max_size=120).map(str.encode)
    | st.lists(st.floats(0, 20, width=32), min_size=1, max_size=12).map(lambda v: ",".join(map(str, v)).encode()),
    cut=st.integers(0, 40),
)
def test_garbage_gives_an_array_or_an_error_naming_the_file(tmp_path: Path, data: bytes, cut: int) -> None:
    path = _write(tmp_path / "garbage.csv", data[: len(data) - cut] if cut < len(data) else data)
    try:
        depth = read_realsense_csv(path)
    except FreespaceInputError as exc:
        assert "garbage.csv" in str(exc)
    else:
        assert depth.ndim == 2 and depth.size > 0 and np.all(np.isfinite(depth)) and np.all(depth >= 0)


# --- read_points -------------------------------------------------------------------------------------------


def test_read_points_uses_the_d435_preset_of_the_csv_size(tmp_path: Path) -> None:
    assert ".csv" in DEPTH_SUFFIXES
    depth = np.zeros((480, 848))
    depth[100, 200], depth[479, 847] = 1.304, 2.5
    write_realsense_csv(tmp_path / "f.csv", depth)
    cloud = read_points(tmp_path / "f.csv")
    assert cloud.frame == "sensor" and cloud.points.dtype == np.float64
    np.testing.assert_array_equal(cloud.points, depth_to_points(depth, PRESETS["d435-848x480"]))
    np.testing.assert_array_equal(cloud.fields["u"], [200, 847])
    np.testing.assert_array_equal(cloud.fields["v"], [100, 479])
    hd = np.zeros((720, 1280))
    hd[0, 0] = 1.0
    write_realsense_csv(tmp_path / "hd.CSV", hd)
    np.testing.assert_array_equal(
        read_points(tmp_path / "hd.CSV").points, depth_to_points(hd, PRESETS["d435-1280x720"])
    )


def test_read_points_csv_with_intrinsics_sidecar_and_refusals(tmp_path: Path, rejects) -> None:
    camera = PinholeIntrinsics(fx=2.0, fy=2.0, cx=1.0, cy=0.5, width=3, height=2)
    path = _write(tmp_path / "small.csv", "0,1.304,2.5\n0.701,0,1\n")
    rejects(read_points, path, "3 x 2", "no D435 preset", "give intrinsics")
    expected = depth_to_points(DEPTH.astype(np.float64), camera)
    np.testing.assert_allclose(read_points(path, intrinsics=camera).points, expected, rtol=1e-7)
    assert read_points(path, intrinsics=camera).points[0, 2] == 1.304  # parsed in float64
    (tmp_path / "small.json").write_text(json.dumps({**camera.to_dict(), "depth_scale": 0.01}))
    np.testing.assert_array_equal(read_points(path).points[:, 2], [1.304, 2.5, 0.701, 1.0])  # metres: scale unused
    rejects(lambda p: read_points(p, depth_encoding="z16"), path, "metres", "does not apply")
    rejects(lambda p: read_points(p, intrinsics="primesense"), path, "3 x 2", "640 x 480")


# --- the real frames ---------------------------------------------------------------------------------------


def _real_frames(shared_data: Path) -> list[Path]:
    folder = shared_data / "realsense-cow"
    paths = sorted(folder.glob("_Depth_*.csv"))
    if not paths:
        pytest.fail(f"no RealSense CSVs in {folder}")
    return paths


@pytest.mark.shared
def test_real_frames_read_as_the_readme_says(shared_data: Path) -> None:
    paths = _real_frames(shared_data)
    assert len(paths) == 6
    for path in paths:
        depth = read_realsense_csv(path)
        assert depth.shape == (480, 848) and depth.dtype == np.float32
        valid = depth > 0
        assert valid.mean() == pytest.approx(0.86, abs=0.01)
        assert 0.5 <= depth[valid].min() < 0.55 and 3.0 < depth[valid].max() <= 3.15
        assert np.median(depth[valid]) == pytest.approx(1.3, abs=0.02)
        z16 = read_realsense_csv_z16(path)
        metres = read_realsense_csv(path, dtype=np.float64)
        np.testing.assert_allclose(z16.astype(np.float64) * 0.001, metres, rtol=0, atol=1e-12)  # whole mm


@pytest.mark.shared
def test_real_frame_round_trips_to_the_same_bytes(shared_data: Path, tmp_path: Path) -> None:
    path = _real_frames(shared_data)[0]
    write_realsense_csv(tmp_path / "copy.csv", read_realsense_csv(path))
    assert (tmp_path / "copy.csv").read_bytes() == path.read_bytes()


@pytest.mark.shared
def test_real_frame_back_projects_through_the_d435_preset(shared_data: Path) -> None:
    cloud = read_points(_real_frames(shared_data)[0])
    assert cloud.frame == "sensor" and len(cloud) == pytest.approx(0.86 * 848 * 480, rel=0.02)
    z = cloud.points[:, 2]
    assert 0.5 <= z.min() and z.max() <= 3.15
    camera = PRESETS["d435-848x480"]
    assert np.all(np.abs(cloud.points[:, 0] / z) <= (camera.cx + 1) / camera.fx)
    assert np.all(np.abs(cloud.points[:, 1] / z) <= (camera.cy + 1) / camera.fy)
