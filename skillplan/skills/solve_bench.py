"""``skillplan bench solve``: where the skill planner's time goes and how it scales.

One CEM iteration = Monte Carlo chaining of ``samples`` candidate plans with
``particles`` particles each through the push model, plus the goal and
collision scores. Times are medians of repeats on this machine, in one run.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import torch

from skillplan.skills.planner import PlannerConfig
from skillplan.skills.solve import DEFAULT_MODEL, prepare
from skillplan.timing import median_times

__all__ = ["bench_solve"]


def bench_solve(
    scene: str = "cabinet-tall",
    particles: Sequence[int] = (16, 64, 256),
    steps: Sequence[int] = (1, 2, 3),
    samples: int = 256,
    repeats: int = 3,
    full_solve: bool = True,
    seed: int = 0,
) -> dict[str, Any]:
    """Seconds per CEM iteration over ``particles x steps``, and per full default solve."""
    setup = prepare(scene, DEFAULT_MODEL)
    rows = []
    with torch.inference_mode():
        for p in particles:
            for s in steps:
                planner = setup.planner(
                    PlannerConfig(particles=p, samples=samples, elites=min(24, samples))
                )
                gen = torch.Generator().manual_seed(seed)
                low, high = planner.low, planner.high
                theta = low + (high - low) * torch.rand(
                    samples, s, 5, generator=gen, dtype=low.dtype
                )
                problem = planner.problem(s, planner.particles(p, gen))

                def iteration() -> None:
                    problem.evaluate(theta, gen)  # noqa: B023

                sec = median_times({"iteration": iteration}, repeats)["iteration"]
                rows.append(
                    {
                        "particles": p,
                        "steps": s,
                        "samples": samples,
                        "cem_iteration_s": sec,
                        "model_rows_per_s": samples * p * s / sec,
                    }
                )
        report: dict[str, Any] = {"scene": scene, "seed": seed, "cem_iteration": rows}
        if full_solve:
            config = PlannerConfig()
            start = time.perf_counter()
            plan = setup.planner(config).solve(seed)
            report["full_solve"] = {
                "wall_time_s": time.perf_counter() - start,
                "planner": {
                    "particles": config.particles,
                    "samples": config.samples,
                    "iterations": config.iterations,
                    "max_steps": config.max_steps,
                },
                "num_steps": plan.num_steps,
                "predicted_success": plan.predicted_success,
            }
    report["threads"] = torch.get_num_threads()
    return report
