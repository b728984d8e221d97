"""Ctrl-C stops every long-running command within :data:`BOUND_S`, workers included, and leaves no partial output
(docs/reliability.md, "Signals").

Each command runs in a process group of its own and gets SIGINT (or SIGTERM) there, as a terminal's Ctrl-C (a
``docker stop``) reaches a command and its workers together, once it is at work; the test times the exit from the
signal, then checks the exit code (130, 143), the one line on stderr, that no process of the group is left, and
that no temporary file or half-made output is.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _faults import popen_cli, temporary_files
from _helpers import TINY_DEEPLAB_TOML, every_command_runs
from freespace.cli import main

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")

#: Seconds from the signal to the command's exit. Measured on 2 shared cores (AMD EPYC): 0.15-0.55 s for every
#: command below; 0.7-2.1 s while the interpreter's teardown still collected torch's heap (before
#: ``freespace.cli.program`` froze it), and 3-8 s for `barn generate --workers 2` while its workers were waited for.
BOUND_S = 2.0
#: Seconds of work before the signal (after the workers are up, for the commands that have them).
AT_WORK_S = 1.0


def _group(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            found.append(int(entry.name))
    return found


def _workers(pid: int) -> list[int]:
    return [p for p in _group(pid) if p != pid]


@pytest.fixture(scope="module")
def work(tmp_path_factory, road_sim) -> dict[str, Path]:
    """Inputs of a few seconds' work for each command: a barn data set and a run trained on it, a road data set,
    a folder of 200 road frames, a folder of 200 clouds, a tiny segmenter config."""
    root = tmp_path_factory.mktemp("signals")
    barn = root / "barn"
    assert main(["barn", "generate", "--per-class", "12", "--seed", "3", "--out", str(barn)]) == 0
    run = root / "run"
    argv = ["collision", "train", "--model", "cgmnet", "--epochs", "1", "--hidden", "8", "--data", str(barn)]
    assert main([*argv, "--out", str(run)]) == 0
    frames = root / "frames"
    frames.mkdir()
    image = next((road_sim / "images" / "100k" / "train").glob("*.jpg"))
    for i in range(200):
        shutil.copy(image, frames / f"f{i:03d}.jpg")
    clouds = root / "clouds"
    clouds.mkdir()
    pts = np.random.default_rng(0).uniform([-0.7, -0.4, 0.2], [0.7, 0.4, 1.9], (3000, 3)).astype("<f4")
    header = b"ply\nformat binary_little_endian 1.0\nelement vertex 3000\n"
    header += b"property float x\nproperty float y\nproperty float z\nend_header\n"
    for i in range(200):
        (clouds / f"c{i:03d}.ply").write_bytes(header + pts.tobytes())
    config = root / "tiny.toml"
    config.write_text("batch_size = 2\n" + TINY_DEEPLAB_TOML)
    calib = road_sim / "calib" / "train" / f"{image.stem}.json"
    return {"barn": barn, "run": run, "roads": road_sim, "frames": frames, "calib": calib, "clouds": clouds,
            "config": config}  # fmt: skip


#: (id, argv with O for the output and {name} for an input of :func:`work`, worker processes it starts)
COMMANDS = [
    ("barn generate --workers 2", ["barn", "generate", "--per-class", "300", "--seed", "5", "--workers", "2",
        "--out", "O"], 2),
    ("drive generate --workers 2", ["drive", "generate", "--n", "300", "--workers", "2", "--out", "O"], 2),
    ("collision train", ["collision", "train", "--model", "cgmnet", "--epochs", "500", "--threads", "1", "--data",
        "{barn}", "--out", "O"], 0),
    ("drive train --workers 2", ["drive", "train", "--config", "{config}", "--data", "{roads}", "--iterations",
        "100000", "--workers", "2", "--threads", "1", "--out", "O"], 2),
    ("drive measure", ["drive", "measure", "{frames}", "--calib", "{calib}", "--threads", "1", "--out", "O"], 0),
    ("cgm build", ["cgm", "build", "{clouds}", "--plot", "--out", "O"], 0),
    # 40 checkpoints: the signal lands while they are scored (about 0.13 s each), not in the report's figures
    ("collision eval", ["collision", "eval", "--checkpoint", *["{run}"] * 40, "--data", "{barn}", "--split", "all",
        "--report", "O"], 0),
]  # fmt: skip


def _start(template: list[str], work: dict[str, Path], out: Path, workers: int):
    names = {k: str(v) for k, v in work.items()}
    proc = popen_cli([str(out) if a == "O" else a.format(**names) for a in template])
    end = time.monotonic() + 90
    while workers and len(_workers(proc.pid)) < workers and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(AT_WORK_S if workers else 2.5)
    assert proc.poll() is None, f"the command ended before the signal: {proc.communicate()[1][-2000:]}"
    return proc


def _stop(proc, signum: int) -> tuple[float, str]:
    """Send ``signum`` to the command's process group; (seconds until it exited, its stderr)."""
    seen = _workers(proc.pid)
    start = time.monotonic()
    os.killpg(proc.pid, signum)
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    elapsed = time.monotonic() - start
    deadline = time.monotonic() + 1.0  # a worker killed just now may still be on its way out
    while _group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = _group(proc.pid)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert left == [], f"processes left behind: {left} (workers seen: {seen})"
    return elapsed, err


def _no_partial_output(out: Path) -> None:
    """Nothing half-made: no temporary file or staged folder anywhere near ``out``; a data set or report is not
    there at all; a training run is there only whole (a checkpoint, marked unfinished, that --resume takes up);
    per-input outputs only as complete files."""
    assert temporary_files(out.parent) == []
    if not out.exists():
        return
    names = {p.name for p in out.iterdir()}
    if "model.json" in names or "unfinished.json" in names:
        assert {"model.json", "model.safetensors", "unfinished.json"} <= names, names
    else:
        assert not (out / "card.json").exists()
        assert all(p.stat().st_size > 0 for p in out.iterdir())


#: How a command ends on each stop signal: (exit status, its last line's word, the signal's name in messages).
STOPS = {signal.SIGINT: (130, "interrupted", "Ctrl-C"), signal.SIGTERM: (143, "terminated", "SIGTERM")}


def _stops_cleanly(template: list[str], work: dict[str, Path], out: Path, workers: int, signum: int) -> None:
    """Start the command, send ``signum`` once it is at work, and check that it ends as :data:`STOPS` says,
    within :data:`BOUND_S`, without a traceback or a partial output in ``out``."""
    code, word, name = STOPS[signum]
    proc = _start(template, work, out, workers)
    elapsed, err = _stop(proc, signum)
    assert proc.returncode == code, err[-3000:]
    assert err.rstrip().endswith(f"freespace: error: {word}") and "Traceback" not in err, err[-3000:]
    assert elapsed < BOUND_S, f"{elapsed:.2f} s from {name} to exit"
    _no_partial_output(out)


@pytest.mark.parametrize(("template", "workers"), [c[1:] for c in COMMANDS], ids=[c[0] for c in COMMANDS])
def test_ctrl_c_stops_the_command_and_its_workers_quickly(work, tmp_path, template, workers):
    _stops_cleanly(template, work, tmp_path / "out", workers, signal.SIGINT)


@pytest.mark.parametrize(("template", "workers"), [COMMANDS[0][1:], COMMANDS[3][1:]], ids=["pool", "DataLoader"])
def test_sigterm_to_the_whole_group_stops_it_cleanly(work, tmp_path, template, workers):
    """SIGTERM to the command and its workers at once (``docker stop``, systemd): the workers leave it to the
    parent, which exits 143 instead of reporting a dead worker."""
    _stops_cleanly(template, work, tmp_path / "out", workers, signal.SIGTERM)


def test_a_ctrl_c_swallowed_by_a_finalizer_still_stops_the_command(monkeypatch, capsys):
    """Ctrl-C landing while the garbage collector runs a ``__del__`` is "ignored" by Python (printed, lost): the
    command line delivers it again and the command stops with 130, without the ignored traceback."""

    class Finalized:
        def __del__(self):
            raise KeyboardInterrupt  # as the signal handler does when Ctrl-C comes during a finalizer

    def run(args):
        Finalized()  # dropped at once: its __del__ raises, and Python ignores that
        end = time.monotonic() + 5
        while time.monotonic() < end:
            time.sleep(0.01)
        raise AssertionError("the Ctrl-C was lost")

    every_command_runs(monkeypatch, run)
    # Python's Ctrl-C handler, as the program has it (a test run started in the background has SIGINT ignored,
    # and a signal delivered again to an ignored handler does nothing)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert main(["cgm", "info", "x.cgm.npz"]) == 130
    finally:
        signal.signal(signal.SIGINT, previous)
    assert capsys.readouterr().err == "freespace: error: interrupted\n"


def test_a_ctrl_c_inside_code_run_from_a_string_still_exits_130(tmp_path):
    """A Ctrl-C that lands in code made from a string (``exec(text)``: dataclasses, namedtuple; torch imports
    hundreds lazily) is caught and reported as any other, and ``python -m freespace`` exits 130: CPython's note of
    an unhandled KeyboardInterrupt, left by that ``exec``, would otherwise kill the process with SIGINT at exit."""
    (tmp_path / "ctrl_c_in_exec.py").write_text(
        "import sys\n"
        "import freespace.cli as cli\n"
        "def run(argv):\n"
        "    exec('raise KeyboardInterrupt')\n"
        "cli._run = run\n"
        "sys.exit(cli.main(['cgm', 'info', 'x.cgm.npz']))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-m", "ctrl_c_in_exec"], env=env, capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert (done.returncode, done.stderr) == (130, "freespace: error: interrupted\n")


def _run_with_handlers(monkeypatch, run) -> int:
    """``main`` with ``run`` as every command's run, under Python's own Ctrl-C handler (as the program has it)."""
    every_command_runs(monkeypatch, run)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return main(["cgm", "info", "x.cgm.npz"])
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["Ctrl-C", "SIGTERM"])
def test_a_stop_signal_during_an_import_waits_for_the_import_to_end(monkeypatch, tmp_path, capsys, signum):
    """A stop signal that comes while a module is being imported is raised once the import is over, not inside it:
    inside torch's C++ start-up (which calls Python back) the exception aborted the process (status -6)."""
    name = f"slow_import_{signum}"
    (tmp_path / f"{name}.py").write_text(
        "import os, signal, time\n"
        f"os.kill(os.getpid(), {int(signum)})\n"
        "end = time.monotonic() + 0.3\n"
        "while time.monotonic() < end:\n"
        "    pass\n"
        "COMPLETE = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, name, raising=False)

    def run(args):
        __import__(name)
        time.sleep(5)
        raise AssertionError("the signal was lost")

    code, word = STOPS[signum][:2]
    assert _run_with_handlers(monkeypatch, run) == code
    assert sys.modules[name].COMPLETE  # the import ran to its end
    assert capsys.readouterr().err == f"freespace: error: {word}\n"


def test_a_stop_signal_in_a_deferred_section_is_raised_after_it(monkeypatch, capsys):
    """A section that starts worker processes (:func:`deferred_signals`) is not cut: Ctrl-C is raised after it."""
    from freespace.core.signals import deferred_signals

    done = []

    def run(args):
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.3)
            done.append(True)
        time.sleep(5)
        raise AssertionError("the Ctrl-C was lost")

    assert _run_with_handlers(monkeypatch, run) == 130
    assert done == [True]
    assert capsys.readouterr().err == "freespace: error: interrupted\n"


def test_a_stop_signal_still_waiting_when_the_command_ends_is_raised(monkeypatch, capsys):
    """A signal that came in a deferred section the command's last moment closed still stops it (143, not 0)."""
    from freespace.core.signals import deferred_signals

    def run(args):
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
        return 0

    assert _run_with_handlers(monkeypatch, run) == 143
    assert capsys.readouterr().err == "freespace: error: terminated\n"


def test_a_section_that_never_ends_does_not_hold_a_stop_signal_for_ever(monkeypatch, capsys):
    """After :data:`MAX_DEFER_S` the signal is raised wherever the program is: a stuck section cannot make Ctrl-C
    hang."""
    from freespace.core import signals

    monkeypatch.setattr(signals, "MAX_DEFER_S", 0.2)

    def run(args):
        with signals.deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            end = time.monotonic() + 5
            while time.monotonic() < end:
                time.sleep(0.01)
        raise AssertionError("the Ctrl-C waited for the whole section")

    start = time.monotonic()
    assert _run_with_handlers(monkeypatch, run) == 130
    assert time.monotonic() - start < 3
    assert capsys.readouterr().err == "freespace: error: interrupted\n"


def test_the_handlers_are_put_back_after_a_command(monkeypatch):
    """main leaves SIGINT's and SIGTERM's handlers and the unraisable hook as it found them, an ignored Ctrl-C
    (a program started in the background) included."""

    def run(args):
        return 0

    every_command_runs(monkeypatch, run)
    before = signal.getsignal(signal.SIGTERM), sys.unraisablehook
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert main(["cgm", "info", "x.cgm.npz"]) == 0
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    assert (signal.getsignal(signal.SIGTERM), sys.unraisablehook) == before
