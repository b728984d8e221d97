"""Every reader, fed damaged versions of valid files: a result or one FreespaceInputError line naming the file.

Damage: truncation, bit flips, inserted and deleted bytes, garbage after the end, and header edits (a number in
the first bytes replaced by another: counts, sizes, dimensions). The fast profile (the same examples every run)
runs in the normal suite; the long one (many more, new ones each run) runs with ``-m fuzz`` or
``FREESPACE_FUZZ=long``.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, collision_grid_map, load_cgm, save_cgm
from freespace.grid.storage import read_cgm_header
from freespace.io import (
    read_depth_raw,
    read_intrinsics_json,
    read_points,
    read_realsense_csv,
    write_pcd,
    write_ply,
    write_realsense_csv,
)

RNG = np.random.default_rng(7)
POINTS = RNG.normal(size=(20, 3)).astype(np.float32)
FIELDS = {"intensity": RNG.random(20).astype(np.float32), "ring": RNG.integers(0, 16, 20).astype(np.uint16)}
SPEC = GridSpec(x_min=-1, x_max=1, y_min=-1, y_max=1, resolution=0.25)


def _seed_files(folder: Path) -> dict[str, bytes]:
    write_ply(folder / "a.ply", POINTS, FIELDS, format="ascii")
    write_ply(folder / "b.ply", POINTS, FIELDS, format="binary_big_endian")
    faces = b"element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    data = (folder / "a.ply").read_bytes().replace(b"end_header\n", faces, 1)
    (folder / "c.ply").write_bytes(data + b"3 0 1 2\n4 0 1 2 3\n")  # ascii with faces after the vertices
    write_pcd(folder / "a.pcd", POINTS, {"normal": np.ones((20, 3), np.float32)}, data="ascii")
    write_pcd(folder / "b.pcd", POINTS, FIELDS, data="binary")
    write_pcd(folder / "c.pcd", POINTS, FIELDS, data="binary_compressed")
    np.save(folder / "a.npy", POINTS)
    np.savez_compressed(folder / "a.npz", points=POINTS, ring=FIELDS["ring"])
    np.savez(folder / "b.npz", points=POINTS, ring=FIELDS["ring"])  # stored: the npy headers stay visible
    (folder / "a.bin").write_bytes(np.hstack([POINTS, POINTS[:, :1]]).astype("<f4").tobytes())
    Image.fromarray(RNG.integers(0, 65535, (6, 5), dtype=np.uint16)).save(folder / "a.png")
    (folder / "a.pgm").write_bytes(b"P5\n5 6\n65535\n" + RNG.integers(0, 65535, 30).astype(">u2").tobytes())
    (folder / "a.json").write_text('{"fx": 5, "fy": 5, "cx": 2, "cy": 3, "depth_scale": 0.001}')
    write_realsense_csv(folder / "a.csv", RNG.integers(0, 3000, (4, 5)).astype(np.float32) / 1000)
    cgm = collision_grid_map(RNG.uniform(-1, 1, (200, 3)) + np.array([0, 0, 1.5]), SPEC)
    save_cgm(folder / "a.cgm.npz", np.stack([cgm, cgm]), SPEC, meta={"source": "fuzz"})
    try:
        import laspy
    except ImportError:
        pass
    else:
        las = laspy.create(point_format=1, file_version="1.2")
        las.x, las.y, las.z = POINTS.T.astype(np.float64)
        las.write(folder / "a.las")
    return {p.name: p.read_bytes() for p in folder.iterdir()}


SEEDS = _seed_files(Path(tempfile.mkdtemp(prefix="freespace-fuzz-")))


def _read_cgm(path: Path) -> object:
    header = read_cgm_header(path)
    loaded = load_cgm(path)  # both, so that whatever one accepts the other reads the same
    assert loaded.frames == header.frames and loaded.spec == header.spec
    return loaded


READERS: dict[str, Callable[[Path], object]] = {
    ".json": read_intrinsics_json,
    ".png": read_depth_raw,
    ".pgm": read_depth_raw,
    ".csv": read_realsense_csv,
    ".cgm.npz": _read_cgm,
}


def _read(path: Path) -> object:
    suffix = ".cgm.npz" if path.name.endswith(".cgm.npz") else path.suffix
    return READERS.get(suffix, read_points)(path)


_DIGITS = re.compile(rb"[0-9]+")
_NUMBERS = st.one_of(
    st.integers(0, 100),
    st.sampled_from([255, 256, 65535, 65536, 2**31 - 1, 2**31, 2**32 - 1, 2**32 + 1, 10**9, 10**12, 10**19]),
)


@st.composite
def damaged(draw: st.DrawFn, name: str) -> bytes:
    data = bytearray(SEEDS[name])
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "insert", "delete", "garbage-tail", "number"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "truncate":
            del data[at:]
        elif kind == "flip" and data:
            data[at] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif kind == "delete":
            del data[at : at + draw(st.integers(1, 8))]
        elif kind == "garbage-tail":
            data += draw(st.binary(min_size=1, max_size=40))
        else:  # a header edit: a count, size or dimension among the first bytes made another number
            runs = list(_DIGITS.finditer(bytes(data[:600])))
            if runs:
                run = draw(st.sampled_from(runs))
                data[run.start() : run.end()] = str(draw(_NUMBERS)).encode()
    return bytes(data)


def _check(tmp_path: Path, name: str, data: bytes) -> None:
    path = tmp_path / name
    path.write_bytes(data)
    start = time.perf_counter()
    try:
        _read(path)
    except FreespaceInputError as exc:
        message = str(exc)
        assert name in message, message
        assert "\n" not in message and "\r" not in message, message
    assert time.perf_counter() - start < 2.0


_COMMON = {"deadline": None, "database": None, "suppress_health_check": [HealthCheck.function_scoped_fixture]}
_FAST = settings(max_examples=40, derandomize=True, **_COMMON)
_LONG = settings(max_examples=3000, **_COMMON)


@pytest.fixture
def long_fuzz(request: pytest.FixtureRequest) -> None:
    """Skip unless the run asked for the long profile (``-m fuzz`` or ``FREESPACE_FUZZ=long``): it takes minutes."""
    if os.environ.get("FREESPACE_FUZZ") != "long" and "fuzz" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("the long fuzz profile: run with -m fuzz or FREESPACE_FUZZ=long")


@pytest.mark.parametrize("name", sorted(SEEDS))
@_FAST
@given(data=st.data())
def test_damaged_files(tmp_path: Path, name: str, data: st.DataObject) -> None:
    _check(tmp_path, name, data.draw(damaged(name)))


@pytest.mark.fuzz
@pytest.mark.parametrize("name", sorted(SEEDS))
@_LONG
@given(data=st.data())
def test_damaged_files_long(tmp_path: Path, long_fuzz: None, name: str, data: st.DataObject) -> None:
    _check(tmp_path, name, data.draw(damaged(name)))


@settings(max_examples=150, derandomize=True, **_COMMON)
@given(suffix=st.sampled_from([".ply", ".pcd", ".npy", ".npz", ".bin", ".png", ".pgm", ".json", ".csv", ".cgm.npz",
                               ".las"]),
       data=st.binary(min_size=1, max_size=300))  # fmt: skip
def test_garbage_files(tmp_path: Path, suffix: str, data: bytes) -> None:
    _check(tmp_path, f"garbage{suffix}", data)


@pytest.mark.parametrize("name", sorted(SEEDS))
def test_seeds_are_valid(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(SEEDS[name])
    _read(path)
