"""Fixtures of the command-line tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from _helpers import write_config


@pytest.fixture(scope="module")
def config(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test module's tiny training config (its ``TINY_TOML`` text) as a settings file, written once a module."""
    return write_config(tmp_path_factory, request.module.TINY_TOML)
