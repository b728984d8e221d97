"""The stream runner: stages in threads give what one frame at a time gives, in order; an error anywhere stops the
stream and reaches the caller; the summary counts frames and stage times."""

from __future__ import annotations

import threading

import pytest

from freespace.core.errors import FreespaceInputError
from freespace.predict.stream import StreamSummary, run_stages


def _numbers(n: int, closed: list[bool], fail_at: int | None = None):
    try:
        for i in range(n):
            if i == fail_at:
                raise FreespaceInputError(f"frame {i} is broken", "clip.mp4")
            yield i
    finally:
        closed.append(True)


@pytest.mark.parametrize("pipeline", [True, False])
def test_stages_run_in_order_and_give_the_same_results(pipeline: bool) -> None:
    seen: list[tuple[int, int]] = []
    threads: set[str] = set()

    def square(i: int, times) -> tuple[int, int]:
        with times.stage("square"):
            threads.add(threading.current_thread().name)
            return i, i * i

    def keep(item: tuple[int, int], times) -> None:
        seen.append(item)

    closed: list[bool] = []
    summary = run_stages(_numbers(50, closed), [square, keep], source="numbers", pipeline=pipeline)
    assert seen == [(i, i * i) for i in range(50)] and closed == [True]
    assert summary.frames == 50 and summary.source == "numbers" and set(summary.stage_s) == {"decode", "square"}
    assert (threading.main_thread().name in threads) is not pipeline  # the stages ran in threads of their own


@pytest.mark.parametrize("pipeline", [True, False])
def test_an_error_in_a_stage_stops_the_stream(pipeline: bool) -> None:
    closed: list[bool] = []
    done: list[int] = []

    def fail_at_7(i: int, times) -> int:
        if i == 7:
            raise FreespaceInputError("cannot measure frame 7")
        return i

    with pytest.raises(FreespaceInputError, match="frame 7"):
        run_stages(_numbers(1000, closed), [fail_at_7, lambda i, t: done.append(i)], pipeline=pipeline)
    assert closed == [True] and done == list(range(7))  # nothing after the broken frame reached the end


@pytest.mark.parametrize("pipeline", [True, False])
def test_an_error_while_reading_reaches_the_caller(pipeline: bool) -> None:
    closed: list[bool] = []
    done: list[int] = []
    with pytest.raises(FreespaceInputError, match="frame 3 is broken"):
        run_stages(_numbers(10, closed, fail_at=3), [lambda i, t: done.append(i)], pipeline=pipeline)
    assert done == [0, 1, 2] and closed == [True]


def test_summary_text_and_rates() -> None:
    s = StreamSummary("clip.mp4", 20, 2.0, 3.0, {"decode": 0.1, "segment": 1.0})
    assert s.fps == 10.0
    assert s.to_text() == "clip.mp4: 20 frames in 2.0 s, 10.0 frames/s"
    assert s.stages_text() == "decode 5.0, segment 50.0 ms a frame"
    assert s.to_dict()["cpu_ms_per_frame"] == 150.0 and s.to_dict()["stage_ms_per_frame"]["segment"] == 50.0
    empty = StreamSummary("x", 0, 0.0)
    assert empty.fps == 0.0 and empty.stages_text() == "" and "0 frames" in empty.to_text()
    assert StreamSummary("x", 1, 1.0).to_text() == "x: 1 frame in 1.0 s, 1.0 frames/s"
