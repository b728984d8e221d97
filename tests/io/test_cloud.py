"""The cloud writers' bodies (io/cloud.ascii_rows, packed_rows), by hand."""

from __future__ import annotations

import numpy as np

from freespace.io.cloud import ascii_rows, packed_rows


def test_ascii_rows_by_hand() -> None:
    x = np.array([0.5, -1.0], dtype=np.float32)
    i = np.array([3, 250], dtype=np.uint8)
    assert ascii_rows([x, i]) == b"0.5 3\n-1.0 250\n"
    assert ascii_rows([np.zeros(0, np.float32)]) == b""


def test_packed_rows_by_hand_both_byte_orders() -> None:
    x = np.array([1.0, 2.0], dtype=np.float32)
    n = np.array([[1, 2], [3, 4]], dtype=np.int16)  # a column of 2 values per point
    little = packed_rows([x, n], "<")
    assert len(little) == 2 * (4 + 2 * 2)
    assert little[:8] == np.array([1.0], "<f4").tobytes() + np.array([1, 2], "<i2").tobytes()
    big = packed_rows([x, n], ">")
    assert big[:8] == np.array([1.0], ">f4").tobytes() + np.array([1, 2], ">i2").tobytes()
