"""The benchmarks' one timer: the median wall time of repeated calls."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_time_s(fn: Callable[[], object], repeat: int) -> float:
    """Call ``fn`` once untimed, then ``repeat`` times; return the median duration (s).

    The untimed call takes the one-off costs (numba compiling, imports, first-touch caches) out
    of the figure, and the median the noise of a shared machine.
    """
    fn()
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)
