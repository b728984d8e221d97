"""Helpers for the reader tests: every malformed file must raise FreespaceInputError naming the file."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from freespace.core.errors import FreespaceInputError

Rejects = Callable[..., str]


@pytest.fixture
def rejects() -> Rejects:
    """``rejects(reader, path, *fragments)``: assert ``reader(path)`` raises FreespaceInputError whose message
    names the file and contains each fragment (case-insensitive); returns the message."""

    def check(reader: Callable[[Path], object], path: Path, *fragments: str) -> str:
        with pytest.raises(FreespaceInputError) as info:
            reader(path)
        message = str(info.value)
        assert Path(path).name in message, message
        for fragment in fragments:
            assert fragment.lower() in message.lower(), message
        return message

    return check
