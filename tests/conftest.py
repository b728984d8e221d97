"""Fixtures shared by the whole test tree."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: The real sample data lives beside the repository, in ``../shared/data`` (never copied into it).
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data``: skips when absent, fails when env ``CI`` is set (it must be there)."""
    if not SHARED_DATA.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but the shared sample data folder {SHARED_DATA} is missing")
        pytest.skip(f"shared sample data not found at {SHARED_DATA}")
    return SHARED_DATA
