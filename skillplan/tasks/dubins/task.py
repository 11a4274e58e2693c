"""Dubins car among circular obstacles, planned to six goal families (paper Sec. 8.1, App. D.1).

The car (:class:`~skillplan.tasks.dubins.map.DubinsCar`) starts from a Gaussian belief
``N(x_0, 0.02 I)``; the unscented transform (``beta``, paper Sec. 6.1) propagates it
through ``T = 45`` arc primitives of ``dt = 0.3`` with process noise ``0.002 I``. The
goal is a distribution over the terminal position, reached by minimising the
cross-entropy in the I- or M-projection (paper eq. 20a). Collision constraints
``-sdf(x) <= 0`` hold at the mean and every sigma point of every step (eq. 20g),
where ``sdf`` is the world's signed distance (the minimum over the discs, so one
row per point stands for one row per disc); the mean also stays within the
workspace (eq. 20c). The NLP is solved by :class:`~skillplan.solvers.GradientSolver`
(SLSQP by default, trust-constr as the second backend; SNOPT, the paper's solver, and
IPOPT through Drake in the multiple-shooting form).

Initialisation: the solver is local, so the homotopy class of a plan is the one of
its seed. Each route of the world (through the gap, above the upper disc) gives a
deterministic seed by steering the noise-free car through the route's via points to
the goal (:func:`~skillplan.tasks.dubins.map.follow_route`). Seeds whose belief
rollout is collision-free are all solved and the cheapest feasible plan is kept;
if none is, the seeds are solved in order of total constraint violation until a plan
is feasible (``init_route`` forces one route). With ``beta = 0.2`` both seeds of the
default map are collision-free and, for a point goal, the one through the gap ends
cheapest; at ``beta = 2`` the gap seed's sigma points hit both discs and its repair
fails, so the plan goes round (paper Fig. 3f).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from skillplan.propagation import BeliefTrajectory
from skillplan.report import Report
from skillplan.solvers import GradientSolver, Plan
from skillplan.tasks.dubins.config import Config
from skillplan.tasks.dubins.goals import assess
from skillplan.tasks.dubins.map import DubinsWorld, follow_route
from skillplan.tasks.dubins.problem import (
    Setup,
    bounds_constraint,
    build,
    obstacle_constraint,
    position,
)

__all__ = [
    "Config",
    "Seed",
    "Setup",
    "bounds_constraint",
    "build",
    "clearance",
    "obstacle_constraint",
    "position",
    "route_seeds",
    "run",
    "solve",
]


@dataclass
class Seed:
    """A seed action sequence ``[T, 2]`` from a route, scored by its belief rollout."""

    route: str
    actions: Tensor
    cost: float
    worst_violation: float
    total_violation: float
    collision_free: bool


def route_seeds(config: Config, setup: Setup) -> list[Seed]:
    """Seeds of the routes (all, or ``init_route``): collision-free ones first, cheapest
    first, then the others by total constraint violation."""
    names = config.world.route_names if config.init_route == "auto" else (config.init_route,)
    start = setup.problem.initial_belief.mean
    actions = [
        follow_route(
            setup.dynamics,
            start,
            config.world.route(name),
            setup.target,
            config.horizon,
            config.v_max,
            math.tan(config.psi_max),
        )
        for name in names
    ]
    with torch.no_grad():
        ev = setup.problem.evaluate(torch.stack(actions))
    total = ev.constraints.clamp_min(0).sum(-1)
    seeds = [
        Seed(name, a, float(c), float(w), float(t), float(w) <= config.clearance_margin)
        for name, a, c, w, t in zip(names, actions, ev.cost, ev.violation, total, strict=True)
    ]
    return sorted(
        seeds,
        key=lambda s: (not s.collision_free, s.cost if s.collision_free else s.total_violation),
    )


def clearance(trajectory: BeliefTrajectory, world: DubinsWorld) -> float:
    """Smallest distance from any sigma point (mean included) of any step to any obstacle.

    Recomputed in NumPy from the positions, independently of the solver's constraints.
    """
    points = trajectory.sigma_points[..., :2].detach().numpy().reshape(-1, 1, 2)
    data = np.asarray(world.obstacles, dtype=np.float64).reshape(-1, 3)
    if len(data) == 0:
        return math.inf
    dist = np.sqrt(((points - data[None, :, :2]) ** 2).sum(-1)) - data[None, :, 2]
    return float(dist.min())


def solve(
    config: Config, setup: Setup, *, seed: int = 0, progress: bool = False
) -> tuple[Plan, str, list[dict[str, Any]]]:
    """Multi-start from the route seeds; keep the cheapest feasible plan.

    Every collision-free seed is solved and the cheapest feasible result kept; when
    no seed is collision-free, seeds are solved in order of total violation until
    one result is feasible. A plan is feasible when no constraint is violated by
    more than the clearance margin, i.e. every sigma point is clear of every
    obstacle. With no feasible result, the least violating plan is returned.

    Returns:
        The kept plan, its seed route, and one record per solver run.
    """
    solver = GradientSolver(config.backend, config.iterations, derivatives=config.derivatives)
    seeds = route_seeds(config, setup)
    free = [s for s in seeds if s.collision_free]
    attempts: list[dict[str, Any]] = []
    plans: list[tuple[Plan, str]] = []
    candidates = free or seeds
    bar = tqdm(total=len(candidates), desc="dubins: solve", unit="seed", disable=not progress)
    for s in candidates:
        bar.set_postfix_str(s.route)
        plan = solver.solve(setup.problem, init=s.actions, seed=seed)
        bar.update()
        plans.append((plan, s.route))
        attempts.append(
            {
                "route": s.route,
                "seed_cost": s.cost,
                "seed_violation": s.worst_violation,
                "cost": plan.cost,
                "max_violation": plan.max_violation,
                "iterations": plan.iterations,
                "status": plan.info.get("message", ""),
                "homotopy": config.world.homotopy(plan.trajectory.means[:, :2].numpy()),
            }
        )
        if not free and plan.feasible(config.clearance_margin):
            break
    bar.close()
    feasible = [p for p in plans if p[0].feasible(config.clearance_margin)]
    if feasible:
        plan, route = min(feasible, key=lambda p: p[0].cost)
    else:
        plan, route = min(plans, key=lambda p: p[0].max_violation)
    return plan, route, attempts


def run(
    config: Config,
    *,
    seed: int = 0,
    rerun: str | os.PathLike[str] | None = None,
    progress: bool = False,
    figure: str | os.PathLike[str] | None = None,
) -> Report:
    """Plan the Dubins task and report (the keys ``tests/tasks/test_dubins.py`` requires).

    Args:
        config: settings (validated on construction).
        seed: seeds the classifier's data and weights and the solver.
        rerun: write a Rerun recording here (obstacles, goal, mean path, 2-sigma
            ellipses, sigma points).
        progress: show a progress bar over the solver attempts.
        figure: write a PNG in the style of the paper's Fig. 3 here.

    Returns:
        JSON-serialisable report; see the module docs of
        :mod:`skillplan.tasks.dubins.goals` for ``goal_probability`` per family.
    """
    if not isinstance(config, Config):
        raise ValueError(f"config must be a dubins Config, got {type(config).__name__}")
    start = time.perf_counter()
    setup = build(config, seed)
    plan, route, attempts = solve(config, setup, seed=seed, progress=progress)
    traj = plan.trajectory
    assert isinstance(traj, BeliefTrajectory)  # an unscented plan
    mean = traj.means[-1, :2].numpy()
    cov = traj.covariances[-1, :2, :2].numpy()
    cov = 0.5 * (cov + cov.T)
    min_clear = clearance(traj, config.world)
    report = Report(
        {
            "task": "dubins",
            "goal": config.goal,
            "projection": config.projection,
            "loss": config.loss,
            "beta": config.beta,
            "feasible": bool(min_clear >= 0),
            "min_clearance": min_clear,
            "in_bounds": bool(config.world.inside(traj.means[:, :2].numpy()).all()),
            "terminal_mean": mean.tolist(),
            "terminal_cov": cov.tolist(),
            "terminal_heading": float(traj.means[-1, 2]),
        }
    )
    report.update(assess(config.goal, str(config.projection), setup.goal, mean, cov))
    report.update(
        {
            "homotopy": config.world.homotopy(traj.means[:, :2].numpy()),
            "init_route": route,
            "attempts": attempts,
            "cost": plan.cost,
            "goal_loss": plan.goal_loss,
            "max_violation": plan.max_violation,
            "solver": {
                "backend": config.backend,
                "iterations": plan.iterations,
                **plan.info,
            },
            "actions": plan.actions.tolist(),
            "wall_time_s": time.perf_counter() - start,
            "seed": seed,
            "config": dataclasses.asdict(config),
        }
    )
    if rerun is not None or figure is not None:
        from skillplan.tasks.dubins.figure import log_plan, plot_plan

        if rerun is not None:
            log_plan(rerun, config, setup, traj)
        if figure is not None:
            plot_plan(figure, config, setup, traj, report)
    return report
