"""The intercept closed loop: world, Kalman filter, adaptive horizon, MPPI in MPC.

See :mod:`skillplan.tasks.intercept.task` for the method (paper Sec. 8.3, App. D.3).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from skillplan.devices import seeded_generator
from skillplan.distributions import Gaussian
from skillplan.losses import kl_divergence
from skillplan.planning import Problem, StateConstraint
from skillplan.propagation import LinearDynamics, UnscentedTransform
from skillplan.solvers import MPC, MPPI, Plan, horizon_from_divergence
from skillplan.tasks.intercept.config import Config, obstacle_violation
from skillplan.tasks.intercept.kalman import (
    double_integrator,
    kalman_predict,
    kalman_project,
    kalman_update,
    white_noise_acceleration,
)

DTYPE = torch.float64


def adaptive_horizon(divergences: Sequence[float], config: Config) -> int:
    """Shortest ``h`` in ``[H_min, H_max]`` with ``g(divergences[h]) <= h`` (App. D.3).

    ``g`` is :func:`~skillplan.solvers.horizon_from_divergence` with
    ``config.kl_far``; ``divergences[h]`` is ``KL(q_agent || p_h)`` for the target
    belief projected ``h`` steps (``H_max + 1`` entries). See
    :mod:`skillplan.tasks.intercept.task` for why a fixed point.
    """
    c = config
    if len(divergences) != c.horizon_max + 1:
        raise ValueError(f"need {c.horizon_max + 1} divergences, got {len(divergences)}")
    return next(
        h
        for h in range(c.horizon_min, c.horizon_max + 1)
        if horizon_from_divergence(divergences[h], c.kl_far, c.horizon_min, c.horizon_max) <= h
    )


@dataclass
class Episode:
    """Everything one closed loop produced, over ``S`` executed MPC steps.

    Entry ``k`` of the per-state lists is the state after ``k`` executed actions
    (``S + 1`` entries); entry ``k`` of the per-step lists belongs to the plan made
    at step ``k`` (``S`` entries).

    Attributes:
        agent: true agent states ``[4]`` (position, velocity).
        target: true target states ``[4]``.
        observations: noisy target position observations ``[2]``.
        belief_means, belief_covs: filtered target belief ``[4]``, ``[4, 4]``.
        goal_means, goal_covs: per step, the projected target position belief
            used as the goal ``[2]``, ``[2, 2]``.
        horizons: per step, the adaptive horizon.
        divergences: per step, ``KL(q_agent || p_H)`` at the chosen horizon.
        plans: per step, the MPPI plan.
        wall_time_s: closed-loop time.
    """

    config: Config
    agent: list[Tensor] = field(default_factory=list)
    target: list[Tensor] = field(default_factory=list)
    observations: list[Tensor] = field(default_factory=list)
    belief_means: list[Tensor] = field(default_factory=list)
    belief_covs: list[Tensor] = field(default_factory=list)
    goal_means: list[Tensor] = field(default_factory=list)
    goal_covs: list[Tensor] = field(default_factory=list)
    horizons: list[int] = field(default_factory=list)
    divergences: list[float] = field(default_factory=list)
    plans: list[Plan] = field(default_factory=list)
    wall_time_s: float = 0.0

    def distances(self) -> Tensor:
        """True agent-target distance after each executed step, ``[S + 1]``."""
        return (torch.stack(self.agent)[:, :2] - torch.stack(self.target)[:, :2]).norm(dim=-1)


class _ClosedLoop:
    """The world (true agent and target, sampled noise) and the agent's filter."""

    H = torch.cat([torch.eye(2, dtype=DTYPE), torch.zeros(2, 2, dtype=DTYPE)], 1)

    def __init__(self, config: Config, seed: int, check_each_step: bool = False) -> None:
        self.config = c = config
        self.check_each_step = check_each_step
        A, B = double_integrator(c.dt)
        self.dynamics = LinearDynamics(A, B, white_noise_acceleration(c.dt, c.agent_noise))
        self.F = A  # the target is a double integrator with zero acceleration
        self.Q = white_noise_acceleration(c.dt, c.target_model_noise)
        self.generator = seeded_generator(seed)
        self.self_cov = c.agent_std**2 * torch.eye(4, dtype=DTYPE)
        self.bounds = (
            torch.full((2,), -c.max_accel, dtype=DTYPE),
            torch.full((2,), c.max_accel, dtype=DTYPE),
        )
        self.constraint = StateConstraint(obstacle_violation(c))
        self.episode = Episode(c)
        zero = torch.zeros(2, dtype=DTYPE)
        self.agent = torch.tensor([*c.agent_start, 0.0, 0.0], dtype=DTYPE)
        self.target = torch.tensor([*c.target_start, *c.target_velocity], dtype=DTYPE)
        z = self.observe()
        std = float(c.observation_std((z - self.agent[:2]).norm()))
        self.mean = torch.cat([z, zero])
        self.cov = torch.diag(
            torch.tensor([std, std, c.target_velocity_std, c.target_velocity_std], dtype=DTYPE) ** 2
        )
        self.record(z)

    def observe(self) -> Tensor:
        """Noisy target position ``[2]``, noise from the true distance."""
        d = (self.target[:2] - self.agent[:2]).norm()
        noise = torch.randn(2, generator=self.generator, dtype=DTYPE)
        return self.target[:2] + self.config.observation_std(d) * noise

    def record(self, z: Tensor) -> None:
        ep = self.episode
        ep.agent.append(self.agent)
        ep.target.append(self.target)
        ep.observations.append(z)
        ep.belief_means.append(self.mean)
        ep.belief_covs.append(self.cov)

    def agent_belief(self) -> Gaussian:
        return Gaussian(self.agent, self.self_cov)

    def horizon(self, step: int) -> int:
        """Adaptive horizon: shortest ``h`` whose own divergence asks for no more (module doc)."""
        c = self.config
        # kept for :meth:`problem`, which MPC calls next with the chosen horizon
        self.projected = kalman_project(
            self.mean, self.cov, self.F, self.Q, c.horizon_max, self.check_each_step
        )
        means, covs = self.projected
        agent = Gaussian(self.agent[:2], self.self_cov[:2, :2])
        kl = kl_divergence(agent, Gaussian(means[:, :2], covs[:, :2, :2])).tolist()
        h = adaptive_horizon(kl, c)
        self.episode.divergences.append(kl[h])
        self.episode.horizons.append(h)
        return h

    def problem(self, step: int, horizon: int) -> Problem:
        d = 2 if self.config.goal_space == "position" else 4
        mean, cov = self.projected[0][horizon], self.projected[1][horizon]
        self.episode.goal_means.append(mean[:2])
        self.episode.goal_covs.append(cov[:2, :2])
        return Problem(
            self.dynamics,
            self.agent_belief(),
            Gaussian(mean[:d], cov[:d, :d]),
            horizon,
            loss="ce",
            projection="I",
            goal_map=(lambda x: x[..., :2]) if d == 2 else None,
            constraints=(self.constraint,),
            action_bounds=self.bounds,
            propagator=UnscentedTransform(self.config.beta),
        )

    def execute(self, step: int, action: Tensor, plan: Plan) -> bool:
        """Apply ``action``, move the target, observe it and update the filter."""
        c = self.config
        self.episode.plans.append(plan)
        self.agent = self.dynamics.sample_step(self.agent, action, self.generator)
        self.target = self.target @ self.F.mT
        self.mean, self.cov = kalman_predict(self.mean, self.cov, self.F, self.Q)
        z = self.observe()
        std = c.observation_std((self.mean[:2] - self.agent[:2]).norm())
        R = std**2 * torch.eye(2, dtype=DTYPE)
        self.mean, self.cov = kalman_update(self.mean, self.cov, z, self.H, R)
        self.record(z)
        return False


def simulate(
    config: Config, *, seed: int = 0, progress: bool = False, check_each_step: bool = False
) -> Episode:
    """Run the closed loop: plan (MPPI in MPC), act, observe, filter; ``config.steps`` times.

    The world noise (agent motion, observations) and the MPPI samples come from
    two independent streams derived from ``seed``. ``check_each_step`` runs the
    projection's argument checks at every predict (the benchmark's baseline).
    """
    world_seed, solver_seed = (int(s) for s in np.random.SeedSequence(seed).generate_state(2))
    loop = _ClosedLoop(config, world_seed, check_each_step)
    c = config

    def mppi(step: int) -> MPPI:
        first, last = c.variances(step)
        return MPPI(c.num_samples, c.iterations_per_step, first, last, c.temperature, c.penalty)

    mpc = MPC(mppi(0), c.horizon_max)
    bar = tqdm(total=c.steps, desc="intercept MPC", disable=not progress, leave=False)

    def execute(step: int, action: Tensor, plan: Plan) -> bool:
        bar.update()
        return loop.execute(step, action, plan)

    start = time.perf_counter()
    with bar:
        # each step's MPPI carries its slice of the variance schedule
        mpc.run(
            loop.problem,
            execute,
            c.steps,
            horizon_fn=loop.horizon,
            solver_fn=mppi,
            seed=solver_seed,
        )
    loop.episode.wall_time_s = time.perf_counter() - start
    return loop.episode
