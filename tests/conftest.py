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


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch intra-op thread for a test module, restored afterwards: the shared CPU cores are busy, and
    thread hand-offs cost more than the tiny convolutions of the unit tests. Use it with
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def road_sim(tmp_path_factory) -> Path:
    """Four simulated 64 x 48 road frames (three train, one val) with depth maps and calibrations, written once for
    the session: read it, copy it to change it."""
    import dataclasses

    from freespace.synth.road_dataset import DATASET_CONFIG, generate_road_dataset

    config = dataclasses.replace(DATASET_CONFIG, width=64, height=48)
    return generate_road_dataset(tmp_path_factory.mktemp("sim"), n=4, seed=1, config=config, progress=False)
