"""Timing helpers of the benchmark: best-of-k per-call times, measured side by side.

Per-call figures are the MINIMUM over k repeats of (loop time / calls), as timeit recommends:
on a shared 2-core machine noise only ever adds time, so the minimum is the most repeatable
estimate of the code's own cost. Ours and the anchor are measured in alternating repeats so a
load change on the machine hits both.
"""

from __future__ import annotations

import gc
import time
import timeit
from collections.abc import Callable
from typing import Any


def calibrate(timer: timeit.Timer, budget: float) -> int:
    """Number of calls such that one repeat takes about ``budget`` seconds."""
    number = 1
    while True:
        elapsed = timer.timeit(number)
        if elapsed >= budget / 10 or number >= 10 ** 8:
            return max(1, int(number * budget / max(elapsed, 1e-9)))
        number *= 10


def make_timer(stmt: str, namespace: dict[str, Any]) -> timeit.Timer:
    return timeit.Timer(stmt, globals=dict(namespace))


def side_by_side(timers: dict[str, timeit.Timer], repeats: int = 5,
                 budget: float = 0.04) -> dict[str, float]:
    """Best per-call time (s) of each timer, the timers interleaved repeat by repeat."""
    numbers = {name: calibrate(t, budget) for name, t in timers.items()}
    best = {name: float('inf') for name in timers}
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            for name, t in timers.items():
                n = numbers[name]
                best[name] = min(best[name], t.timeit(n) / n)
    finally:
        if gc_was_enabled:
            gc.enable()
    return best


def best_of(fn: Callable[[], Any], repeats: int = 3) -> float:
    """Best wall time (s) of ``fn()`` over ``repeats`` calls (for long batch calls)."""
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def percentile(sorted_values: list[float], fraction: float) -> float:
    """Nearest-rank percentile of an ascending list (fraction in [0, 1])."""
    if not sorted_values:
        return float('nan')
    index = min(len(sorted_values) - 1, max(0, round(fraction * (len(sorted_values) - 1))))
    return sorted_values[index]
