"""``skillplan bench plan``: plan times of the analytic tasks, one module each.

:mod:`~skillplan.bench.dubins`, :mod:`~skillplan.bench.ball`,
:mod:`~skillplan.bench.intercept` and :mod:`~skillplan.bench.arm` each time their task
(paper Sec. 8.1-8.4) against the old implementation in the same run; only the tasks
asked for are imported.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any

import torch

from skillplan.tasks import TASKS, check_task
from skillplan.timing import load_average

__all__ = ["bench_plan", "task_benchmark"]


def task_benchmark(name: str) -> Callable[..., dict[str, Any]]:
    """``bench_<name>`` of :mod:`skillplan.bench.<name>` (``ValueError`` for an unknown task)."""
    module = importlib.import_module(f"skillplan.bench.{check_task(name)}")
    return getattr(module, f"bench_{name}")


def bench_plan(tasks: Sequence[str] = TASKS, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """Each task's benchmark (``quick``: reduced settings), keyed by task name.

    The benchmarks seed themselves; ``seed`` is recorded. The report carries the
    torch threads and the 1/5/15-minute load averages before and after.
    """
    benchmarks = {name: task_benchmark(name) for name in tasks}  # unknown names fail first
    load_before = load_average()
    report: dict[str, Any] = {name: run(quick=quick) for name, run in benchmarks.items()}
    return {
        **report,
        "seed": seed,
        "threads": torch.get_num_threads(),
        "load_average": {"before": load_before, "after": load_average()},
    }
