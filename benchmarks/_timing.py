"""Timing helper of the benchmark scripts (run from any folder: `python benchmarks/bench_x.py`)."""

from __future__ import annotations

import statistics
import time


def best_of(fn, repeat: int) -> tuple[float, float, object]:  # noqa: ANN001
    """(best, median) wall seconds of `repeat` calls of fn() and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), out
