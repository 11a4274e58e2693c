"""``skillplan bench plan --task intercept``: the MPC loop's step rate.

The intercept task (paper Sec. 8.3, :mod:`skillplan.tasks.intercept`) simulated by
:func:`skillplan.tasks.intercept.loop.simulate`, interleaved
(:func:`~skillplan.timing.interleaved`) with its checked variant; medians.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from skillplan.tasks.intercept.config import Config
from skillplan.tasks.intercept.loop import simulate
from skillplan.timing import interleaved

__all__ = ["bench_intercept"]


def bench_intercept(quick: bool = False, repeats: int = 3) -> dict[str, Any]:
    """MPC step rate (plan + act + filter) at the paper's settings (reduced with ``quick``).

    On one torch thread (the CLI's default: the loop is thousands of tiny
    linear-algebra calls, where OpenMP threads only add overhead), the loop against
    the same loop with the projection's checks at every predict (the old
    implementation), interleaved, ``repeats`` episodes each; medians.
    """
    config = Config.reduced() if quick else Config()
    repeats = 1 if quick else repeats
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        runs = interleaved(
            {
                "new": lambda: simulate(config, seed=0),
                "old": lambda: simulate(config, seed=0, check_each_step=True),
            },
            repeats,
        )
    finally:
        torch.set_num_threads(threads)
    rates = {name: config.steps / run["median_s"] for name, run in runs.items()}
    plans = runs["new"]["result"].plans
    return {
        "task": "intercept",
        "quick": quick,
        "steps": config.steps,
        "num_samples": config.num_samples,
        "iterations_per_step": config.iterations_per_step,
        "horizon_max": config.horizon_max,
        "torch_threads": 1,
        "repeats": repeats,
        "mpc_steps_per_s": rates["new"],
        "mpc_steps_per_s_old": rates["old"],
        "speedup": rates["new"] / rates["old"],
        "plan_time_s_median": float(np.median([p.wall_time_s for p in plans])),
        "same_horizons": runs["new"]["result"].horizons == runs["old"]["result"].horizons,
    }
