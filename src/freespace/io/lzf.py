"""LZF (liblzf, Marc Lehmann) in pure Python: the codec of PCD's ``DATA binary_compressed``.

Stream format, a sequence of chunks, each starting with a control byte ``c``:

* ``c < 32``: a literal run; the next ``c + 1`` bytes are copied to the output.
* ``c >= 32``: a back-reference; ``length = c >> 5`` (if 7, one more byte is added to it), then one more byte
  ``low``; ``length + 2`` bytes are copied from ``distance = ((c & 0x1f) << 8) + low + 1`` bytes back in the
  output (the copy may overlap what it writes, as in LZ77).

So a 3-byte back-reference yields at most 264 bytes: no valid stream expands by more than :data:`MAX_RATIO`,
which lets callers reject an absurd claimed size before allocating anything.
"""

from __future__ import annotations

from freespace.core.errors import FreespaceInputError

#: A 3-byte back-reference (control, extra length, low offset) yields at most 7 + 255 + 2 = 264 bytes.
MAX_RATIO = 88

_MAX_LITERAL = 32  # control byte 0..31 -> 1..32 literal bytes
_MAX_DISTANCE = 1 << 13  # 13 offset bits, stored minus one
_MAX_MATCH = 7 + 255 + 2  # longest back-reference


def lzf_decompress(data: bytes, expected_size: int) -> bytes:
    """Decompress an LZF stream that must expand to exactly ``expected_size`` bytes.

    Runs in the native kernel (``freespace._native``) when it is built, else in Python; a stream the kernel
    refuses is decoded again in Python, which says where and why it is malformed.

    Args:
        data: the compressed stream.
        expected_size: the decompressed size the container (e.g. a PCD file) promises, bytes.

    Returns:
        The ``expected_size`` decompressed bytes.

    Raises:
        FreespaceInputError: the stream is truncated, refers back before the start of the output,
            would write past ``expected_size``, ends short of it, or ``expected_size`` is more than any
            stream of this length can produce (checked before any output is allocated).
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise FreespaceInputError(f"LZF data must be bytes, got {type(data).__name__}")
    data = bytes(data)
    if isinstance(expected_size, bool) or not isinstance(expected_size, int) or expected_size < 0:
        raise FreespaceInputError(f"LZF expected size must be an integer >= 0, got {expected_size!r}")
    n_in = len(data)
    if expected_size > MAX_RATIO * n_in:
        raise FreespaceInputError(
            f"LZF stream of {n_in} bytes cannot expand to the claimed {expected_size} bytes (at most {MAX_RATIO}x)"
        )
    native = _native_decompress()
    if native is not None:
        try:
            return native(data, expected_size)
        except ValueError:
            pass  # malformed: the Python decoder below finds the place and raises with it
    return _python_decompress(data, expected_size)


def _native_decompress():
    try:
        from freespace import _native
    except ImportError:  # a source tree without the built extension
        return None
    return _native.lzf_decompress


def _python_decompress(data: bytes, expected_size: int) -> bytes:
    """The reference decoder, byte by byte (slow: about 1 MB/s)."""
    n_in = len(data)
    out = bytearray()
    ip = 0
    while ip < n_in:
        ctrl = data[ip]
        ip += 1
        if ctrl < 32:
            run = ctrl + 1
            if ip + run > n_in:
                raise FreespaceInputError(
                    f"LZF stream truncated: literal run of {run} bytes at input byte {ip - 1} "
                    f"but only {n_in - ip} bytes remain"
                )
            if len(out) + run > expected_size:
                raise FreespaceInputError(f"LZF stream overruns the expected {expected_size} bytes of output")
            out += data[ip : ip + run]
            ip += run
            continue
        length = ctrl >> 5
        if length == 7:
            if ip >= n_in:
                raise FreespaceInputError(f"LZF stream truncated inside a back-reference at input byte {ip - 1}")
            length += data[ip]
            ip += 1
        if ip >= n_in:
            raise FreespaceInputError(f"LZF stream truncated inside a back-reference at input byte {ip - 1}")
        distance = ((ctrl & 0x1F) << 8) + data[ip] + 1
        ip += 1
        length += 2
        op = len(out)
        if distance > op:
            raise FreespaceInputError(
                f"LZF back-reference {distance} bytes back at output byte {op} points before the start"
            )
        if op + length > expected_size:
            raise FreespaceInputError(f"LZF stream overruns the expected {expected_size} bytes of output")
        ref = op - distance
        if distance >= length:
            out += out[ref : ref + length]
        else:
            # Overlapping copy: the referenced `distance` bytes repeat (LZ77 run semantics).
            pattern = bytes(out[ref:op])
            out += (pattern * (length // distance + 1))[:length]
    if len(out) != expected_size:
        raise FreespaceInputError(
            f"LZF stream decompressed to {len(out)} bytes, expected {expected_size} (truncated stream?)"
        )
    return bytes(out)


def lzf_compress(data: bytes) -> bytes:
    """Compress ``data`` into an LZF stream that :func:`lzf_decompress` (and liblzf, PCL) can read.

    A plain greedy compressor with a hash of the last position of each 3-byte sequence: correct and simple,
    not as fast or as tight as liblzf. Empty input gives an empty stream.

    Args:
        data: bytes to compress.

    Returns:
        The LZF stream; at most ``len(data) + len(data) // 32 + 1`` bytes.
    """
    data = bytes(data)
    n = len(data)
    out = bytearray()
    literals_start = 0  # first byte of the pending literal run
    last_seen: dict[bytes, int] = {}
    ip = 0

    def flush_literals(end: int) -> None:
        start = literals_start
        while start < end:
            run = min(_MAX_LITERAL, end - start)
            out.append(run - 1)
            out.extend(data[start : start + run])
            start += run

    while ip + 2 < n:
        key = data[ip : ip + 3]
        ref = last_seen.get(key)
        last_seen[key] = ip
        if ref is None or ip - ref > _MAX_DISTANCE:
            ip += 1
            continue
        length = 3
        limit = min(_MAX_MATCH, n - ip)
        while length < limit and data[ref + length] == data[ip + length]:
            length += 1
        flush_literals(ip)
        distance = ip - ref - 1
        encoded = length - 2
        if encoded < 7:
            out.append((encoded << 5) | (distance >> 8))
        else:
            out.append((7 << 5) | (distance >> 8))
            out.append(encoded - 7)
        out.append(distance & 0xFF)
        # Index the positions inside the match too, so later repeats find them.
        for j in range(ip + 1, min(ip + length, n - 2)):
            last_seen[data[j : j + 3]] = j
        ip += length
        literals_start = ip
    flush_literals(n)
    return bytes(out)
