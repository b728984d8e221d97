"""DataLoader workers are clipped to the CPUs this process may use, with one line saying so."""

from __future__ import annotations

import pytest

from freespace.core import pool
from freespace.train.segmentation import loader_workers


@pytest.mark.parametrize(("asked", "cpus", "used", "notes"), [(4, 2, 2, 1), (2, 2, 2, 0), (1, 8, 1, 0), (0, 1, 0, 0)])
def test_workers_at_most_one_per_cpu(monkeypatch, asked, cpus, used, notes):
    monkeypatch.setattr(pool, "usable_cpus", lambda: cpus)
    lines: list[str] = []
    assert loader_workers(asked, lines.append) == used
    assert len(lines) == notes
    if notes:
        assert lines[0] == f"note: {asked} DataLoader workers asked for, {cpus} CPUs available: using {cpus}"
    assert loader_workers(asked, None) == used  # silent without a log


def test_usable_cpus_is_the_affinity_mask():
    import os

    expected = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert pool.usable_cpus() == max(1, expected or 1)
