"""Skill planning to a goal mixture with a learned push model (Sec. 8.5, App. E.4).

A plan is a sequence of ``S`` pushes, each given by the five push coordinates of
:mod:`skillplan.skills.pushes`. It is scored by **Monte Carlo chaining** (Sec.
8.5): particles of the initial belief are pushed through the skill-effect model,
one sample per particle and step, ``x_{t+1} ~ f(x_t, theta_t)``, and the terminal
particles give the cross-entropy of the goal mixture under the predicted terminal
distribution (the I-projection form, ``-1/P sum_i log p_goal(x_T^i)``). The
costs of App. E.4 and the scene (:mod:`skillplan.skills.costs`) are added:

``J = CE + sum_t (w_off o_t^2 + w_h h_t^2 + w_face a_t) + w_pre * pre-push penetration
+ w_path * end-effector path penetration + w_obj * predicted object penetration``,
penetrations and ``a_t`` averaged over particles and summed over steps. The running
cost is a prior for central, low, square contacts, where the push data are dense
(``skillplan collect --focus``) and the outcome is least sensitive: ``o_t, h_t`` are
the lateral offset and height fractions of each push, ``a_t`` the ``sin^2`` of the
angle between the push and the object's nearest principal axis
(:meth:`PushGeometry.misalignment`). A model still blurs the centimetre and the few
degrees on which sliding turns into slipping or turning, and CEM finds the pushes
whose outcome it over-rates (measured on cabinet-dense: an end-on slide 10 degrees
off the bottle's axis, predicted to keep the axis, turns it by 50 degrees in the
simulator).

CEM (App. D.2) searches ``[S, 5]`` within the training data's push ranges, for
``S = 1, 2, ..., max_steps``; of its best sample and its final mean, the one
with the lower cost on fresh particles is refined by a coordinate search on common
random numbers and scored again on fresh particles: that length's plan. The shortest plan
whose predicted success (fraction of fresh particles ending inside the goal
compartment) reaches ``accept`` is kept; if none does, the shortest whose predicted
success is within ``tolerance`` of the best ("the shortest plan whose cost is good
enough"). Success decides, not the cost: the cross-entropy of a Gaussian goal barely
separates a particle just outside the compartment from one just inside (measured
on cabinet-offset: a 1-push plan predicted to succeed 0.54 had a lower cost than
a 2-push plan predicted 0.88, which executes at about 0.9).

The first push is laid out against the belief's mean pose (what the robot
believes when it commits to the push) and applied to every particle; later
pushes are laid out against each particle's own pose, because the robot looks
at the object again before each push (as :func:`execute_plan` does).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import roma
import torch
from torch import Tensor

from skillplan._validation import check_positive_int
from skillplan.skills.costs import object_penetration, path_penetration
from skillplan.skills.pushes import THETA_NAMES, PushGeometry
from skillplan.solvers.cem import cem_refit, cem_sample

__all__ = ["Chain", "PlannerConfig", "SkillPlan", "SkillPlanner", "perturb_poses"]


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`SkillPlanner`.

    Attributes:
        particles: initial-belief particles per candidate during the search.
        eval_particles: fresh particles for the final check of each plan length.
        samples, elites, iterations: CEM's ``N``, ``K`` and ``I`` (App. D.2).
        max_steps: longest plan tried.
        accept: predicted success that stops the search at a shorter plan.
        tolerance: if no plan length reaches ``accept``, the shortest plan whose
            predicted success is within this of the best is kept.
        refine_rounds: rounds of coordinate search after CEM (:meth:`SkillPlanner.refine`).
        restarts: further CEM runs for the longest plan if it falls short of ``accept``.
        init_std, min_std: CEM's initial and smallest standard deviation, as
            fractions of each push coordinate's range.
        offset_weight, height_weight: running cost per push on the squared lateral
            offset and height fractions (``theta[2]``, ``theta[1]``): a preference for
            central, low contacts where the model cannot tell them apart.
        face_weight: running cost per push on its misalignment with the object's
            principal axes (module docstring).
        prepush_weight, path_weight, object_weight: weights (per metre of
            penetration) of the pre-push, end-effector path and object costs.
    """

    particles: int = 64
    eval_particles: int = 512
    samples: int = 256
    elites: int = 24
    iterations: int = 10
    max_steps: int = 2
    accept: float = 0.9
    tolerance: float = 0.02
    refine_rounds: int = 4
    restarts: int = 1
    init_std: float = 0.5
    min_std: float = 0.01
    offset_weight: float = 25.0
    height_weight: float = 4.0
    face_weight: float = 20.0
    prepush_weight: float = 1000.0
    path_weight: float = 1000.0
    object_weight: float = 1000.0

    @classmethod
    def reduced(cls, max_steps: int = 2, accept: float = 0.9) -> PlannerConfig:
        """Tiny search settings for tests, notebooks and ``reproduce --quick``."""
        return cls(
            particles=16,
            eval_particles=64,
            samples=32,
            elites=6,
            iterations=2,
            max_steps=max_steps,
            accept=accept,
            restarts=0,
        )

    def __post_init__(self) -> None:
        for name in ("particles", "eval_particles", "samples", "elites", "iterations"):
            check_positive_int(name, getattr(self, name))
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {self.max_steps!r}")
        for name in ("refine_rounds", "restarts"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        if self.elites > self.samples:
            raise ValueError("elites must not exceed samples")
        if not 0.0 <= self.accept <= 1.0:
            raise ValueError(f"accept must lie in [0, 1], got {self.accept}")
        if not 0.0 <= self.tolerance <= 1.0:
            raise ValueError(f"tolerance must lie in [0, 1], got {self.tolerance}")
        if not 0 < self.min_std <= self.init_std:
            raise ValueError("need 0 < min_std <= init_std")


def perturb_poses(
    mean: Tensor,
    com: Tensor,
    n: int,
    position_std: float,
    yaw_std: float,
    generator: torch.Generator,
) -> Tensor:
    """``n`` poses ``[n, 7]`` about ``mean [7]``: planar Gaussian COM shift and yaw about the COM.

    The object keeps its resting tilt and height; ``com [3]`` is its centre of mass
    in the object frame.
    """
    dtype = mean.dtype
    noise = torch.randn(n, 3, generator=generator, dtype=dtype)
    yaw = noise[:, 2] * yaw_std
    turn = torch.zeros(n, 4, dtype=dtype)
    turn[:, 2], turn[:, 3] = torch.sin(yaw / 2), torch.cos(yaw / 2)
    quat = roma.quat_product(turn, mean[3:].expand(n, 4))
    center = mean[:3] + roma.unitquat_to_rotmat(mean[3:]) @ com
    center = center + torch.cat([position_std * noise[:, :2], torch.zeros(n, 1, dtype=dtype)], 1)
    origin = center - (roma.unitquat_to_rotmat(quat) @ com.unsqueeze(-1)).squeeze(-1)
    return torch.cat([origin, quat], -1)


@dataclass
class Chain:
    """Monte Carlo chaining of candidate plans ``[N, S, 5]`` through the model.

    Attributes:
        poses: ``S + 1`` tensors ``[N, P, 7]``: the particles before each push and at the end.
        starts, ends: ``S`` tensors ``[N, P, 3]``: world end-effector segments.
        prepush, path, collision: ``[N]`` penetration costs summed over steps (m).
        misalignment: ``[N]`` particle-mean push misalignment summed over steps.
    """

    poses: list[Tensor]
    starts: list[Tensor]
    ends: list[Tensor]
    prepush: Tensor
    path: Tensor
    collision: Tensor
    misalignment: Tensor


@dataclass
class SkillPlan:
    """The chosen plan and what the planner predicted for it."""

    theta: Tensor  # [S, 5]
    cross_entropy: float
    predicted_success: float
    cost: float
    chain: Chain  # of theta with the eval particles (N = 1)
    tried: list[dict[str, Any]] = field(default_factory=list)
    wall_time_s: float = 0.0
    seed: int = 0

    @property
    def num_steps(self) -> int:
        return int(self.theta.shape[0])

    def steps(self) -> list[dict[str, Any]]:
        """``[{skill, params}]`` with the push coordinates (and the first push in world terms)."""
        out = []
        for s in range(self.num_steps):
            params: dict[str, Any] = {
                k: float(v) for k, v in zip(THETA_NAMES, self.theta[s], strict=True)
            }
            params["yaw_deg"] = math.degrees(params["yaw"])
            if s == 0:
                params["start_world"] = self.chain.starts[0][0, 0].tolist()
                params["end_world"] = self.chain.ends[0][0, 0].tolist()
            out.append({"skill": "push", "params": params})
        return out


def _fork(generator: torch.Generator) -> Tensor:
    """The state of a new generator seeded from ``generator`` (an independent stream)."""
    seed = int(torch.randint(2**62, (1,), generator=generator))
    return torch.Generator().manual_seed(seed).get_state()


def _shortest_good_enough(plans: list[SkillPlan], accept: float, tolerance: float) -> SkillPlan:
    """The shortest plan predicted to succeed ``>= accept``, or else the shortest whose
    predicted success is within ``tolerance`` of the best (``plans`` are ordered by length)."""
    for plan in plans:
        if plan.predicted_success >= accept:
            return plan
    bar = max(p.predicted_success for p in plans) - tolerance
    return next(p for p in plans if p.predicted_success >= bar)


class SkillPlanner:
    """CEM over push sequences scored by Monte Carlo chaining (module docstring).

    Args:
        model: skill-effect model with ``sample(initial [..., 7], push [..., 14], generator)``.
        pushes: the push layout (object, data ranges, pusher radius).
        goal_log_prob: ``log p_goal`` of poses ``[..., 7]`` -> ``[...]`` (float64).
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
        goal_log_prob: Callable[[Tensor], Tensor],
        contains: Callable[[Tensor], Tensor],
        boxes: tuple[Tensor, Tensor],
        initial_mean: Tensor,
        position_std: float,
        yaw_std: float,
        config: PlannerConfig | None = None,
    ) -> None:
        self.model, self.pushes, self.config = model, pushes, config or PlannerConfig()
        self.goal_log_prob, self.contains = goal_log_prob, contains
        self.centers, self.half_extents = (b.to(pushes.dtype) for b in boxes)
        self.initial_mean = initial_mean.to(pushes.dtype)
        self.position_std, self.yaw_std = float(position_std), float(yaw_std)
        self.low, self.high = pushes.bounds()

    # -- prediction --------------------------------------------------------------------
    def particles(self, n: int, generator: torch.Generator) -> Tensor:
        """``n`` draws ``[n, 7]`` from the initial belief."""
        return perturb_poses(
            self.initial_mean, self.pushes.com, n, self.position_std, self.yaw_std, generator
        )

    def clip(self, theta: Tensor) -> Tensor:
        """``theta [..., 5]`` clipped to the data's push ranges."""
        return torch.maximum(torch.minimum(theta, self.high), self.low)

    @torch.no_grad()
    def chain(self, theta: Tensor, particles: Tensor, generator: torch.Generator) -> Chain:
        """Push ``particles [P, 7]`` through plans ``theta [N, S, 5]`` (Sec. 8.5 chaining)."""
        n, steps = theta.shape[:2]
        geo, dt = self.pushes, self.pushes.dtype
        pose = particles.to(dt).expand(n, *particles.shape)
        anchor = self.initial_mean.expand(n, 1, 7)
        zero = torch.zeros(n, dtype=dt)
        out = Chain([pose], [], [], zero, zero.clone(), zero.clone(), zero.clone())
        for s in range(steps):
            start, end, quat = geo.segment(anchor if s == 0 else pose, theta[:, s, None])
            start, end = start.expand_as(pose[..., :3]), end.expand_as(pose[..., :3])
            push = geo.object_frame(pose, start, end, quat.expand_as(pose[..., 3:]))
            out.prepush += geo.prepush_penetration(push).mean(-1)
            out.misalignment += geo.misalignment(push).mean(-1)
            out.path += path_penetration(
                start, end, geo.radius, self.centers, self.half_extents
            ).mean(-1)
            pose = self.model.sample(pose.float(), push.float(), generator).to(dt)
            pose = torch.cat(
                [pose[..., :3], pose[..., 3:] / pose[..., 3:].norm(dim=-1, keepdim=True)], -1
            )
            hull = geo.world_hull(pose)
            out.collision += object_penetration(hull, self.centers, self.half_extents).mean(-1)
            out.poses.append(pose)
            out.starts.append(start)
            out.ends.append(end)
        return out

    def score(self, chain: Chain, theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``(cost [N], cross_entropy [N], predicted_success [N])`` of plans ``theta [N, S, 5]``."""
        c = self.config
        final = chain.poses[-1]
        cross_entropy = -self.goal_log_prob(final).mean(-1)
        running = (
            c.offset_weight * theta[..., 2].square() + c.height_weight * theta[..., 1].square()
        )
        cost = (
            cross_entropy
            + running.sum(-1)
            + c.face_weight * chain.misalignment
            + c.prepush_weight * chain.prepush
            + c.path_weight * chain.path
            + c.object_weight * chain.collision
        )
        success = self.contains(final).to(final.dtype).mean(-1)
        return cost, cross_entropy, success

    # -- search ------------------------------------------------------------------------
    def search(
        self, steps: int, generator: torch.Generator, progress: Callable[[], None] | None = None
    ) -> tuple[Tensor, Tensor, list[float]]:
        """CEM for an ``steps``-push plan.

        Returns the best sample seen and the final sampling mean (``theta [S, 5]``
        each), and the best cost after each iteration. The best sample's cost is
        optimistic (the lowest of many noisy estimates); the mean averages the
        elites.
        """
        c = self.config
        width = self.high - self.low
        mean = ((self.low + self.high) / 2).expand(steps, 5).clone()
        std = (c.init_std * width).expand(steps, 5).clone()
        particles = self.particles(c.particles, generator)  # common to all candidates
        best, best_cost, history = mean, math.inf, []
        for _ in range(c.iterations):
            samples = cem_sample(mean, std, c.samples, generator, self.clip)
            cost, _, _ = self.score(self.chain(samples, particles, generator), samples)
            mean, std, elite = cem_refit(mean, std, samples, cost, c.elites)
            std = torch.maximum(std, c.min_std * width)
            if float(cost[elite[0]]) < best_cost:
                best_cost, best = float(cost[elite[0]]), samples[elite[0]].clone()
            history.append(best_cost)
            if progress is not None:
                progress()
        return best, self.clip(mean), history

    def evaluate(
        self, theta: Tensor, particles: Tensor, draws: torch.Tensor, seed: int = 0
    ) -> SkillPlan:
        """Score one plan ``theta [S, 5]`` on ``particles [P, 7]`` with the model draws of
        the generator state ``draws`` (the same state gives the same draws: common
        random numbers, so two plans are compared on equal terms)."""
        generator = torch.Generator().set_state(draws)
        chain = self.chain(theta.unsqueeze(0), particles, generator)
        cost, ce, success = (float(v[0]) for v in self.score(chain, theta.unsqueeze(0)))
        return SkillPlan(theta, ce, success, cost, chain, seed=int(seed))

    def refine(self, plan: SkillPlan, particles: Tensor, draws: Tensor, rounds: int) -> SkillPlan:
        """Coordinate search about ``plan.theta`` on common random numbers.

        Each round tries every coordinate of every push one step up and down (a
        tenth of its range at first, halved after a round without improvement) and
        keeps what lowers the cost. CEM's noisy ranking leaves its plans short of the
        data's bounds (e.g. a slide's travel 3 cm under the longest push the model
        predicts best); this closes such gaps.
        """
        step = 0.1 * (self.high - self.low)
        best = plan
        for _ in range(rounds):
            improved = False
            for s in range(best.theta.shape[0]):
                for k in range(best.theta.shape[1]):
                    for sign in (1.0, -1.0):
                        theta = best.theta.clone()
                        theta[s, k] += sign * step[k]
                        theta = self.clip(theta)
                        if torch.equal(theta, best.theta):
                            continue
                        candidate = self.evaluate(theta, particles, draws, plan.seed)
                        if candidate.cost < best.cost:
                            best, improved = candidate, True
            if not improved:
                step = step / 2
        return best

    def plan_length(
        self, steps: int, generator: torch.Generator, seed: int, progress: Callable[[], None] | None
    ) -> tuple[SkillPlan, list[float]]:
        """One CEM search for a ``steps``-push plan, refined and scored on fresh particles;
        returns the plan and CEM's best-cost history."""
        c = self.config
        best, mean, history = self.search(steps, generator, progress)
        tune = self.particles(c.eval_particles, generator)
        draws = _fork(generator)
        plan = min(
            (self.evaluate(theta, tune, draws, seed) for theta in (best, mean)),
            key=lambda p: p.cost,
        )
        plan = self.refine(plan, tune, draws, c.refine_rounds)
        # the plan was chosen on these particles and draws: report it on fresh ones
        check = self.particles(c.eval_particles, generator)
        return self.evaluate(plan.theta, check, _fork(generator), seed), history

    def solve(self, seed: int = 0, progress: Callable[[], None] | None = None) -> SkillPlan:
        """Plans of 1..``max_steps`` pushes; the shortest good enough one (module docstring).

        If the longest plan falls short of ``accept`` it is searched again
        (``restarts`` times at most, each CEM run from the generator's next state),
        keeping the plan predicted to succeed most often: CEM in ten dimensions
        sometimes settles on a poor local optimum (measured on cabinet-dense: one seed
        in three). A shorter length that falls short needs no restart: the next length
        is tried anyway.
        """
        start = time.perf_counter()
        c = self.config
        generator = torch.Generator().manual_seed(int(seed))
        tried: list[dict[str, Any]] = []
        plans: list[SkillPlan] = []
        for steps in range(1, c.max_steps + 1):
            kept: SkillPlan | None = None
            for attempt in range(1 + (c.restarts if steps == c.max_steps else 0)):
                plan, history = self.plan_length(steps, generator, seed, progress)
                tried.append(
                    {
                        "steps": steps,
                        "attempt": attempt,
                        "cost": plan.cost,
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
        chosen = _shortest_good_enough(plans, c.accept, c.tolerance)
        chosen.tried = tried
        chosen.wall_time_s = time.perf_counter() - start
        return chosen
