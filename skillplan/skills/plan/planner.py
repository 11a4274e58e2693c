"""Skill planning to a goal mixture with a learned push model (Sec. 8.5, App. E.4).

A plan is a sequence of ``S`` pushes, each given by the five push coordinates of
:mod:`skillplan.skills.plan.pushes`. :class:`SkillPlanner` builds, for each plan length,
a core :class:`~skillplan.planning.Problem` (:mod:`skillplan.skills.plan.problem`):
particles of the initial belief chained through the skill-effect model by Monte
Carlo (Sec. 8.5), scored against the goal mixture by the configured loss
(default: the I-projection cross-entropy of the terminal particles,
``-1/P sum_i log p_goal(x_T^i)``; with ``terminal="fit"`` a pose mixture fitted
to them by maximum likelihood, which every loss and projection accepts), plus the
push costs. The running cost is a prior for central, low, square contacts, where
the push data are dense (``skillplan collect --focus``) and the outcome is least
sensitive. A model still blurs the centimetre and the few degrees on which sliding
turns into slipping or turning, and CEM finds the pushes whose outcome it
over-rates (measured on cabinet-dense: an end-on slide 10 degrees off the bottle's
axis, predicted to keep the axis, turns it by 50 degrees in the simulator).

Each length is searched by the core CEM (App. D.2) within the training data's push
ranges; of its best sample and its final mean, the one with the lower cost on
fresh particles is polished by the core coordinate search on common random
numbers and scored again on fresh particles: that length's plan. The shortest plan
whose predicted success (fraction of fresh particles ending inside the goal
compartment) reaches ``accept`` is kept; if none does, the shortest whose
predicted success is within ``tolerance`` of the best. Success decides, not the
cost: the cross-entropy of a Gaussian goal barely separates a particle just
outside the compartment from one just inside (measured on cabinet-offset: a 1-push
plan predicted to succeed 0.54 had a lower cost than a 2-push plan predicted 0.88,
which executes at about 0.9).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor
from torch.distributions import Distribution

from skillplan.fitting import fit_pose_mixture
from skillplan.planning import Evaluation, Problem
from skillplan.propagation import ParticleBelief, ParticleTrajectory
from skillplan.skills.plan.config import PlannerConfig
from skillplan.skills.plan.problem import (
    PushCosts,
    PushDynamics,
    initial_particles,
    perturb_poses,
)
from skillplan.skills.plan.pushes import THETA_NAMES, PushGeometry
from skillplan.solvers import CEM, MPPI, CoordinateSearch, Solver

__all__ = ["PlannerConfig", "SkillPlan", "SkillPlanner", "shortest_good_enough"]


@dataclass
class SkillPlan:
    """The chosen plan and what the planner predicted for it on fresh particles.

    Attributes:
        theta: ``[S, 5]`` push coordinates.
        cross_entropy: ``-mean log p_goal`` of the predicted terminal poses.
        goal_loss: the configured loss (equal to ``cross_entropy`` by default).
        predicted_success: fraction of predicted terminal poses inside the goal volume.
        cost: goal loss plus push costs.
        trajectory: the particles ``[1, S + 1, P, 14]`` the plan was scored on.
        segments: world ``(start, end)`` ``[S, P, 3]`` of each push on each particle.
        reachable: whether any plan tried put any predicted particle in the goal
            volume (``False``: the model predicts the goal out of reach).
    """

    theta: Tensor
    cross_entropy: float
    goal_loss: float
    predicted_success: float
    cost: float
    trajectory: ParticleTrajectory
    segments: tuple[Tensor, Tensor]
    tried: list[dict[str, Any]] = field(default_factory=list)
    wall_time_s: float = 0.0
    seed: int = 0
    reachable: bool = True

    @property
    def num_steps(self) -> int:
        return int(self.theta.shape[0])

    @property
    def poses(self) -> Tensor:
        """Predicted object poses ``[S + 1, P, 7]``: initial particles, then after each push."""
        return self.trajectory.particles[0, ..., :7]

    def steps(self) -> list[dict[str, Any]]:
        """``[{skill, params}]`` with the push coordinates (and the first push in world terms)."""
        out = []
        for s in range(self.num_steps):
            params: dict[str, Any] = {
                k: float(v) for k, v in zip(THETA_NAMES, self.theta[s], strict=True)
            }
            params["yaw_deg"] = math.degrees(params["yaw"])
            if s == 0:
                params["start_world"] = self.segments[0][0, 0].tolist()
                params["end_world"] = self.segments[1][0, 0].tolist()
            out.append({"skill": "push", "params": params})
        return out


def shortest_good_enough(plans: list[SkillPlan], accept: float, tolerance: float) -> SkillPlan:
    """The shortest plan predicted to succeed ``>= accept``, or else the shortest whose
    predicted success is within ``tolerance`` of the best (``plans`` are ordered by length)."""
    for plan in plans:
        if plan.predicted_success >= accept:
            return plan
    bar = max(p.predicted_success for p in plans) - tolerance
    return next(p for p in plans if p.predicted_success >= bar)


class SkillPlanner:
    """Push plans as core Problems, solved by the core solvers (module docstring).

    Args:
        model: skill-effect model with ``sample(initial [..., 7], push [..., 14], generator)``.
        pushes: the push layout (object, data ranges, pusher radius).
        goal: the goal distribution over poses ``[..., 7]`` (a pose mixture).
        contains: whether poses ``[..., 7]`` lie inside the goal volume -> bool ``[...]``.
        boxes: ``(centers [B, 3], half_extents [B, 3])`` of the scene's solid boxes.
        initial_mean: ``[7]`` mean pose of the initial belief.
        position_std, yaw_std: the initial belief's planar spread (m, rad).
        config: :class:`PlannerConfig`.
    """

    def __init__(
        self,
        model: Any,
        pushes: PushGeometry,
        goal: Distribution,
        contains: Callable[[Tensor], Tensor],
        boxes: tuple[Tensor, Tensor],
        initial_mean: Tensor,
        position_std: float,
        yaw_std: float,
        config: PlannerConfig | None = None,
    ) -> None:
        self.pushes, self.config = pushes, config or PlannerConfig()
        self.goal, self.contains = goal, contains
        self.dynamics = PushDynamics(model, pushes)
        self.costs = PushCosts(self.dynamics, boxes, self.config.weights)
        self.initial_mean = initial_mean.to(pushes.dtype)
        self.position_std, self.yaw_std = float(position_std), float(yaw_std)
        self.low, self.high = pushes.bounds()

    # -- the problem -------------------------------------------------------------------
    def particles(self, n: int, generator: torch.Generator) -> Tensor:
        """``n`` draws ``[n, 14]`` from the initial belief, each with the mean as estimate."""
        poses = perturb_poses(
            self.initial_mean, self.pushes.com, n, self.position_std, self.yaw_std, generator
        )
        return initial_particles(poses, self.initial_mean)

    def _fit(self, x: Tensor, weights: Tensor) -> Distribution:
        """Pose-mixture fit of terminal poses ``x [B, P, 7]`` (the ``terminal="fit"`` belief)."""
        k = self.config.fit_components
        return fit_pose_mixture(x[..., :3], x[..., 3:], k, weights=weights, iters=10, tol=1e-4)

    def problem(self, steps: int, particles: Tensor) -> Problem:
        """The ``steps``-push Problem from the initial particles ``[P, 14]``."""
        c = self.config
        return Problem(
            self.dynamics,
            ParticleBelief(particles),
            self.goal,
            horizon=steps,
            loss=c.loss,
            projection=c.projection,
            goal_map=lambda x: x[..., :7],
            running_cost=self.costs.running,
            state_cost=self.costs.state,
            action_bounds=(self.low, self.high),
            terminal=c.terminal,
            terminal_fit=self._fit if c.terminal == "fit" else None,
        )

    def solver(self) -> Solver:
        """The sampling solver of the configuration (variances relative to the push ranges)."""
        c = self.config
        init, least = self.variances(c.init_variance), self.variances(c.min_variance)
        if c.solver == "mppi":
            return MPPI(c.num_samples, c.iterations, init_variance=init, final_variance=least)
        return CEM(
            c.num_samples, c.num_elites, c.iterations, init_variance=init, min_variance=least
        )

    def variances(self, fraction: float) -> Tensor:
        """``fraction * range^2`` per push coordinate, ``[5]``, taken as ``(sqrt(fraction)
        * range)^2``: the same numbers as the spreads given as standard deviations."""
        return (math.sqrt(fraction) * (self.high - self.low)).square()

    def assess(self, theta: Tensor, problem: Problem, seed: int) -> SkillPlan:
        """Score ``theta [S, 5]`` on ``problem``'s particles with the draws of ``seed``."""
        ev: Evaluation = problem.evaluate(theta.unsqueeze(0), torch.Generator().manual_seed(seed))
        trajectory = ev.trajectory
        assert isinstance(trajectory, ParticleTrajectory)
        poses = trajectory.particles[0, -1, :, :7]
        segments = self._segments(trajectory.particles[0], theta)
        return SkillPlan(
            theta=theta,
            cross_entropy=float(-self.goal.log_prob(poses).mean()),
            goal_loss=float(ev.goal_loss[0]),
            predicted_success=float(self.contains(poses).to(poses.dtype).mean()),
            cost=float(ev.cost[0]),
            trajectory=trajectory,
            segments=segments,
        )

    def _segments(self, particles: Tensor, theta: Tensor) -> tuple[Tensor, Tensor]:
        """World push segments ``[S, P, 3]`` of ``theta [S, 5]`` on ``particles [S + 1, P, 14]``."""
        start, end, _ = self.dynamics.layout(particles[:-1], theta.unsqueeze(-2))
        shape = particles[:-1, :, :3].shape
        return start.expand(shape), end.expand(shape)

    # -- search ------------------------------------------------------------------------
    def plan_length(
        self,
        steps: int,
        generator: torch.Generator,
        progress: Callable[[], None] | None,
        warm: Tensor | None = None,
    ) -> tuple[SkillPlan, list[float]]:
        """One search for a ``steps``-push plan, polished and scored on fresh particles;
        returns the plan and the solver's best-cost history. ``warm [steps, 5]`` starts
        the search (default: the middle of the push ranges)."""
        c = self.config

        def seed() -> int:
            return int(torch.randint(2**62, (1,), generator=generator))

        search = self.problem(steps, self.particles(c.particles, generator))
        found = self.solver().solve(search, init=warm, seed=seed(), progress=progress)
        tune = self.problem(steps, self.particles(c.eval_particles, generator))
        crn, polish = seed(), CoordinateSearch(c.refine_rounds)
        start = min(
            (found.actions, found.info["mean"]),
            key=lambda theta: CoordinateSearch(0).solve(tune, init=theta, seed=crn).cost,
        )
        theta = polish.solve(tune, init=start, seed=crn).actions
        # the plan was chosen on these particles and draws: report it on fresh ones
        check = self.problem(steps, self.particles(c.eval_particles, generator))
        return self.assess(theta, check, seed()), found.history

    def solve(
        self,
        seed: int = 0,
        progress: Callable[[], None] | None = None,
        warm: Tensor | None = None,
    ) -> SkillPlan:
        """Plans of 1..``max_steps`` pushes; the shortest good enough one (module docstring).

        If the longest plan falls short of ``accept`` it is searched again
        (``restarts`` times at most, each from the generator's next state),
        keeping the plan predicted to succeed most often: CEM in ten dimensions
        sometimes settles on a poor local optimum (measured on cabinet-dense: one seed
        in three). A shorter length that falls short needs no restart: the next length
        is tried anyway. ``warm [S, 5]`` (e.g. the rest of a previous plan when
        re-planning) starts the search of its own length.
        """
        start = time.perf_counter()
        c = self.config
        generator = torch.Generator().manual_seed(int(seed))
        tried: list[dict[str, Any]] = []
        plans: list[SkillPlan] = []
        for steps in range(1, c.max_steps + 1):
            kept: SkillPlan | None = None
            init = warm if warm is not None and warm.shape[0] == steps else None
            for attempt in range(1 + (c.restarts if steps == c.max_steps else 0)):
                plan, history = self.plan_length(steps, generator, progress, init)
                tried.append(
                    {
                        "steps": steps,
                        "attempt": attempt,
                        "cost": plan.cost,
                        "goal_loss": plan.goal_loss,
                        "cross_entropy": plan.cross_entropy,
                        "predicted_success": plan.predicted_success,
                        "history": history,
                    }
                )
                if kept is None or plan.predicted_success > kept.predicted_success:
                    kept = plan
                if kept.predicted_success >= c.accept:
                    break
            assert kept is not None
            plans.append(kept)
            if kept.predicted_success >= c.accept:
                break
        chosen = shortest_good_enough(plans, c.accept, c.tolerance)
        chosen.tried = tried
        chosen.wall_time_s = time.perf_counter() - start
        chosen.seed = int(seed)
        chosen.reachable = any(t["predicted_success"] > 0 for t in tried)
        return chosen
