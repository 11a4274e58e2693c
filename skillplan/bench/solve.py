"""``skillplan bench solve``: where the skill planner's time goes and how it scales.

One CEM iteration = Monte Carlo chaining of ``num_samples`` candidate plans with
``particles`` particles each through the push model, plus the goal and
collision scores. Times are medians of repeats on this machine, in one run.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

import skillplan
from skillplan._paths import source_tree
from skillplan.skills.plan.planner import PlannerConfig
from skillplan.skills.plan.pushes import THETA_NAMES
from skillplan.skills.plan.solve import Setup, prepare
from skillplan.timing import load_average, median_times

__all__ = ["bench_solve", "bench_solve_before"]


def bench_solve(
    scene: str = "cabinet-tall",
    particles: Sequence[int] = (16, 64, 256),
    steps: Sequence[int] = (1, 2, 3),
    num_samples: int = 256,
    repeats: int = 3,
    full_solve: bool = True,
    seed: int = 0,
) -> dict[str, Any]:
    """Seconds per CEM iteration over ``particles x steps``, the model's rows per second
    against its network's own, and the seconds of a full default solve."""
    setup = prepare(scene)
    rows = []
    with torch.inference_mode():
        model_rate = _model_throughput(setup, num_samples * 64, repeats, seed)
        for p in particles:
            for s in steps:
                planner = setup.planner(
                    PlannerConfig(
                        particles=p, num_samples=num_samples, num_elites=min(24, num_samples)
                    )
                )
                gen = torch.Generator().manual_seed(seed)
                low, high = planner.low, planner.high
                theta = low + (high - low) * torch.rand(
                    num_samples, s, 5, generator=gen, dtype=low.dtype
                )
                problem = planner.problem(s, planner.particles(p, gen))

                def iteration() -> None:
                    problem.evaluate(theta, gen)  # noqa: B023

                sec = median_times({"iteration": iteration}, repeats)["iteration"]
                rows.append(
                    {
                        "particles": p,
                        "steps": s,
                        "num_samples": num_samples,
                        "cem_iteration_s": sec,
                        "model_rows_per_s": num_samples * p * s / sec,
                    }
                )
        report: dict[str, Any] = {
            "scene": scene,
            "seed": seed,
            "cem_iteration": rows,
            "model": model_rate,
        }
        if full_solve:
            config = PlannerConfig()
            start = time.perf_counter()
            plan = setup.planner(config).solve(seed)
            report["full_solve"] = {
                "wall_time_s": time.perf_counter() - start,
                "planner": {
                    "particles": config.particles,
                    "num_samples": config.num_samples,
                    "iterations": config.iterations,
                    "max_steps": config.max_steps,
                },
                "num_steps": plan.num_steps,
                "predicted_success": plan.predicted_success,
            }
    report["threads"] = torch.get_num_threads()
    return report


def _model_throughput(setup: Setup, rows: int, repeats: int, seed: int) -> dict[str, Any]:
    """Rows per second of a push step on ``rows`` particles: the network alone (its
    standardised features precomputed), the model's draw (features, network, mixture,
    draw) and the planner's whole step (push layout too), interleaved; medians."""
    planner = setup.planner(PlannerConfig())
    gen = torch.Generator().manual_seed(seed)
    low, high = planner.low, planner.high
    theta = low + (high - low) * torch.rand(rows, 1, 5, generator=gen, dtype=low.dtype)
    x = planner.particles(rows, gen).unsqueeze(1)  # [rows, 1, 14]: one particle per push
    _, _, push = planner.dynamics.layout(x, theta)
    model = planner.dynamics.model
    initial, push = x[..., :7].reshape(rows, 7).float(), push.reshape(rows, 14).float()
    features = (model.features(initial, push)[0] - model.input_mean) / model.input_std
    times = median_times(
        {
            "network": lambda: model.net(features),
            "model_sample": lambda: model.sample(initial, push, gen),
            "planner_step": lambda: planner.dynamics.sample_step(x, theta, gen),
        },
        repeats,
    )
    rates = {f"{name}_rows_per_s": rows / sec for name, sec in times.items()}
    return {
        "rows": rows,
        **rates,
        "sample_over_network": times["model_sample"] / times["network"],
    }


def _timed_solve(root: Path, scene: str, seed: int, reduced: bool) -> dict[str, Any]:
    """One ``skillplan solve`` (default or ``--reduced``) of the tree at ``root``, in a fresh
    process."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "solve.json"
        env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1"}
        command = [sys.executable, "-m", "skillplan.cli", "solve", "--scene", scene]
        command += ["--seed", str(seed), "--no-progress", "--json", str(report)]
        command += ["--reduced"] if reduced else []
        done = subprocess.run(command, env=env, cwd=tmp, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"solve of {root} failed: {done.stderr.strip()[-500:]}")
        out = json.loads(report.read_text())
    return {
        "plan_time_s": out["plan_time_s"],
        "num_steps": out["num_steps"],
        "predicted_success": out["predicted_success"],
        "theta": [[round(step["params"][k], 6) for k in THETA_NAMES] for step in out["steps"]],
    }


def bench_solve_before(
    before: str | Path,
    scenes: Sequence[str] = ("cabinet-dense",),
    seeds: Sequence[int] = (0,),
    repeats: int = 2,
    reduced: bool = False,
    phase: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Full default solves of this tree and of the source tree ``before``, alternating.

    Each solve runs in a fresh process with one thread (the CLI's own ``solve``), so
    both sides pay the same start-up and neither warms the other's caches; the
    figure is ``plan_time_s``, the planner's own clock (``reduced``: the solves'
    ``--reduced`` settings, a smoke test). Per scene and seed: each
    side's median over ``repeats`` and the ratio, with each side's plan.
    """
    this = Path(skillplan.__file__).resolve().parents[1]  # the tree of this run
    roots = {"now": this, "before": source_tree(before)}
    load_before, rows = load_average(), []
    for scene in scenes:
        for seed in seeds:
            runs: dict[str, list[dict[str, Any]]] = {side: [] for side in roots}
            for r in range(repeats):
                for side, root in roots.items():
                    if phase is not None:
                        phase(f"{scene} seed {seed}: {side} ({root}), repeat {r + 1}/{repeats}")
                    runs[side].append(_timed_solve(root, scene, seed, reduced))
            median = {s: statistics.median(x["plan_time_s"] for x in runs[s]) for s in roots}
            rows.append(
                {
                    "scene": scene,
                    "seed": seed,
                    "plan_time_s": median,
                    "ratio": median["before"] / median["now"],
                    "runs": runs,
                }
            )
    return {
        "before": str(roots["before"]),
        "now": str(roots["now"]),
        "repeats": repeats,
        "reduced": reduced,
        "rows": rows,
        "load_before": load_before,
        "load_after": load_average(),
    }
