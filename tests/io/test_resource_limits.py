"""Small files that claim huge contents: refused before allocating, or read in memory a small multiple of their size.

Each peak is measured in a fresh Python process (``ru_maxrss``), against the same process's resident memory after
its imports, so that the figure is what reading the file cost. The files are written by the tests: a 16-bit PNG of
8192 x 8192 zeros (130 KB), .npz and .cgm.npz archives of zeros that deflate 1000x, ASCII PLY and PCD clouds.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, load_cgm, save_cgm
from freespace.grid.storage import encode_cgm, read_cgm_header
from freespace.io import read_depth_raw, read_npy, read_pcd, read_ply, read_points, write_pcd, write_ply
from freespace.io.images import read_rgb

resource = pytest.importorskip("resource")
MB = 1 << 20
#: ru_maxrss is in KiB on Linux, in bytes on macOS.
_RSS_UNIT = 1 if sys.platform == "darwin" else 1024

_PROBE = """
import json, resource, sys, time
{imports}
def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * {unit}
base = rss()
start = time.perf_counter()
try:
    {call}
    outcome = "ok"
except Exception as exc:
    outcome = type(exc).__name__ + ": " + str(exc)
print(json.dumps({{"base": base, "peak": rss(), "seconds": time.perf_counter() - start, "outcome": outcome}}))
"""


def _probe(imports: str, call: str, env: dict[str, str] | None = None) -> dict:
    """Run ``call`` after ``imports`` in a fresh interpreter: its baseline and peak RSS (bytes), time, outcome."""
    code = _PROBE.format(imports=imports, call=call, unit=_RSS_UNIT)
    environ = {k: v for k, v in os.environ.items() if not k.startswith("FREESPACE_MAX")}
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**environ, **(env or {})}, timeout=120
    )
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def _read_points_probe(path: Path, **kwargs: str) -> dict:
    args = ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
    return _probe("from freespace.io import read_points", f"read_points({str(path)!r}{', ' if args else ''}{args})")


# --- files written by the tests ---------------------------------------------------------------------------------


def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def png16_zeros(path: Path, width: int, height: int) -> Path:
    """A valid 16-bit greyscale PNG of zeros, compressed row block by row block (never held whole)."""
    deflate = zlib.compressobj(9)
    row = bytes(1 + 2 * width)  # filter byte 0, then the samples
    rows_per_block = max(1, (8 * MB) // len(row))
    parts = []
    for start in range(0, height, rows_per_block):
        parts.append(deflate.compress(row * min(rows_per_block, height - start)))
    parts.append(deflate.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", b"".join(parts))
    path.write_bytes(data + _png_chunk(b"IEND", b""))
    return path


def npy_header(shape: tuple[int, ...], descr: str = "<f4") -> bytes:
    """The npy 1.0 header of a C-order array (what np.save writes before the payload)."""
    text = repr({"descr": descr, "fortran_order": False, "shape": shape})
    pad = 64 - (10 + len(text) + 1) % 64
    body = (text + " " * pad + "\n").encode("latin-1")
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(body)) + body


def zip_members(path: Path, members: dict[str, tuple[bytes, int]], claimed: dict[str, int] | None = None) -> Path:
    """A zip archive of deflated members written by hand: name -> (npy header, zero payload bytes), the payload
    deflated in blocks (never held whole). ``claimed`` overrides a member's uncompressed size in both headers
    (a lying archive)."""
    local, central = bytearray(), bytearray()
    for name, (head, zeros) in members.items():
        deflate = zlib.compressobj(9, zlib.DEFLATED, -15)
        crc = zlib.crc32(head)
        parts = [deflate.compress(head)]
        block = bytes(8 * MB)
        left = zeros
        while left:
            chunk = block[: min(left, len(block))]
            crc = zlib.crc32(chunk, crc)
            parts.append(deflate.compress(chunk))
            left -= len(chunk)
        parts.append(deflate.flush())
        data = b"".join(parts)
        size = (claimed or {}).get(name, len(head) + zeros)
        fields = struct.pack("<HHHHHIII", 20, 0, 8, 0, 0x21, crc, len(data), size)
        encoded = name.encode()
        offset = len(local)
        local += b"PK\x03\x04" + fields + struct.pack("<HH", len(encoded), 0) + encoded + data
        central += b"PK\x01\x02" + struct.pack("<H", 20) + fields
        central += struct.pack("<HHHHHI", len(encoded), 0, 0, 0, 0, 0) + struct.pack("<I", offset) + encoded
    end = b"PK\x05\x06" + struct.pack("<HHHHIIH", 0, 0, len(members), len(members), len(central), len(local), 0)
    path.write_bytes(bytes(local) + bytes(central) + end)
    return path


def cgm_zeros(path: Path, frames: int, spec: GridSpec = GridSpec()) -> Path:
    """A .cgm.npz of ``frames`` empty maps on ``spec``, as save_cgm writes it but deflated in blocks."""
    header = json.dumps({"format": "freespace-cgm", "version": 1, "spec": spec.to_dict(), "meta": {}}).encode()
    head = npy_header((len(header),), "|u1")
    # The header array's payload is JSON text, not zeros: store it as a member of its own.
    archive = zip_members(path, {"cgm.npy": (npy_header((frames, *spec.shape)), frames * 4 * int(np.prod(spec.shape)))})
    data = bytearray(archive.read_bytes())
    end = data.rindex(b"PK\x05\x06")
    central_at = data.rindex(b"PK\x01\x02", 0, end)
    deflate = zlib.compressobj(9, zlib.DEFLATED, -15)
    body = deflate.compress(head + header) + deflate.flush()
    crc = zlib.crc32(head + header)
    fields = struct.pack("<HHHHHIII", 20, 0, 8, 0, 0x21, crc, len(body), len(head) + len(header))
    name = b"header.npy"
    local = b"PK\x03\x04" + fields + struct.pack("<HH", len(name), 0) + name + body
    entry = b"PK\x01\x02" + struct.pack("<H", 20) + fields
    entry += struct.pack("<HHHHHI", len(name), 0, 0, 0, 0, 0) + struct.pack("<I", central_at) + name
    central = bytes(data[central_at:end]) + entry
    tail = b"PK\x05\x06" + struct.pack("<HHHHIIH", 0, 0, 2, 2, len(central), central_at + len(local), 0)
    path.write_bytes(bytes(data[:central_at]) + local + central + tail)
    return path


# --- the regression cases, in a fresh process ---------------------------------------------------------------------


def test_png_bomb_is_refused_from_its_header(tmp_path: Path) -> None:
    path = png16_zeros(tmp_path / "bomb.png", 8192, 8192)
    assert path.stat().st_size < 300_000  # 134 MB of samples in 130 KB
    result = _read_points_probe(path, intrinsics="primesense")
    assert result["outcome"].startswith("FreespaceInputError: "), result
    assert "bomb.png" in result["outcome"] and "FREESPACE_MAX_DEPTH_PIXELS" in result["outcome"]
    assert "8192 x 8192 depth image of 67,108,864 pixels" in result["outcome"]
    assert result["peak"] - result["base"] < 16 * MB, result
    assert result["seconds"] < 1.0, result


def test_npz_bomb_is_refused_from_its_zip_directory(tmp_path: Path) -> None:
    n = (300 * MB) // 12  # past the 256 MiB any archive may expand to
    path = zip_members(tmp_path / "bomb.npz", {"points.npy": (npy_header((n, 3)), 12 * n)})
    assert path.stat().st_size < 400_000  # 300 MB in 300 KB
    result = _read_points_probe(path)
    assert result["outcome"].startswith("FreespaceInputError: "), result
    assert "bomb.npz" in result["outcome"] and "FREESPACE_MAX_INFLATE_RATIO" in result["outcome"]
    assert result["peak"] - result["base"] < 16 * MB, result


def test_npz_lying_about_its_size_reads_no_more_than_it_claims(tmp_path: Path) -> None:
    # The zip directory claims 1,000 points; the deflate stream holds 8 M (96 MB of zeros).
    head = npy_header((1000, 3))
    path = zip_members(
        tmp_path / "liar.npz", {"points.npy": (head, 96 * MB)}, claimed={"points.npy": len(head) + 12_000}
    )
    result = _read_points_probe(path)
    assert result["outcome"].startswith("FreespaceInputError: "), result
    assert "liar.npz" in result["outcome"] and "corrupt" in result["outcome"], result  # the CRC is checked
    assert result["peak"] - result["base"] < 16 * MB, result


def test_cgm_bomb_is_refused_by_cgm_info(tmp_path: Path) -> None:
    path = cgm_zeros(tmp_path / "bomb.cgm.npz", frames=2400)  # 288 MB of maps, past the 256 MiB grace
    assert path.stat().st_size < 400_000
    result = _probe(
        "import argparse, contextlib, io\nfrom freespace.cli.cgm import run_info",
        f"err = io.StringIO()\n    with contextlib.redirect_stderr(err):\n"
        f"        code = run_info(argparse.Namespace(files=[{str(path)!r}], json=True))\n"
        f"    raise RuntimeError(str(code) + ' ' + err.getvalue())",
    )
    assert result["outcome"].startswith("RuntimeError: 2 freespace: error: "), result
    assert "bomb.cgm.npz" in result["outcome"] and "FREESPACE_MAX_INFLATE_RATIO" in result["outcome"]
    assert result["outcome"].count("\n") == 1, result  # one line on stderr
    assert result["peak"] - result["base"] < 16 * MB, result


def test_cgm_info_checks_a_large_file_in_constant_memory(tmp_path: Path) -> None:
    path = cgm_zeros(tmp_path / "many.cgm.npz", frames=500)  # 60 MB of maps: under the 64 MiB grace
    header = read_cgm_header(path)
    assert header.frames == 500 and header.spec == GridSpec() and header.stored_dtype == "float32"
    result = _probe("from freespace.grid.storage import read_cgm_header", f"read_cgm_header({str(path)!r})")
    assert result["outcome"] == "ok", result
    assert result["peak"] - result["base"] < 16 * MB, result


def _ascii_cloud(path: Path, n: int, pcd: bool) -> Path:
    row = b"0.125 -1.5 2.25 7\n"
    if pcd:
        header = (
            f"VERSION 0.7\nFIELDS x y z ring\nSIZE 4 4 4 2\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n"
        ).encode()
    else:
        header = (
            f"ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
            "property ushort ring\nend_header\n"
        ).encode()
    with open(path, "wb") as f:
        f.write(header)
        for start in range(0, n, 100_000):
            f.write(row * min(100_000, n - start))
    return path


@pytest.mark.parametrize("suffix", [".ply", ".pcd"])
def test_ascii_cloud_peak_is_a_small_multiple_of_its_size(tmp_path: Path, suffix: str) -> None:
    n = 1_000_000
    path = _ascii_cloud(tmp_path / f"big{suffix}", n, pcd=suffix == ".pcd")
    size = path.stat().st_size  # 18 MB: 18 bytes a point; the cloud is 14 bytes a point
    result = _read_points_probe(path)
    assert result["outcome"] == "ok", result
    assert result["peak"] - result["base"] <= 3 * size, (result, size)
    assert result["seconds"] < 10, result


def test_ascii_cloud_is_read_exactly_across_blocks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from freespace.io import cloud

    rng = np.random.default_rng(3)
    points = rng.normal(size=(5000, 3)).astype(np.float32)
    ring = rng.integers(0, 65535, 5000).astype(np.uint16)
    write_ply(tmp_path / "a.ply", points, {"ring": ring}, format="ascii")
    write_pcd(tmp_path / "a.pcd", points, {"ring": ring, "normal": np.ones((5000, 3), np.float32)}, data="ascii")
    monkeypatch.setattr(cloud, "ASCII_BLOCK", 1000)  # lines cut at every block boundary
    monkeypatch.setattr(cloud.AsciiLines.__init__, "__defaults__", (1000,))
    for cloud_read in (read_ply(tmp_path / "a.ply"), read_pcd(tmp_path / "a.pcd")):
        np.testing.assert_array_equal(cloud_read.points, points)
        np.testing.assert_array_equal(cloud_read.fields["ring"], ring)


def test_ascii_line_without_end_is_refused(tmp_path: Path) -> None:
    header = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
    path = tmp_path / "one-line.ply"
    path.write_bytes(header + b"end_header\n" + b"1 " * (3 << 20))  # 6 MiB, no line end
    _refused(read_ply, path, "PLY ascii body has a line of more than 1048576 bytes")


# --- each limit, raised and lowered through the environment -------------------------------------------------------

THREE = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 4.0], [0.0, -1.0, 2.5]], dtype=np.float32)


def _refused(read, path: Path, *fragments: str) -> str:
    with pytest.raises(FreespaceInputError) as info:
        read(path)
    message = str(info.value)
    assert path.name in message and "\n" not in message, message
    for fragment in fragments:
        assert fragment in message, message
    return message


def _clouds(folder: Path) -> list[Path]:
    write_ply(folder / "a.ply", THREE, format="ascii")
    write_ply(folder / "b.ply", THREE)
    write_pcd(folder / "a.pcd", THREE, data="ascii")
    write_pcd(folder / "b.pcd", THREE)
    write_pcd(folder / "c.pcd", THREE, data="binary_compressed")
    np.save(folder / "a.npy", THREE)
    np.savez_compressed(folder / "a.npz", points=THREE)
    (folder / "a.bin").write_bytes(np.hstack([THREE, THREE[:, :1]]).astype("<f4").tobytes())
    return sorted(folder.iterdir())


def test_points_limit_for_every_cloud_reader(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    paths = _clouds(tmp_path)
    monkeypatch.setenv("FREESPACE_MAX_POINTS", "2")
    for path in paths:
        _refused(read_points, path, "3 points is over the limit of 2 points per cloud", "FREESPACE_MAX_POINTS=")
    monkeypatch.setenv("FREESPACE_MAX_POINTS", "3")
    for path in paths:
        assert len(read_points(path)) == 3


def test_points_limit_for_las(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    laspy = pytest.importorskip("laspy")
    las = laspy.create(point_format=0, file_version="1.2")
    las.x, las.y, las.z = THREE.T.astype(np.float64)
    las.write(tmp_path / "a.las")
    monkeypatch.setenv("FREESPACE_MAX_POINTS", "2")
    _refused(read_points, tmp_path / "a.las", "over the limit of 2 points", "FREESPACE_MAX_POINTS=")
    monkeypatch.setenv("FREESPACE_MAX_POINTS", "3")
    assert len(read_points(tmp_path / "a.las")) == 3


def test_a_count_the_file_cannot_hold_says_so_before_the_limit(tmp_path: Path) -> None:
    write_ply(tmp_path / "a.ply", THREE, format="ascii")
    data = (tmp_path / "a.ply").read_bytes().replace(b"vertex 3", b"vertex 1000000000000")
    (tmp_path / "a.ply").write_bytes(data)
    _refused(read_ply, tmp_path / "a.ply", "declares 1000000000000 rows", "truncated file or wrong count")


def test_pixel_limits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from PIL import Image

    Image.fromarray(np.zeros((4, 5, 3), np.uint8)).save(tmp_path / "photo.png")
    png16_zeros(tmp_path / "depth.png", 5, 4)
    monkeypatch.setenv("FREESPACE_MAX_PIXELS", "19")
    _refused(read_rgb, tmp_path / "photo.png", "5 x 4 image of 20 pixels", "FREESPACE_MAX_PIXELS=")
    read_depth_raw(tmp_path / "depth.png")  # depth images have their own limit
    monkeypatch.setenv("FREESPACE_MAX_DEPTH_PIXELS", "19")
    _refused(read_depth_raw, tmp_path / "depth.png", "5 x 4 depth image of 20 pixels", "FREESPACE_MAX_DEPTH_PIXELS=")
    monkeypatch.setenv("FREESPACE_MAX_PIXELS", "20")
    monkeypatch.setenv("FREESPACE_MAX_DEPTH_PIXELS", "20")
    assert read_rgb(tmp_path / "photo.png").shape == (4, 5, 3)
    assert read_depth_raw(tmp_path / "depth.png").shape == (4, 5)


def test_npz_bytes_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    np.savez_compressed(tmp_path / "a.npz", points=THREE, ring=np.arange(3))
    monkeypatch.setenv("FREESPACE_MAX_NPZ_BYTES", "200")
    _refused(read_npy, tmp_path / "a.npz", "over the limit of 200 bytes", "FREESPACE_MAX_NPZ_BYTES=")
    monkeypatch.setenv("FREESPACE_MAX_NPZ_BYTES", "1000")
    assert set(read_npy(tmp_path / "a.npz").fields) == {"ring"}


def test_cgm_cells_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spec = GridSpec(x_min=-1, x_max=1, y_min=-1, y_max=1, resolution=0.5)  # 4 x 4 cells
    path = save_cgm(tmp_path / "a.cgm.npz", np.zeros((3, *spec.shape), np.float32), spec)
    monkeypatch.setenv("FREESPACE_MAX_CGM_CELLS", "47")
    for read in (load_cgm, read_cgm_header):
        _refused(read, path, "48 cells is over the limit of 47 cells", "FREESPACE_MAX_CGM_CELLS=")
    monkeypatch.setenv("FREESPACE_MAX_CGM_CELLS", "48")
    assert load_cgm(path).frames == read_cgm_header(path).frames == 3


def test_cgm_header_sized_by_its_frames(tmp_path: Path) -> None:
    spec = GridSpec(x_min=-1, x_max=1, y_min=-1, y_max=1, resolution=0.5)
    path = tmp_path / "a.cgm.npz"
    path.write_bytes(encode_cgm(np.zeros(spec.shape, np.float32), spec, meta={"junk": "x" * (2 << 20)}))
    _refused(load_cgm, path, "CGM header of", "too large for 1 frames")


# --- foreign errors as one line naming the file --------------------------------------------------------------------


def test_symbolic_links(tmp_path: Path) -> None:
    loop = tmp_path / "loop.ply"
    loop.symlink_to(loop)
    _refused(read_points, loop, "symbolic link loop")
    _refused(load_cgm, loop, "symbolic link loop")
    broken = tmp_path / "broken.cgm.npz"
    broken.symlink_to(tmp_path / "gone.cgm.npz")
    _refused(load_cgm, broken, "broken symbolic link", "gone.cgm.npz")
    _refused(read_points, tmp_path / "absent.pcd", "no such file")


def test_npy_header_errors_are_one_line(tmp_path: Path) -> None:
    big = repr({"descr": "<f4", "fortran_order": False, "shape": (3, 3)}) + " " * 70_000 + "\n"
    (tmp_path / "big.npy").write_bytes(b"\x93NUMPY\x02\x00" + struct.pack("<I", len(big)) + big.encode())
    _refused(read_npy, tmp_path / "big.npy", "malformed npy header")
    for header in (b"{'descr': '<f4', 'fortran_order': False, 'shape': (3, 3)", b"{'descr': '<f4'\n\n\n}"):
        body = header.ljust(118) + b"\n"
        (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(body)) + body + bytes(36))
        _refused(read_npy, tmp_path / "bad.npy", "malformed npy header")


def test_corrupt_cgm_files_are_one_line(tmp_path: Path) -> None:
    maps = np.random.default_rng(0).random((2, *GridSpec().shape), dtype=np.float32)  # 120 KB that do not deflate
    good = save_cgm(tmp_path / "good.cgm.npz", maps, GridSpec()).read_bytes()
    bad = tmp_path / "bad.cgm.npz"
    at = good.index(b"cgm.npy") + 200  # inside the maps' deflate stream
    for flipped in (bytes([good[at] ^ 0xFF]), b"\x00" * 64):
        bad.write_bytes(good[:at] + flipped + good[at + len(flipped) :])
        for read in (load_cgm, read_cgm_header):
            _refused(read, bad, "CGM file is corrupt")
    # A stored (not deflated) archive whose maps' npy header is cut short: NumPy's parser raises TokenError.
    header = np.frombuffer(json.dumps({"format": "freespace-cgm", "version": 1, "spec": GridSpec().to_dict()}).encode(),
                           np.uint8)  # fmt: skip
    np.savez(tmp_path / "stored.cgm.npz", cgm=maps, header=header)
    data = (tmp_path / "stored.cgm.npz").read_bytes()
    bad.write_bytes(data.replace(b"(2, 2, 100, 150), }", b"(2, 2, 100, 150),  "))
    for read in (load_cgm, read_cgm_header):
        _refused(read, bad, "malformed npy header", "TokenError")
