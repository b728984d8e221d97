"""LZF codec: hand-made streams, round trips, and malformed streams."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from freespace.core.errors import FreespaceInputError
from freespace.io.lzf import MAX_RATIO, lzf_compress, lzf_decompress


def test_literal_run_by_hand() -> None:
    assert lzf_decompress(b"\x02abc", 3) == b"abc"


def test_back_reference_by_hand() -> None:
    # literal "abc", then copy 3 bytes from 3 back: ctrl = (3 - 2) << 5 | 0, low offset byte = 3 - 1.
    assert lzf_decompress(b"\x02abc\x20\x02", 6) == b"abcabc"


def test_overlapping_back_reference_repeats_a_run() -> None:
    # literal "a", then copy 9 bytes from 1 back: an overlapping copy that repeats the byte.
    assert lzf_decompress(b"\x00a" + bytes([(7 << 5), 9 - 2 - 7, 0]), 10) == b"a" * 10


def test_long_back_reference_uses_the_extra_length_byte() -> None:
    # Length 264 = 7 + 255 + 2, the longest one reference can carry.
    assert lzf_decompress(b"\x00z" + bytes([7 << 5, 255, 0]), 265) == b"z" * 265


def test_empty() -> None:
    assert lzf_compress(b"") == b""
    assert lzf_decompress(b"", 0) == b""


@pytest.mark.parametrize(
    "data",
    [
        b"x",
        b"ab",
        b"abc" * 1000,
        bytes(5000),
        bytes(range(256)) * 40,
        random.Random(0).randbytes(3000),
        b"".join(i.to_bytes(4, "little") for i in range(2000)),  # structured, like a column of uint32
    ],
    ids=["one", "two", "repeats", "zeros", "ramp", "random", "uint32-column"],
)
def test_round_trip(data: bytes) -> None:
    packed = lzf_compress(data)
    assert lzf_decompress(packed, len(data)) == data
    assert len(packed) <= len(data) + len(data) // 32 + 1


def test_compresses_redundant_data() -> None:
    assert len(lzf_compress(bytes(10000))) < 200
    assert len(lzf_compress(b"abc" * 1000)) < 100


def test_far_repeats_beyond_the_window_still_round_trip() -> None:
    block = random.Random(1).randbytes(9000)  # longer than the 8 KiB window
    data = block + block
    assert lzf_decompress(lzf_compress(data), len(data)) == data


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=2000))
def test_round_trip_property(data: bytes) -> None:
    assert lzf_decompress(lzf_compress(data), len(data)) == data


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from([b"a", b"b", b"ab", b"\0\0\0\0"]), max_size=500).map(b"".join))
def test_round_trip_property_redundant(data: bytes) -> None:
    assert lzf_decompress(lzf_compress(data), len(data)) == data


@pytest.mark.parametrize(
    ("stream", "size", "fragment"),
    [
        (b"\x05abc", 6, "truncated"),  # literal run longer than the rest
        (b"\x02abc\x20", 6, "truncated"),  # back-reference without its offset byte
        (b"\x02abc\xe0", 300, "truncated"),  # long back-reference without its length byte
        (b"\x02abc\x20\x05", 6, "before the start"),  # 6 bytes back from output byte 3
        (b"\x20\x00", 3, "before the start"),  # back-reference with no output yet
        (b"\x02abc", 2, "overruns"),  # more literal output than expected
        (b"\x02abc\x20\x02", 5, "overruns"),  # more copied output than expected
        (b"\x02abc", 4, "expected 4"),  # stream ends short
    ],
)
def test_malformed_streams(stream: bytes, size: int, fragment: str) -> None:
    with pytest.raises(FreespaceInputError, match=fragment):
        lzf_decompress(stream, size)


def test_absurd_expected_size_fails_before_allocating() -> None:
    with pytest.raises(FreespaceInputError, match="cannot expand"):
        lzf_decompress(b"\x00a", 10**12)
    assert MAX_RATIO * 3 >= 7 + 255 + 2


@pytest.mark.parametrize("size", [-1, 1.5, True])
def test_bad_expected_size(size: object) -> None:
    with pytest.raises(FreespaceInputError, match="expected size"):
        lzf_decompress(b"\x00a", size)  # type: ignore[arg-type]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 20000))
def test_garbage_never_escapes(stream: bytes, size: int) -> None:
    try:
        out = lzf_decompress(stream, size)
    except FreespaceInputError:
        return
    assert len(out) == size


def test_native_and_python_decoders_agree():
    import os

    from freespace.io.lzf import _native_decompress, _python_decompress

    native = _native_decompress()
    if native is None:
        pytest.skip("freespace._native is not built")
    rng = np.random.default_rng(5)
    for size in (0, 1, 100, 5000):
        raw = bytes(rng.integers(0, 4, size, dtype=np.uint8)) + os.urandom(size // 10)
        packed = lzf_compress(raw)
        assert native(packed, len(raw)) == _python_decompress(packed, len(raw)) == raw
