"""What the forward-speed benchmarks share: their command line's timing options and timed forwards.

Imported by the scripts beside it (``python benchmarks/bench_cgmnet.py`` puts this folder on ``sys.path``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch


def timing_parser(
    doc: str,
    threads: int,
    iters: int,
    warmup: int,
    *,
    threads_help: str | None = None,
    iters_help: str = "timed forwards per variant",
    warmup_help: str = "untimed forwards first",
) -> argparse.ArgumentParser:
    """A benchmark's parser, described by the first line of its docstring ``doc``, with ``--threads`` (torch's
    intra-op threads; ``threads_help`` defaults to saying so and its default), ``--iters`` and ``--warmup``
    (forwards timed, and untimed before them) defaulting to ``threads``, ``iters`` and ``warmup``."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument(
        "--threads", type=int, default=threads, help=threads_help or f"torch intra-op threads (default {threads})"
    )
    parser.add_argument("--iters", type=int, default=iters, help=iters_help)
    parser.add_argument("--warmup", type=int, default=warmup, help=warmup_help)
    return parser


def forward_times_ms(fn: Callable[[torch.Tensor], object], x: torch.Tensor, iters: int, warmup: int) -> list[float]:
    """Milliseconds of each of ``iters`` calls ``fn(x)`` after ``warmup`` untimed ones, under
    ``torch.inference_mode``."""
    with torch.inference_mode():
        for _ in range(warmup):
            fn(x)
        out = []
        for _ in range(iters):
            t0 = time.perf_counter_ns()
            fn(x)
            out.append((time.perf_counter_ns() - t0) / 1e6)
    return out


def median_p10_p90(ms: list[float]) -> tuple[float, float, float]:
    """(median, 10th, 90th percentile) of timings ``ms``; all three the one timing when there is only one."""
    q = statistics.quantiles(ms, n=10) if len(ms) > 1 else [ms[0]] * 9
    return statistics.median(ms), q[0], q[-1]
