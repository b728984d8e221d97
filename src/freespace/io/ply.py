"""PLY (Stanford polygon format) point clouds: ascii, binary_little_endian and binary_big_endian.

Only the ``vertex`` element is returned; every other element (``face`` with its list properties, ``edge``,
anything else) is walked over and checked for size wherever it stands, before or after ``vertex``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO, Literal

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.inputs import input_errors
from freespace.core.limits import MAX_POINTS
from freespace.io import cloud
from freespace.io.cloud import AsciiLines, PointCloud

PlyFormat = Literal["ascii", "binary_little_endian", "binary_big_endian"]

#: PLY scalar type names (both spellings of the 1.0 specification) -> NumPy dtype without byte order.
PLY_TYPES: dict[str, str] = {
    "char": "i1", "int8": "i1",
    "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4",
    "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}  # fmt: skip
_WRITE_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
                "f4": "float", "f8": "double"}  # fmt: skip
_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
_MAX_HEADER = 1 << 20  # bytes; a PLY header is a few hundred bytes, comments included
_COUNT = re.compile(r"[0-9]{1,19}")


@dataclass(frozen=True)
class _Property:
    name: str
    code: str  # NumPy dtype code without byte order, e.g. "f4"
    count_code: str | None = None  # list properties: dtype code of the item count


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: tuple[_Property, ...]

    @property
    def has_lists(self) -> bool:
        return any(p.count_code is not None for p in self.properties)


def read_ply(path: str | os.PathLike[str]) -> PointCloud:
    """Read the vertices of a PLY file.

    Args:
        path: a ``.ply`` file, ascii or binary (either byte order).

    Returns:
        PointCloud with ``points`` (N, 3) from the vertex properties x, y, z (float64 if any of them is
        ``double``, else float32) and every other scalar vertex property in ``fields`` in its own dtype
        (list properties of ``vertex`` are skipped). ``frame`` is ``"file"``: PLY carries no frame.

    Raises:
        FreespaceInputError: naming the file, for anything malformed: no ``ply`` magic, unknown format
            or type, no ``vertex`` element or no x/y/z, non-UTF-8 header, counts that do not match the payload
            (truncated, or extra rows/bytes), non-numeric or out-of-range ascii values.
    """
    p = cloud.check_file(path)
    with input_errors(p), open(p, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        fmt, elements, body = _parse_header(f.read(_MAX_HEADER), p)
        _check_room(elements, fmt, size - body, p)
        vertex = next(e for e in elements if e.name == "vertex")
        MAX_POINTS.check(vertex.count, p, "PLY vertex element")
        codes = {prop.name: prop.code for prop in vertex.properties}
        float64 = any(codes[c] == "f8" for c in "xyz")
        if fmt == "ascii":
            f.seek(body)
            points, fields = _read_ascii_body(f, elements, float64, p)
            return PointCloud(points=points, fields=fields, path=str(p))
        f.seek(0)
        data = f.read()
    columns = _read_binary_body(data, body, elements, "<" if fmt == "binary_little_endian" else ">", p)
    points = cloud.stack_xyz(columns["x"], columns["y"], columns["z"], float64)
    fields = {  # copies: never a view that keeps the whole file's bytes alive
        name: np.array(values, dtype=values.dtype.newbyteorder("="), order="C")
        for name, values in columns.items()
        if name not in ("x", "y", "z")
    }
    return PointCloud(points=points, fields=fields, path=str(p))


def _parse_header(data: bytes, path: os.PathLike[str]) -> tuple[str, list[_Element], int]:
    """Return (format, elements, offset of the first body byte)."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise FreespaceInputError("not a PLY file: the first line is not 'ply'", path)
    fmt: str | None = None
    elements: list[_Element] = []
    props: list[_Property] = []
    body = 0  # set at end_header: _header_lines raises when the header has none
    for line_no, line, tokens, end in _header_lines(data, path):
        key = tokens[0]
        if key in ("comment", "obj_info"):
            continue
        if key == "format":
            if fmt is not None:
                raise FreespaceInputError(f"PLY header line {line_no}: a second 'format' line", path)
            fmt = _parse_format(tokens, line, line_no, path)
        elif key == "element":
            if len(tokens) != 3 or not _COUNT.fullmatch(tokens[2]):
                raise FreespaceInputError(
                    f"PLY header line {line_no}: expected 'element <name> <count>', got {line!r}", path
                )
            if elements:
                elements[-1] = _close_element(elements[-1], props, path)
            if any(e.name == tokens[1] for e in elements):
                raise FreespaceInputError(f"PLY header declares element {tokens[1]!r} twice", path)
            elements.append(_Element(tokens[1], int(tokens[2]), ()))
            props = []
        elif key == "property":
            if not elements:
                raise FreespaceInputError(f"PLY header line {line_no}: 'property' before any 'element'", path)
            prop = _parse_property(tokens, line, line_no, path)
            if any(q.name == prop.name for q in props):
                raise FreespaceInputError(
                    f"PLY element {elements[-1].name!r} declares property {prop.name!r} twice", path
                )
            props.append(prop)
        elif key == "end_header":
            body = end
            break
        else:
            raise FreespaceInputError(f"PLY header line {line_no}: unknown keyword {key!r}", path)
    if fmt is None:
        raise FreespaceInputError("PLY header has no 'format' line", path)
    if not elements:
        raise FreespaceInputError("PLY header declares no elements", path)
    elements[-1] = _close_element(elements[-1], props, path)
    _check_vertex(elements, path)
    return fmt, elements, body


def _header_lines(data: bytes, path: os.PathLike[str]) -> Iterator[tuple[int, str, list[str], int]]:
    """The header's lines after the first that hold a token: (line number from 1, the line, its tokens, offset
    of the next line's first byte), until the caller stops at ``end_header``.

    Raises:
        FreespaceInputError: a line that is not UTF-8, or no line end within the header's bytes.
    """
    pos = 0
    line_no = 0
    while True:
        nl = data.find(b"\n", pos, _MAX_HEADER)
        if nl < 0:
            raise FreespaceInputError(
                f"PLY header has no 'end_header' line within the first {min(len(data), _MAX_HEADER)} bytes "
                "(truncated file?)",
                path,
            )
        raw = data[pos:nl]
        pos = nl + 1
        line_no += 1
        line, tokens = cloud.header_line(raw, line_no, path, "PLY")
        if line_no > 1 and tokens:
            yield line_no, line, tokens, pos


def _parse_format(tokens: list[str], line: str, line_no: int, path: os.PathLike[str]) -> str:
    """The format named by a ``format <ascii|binary_little_endian|binary_big_endian> 1.0`` line."""
    if len(tokens) != 3 or tokens[1] not in _FORMATS or tokens[2] not in ("1.0", "1"):
        raise FreespaceInputError(
            f"PLY header line {line_no}: expected 'format <{'|'.join(_FORMATS)}> 1.0', got {line!r}",
            path,
        )
    return tokens[1]


def _check_vertex(elements: list[_Element], path: os.PathLike[str]) -> None:
    """Refuse a header without a ``vertex`` element holding scalar properties x, y and z."""
    vertex = [e for e in elements if e.name == "vertex"]
    if not vertex:
        raise FreespaceInputError(
            f"PLY file has no 'vertex' element (elements: {', '.join(e.name for e in elements)})", path
        )
    scalar = {q.name for q in vertex[0].properties if q.count_code is None}
    missing = [c for c in "xyz" if c not in scalar]
    if missing:
        raise FreespaceInputError(
            f"PLY vertex element lacks scalar properties {', '.join(missing)} "
            f"(has {', '.join(q.name for q in vertex[0].properties)})",
            path,
        )


def _parse_property(tokens: list[str], line: str, line_no: int, path: os.PathLike[str]) -> _Property:
    if len(tokens) == 3 and tokens[1] != "list":
        code = PLY_TYPES.get(tokens[1])
        if code is None:
            raise FreespaceInputError(f"PLY header line {line_no}: unknown property type {tokens[1]!r}", path)
        return _Property(tokens[2], code)
    if len(tokens) == 5 and tokens[1] == "list":
        count_code, code = PLY_TYPES.get(tokens[2]), PLY_TYPES.get(tokens[3])
        if count_code is None or count_code[0] not in "iu":
            raise FreespaceInputError(
                f"PLY header line {line_no}: list count type must be an integer type, got {tokens[2]!r}", path
            )
        if code is None:
            raise FreespaceInputError(f"PLY header line {line_no}: unknown list item type {tokens[3]!r}", path)
        return _Property(tokens[4], code, count_code)
    raise FreespaceInputError(
        f"PLY header line {line_no}: expected 'property <type> <name>' or "
        f"'property list <count type> <item type> <name>', got {line!r}",
        path,
    )


def _close_element(element: _Element, props: list[_Property], path: os.PathLike[str]) -> _Element:
    if not props:
        raise FreespaceInputError(f"PLY element {element.name!r} has no properties", path)
    return _Element(element.name, element.count, tuple(props))


def _check_room(elements: list[_Element], fmt: str, remaining: int, path: os.PathLike[str]) -> None:
    """Refuse counts the file has no room for, before anything is read or allocated.

    Binary rows take their properties' bytes (list properties at least their count's); an ascii row at least
    two bytes (a digit and a line end): a count far past what the file holds is refused here, a row or two short
    is found (and named) by the parse.
    """
    left = remaining
    for element in elements:
        if fmt == "ascii":
            min_row = 2
        else:
            min_row = sum(np.dtype(q.count_code or q.code).itemsize for q in element.properties)
        needed = element.count * min_row
        if needed <= left:
            left -= needed
            continue
        if fmt == "ascii":
            raise FreespaceInputError(
                f"PLY element {element.name!r} declares {element.count} rows but the {remaining} bytes after the "
                f"header hold at most {remaining // min_row} (truncated file or wrong count)",
                path,
            )
        if element.has_lists:
            raise FreespaceInputError(
                f"PLY element {element.name!r} declares {element.count} rows of at least {min_row} bytes but only "
                f"{left} bytes remain (truncated file or wrong count)",
                path,
            )
        raise FreespaceInputError(
            f"PLY element {element.name!r} needs {needed} bytes ({element.count} rows of {min_row}) but only "
            f"{left} remain (truncated file or wrong count)",
            path,
        )


# --- binary -------------------------------------------------------------------------------------------------


def _read_binary_body(
    data: bytes, pos: int, elements: list[_Element], endian: str, path: os.PathLike[str]
) -> dict[str, np.ndarray]:
    columns: dict[str, np.ndarray] = {}
    for element in elements:
        keep = element.name == "vertex"
        if element.has_lists:
            values, pos = _binary_list_element(data, pos, element, endian, keep, path)
        else:
            dtype = np.dtype([(f"p{i}", endian + q.code) for i, q in enumerate(element.properties)])
            needed = element.count * dtype.itemsize
            if needed > len(data) - pos:
                raise FreespaceInputError(
                    f"PLY element {element.name!r} needs {needed} bytes ({element.count} rows of "
                    f"{dtype.itemsize}) but only {len(data) - pos} remain (truncated file or wrong count)",
                    path,
                )
            rows = np.frombuffer(data, dtype=dtype, count=element.count, offset=pos)
            pos += needed
            values = {q.name: rows[f"p{i}"] for i, q in enumerate(element.properties)} if keep else {}
        columns.update(values)
    cloud.check_trailing(data, pos, path, "last PLY element")
    return columns


def _binary_list_element(
    data: bytes, pos: int, element: _Element, endian: str, keep: bool, path: os.PathLike[str]
) -> tuple[dict[str, np.ndarray], int]:
    """Walk an element with list properties; returns its scalar columns (if ``keep``) and the end offset."""
    props = element.properties
    n = element.count
    remaining = len(data) - pos
    min_row = sum(np.dtype(q.count_code or q.code).itemsize for q in props)
    if n * min_row > remaining:
        raise FreespaceInputError(
            f"PLY element {element.name!r} declares {n} rows of at least {min_row} bytes but only "
            f"{remaining} bytes remain (truncated file or wrong count)",
            path,
        )
    if n == 0:
        return ({q.name: np.empty(0, q.code) for q in props if q.count_code is None} if keep else {}), pos
    # Fast path: every row has the list lengths of the first row (all triangles, say): one structured read.
    first = _walk_row(data, pos, props, endian, element, path)
    fields = []
    for i, q in enumerate(props):
        if q.count_code is None:
            fields.append((f"p{i}", endian + q.code))
        else:
            fields.append((f"c{i}", endian + q.count_code))
            fields.append((f"p{i}", endian + q.code, (first[i],)))
    row_size = sum(
        np.dtype(q.code).itemsize if q.count_code is None
        else np.dtype(q.count_code).itemsize + first[i] * np.dtype(q.code).itemsize
        for i, q in enumerate(props)
    )  # fmt: skip
    dtype = np.dtype(fields) if n * row_size <= remaining else None
    if dtype is not None:
        rows = np.frombuffer(data, dtype=dtype, count=n, offset=pos)
        if all(np.all(rows[f"c{i}"] == first[i]) for i, q in enumerate(props) if q.count_code is not None):
            columns = {q.name: rows[f"p{i}"] for i, q in enumerate(props) if q.count_code is None} if keep else {}
            return columns, pos + n * dtype.itemsize
    # Slow path: list lengths vary (mixed polygons); walk row by row, remembering where the scalars are.
    row_pos = pos
    scalar_offsets: list[list[int]] = [[] for _ in props]
    for _ in range(n):
        counts = _walk_row(data, row_pos, props, endian, element, path)
        offset = row_pos
        for i, q in enumerate(props):
            if q.count_code is None:
                if keep:
                    scalar_offsets[i].append(offset)
                offset += np.dtype(q.code).itemsize
            else:
                offset += np.dtype(q.count_code).itemsize + counts[i] * np.dtype(q.code).itemsize
        row_pos = offset
    columns = {}
    if keep:
        buf = np.frombuffer(data, dtype=np.uint8)
        for i, q in enumerate(props):
            if q.count_code is None:
                size = np.dtype(q.code).itemsize
                index = np.asarray(scalar_offsets[i], dtype=np.int64)[:, None] + np.arange(size)
                columns[q.name] = buf[index].reshape(-1).view(endian + q.code)
    return columns, row_pos


def _walk_row(
    data: bytes,
    pos: int,
    props: tuple[_Property, ...],
    endian: str,
    element: _Element,
    path: os.PathLike[str],
) -> list[int]:
    """List lengths of the row at ``pos`` (0 for scalar properties), bounds-checked against the file."""
    counts = []
    byteorder: Literal["little", "big"] = "little" if endian == "<" else "big"
    for q in props:
        if q.count_code is None:
            size = np.dtype(q.code).itemsize
            count = 0
        else:
            csize = np.dtype(q.count_code).itemsize
            if pos + csize > len(data):
                raise FreespaceInputError(f"PLY element {element.name!r} is truncated (inside a list count)", path)
            count = int.from_bytes(data[pos : pos + csize], byteorder, signed=q.count_code[0] == "i")
            if count < 0:
                raise FreespaceInputError(
                    f"PLY element {element.name!r} has a negative list length {count} for {q.name!r}", path
                )
            pos += csize
            size = count * np.dtype(q.code).itemsize
        if pos + size > len(data):
            raise FreespaceInputError(
                f"PLY element {element.name!r} is truncated (a row of {q.name!r} runs past the end of the file)",
                path,
            )
        pos += size
        counts.append(count)
    return counts


# --- ascii --------------------------------------------------------------------------------------------------


def _read_ascii_body(
    f: BinaryIO, elements: list[_Element], float64: bool, path: os.PathLike[str]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(points (N, 3), fields) of an ascii body, read in blocks of lines into arrays sized from the header."""
    lines = AsciiLines(f, path, "PLY ascii body")
    points = np.empty((0, 3), np.float64 if float64 else np.float32)
    fields: dict[str, np.ndarray] = {}
    for element in elements:
        first = lines.rows
        if element.name == "vertex":
            points, fields = _ascii_vertex(lines, element, float64, path)
        else:
            for _ in lines.take(element.count):
                pass
        got = lines.rows - first
        if got < element.count:
            raise FreespaceInputError(
                f"PLY element {element.name!r} declares {element.count} rows but only {got} data lines remain "
                "(truncated file or wrong count)",
                path,
            )
    extra = lines.rest()
    if extra:
        raise FreespaceInputError(f"{extra} data lines after the last PLY element (header counts too small?)", path)
    return points, fields


def _ascii_vertex(
    lines: AsciiLines, element: _Element, float64: bool, path: os.PathLike[str]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Parse the vertex rows block by block into points (N, 3) and scalar fields of their own dtypes."""
    n = element.count
    scalars = [q for q in element.properties if q.count_code is None]
    points = np.empty((n, 3), dtype=np.float64 if float64 else np.float32)
    fields = {q.name: np.empty(n, dtype=q.code) for q in scalars if q.name not in ("x", "y", "z")}
    targets = {**{axis: points[:, i] for i, axis in enumerate("xyz")}, **fields}
    row = 0
    for block in lines.take(n):
        if element.has_lists:
            table = _ascii_list_rows(block, row, element, path)
        else:

            def diagnose(k: int, tokens: list[bytes], row: int = row) -> None:
                _diagnose_row(tokens, row + k, len(element.properties), path)

            table = cloud.parse_block(block, np.float64, len(scalars), diagnose, path, "PLY ascii vertex data")
        for i, q in enumerate(scalars):
            targets[q.name][row : row + len(table)] = _cast_column(table[:, i], q.code, q.name, row, path)
        row += len(table)
    return points, fields


def _diagnose_row(tokens: list[bytes], row: int, expected: int, path: os.PathLike[str]) -> None:
    """Raise for a vertex row (0-based ``row``) with the wrong number of values or a non-numeric one."""
    if len(tokens) != expected:
        raise FreespaceInputError(f"PLY ascii vertex row {row + 1} has {len(tokens)} values, expected {expected}", path)
    for token in tokens:
        try:
            float(token)
        except ValueError:
            text = token[:40].decode("latin-1")
            raise FreespaceInputError(
                f"PLY ascii vertex data holds a non-numeric value {text!r} in vertex row {row + 1}", path
            ) from None


def _ascii_list_rows(block: bytes, first_row: int, element: _Element, path: os.PathLike[str]) -> np.ndarray:
    """(rows, scalar properties) float64 of vertex rows that hold list properties too (walked over)."""
    props = element.properties
    kept_rows = []
    for k, line in enumerate(block.split(b"\n")[:-1]):
        toks = line.split()
        kept, i = [], 0
        for q in props:
            if i >= len(toks):
                raise FreespaceInputError(f"PLY ascii vertex row {first_row + k + 1} is short", path)
            if q.count_code is None:
                kept.append(toks[i])
                i += 1
            else:
                count = _parse_int_token(toks[i].decode("latin-1"), path, first_row + k)
                i += 1 + count
        if i != len(toks):
            raise FreespaceInputError(
                f"PLY ascii vertex row {first_row + k + 1} has {len(toks)} values, its properties need {i}", path
            )
        kept_rows.append(kept)
    try:
        return np.array([[float(t) for t in r] for r in kept_rows], dtype=np.float64).reshape(len(kept_rows), -1)
    except ValueError as exc:
        raise FreespaceInputError("PLY ascii vertex data holds a non-numeric value", path) from exc


def _parse_int_token(token: str, path: os.PathLike[str], row: int) -> int:
    if not _COUNT.fullmatch(token):
        raise FreespaceInputError(f"PLY ascii row {row + 1}: list length {token!r} is not a count", path)
    return int(token)


def _cast_column(values: np.ndarray, code: str, name: str, first_row: int, path: os.PathLike[str]) -> np.ndarray:
    """float64 values parsed from ascii (vertex rows from ``first_row``, 0-based) -> the property's dtype,
    rejecting fractions and out-of-range ints."""
    dtype = np.dtype(code)
    if dtype.kind == "f":
        return values.astype(dtype)
    info = np.iinfo(dtype)
    bad = ~np.isfinite(values) | (values != np.trunc(values)) | (values < info.min) | (values > info.max)
    if bad.any():
        k = int(np.argmax(bad))
        raise FreespaceInputError(
            f"PLY ascii property {name!r} ({code}) holds {float(values[k])!r} in vertex row {first_row + k + 1}, "
            f"not an integer in [{info.min}, {info.max}]",
            path,
        )
    return values.astype(dtype)


# --- writer -------------------------------------------------------------------------------------------------


def write_ply(
    path: str | os.PathLike[str],
    points: np.ndarray,
    fields: dict[str, np.ndarray] | None = None,
    format: PlyFormat = "binary_little_endian",
) -> None:
    """Write a point cloud as a PLY file with one ``vertex`` element (atomically: never a half-written file).

    Args:
        path: output file.
        points: (N, 3) float32 or float64, metres; stored as ``float`` or ``double`` properties x, y, z.
        fields: extra per-vertex properties, name -> (N,) array of int8/uint8/int16/uint16/int32/uint32/
            float32/float64 (PLY has no 64-bit integers).
        format: ``binary_little_endian`` (default), ``binary_big_endian`` or ``ascii``. ascii floats are
            written as the shortest decimal that reads back to the same value: every format round-trips.
    """
    if format not in _FORMATS:
        raise FreespaceInputError(f"PLY format must be one of {', '.join(_FORMATS)}, got {format!r}")
    columns = cloud.writer_columns(points, fields, frozenset(_WRITE_NAMES), "PLY", allow_2d=False)
    lines = ["ply", f"format {format} 1.0", "comment written by freespace", f"element vertex {len(columns['x'])}"]
    for name, values in columns.items():
        lines.append(f"property {_WRITE_NAMES[values.dtype.str[1:]]} {name}")
    lines.append("end_header")
    header = ("\n".join(lines) + "\n").encode("ascii")
    if format == "ascii":
        body = cloud.ascii_rows(list(columns.values()))
    else:
        body = cloud.packed_rows(list(columns.values()), "<" if format == "binary_little_endian" else ">")
    with atomic_write(path) as tmp:
        tmp.write_bytes(header + body)


__all__ = ["PLY_TYPES", "read_ply", "write_ply"]
