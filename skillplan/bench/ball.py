"""``skillplan bench plan --task ball``: ball CEM plan times, unscented and mean-only.

The ball task (paper Sec. 8.2, :mod:`skillplan.tasks.ball`): one CEM plan of its
scene's problem per seed.
"""

from __future__ import annotations

import statistics
from typing import Any

import torch

from skillplan.distributions import Dirac
from skillplan.solvers import CEM
from skillplan.tasks.ball.config import Config
from skillplan.tasks.ball.plan import Scene

__all__ = ["bench_ball"]


def bench_ball(quick: bool = False) -> dict[str, Any]:
    """Wall time of one ball CEM plan (``kl``, I = 50, N = 500, H = 100; reduced if ``quick``)."""
    result: dict[str, Any] = {"threads": torch.get_num_threads()}
    for objective in ("kl", "deterministic"):
        config = Config.reduced(objective=objective) if quick else Config(objective=objective)
        scene = Scene.from_config(config)
        goal = scene.goal if objective == "kl" else Dirac(scene.goal.loc)
        problem = scene.problem(config, goal)
        solver = CEM(config.num_samples, config.num_elites, config.iterations, config.init_variance)
        init = scene.initial_guess(problem, scene.goal.loc, config.max_speed)
        times = [
            solver.solve(problem, init=init, seed=s).wall_time_s for s in range(2 if quick else 3)
        ]
        result[objective] = {
            "plan_s_median": statistics.median(times),
            "plan_s": times,
            "iterations": config.iterations,
            "num_samples": config.num_samples,
            "horizon": config.horizon,
            "propagator": "unscented" if objective == "kl" else "mean-only",
        }
    return result
