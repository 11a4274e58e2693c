"""``skillplan bench plan --task arm``: arm reach plan times by FK backend and fast path.

The arm task (paper Sec. 8.4, :mod:`skillplan.tasks.arm`): MPPI reaches
(:func:`skillplan.tasks.arm.planner.plan_reach`) with each of :data:`IMPLEMENTATIONS`,
interleaved (:func:`~skillplan.timing.interleaved`); medians.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import statistics
from typing import Any

import torch

from skillplan.devices import seeded_generator
from skillplan.tasks.arm.chain import BatchLastFK
from skillplan.tasks.arm.config import Config
from skillplan.tasks.arm.goal import grasp_mixture, random_object_poses
from skillplan.tasks.arm.kinematics import FK_BACKENDS, KukaIiwa
from skillplan.tasks.arm.planner import plan_reach, reach_problem, seed_sequences
from skillplan.timing import interleaved

__all__ = ["IMPLEMENTATIONS", "bench_arm"]


def _plan_cost(
    robot: KukaIiwa, goal: Any, q0: torch.Tensor, config: Config, seed: int, fast: bool
) -> float:
    return plan_reach(robot, goal, q0, config.table, config.planner, seed, fast=fast)[0].cost


IMPLEMENTATIONS = {
    "fast": ("serial", True),
    "serial": ("serial", False),
    "pytorch_kinematics (old)": ("pytorch_kinematics", False),
}
"""The benchmark's plan implementations: FK backend and ``fast`` (:func:`plan_reach`).
``"serial"`` is the plain path before the fast one, ``"pytorch_kinematics (old)"``
the plain path before the serial-chain FK."""


def bench_arm(quick: bool = False, repeats: int = 3) -> dict[str, Any]:
    """Plan time of the arm reach at the paper's settings (``skillplan bench plan``).

    Plans 3 random object poses (``quick``: 1 pose, reduced MPPI), multi-started from
    every component's mode (no study), the upper bound of ``seeding="reachable"``'s
    cost, with each of :data:`IMPLEMENTATIONS`, interleaved, ``repeats`` times per
    pose; reports the medians over all plans and every plan's cost (the same plans to
    rounding), the parts the fast path changes (one MPPI evaluation of the
    ``num_samples`` sequences and the IK seeding, fast against plain, medians of 5
    interleaved calls) and the FK rates over a planning-sized batch (500 x 15 sigma
    points; the fast path's is :class:`~skillplan.tasks.arm.chain.BatchLastFK`'s).
    """
    config = Config.reduced() if quick else Config()
    settings = config.planner
    robots = {fk: KukaIiwa(fk=fk) for fk in FK_BACKENDS}
    generator = torch.Generator().manual_seed(0)
    num = 1 if quick else 3
    repeats = 1 if quick else repeats
    positions, quats, _ = random_object_poses(num, config.table, generator, config.dims)
    base = grasp_mixture(config.dims, config.pregrasp_distance, config.position_std)
    q0 = torch.tensor(config.start_config, dtype=torch.float64)
    goals = [base.transformed(positions[i], quats[i]) for i in range(num)]
    times: dict[str, list[float]] = {name: [] for name in IMPLEMENTATIONS}
    costs: dict[str, list[float]] = {name: [] for name in IMPLEMENTATIONS}
    for i, goal in enumerate(goals):
        runs = interleaved(
            {
                name: functools.partial(_plan_cost, robots[fk], goal, q0, config, i, fast)
                for name, (fk, fast) in IMPLEMENTATIONS.items()
            },
            repeats,
        )
        for name, run in runs.items():
            times[name] += run["times_s"]
            costs[name].append(run["result"])
    per: dict[str, dict[str, Any]] = {
        name: {
            "plan_time_s_median": statistics.median(times[name]),
            "plan_times_s": times[name],
            "plan_costs": costs[name],
        }
        for name in IMPLEMENTATIONS
    }
    parts = _fast_parts(robots["serial"], goals[0], q0, config, generator)
    serial = robots["serial"]
    batch = serial.lower + (serial.upper - serial.lower) * torch.rand(
        (500 * 15, 7), generator=generator, dtype=torch.float64
    )
    fks = {name: functools.partial(r.palm_pose, batch) for name, r in robots.items()}
    with torch.no_grad():
        fk = interleaved({"batch_last": functools.partial(BatchLastFK(serial), batch), **fks}, 5)
    rate = {name: batch.shape[0] / run["median_s"] for name, run in fk.items()}
    per_fk = {
        name: {**per[name], "fk_configs_per_s": rate[fk_name]}
        for name, (fk_name, _) in IMPLEMENTATIONS.items()
        if name != "fast"
    }
    new, plain = per["fast"] | {"fk_configs_per_s": rate["batch_last"]}, per["serial"]
    return {
        "task": "arm",
        "plan_time_s_median": new["plan_time_s_median"],
        "fk_configs_per_s": new["fk_configs_per_s"],
        "fast": new,
        "per_fk": per_fk,
        "speedup": plain["plan_time_s_median"] / new["plan_time_s_median"],
        "max_plan_cost_difference": max(
            abs(a - b) for a, b in zip(new["plan_costs"], plain["plan_costs"], strict=True)
        ),
        "parts": parts,
        "repeats": repeats,
        "settings": dataclasses.asdict(settings),
        "quick": quick,
    }


def _fast_parts(
    robot: KukaIiwa, goal: Any, q0: torch.Tensor, config: Config, generator: torch.Generator
) -> dict[str, Any]:
    """One MPPI evaluation of ``num_samples`` sequences and the IK seeding, fast against
    plain (medians of 5 interleaved calls, milliseconds)."""
    p = config.planner
    problems = {
        fast: reach_problem(robot, goal, q0, config.table, p, fast) for fast in (True, False)
    }
    noise = torch.randn((p.num_samples, p.horizon, 7), generator=generator, dtype=torch.float64)
    actions = problems[True].clip(math.sqrt(p.init_variance) * noise)
    modes = torch.ones(goal.num_components, dtype=torch.bool)

    def seeds(fast: bool) -> torch.Tensor:
        return seed_sequences(robot, goal, q0, p, modes, seeded_generator(0), fast)

    with torch.no_grad():
        evaluation = interleaved(
            {f"{k}": functools.partial(problems[k].evaluate, actions) for k in (True, False)}, 5
        )
    seeding = interleaved({f"{k}": functools.partial(seeds, k) for k in (True, False)}, 5)
    return {
        name: {
            "fast_ms": 1e3 * runs["True"]["median_s"],
            "plain_ms": 1e3 * runs["False"]["median_s"],
        }
        for name, runs in (("mppi_evaluation", evaluation), ("ik_seeding", seeding))
    }
