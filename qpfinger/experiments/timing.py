"""Timing of repeated calls: the measurement primitives of the benchmarks."""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence

import numpy as np


def time_calls(fn: Callable[[int], object], n: int, warmup: int = 0) -> np.ndarray:
    """Wall time of ``fn(k)`` for k in range(n) [us], after ``warmup`` untimed calls.

    The garbage collector is off during the timed calls (a collection is not the cost of the
    stage; the project's hot path allocates little).
    """
    for k in range(warmup):
        fn(k)
    out = np.empty(n)
    enabled = gc.isenabled()
    gc.disable()
    try:
        clock = time.perf_counter_ns
        for k in range(n):
            t0 = clock()
            fn(k)
            out[k] = clock() - t0
    finally:
        if enabled:
            gc.enable()
    return out * 1e-3


def summary(samples_us: Sequence[float] | np.ndarray) -> dict[str, float]:
    """``{"median_us", "p99_us", "n"}`` of a list of timings [us]."""
    a = np.asarray(samples_us, dtype=float)
    if a.size == 0:
        return {"median_us": math.nan, "p99_us": math.nan, "n": 0}
    return {
        "median_us": round(float(np.median(a)), 2),
        "p99_us": round(float(np.percentile(a, 99)), 2),
        "n": int(a.size),
    }
