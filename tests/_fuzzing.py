"""Damaged versions of valid files for the fuzz tests of the loaders (tests/io/test_settings_fuzz.py,
tests/models/test_checkpoint_fuzz.py), and the two profiles every fuzz test runs with.

Damage: a node of the parsed file replaced by any JSON value (NaN, infinities, integers of 400 digits, strings,
tables, lists), a key removed or added, a node wrapped in up to 5,000 levels of brackets (:func:`damaged_text`);
bytes deleted, inserted or changed, or the file cut short (:func:`damaged_bytes`).

Profiles: the fast one (``test_<name>``, a few derandomised examples each) runs in every test run; the long one
(``test_<name>_long``, marker ``fuzz``, 1500 random examples each, or ``FREESPACE_FUZZ_EXAMPLES``) runs with
``-m fuzz`` or ``FREESPACE_FUZZ=long``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from freespace.core.errors import FreespaceError

LONG = os.environ.get("FREESPACE_FUZZ") == "long"
_COMMON = {"deadline": None, "database": None, "suppress_health_check": list(HealthCheck), "print_blob": True}
FAST = settings(max_examples=12, derandomize=True, **_COMMON)
LONG_PROFILE = settings(max_examples=int(os.environ.get("FREESPACE_FUZZ_EXAMPLES", "1500")), **_COMMON)
NEST = "\x00nest\x00"


def fuzz(*fixtures: str, **strategies: Any) -> Callable[[Callable], tuple[Callable, Callable]]:
    """The fast test of a property and its long test (marker ``fuzz``, skipped unless selected); ``fixtures``:
    the pytest fixtures the property takes beside the drawn arguments."""

    def make(prop: Callable) -> tuple[Callable, Callable]:
        fast = FAST(given(**strategies)(prop))
        long_run = LONG_PROFILE(given(**strategies)(prop))

        @pytest.mark.fuzz
        def long(request: pytest.FixtureRequest) -> None:
            if not (LONG or "fuzz" in (request.config.getoption("markexpr") or "")):
                pytest.skip("the long fuzz profile: run with -m fuzz or FREESPACE_FUZZ=long")
            long_run(**{name: request.getfixturevalue(name) for name in fixtures})

        return fast, long

    return make


# --------------------------------------------------------------------------------------------------- damage

LEAVES = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.sampled_from([10**400, -(10**400), 2**63, 2**63 - 1, 0, -1, 1])
    | st.floats()  # NaN and infinities included
    | st.sampled_from([1e-300, 1e300, 1e-4, 0.0, -0.0, 0.5])
    | st.text(max_size=12)
)
JSON_VALUES = st.recursive(
    LEAVES, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=10), c, max_size=4), max_leaves=10
)


def _nodes(doc: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _nodes(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _nodes(v, (*path, i))
    return out


def _set(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


def damaged_text(data: st.DataObject, seed: Any) -> str:
    """A JSON text of ``seed`` after one or two random damages (module docstring)."""
    doc = json.loads(json.dumps(seed))
    for _ in range(data.draw(st.integers(1, 2), label="damages")):
        kind = data.draw(st.sampled_from(["replace", "delete", "add", "nest"]), label="kind")
        paths = _nodes(doc)
        path = data.draw(st.sampled_from(paths), label="path")
        if kind == "replace":
            doc = _set(doc, path, data.draw(JSON_VALUES, label="value"))
        elif kind == "nest":
            doc = _set(doc, path, NEST)
        else:
            tables = [p for p in paths if isinstance(_get(doc, p), dict)]
            if not tables:
                continue
            where = _get(doc, data.draw(st.sampled_from(tables), label="table"))
            if kind == "delete" and where:
                del where[data.draw(st.sampled_from(sorted(where)), label="key")]
            elif kind == "add":
                where[data.draw(st.text(max_size=10), label="new key")] = data.draw(JSON_VALUES, label="new value")
    text = json.dumps(doc, allow_nan=True)
    depth = data.draw(st.sampled_from([1, 31, 33, 1000, 5000]), label="depth")
    return text.replace(json.dumps(NEST), "[" * depth + "1" + "]" * depth)


def _get(doc: Any, path: tuple) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def damaged_bytes(data: st.DataObject, seed: bytes) -> bytes:
    """``seed`` with a few bytes deleted, inserted or changed, or cut short."""
    out = bytearray(seed)
    for _ in range(data.draw(st.integers(1, 4), label="edits")):
        if not out:
            break
        i = data.draw(st.integers(0, len(out) - 1), label="at")
        kind = data.draw(st.sampled_from(["delete", "insert", "change", "cut"]), label="edit")
        byte = data.draw(st.sampled_from([*b'[]{}"\\,:=.-e0 \n\x00\xff', data.draw(st.integers(0, 255))]))
        if kind == "delete":
            del out[i]
        elif kind == "insert":
            out.insert(i, byte)
        elif kind == "change":
            out[i] = byte
        else:
            del out[i:]
    return bytes(out)


def refused_or_read(read: Callable[[], object], *paths: Path) -> None:
    """``read()`` either returns or raises a FreespaceError of one line that names one of ``paths``; any other
    exception fails the test."""
    try:
        read()
    except FreespaceError as exc:
        message = str(exc)
        assert "\n" not in message, message
        assert any(p.name in message for p in paths), message
