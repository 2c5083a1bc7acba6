"""Timing helper shared by the bench scripts (run them as `python bench/NAME.py`)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

#: The clock the helpers read: wall time by default; ``time.process_time`` (CPU seconds of
#: every thread of this process, llvmpipe's included) is steadier on a shared machine.
CLOCK: Callable[[], float] = time.perf_counter


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median time of ``fn()`` in milliseconds (:data:`CLOCK`) over ``repeats`` runs after
    ``warmup``."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = CLOCK()
        fn()
        times.append((CLOCK() - start) * 1000)
    return statistics.median(times)
