"""Receding-horizon control around any solver (paper Sec. 8.3, App. D.3)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from skillplan._validation import check_positive_int
from skillplan.planning import Problem
from skillplan.solvers.base import Plan, Solver


def shift_plan(actions: Tensor, horizon: int) -> Tensor:
    """Warm start: drop the executed first action, resize ``[T, m]`` to ``[horizon, m]``.

    The tail is padded with zero actions (as ``pytorch_mppi`` pads with ``u_init``;
    repeating the last action would keep e.g. a double integrator accelerating),
    or truncated when the horizon shrinks.
    """
    rest = actions[1:]
    if len(rest) >= horizon:
        return rest[:horizon].clone()
    return torch.cat([rest, rest.new_zeros(horizon - len(rest), actions.shape[-1])])


def horizon_from_divergence(divergence: float, far: float, h_min: int, h_max: int) -> int:
    """Adaptive horizon (paper App. D.3): shorter as the belief nears the goal belief.

    Interpolates linearly in ``divergence`` (e.g. the KL between the agent's belief
    and the projected goal belief): ``h_min`` at 0, ``h_max`` at ``far`` and beyond.
    """
    if not far > 0 or not 0 < h_min <= h_max:
        raise ValueError("need far > 0 and 0 < h_min <= h_max")
    frac = min(max(divergence / far, 0.0), 1.0)
    return round(h_min + frac * (h_max - h_min))


class MPC:
    """Model-predictive control: plan, execute the first action, re-plan warm-started.

    Args:
        solver: any :class:`Solver` (paper: MPPI with one update per step).
        horizon: planning horizon when no ``horizon_fn`` is given.
    """

    def __init__(self, solver: Solver, horizon: int) -> None:
        self.solver = solver
        self.horizon = check_positive_int("horizon", horizon)
        self.previous: Tensor | None = None

    def reset(self) -> None:
        """Forget the warm start."""
        self.previous = None

    def plan(self, problem: Problem, seed: int = 0, solver: Solver | None = None) -> Plan:
        """Solve ``problem`` warm-started from the previous plan shifted by one step.

        ``solver`` overrides the MPC's own for this step (e.g. a step-dependent
        MPPI variance schedule).
        """
        init = None if self.previous is None else shift_plan(self.previous, problem.horizon)
        plan = (solver or self.solver).solve(problem, init=init, seed=seed)
        self.previous = plan.info.get("mean", plan.actions)
        return plan

    def run(
        self,
        make_problem: Callable[[int, int], Problem],
        execute: Callable[[int, Tensor, Plan], bool],
        steps: int,
        horizon_fn: Callable[[int], int] | None = None,
        solver_fn: Callable[[int], Solver] | None = None,
        seed: int = 0,
    ) -> list[Plan]:
        """Closed loop for ``steps`` steps.

        Args:
            make_problem: ``(step, horizon) -> Problem`` from the current belief.
            execute: ``(step, first_action [m], plan) -> stop`` applies the action to
                the world (and updates beliefs); returning ``True`` ends the loop.
            horizon_fn: ``step -> horizon`` (adaptive horizon); default fixed.
            solver_fn: ``step -> solver`` for this step; default the MPC's own.
            seed: base seed; step ``k`` solves with ``seed + k``.

        Returns:
            The plan made at every step.
        """
        check_positive_int("steps", steps)
        self.reset()
        plans = []
        for k in range(steps):
            horizon = self.horizon if horizon_fn is None else horizon_fn(k)
            solver = None if solver_fn is None else solver_fn(k)
            plan = self.plan(make_problem(k, horizon), seed=seed + k, solver=solver)
            plans.append(plan)
            if execute(k, plan.actions[0], plan):
                break
        return plans
