"""Depth images: encodings, raw PNG/PGM reading, intrinsics JSON, back-projection."""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.io import depth as depth_io
from freespace.io.depth import DEPTH_ENCODINGS, DepthEncoding

RAW = np.array([[0, 1000, 2000], [65535, 1, 40000]], dtype=np.uint16)


def _pgm(width: int, height: int, maxval: int, payload: bytes, comment: bytes = b"") -> bytes:
    return b"P5\n" + comment + f"{width} {height}\n{maxval}\n".encode() + payload


def _png16(path: Path, raw: np.ndarray) -> Path:
    Image.fromarray(raw.astype(np.uint16)).save(path)
    return path


# --- encodings --------------------------------------------------------------------------------------------


def test_linear_decode_by_hand() -> None:
    metres = depth_io.decode_depth(RAW, DEPTH_ENCODINGS["z16"])
    assert metres.dtype == np.float32 and metres.shape == RAW.shape
    assert np.isnan(metres[0, 0])
    np.testing.assert_allclose(metres[0, 1:], [1.0, 2.0])
    np.testing.assert_allclose(metres[1], [65.535, 0.001, 40.0], rtol=1e-6)


def test_tum_and_kitti_scales() -> None:
    np.testing.assert_allclose(depth_io.decode_depth(RAW, DEPTH_ENCODINGS["tum"])[0, 1:], [0.2, 0.4], rtol=1e-6)
    np.testing.assert_allclose(depth_io.decode_depth(RAW, DEPTH_ENCODINGS["kitti"])[0, 1:], [1000 / 256, 2000 / 256])


def test_sun_rotation_matches_the_formula() -> None:
    raw = np.random.default_rng(0).integers(0, 65536, (8, 9), dtype=np.uint16)
    v = raw.astype(np.int64)
    rotated = (((v >> 3) | (v << 13)) & 0xFFFF).astype(np.float64)
    metres = depth_io.decode_depth(raw, DEPTH_ENCODINGS["sun"], dtype=np.float64)
    valid = raw != 0
    assert np.isnan(metres[~valid]).all()
    # Exactly "value x scale" (the native kernel's operation); within rounding of the data set's "/ 1000".
    np.testing.assert_array_equal(metres[valid], rotated[valid] * 0.001)
    np.testing.assert_allclose(metres[valid], rotated[valid] / 1000.0, rtol=1e-15)


def test_sun_round_trip_of_millimetres() -> None:
    mm = np.array([[1234, 2700, 0]], dtype=np.uint16)
    stored = ((mm << 3) | (mm >> 13)).astype(np.uint16)  # SUN RGB-D's rotate-left on write
    np.testing.assert_allclose(depth_io.decode_depth(stored, DEPTH_ENCODINGS["sun"])[0, :2], [1.234, 2.7], rtol=1e-6)


def test_nyu_inverse_model() -> None:
    raw = np.array([[0, 800, 1092, 1093, 2047]], dtype=np.uint16)
    metres = depth_io.decode_depth(raw, DEPTH_ENCODINGS["nyu-raw"], dtype=np.float64)
    np.testing.assert_array_equal(metres[0, :3], [351.3 / 1092.5, 351.3 / (1092.5 - 800), 351.3 / 0.5])
    assert np.isnan(metres[0, 3]) and np.isnan(metres[0, 4])  # behind the model's pole; invalid 2047
    assert not depth_io.is_linear(DEPTH_ENCODINGS["nyu-raw"])


def test_to_z16_matches_decode_bit_for_bit() -> None:
    raw = np.random.default_rng(1).integers(0, 65536, (16, 16), dtype=np.uint16)
    for name in ("z16", "tum", "sun", "kitti"):
        encoding = DEPTH_ENCODINGS[name]
        assert depth_io.is_linear(encoding)
        z16, scale = depth_io.to_z16(raw, encoding)
        assert z16.dtype == np.uint16 and z16.flags.c_contiguous
        metres = depth_io.decode_depth(raw, encoding, dtype=np.float64)
        valid = z16 != 0
        np.testing.assert_array_equal(z16[valid].astype(np.float64) * scale, metres[valid])
        assert np.isnan(metres[~valid]).all()


def test_to_z16_zeroes_invalid_values_and_rejects_nonlinear() -> None:
    z16, _ = depth_io.to_z16(np.array([[7, 9]], dtype=np.uint16), DepthEncoding(invalid=(9,)))
    np.testing.assert_array_equal(z16, [[7, 0]])
    with pytest.raises(FreespaceInputError, match="not linear"):
        depth_io.to_z16(RAW, DEPTH_ENCODINGS["nyu-raw"])


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"scale": 0}, "scale"),
        ({"scale": float("nan")}, "scale"),
        ({"scale": "1"}, "scale"),
        ({"rotate_right_bits": 16}, "rotate_right_bits"),
        ({"rotate_right_bits": True}, "rotate_right_bits"),
        ({"model": "log"}, "model"),
        ({"model": "inverse", "a": 0.0, "b": 1.0}, "inverse"),
        ({"invalid": [0]}, "invalid"),
        ({"invalid": (70000,)}, "invalid"),
        ({"byte_order": "middle"}, "byte_order"),
    ],
)
def test_encoding_validation(kwargs: dict, fragment: str) -> None:
    with pytest.raises(FreespaceInputError, match=fragment):
        DepthEncoding(**kwargs)


def test_encodings_are_frozen_and_presets_read_only() -> None:
    with pytest.raises(AttributeError):
        DEPTH_ENCODINGS["z16"].scale = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        DEPTH_ENCODINGS["mine"] = DepthEncoding()  # type: ignore[index]


@pytest.mark.parametrize("raw", [np.zeros((2, 2), np.float32), np.zeros(4, np.uint16), [[1, 2]]])
def test_decode_rejects_non_uint16(raw: object) -> None:
    with pytest.raises(FreespaceInputError, match="uint16"):
        depth_io.decode_depth(raw, DEPTH_ENCODINGS["z16"])  # type: ignore[arg-type]


# --- raw images -------------------------------------------------------------------------------------------


def test_png16(tmp_path: Path) -> None:
    raw = depth_io.read_depth_raw(_png16(tmp_path / "d.png", RAW))
    assert raw.dtype == np.uint16 and raw.dtype.isnative
    np.testing.assert_array_equal(raw, RAW)
    swapped = depth_io.read_depth_raw(tmp_path / "d.png", byte_order="little")
    np.testing.assert_array_equal(swapped, RAW.byteswap())


def test_pgm_big_endian_with_comment(tmp_path: Path) -> None:
    path = tmp_path / "d.pgm"
    path.write_bytes(_pgm(3, 2, 65535, RAW.astype(">u2").tobytes(), comment=b"# a comment\n"))
    np.testing.assert_array_equal(depth_io.read_depth_raw(path), RAW)
    np.testing.assert_array_equal(depth_io.read_depth_raw(path, byte_order="big"), RAW)


def test_pgm_little_endian_override(tmp_path: Path) -> None:
    path = tmp_path / "d.pgm"
    path.write_bytes(_pgm(3, 2, 65535, RAW.astype("<u2").tobytes()))
    np.testing.assert_array_equal(depth_io.read_depth_raw(path, byte_order="little"), RAW)
    np.testing.assert_array_equal(depth_io.read_depth_raw(path), RAW.byteswap())


_RAW_MALFORMED = [
    ("empty.pgm", b"", "empty"),
    ("garbage.png", np.random.default_rng(0).bytes(500), "not a 16-bit png"),
    ("p2.pgm", b"P2\n2 2\n65535\n1 2 3 4\n", "ascii PGM"),
    ("p6.pgm", b"P6\n1 1\n255\n\x00\x00\x00", "colour PPM"),
    ("nospace.pgm", b"P5x", "whitespace"),
    ("nowidth.pgm", b"P5\n# only a comment", "width"),
    ("badheight.pgm", b"P5\n640 x\n65535\n", "height"),
    ("badmax.pgm", b"P5\n2 2\n\xff\n", "maxval"),
    ("hugemax.pgm", _pgm(1, 1, 70000, b"\x00\x00"), "outside"),
    ("zeromax.pgm", _pgm(1, 1, 0, b"\x00\x00"), "outside"),
    ("eight.pgm", _pgm(2, 1, 255, b"\x01\x02"), "8-bit"),
    ("short.pgm", _pgm(3, 2, 65535, bytes(11)), "truncated"),
    ("long.pgm", _pgm(3, 2, 65535, bytes(13)), "extra bytes"),
    ("absurd.pgm", _pgm(1_000_000, 1_000_000, 65535, bytes(12)), "truncated"),
    ("many.pgm", _pgm(90_000, 90_000, 65535, bytes(12)), "truncated"),
    ("zero.pgm", _pgm(0, 5, 65535, b""), "empty"),
    ("digits.pgm", b"P5\n12345678901234567890 1\n65535\n", "width"),
    ("overmax.pgm", _pgm(1, 1, 1000, (4000).to_bytes(2, "big")), "exceeds maxval"),
    ("nowhite.pgm", b"P5\n1 1\n65535", "whitespace"),
]


@pytest.mark.parametrize(("name", "data", "fragment"), _RAW_MALFORMED, ids=[c[0] for c in _RAW_MALFORMED])
def test_raw_malformed(tmp_path: Path, rejects, name: str, data: bytes, fragment: str) -> None:
    path = tmp_path / name
    path.write_bytes(data)
    rejects(depth_io.read_depth_raw, path, fragment)


@pytest.mark.parametrize(
    ("mode", "fragment"),
    [("L", "8-bit greyscale"), ("RGB", "mode RGB"), ("RGBA", "mode RGBA"), ("P", "mode P")],
)
def test_png_modes_rejected(tmp_path: Path, rejects, mode: str, fragment: str) -> None:
    path = tmp_path / f"d_{mode}.png"
    Image.new(mode, (4, 3)).save(path)
    rejects(depth_io.read_depth_raw, path, fragment)


def test_png_truncated(tmp_path: Path, rejects) -> None:
    raw = np.random.default_rng(2).integers(0, 65535, (64, 64), dtype=np.uint16)
    data = _png16(tmp_path / "ok.png", raw).read_bytes()
    path = tmp_path / "cut.png"
    path.write_bytes(data[: len(data) // 2])
    rejects(depth_io.read_depth_raw, path, "cannot decode PNG")


@pytest.mark.parametrize("side", [9000, 200_000])
def test_png_absurd_dimensions_fail_before_decoding(tmp_path: Path, rejects, side: int) -> None:
    data = bytearray(_png16(tmp_path / "ok.png", RAW).read_bytes())
    data[16:24] = side.to_bytes(4, "big") * 2  # IHDR width and height
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")  # a valid IHDR checksum
    path = tmp_path / "huge.png"
    path.write_bytes(bytes(data))
    rejects(
        depth_io.read_depth_raw, path, f"{side} x {side} depth image", "over the limit", "FREESPACE_MAX_DEPTH_PIXELS="
    )


def test_png_limit_raised_by_the_environment(tmp_path: Path, rejects, monkeypatch: pytest.MonkeyPatch) -> None:
    data = bytearray(_png16(tmp_path / "ok.png", RAW).read_bytes())
    data[16:24] = (9000).to_bytes(4, "big") * 2
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
    path = tmp_path / "huge.png"
    path.write_bytes(bytes(data))
    monkeypatch.setenv("FREESPACE_MAX_DEPTH_PIXELS", str(9000 * 9000))
    rejects(depth_io.read_depth_raw, path, "cannot decode PNG")  # past the limit: Pillow finds the pixels missing
    data[16:24] = (20_000).to_bytes(4, "big") * 2
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
    path.write_bytes(bytes(data))
    monkeypatch.setenv("FREESPACE_MAX_DEPTH_PIXELS", str(20_000 * 20_000))
    message = rejects(depth_io.read_depth_raw, path, "decompression-bomb limit")  # Pillow's own, as one line
    assert "\n" not in message
    monkeypatch.setenv("FREESPACE_MAX_DEPTH_PIXELS", "many")
    with pytest.raises(FreespaceInputError, match="FREESPACE_MAX_DEPTH_PIXELS='many' must be a positive integer"):
        depth_io.read_depth_raw(path)


def test_bad_byte_order_argument(tmp_path: Path) -> None:
    with pytest.raises(FreespaceInputError, match="byte_order"):
        depth_io.read_depth_raw(_png16(tmp_path / "d.png", RAW), byte_order="middle")  # type: ignore[arg-type]


# --- intrinsics JSON --------------------------------------------------------------------------------------


def _json(tmp_path: Path, content: object, name: str = "cam.json") -> Path:
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def test_intrinsics_flat_and_nested(tmp_path: Path) -> None:
    flat = {"fx": 525, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480.0}
    intrinsics, scale = depth_io.read_intrinsics_json(_json(tmp_path, flat))
    assert intrinsics == PRESETS["primesense"] and scale is None
    nested = {"intrinsics": {"fx": 600, "fy": 601, "cx": 10, "cy": 20}, "depth_scale": 0.0002}
    intrinsics, scale = depth_io.read_intrinsics_json(_json(tmp_path, nested, "b.json"))
    assert intrinsics == PinholeIntrinsics(600.0, 601.0, 10.0, 20.0) and scale == 0.0002
    intrinsics, scale = depth_io.read_intrinsics_json(_json(tmp_path, {**flat, "depth_scale": 0.001}, "c.json"))
    assert scale == 0.001


_JSON_MALFORMED = [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "must be an object"),
    ({"intrinsics": [1]}, "'intrinsics' must be"),
    ({"fx": 1, "fy": 1, "cx": 1}, "lacks cy"),
    ({"fx": "525", "fy": 1, "cx": 1, "cy": 1}, "fx must be a finite number"),
    ({"fx": True, "fy": 1, "cx": 1, "cy": 1}, "fx must be a finite number"),
    ('{"fx": NaN, "fy": 1, "cx": 1, "cy": 1}', "fx must be a finite number"),
    ({"fx": -1, "fy": 1, "cx": 1, "cy": 1}, "> 0"),
    ({"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 640.5}, "width must be an integer"),
    ({"fx": 1, "fy": 1, "cx": 1, "cy": 1, "height": -5}, "height"),
    ({"fx": 1, "fy": 1, "cx": 1, "cy": 1, "depth_scale": 0}, "depth_scale"),
    ({"fx": 1, "fy": 1, "cx": 1, "cy": 1, "depth_scale": "mm"}, "depth_scale"),
]


@pytest.mark.parametrize(("content", "fragment"), _JSON_MALFORMED, ids=[c[1] for c in _JSON_MALFORMED])
def test_intrinsics_malformed(tmp_path: Path, rejects, content: object, fragment: str) -> None:
    rejects(depth_io.read_intrinsics_json, _json(tmp_path, content, "bad.json"), fragment)


def test_intrinsics_not_utf8_and_missing(tmp_path: Path, rejects) -> None:
    path = tmp_path / "bin.json"
    path.write_bytes(b'{"fx": "\xff"}')
    rejects(depth_io.read_intrinsics_json, path, "UTF-8")
    rejects(depth_io.read_intrinsics_json, tmp_path / "nope.json", "no such file")


# --- back-projection --------------------------------------------------------------------------------------


def test_depth_to_points_by_hand() -> None:
    intrinsics = PinholeIntrinsics(fx=2.0, fy=4.0, cx=1.0, cy=0.5)
    depth = np.array([[2.0, np.nan, 0.0], [1.0, 4.0, -1.0]], dtype=np.float32)
    points = depth_io.depth_to_points(depth, intrinsics)
    assert points.dtype == np.float64 and points.flags.c_contiguous and points.shape == (3, 3)
    # Valid pixels in row-major order: (u, v) = (0, 0), (0, 1), (1, 1).
    np.testing.assert_array_equal(
        points,
        [
            [2 * (0 - 1) / 2, 2 * (0 - 0.5) / 4, 2],
            [1 * (0 - 1) / 2, 1 * (1 - 0.5) / 4, 1],
            [0, 4 * 0.5 / 4, 4],
        ],
    )


def test_depth_to_points_operation_order_is_exact() -> None:
    intrinsics = PRESETS["primesense"]
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.3, 8.0, (480, 640))
    points = depth_io.depth_to_points(depth, intrinsics)
    v, u = np.divmod(np.arange(480 * 640), 640)
    z = depth.reshape(-1)
    np.testing.assert_array_equal(points[:, 0], z * ((u.astype(np.float64) - intrinsics.cx) / intrinsics.fx))
    np.testing.assert_array_equal(points[:, 1], z * ((v.astype(np.float64) - intrinsics.cy) / intrinsics.fy))
    np.testing.assert_array_equal(points[:, 2], z)


def test_depth_to_points_checks_inputs() -> None:
    with pytest.raises(FreespaceInputError, match="float array in metres"):
        depth_io.depth_to_points(RAW, PRESETS["primesense"])
    with pytest.raises(FreespaceInputError, match="intrinsics are for 640 x 480"):
        depth_io.depth_to_points(np.ones((2, 3)), PRESETS["primesense"])
    assert depth_io.depth_to_points(np.full((2, 3), np.nan), PinholeIntrinsics(1, 1, 0, 0)).shape == (0, 3)
