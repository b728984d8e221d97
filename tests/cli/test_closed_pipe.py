"""`freespace ... --json | head`: a reader that goes away ends the command quietly (exit 141, as SIGPIPE would)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from freespace.grid import GridSpec, collision_grid_map, save_cgm


def _closed_after_one_line(argv: list[str]) -> tuple[int, str]:
    """Run ``python -m freespace argv``, read one line of its stdout, close the pipe; (exit code, stderr)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "freespace", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    return proc.wait(timeout=120), err


def test_json_into_a_closed_pipe_ends_quietly(tmp_path):
    spec = GridSpec()
    points = np.random.default_rng(0).uniform([-0.7, -0.4, 0.2], [0.7, 0.4, 1.9], (500, 3))
    path = save_cgm(tmp_path / "a.cgm.npz", collision_grid_map(points, spec), spec)
    # 2000 JSON lines (about 1 MB) cannot all sit in the pipe's buffer: the writes after the close fail
    code, err = _closed_after_one_line(["cgm", "info", "--json", *[str(path)] * 2000])
    assert code == 141 and err == ""
