"""What every solver returns, and the shared ``solve`` wrapper."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from skillplan.devices import seeded_generator
from skillplan.planning import Evaluation, Problem, Trajectory


@dataclass
class Plan:
    """A solved plan.

    Attributes:
        actions: ``[T, m]``.
        cost: objective of ``actions``.
        goal_loss: its goal term.
        max_violation: largest constraint violation (0 when feasible).
        trajectory: predicted beliefs (unbatched).
        history: best cost after each iteration.
        wall_time_s: solve time.
        iterations: iterations run.
        info: solver-specific details (e.g. the NLP status message).
    """

    actions: Tensor
    cost: float
    goal_loss: float
    max_violation: float
    trajectory: Trajectory
    history: list[float]
    wall_time_s: float
    iterations: int
    info: dict[str, Any] = field(default_factory=dict)

    def feasible(self, tol: float = 1e-6) -> bool:
        """Whether every constraint holds within ``tol``."""
        return self.max_violation <= tol


@dataclass
class SolverResult:
    """What ``_solve`` hands back: the chosen actions and the run's record."""

    actions: Tensor
    history: list[float]
    iterations: int
    info: dict[str, Any] = field(default_factory=dict)
    evaluation: Evaluation | None = None  # of ``actions``, when the solver already has it


Progress = Callable[[], None]
"""Called once per solver iteration (a progress bar's tick)."""


class Solver(ABC):
    """``solve(problem, init=None, seed=0) -> Plan``; same seed, same plan."""

    def solve(
        self,
        problem: Problem,
        init: Tensor | None = None,
        seed: int = 0,
        progress: Progress | None = None,
    ) -> Plan:
        """Optimise ``problem``'s actions from ``init [T, m]`` (default: middle of the bounds).

        ``seed`` seeds the solver's generator, which also drives a stochastic
        problem's propagation (Monte Carlo chaining); ``progress`` is ticked once
        per iteration.
        """
        start = time.perf_counter()
        if init is None:
            init = self.default_init(problem)
        init = problem.check_actions(init)
        if init.dim() != 2:
            raise ValueError("init must be a single [T, m] action sequence")
        generator = seeded_generator(seed)
        result = self._solve(problem, problem.clip(init), generator, progress or _no_progress)
        final = result.evaluation
        if final is None:
            with torch.no_grad():
                final = problem.evaluate(result.actions.unsqueeze(0), generator)
        return Plan(
            actions=result.actions.detach(),
            cost=float(final.cost[0]),
            goal_loss=float(final.goal_loss[0]),
            max_violation=float(final.violation[0]),
            trajectory=final.trajectory.index(0),
            history=result.history,
            wall_time_s=time.perf_counter() - start,
            iterations=result.iterations,
            info=result.info,
        )

    @staticmethod
    def default_init(problem: Problem) -> Tensor:
        """Middle of the action bounds (zeros when unbounded), ``[T, m]``."""
        shape = (problem.horizon, problem.action_dim)
        if problem.action_bounds is None:
            return torch.zeros(shape, dtype=problem.dtype)
        low, high = problem.action_bounds
        return ((low + high) / 2).expand(shape).clone()

    @abstractmethod
    def _solve(
        self, problem: Problem, init: Tensor, generator: torch.Generator, progress: Progress
    ) -> SolverResult:
        """Return the best actions found from ``init [T, m]``."""


def _no_progress() -> None:
    pass


def penalised(cost: Tensor, constraints: Tensor, weight: float) -> Tensor:
    """Sampling solvers' merit ``cost + weight * sum(max(g, 0))``, ``[B]``."""
    if constraints.shape[-1] == 0 or weight == 0:
        return cost
    return cost + weight * constraints.clamp_min(0).sum(-1)
