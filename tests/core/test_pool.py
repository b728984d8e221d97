"""Worker processes end with their parent (freespace.core.pool), and SIGTERM stops a command cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from freespace.core.errors import FreespaceError
from freespace.core.pool import map_jobs, optional_pool, process_pool


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped, counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text() if (task / "children").exists() else ""
        found += [int(c) for c in text.split()]
    return found


def _wait_gone(pids: list[int], timeout_s: float = 10.0) -> list[int]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def test_pool_runs_work():
    with process_pool(2) as pool:
        assert list(pool.map(abs, [-1, -2, 3])) == [1, 2, 3]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_workers_end_when_the_parent_dies_without_shutting_down(tmp_path):
    """The parent ends abruptly (os._exit: like SIGKILL, no cleanup at all); its workers must not stay behind."""
    script = textwrap.dedent(
        """
        import os
        from freespace.core.pool import process_pool
        if __name__ == "__main__":
            pool = process_pool(2)
            futures = [pool.submit(os.getpid) for _ in range(8)]
            pids = sorted({f.result() for f in futures})
            print(" ".join(map(str, pids)), flush=True)
            os._exit(0)
        """
    )
    path = tmp_path / "die.py"
    path.write_text(script)
    out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=60, check=True)
    pids = [int(p) for p in out.stdout.split()]
    assert pids and os.getpid() not in pids
    assert _wait_gone(pids) == []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize(
    ("signum", "code", "line"), [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_signal_stops_a_generation_cleanly(tmp_path, signum, code, line):
    """SIGTERM (or Ctrl-C's SIGINT) to `barn generate --workers 2`: exit 143 (130) with one line, no card, no
    temporary file, no worker left."""
    out = tmp_path / "barn"
    cmd = [sys.executable, "-m", "freespace", "barn", "generate", "--per-class", "300", "--out", str(out)]
    # A shell that starts a command in the background (`cmd &` without job control, as CI scripts may) leaves
    # SIGINT ignored, and an ignored signal stays ignored across exec: give the command the default disposition,
    # as a terminal's foreground job has, or it never sees the Ctrl-C this test sends.
    proc = subprocess.Popen(
        [*cmd, "--seed", "1", "--workers", "2"],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        end = time.monotonic() + 60
        workers: list[int] = []
        while time.monotonic() < end and len(workers) < 2 and proc.poll() is None:
            time.sleep(0.2)
            workers = [c for c in _children(proc.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text()]
        assert proc.poll() is None, "the generation ended before it could be stopped"
        time.sleep(1.0)  # the workers are making frames
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code
    assert f"freespace: error: {line}" in err and "Traceback" not in err
    assert not (out / "card.json").exists()
    assert not [p for p in out.rglob(".*") if p.is_file()]  # atomic_write's temporary names start with "."
    assert _wait_gone(workers) == []


def _square(x: int) -> int:
    return x * x


def _die(x: int) -> int:
    os._exit(3)


def test_map_jobs_in_order_here_and_in_workers():
    with optional_pool(1) as none:
        assert none is None
        assert list(map_jobs(none, _square, [3, 1, 2])) == [9, 1, 4]
    with optional_pool(2) as pool:
        assert pool is not None
        assert list(map_jobs(pool, _square, range(5), chunksize=2)) == [0, 1, 4, 9, 16]


def test_map_jobs_names_a_dead_worker():
    with optional_pool(2) as pool, pytest.raises(FreespaceError, match="worker process died"):
        list(map_jobs(pool, _die, [1, 2]))


def _dispositions(_: int) -> tuple[bool, bool, bool]:
    """(SIGINT ignored, SIGTERM ignored, neither blocked) in a worker."""
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    return (
        signal.getsignal(signal.SIGINT) == signal.SIG_IGN,
        signal.getsignal(signal.SIGTERM) == signal.SIG_IGN,
        not ({signal.SIGINT, signal.SIGTERM} & blocked),
    )


def test_workers_leave_sigint_and_sigterm_to_the_parent():
    with process_pool(2) as pool:
        assert set(pool.map(_dispositions, range(4))) == {(True, True, True)}
    assert not {signal.SIGINT, signal.SIGTERM} & signal.pthread_sigmask(signal.SIG_BLOCK, set())  # restored here


def _sleep(seconds: float) -> int:
    time.sleep(seconds)
    return os.getpid()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_an_error_in_the_block_kills_busy_workers_instead_of_waiting():
    """Ctrl-C (any exception) while workers are busy on long jobs: the block ends at once and they are gone."""
    with pytest.raises(KeyboardInterrupt), optional_pool(2) as pool:
        busy = [pool.submit(_sleep, 60) for _ in range(2)]
        time.sleep(0.5)
        pids = list(pool._processes)  # every worker, busy on a minute's job
        assert len(pids) == 2 and not any(f.done() for f in busy)
        start = time.monotonic()
        raise KeyboardInterrupt
    assert time.monotonic() - start < 2.5
    assert _wait_gone(pids, 2.0) == []


_BIG_RESULTS = textwrap.dedent(
    """
    import sys, time
    from freespace.core.pool import process_pool

    def big(i):
        return b"x" * 4_000_000  # a chunk of frames: more than a pipe holds, so written in parts

    if __name__ == "__main__":
        for delay in (0.4, 0.7, 1.0):
            pool = process_pool(2)
            futures = [pool.submit(big, i) for i in range(100)]
            time.sleep(delay)
            start = time.monotonic()
            pool.terminate()
            print(f"{time.monotonic() - start:.2f}", flush=True)
    """
)


def test_killing_workers_that_write_large_results_does_not_hang(tmp_path):
    """Workers killed while they write a result of megabytes (often, with such results): the pool's manager thread
    would read the rest of it for ever and terminate() wait for that thread (a Ctrl-C or SIGTERM to `barn generate
    --workers 2` that never exited)."""
    script = tmp_path / "big_results.py"
    script.write_text(_BIG_RESULTS)
    src = str(Path(__file__).resolve().parents[2] / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [src, os.environ.get("PYTHONPATH")]))}
    try:
        done = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=60,
                              start_new_session=True)  # fmt: skip
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"terminate() hung: {exc.stdout!r}") from None
    assert done.returncode == 0, done.stderr[-2000:]
    assert len(done.stdout.split()) == 3 and all(float(t) < 10 for t in done.stdout.split()), done.stdout
