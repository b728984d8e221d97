"""Every reader, fed damaged versions of valid files: a cloud or a FreespaceInputError, nothing else, fast."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from freespace.core.errors import FreespaceInputError
from freespace.io import read_depth_raw, read_intrinsics_json, read_points, write_pcd, write_ply

RNG = np.random.default_rng(7)
POINTS = RNG.normal(size=(20, 3)).astype(np.float32)
FIELDS = {"intensity": RNG.random(20).astype(np.float32), "ring": RNG.integers(0, 16, 20).astype(np.uint16)}


def _seed_files(folder: Path) -> dict[str, bytes]:
    write_ply(folder / "a.ply", POINTS, FIELDS, format="ascii")
    write_ply(folder / "b.ply", POINTS, FIELDS, format="binary_big_endian")
    write_pcd(folder / "a.pcd", POINTS, {"normal": np.ones((20, 3), np.float32)}, data="ascii")
    write_pcd(folder / "b.pcd", POINTS, FIELDS, data="binary")
    write_pcd(folder / "c.pcd", POINTS, FIELDS, data="binary_compressed")
    np.save(folder / "a.npy", POINTS)
    np.savez_compressed(folder / "a.npz", points=POINTS, ring=FIELDS["ring"])
    (folder / "a.bin").write_bytes(np.hstack([POINTS, POINTS[:, :1]]).astype("<f4").tobytes())
    Image.fromarray(RNG.integers(0, 65535, (6, 5), dtype=np.uint16)).save(folder / "a.png")
    (folder / "a.pgm").write_bytes(b"P5\n5 6\n65535\n" + RNG.integers(0, 65535, 30).astype(">u2").tobytes())
    (folder / "a.json").write_text('{"fx": 5, "fy": 5, "cx": 2, "cy": 3, "depth_scale": 0.001}')
    return {p.name: p.read_bytes() for p in folder.iterdir()}


SEEDS = _seed_files(Path(__import__("tempfile").mkdtemp(prefix="freespace-fuzz-")))
READERS: dict[str, Callable[[Path], object]] = {
    "json": read_intrinsics_json,
    "png": read_depth_raw,
    "pgm": read_depth_raw,
}


def _read(path: Path) -> object:
    reader = READERS.get(path.suffix[1:])
    if reader is not None:
        return reader(path)
    return read_points(path, intrinsics="primesense" if path.suffix in (".png", ".pgm") else None)


@st.composite
def damaged(draw: st.DrawFn) -> tuple[str, bytes]:
    name = draw(st.sampled_from(sorted(SEEDS)))
    data = bytearray(SEEDS[name])
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "insert", "delete", "garbage-tail"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "truncate":
            del data[at:]
        elif kind == "flip" and data:
            data[at] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif kind == "delete":
            del data[at : at + draw(st.integers(1, 8))]
        else:
            data += draw(st.binary(min_size=1, max_size=40))
    return name, bytes(data)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=damaged())
def test_damaged_files(tmp_path: Path, case: tuple[str, bytes]) -> None:
    name, data = case
    path = tmp_path / name
    path.write_bytes(data)
    start = time.perf_counter()
    try:
        _read(path)
    except FreespaceInputError as exc:
        assert name in str(exc)
    assert time.perf_counter() - start < 2.0


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(suffix=st.sampled_from([".ply", ".pcd", ".npy", ".npz", ".bin", ".png", ".pgm", ".json"]),
       data=st.binary(min_size=1, max_size=300))  # fmt: skip
def test_garbage_files(tmp_path: Path, suffix: str, data: bytes) -> None:
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(data)
    try:
        _read(path)
    except FreespaceInputError as exc:
        assert path.name in str(exc)


@pytest.mark.parametrize("name", sorted(SEEDS))
def test_seeds_are_valid(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(SEEDS[name])
    _read(path)
