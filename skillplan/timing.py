"""Timing helpers shared by every benchmark: interleaved repeats, medians, the load.

Figures compared against each other are timed alternately (:func:`interleaved`) so that
load changes on a shared machine hit both alike, and reported as medians.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Mapping
from typing import Any

from skillplan._validation import check_positive_int


def interleaved(fns: Mapping[str, Callable[[], Any]], repeats: int) -> dict[str, dict[str, Any]]:
    """Call each function ``repeats`` times, alternating between them.

    Returns:
        Per name: ``median_s``, every wall time ``times_s``, and the last call's
        ``result``.
    """
    check_positive_int("repeats", repeats)
    times: dict[str, list[float]] = {name: [] for name in fns}
    results: dict[str, Any] = {}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - start)
    return {
        name: {"median_s": statistics.median(t), "times_s": t, "result": results[name]}
        for name, t in times.items()
    }


def median_times(fns: Mapping[str, Callable[[], Any]], repeats: int) -> dict[str, float]:
    """Median wall time of each function over :func:`interleaved` calls."""
    return {name: run["median_s"] for name, run in interleaved(fns, repeats).items()}


def load_average() -> list[float]:
    """The 1/5/15-minute load averages: timings on a shared machine need them."""
    return [round(x, 2) for x in os.getloadavg()]
