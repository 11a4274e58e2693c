"""Planning and evaluating the ball task: scene objects, CEM plans, stochastic rollouts."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from tqdm import tqdm

from skillplan.devices import seeded_generator
from skillplan.distributions import Dirac, Gaussian
from skillplan.fitting import fit_gaussian
from skillplan.losses import kl_divergence
from skillplan.propagation import MeanOnly, UnscentedTransform, chain_samples
from skillplan.solvers import CEM
from skillplan.tasks.ball.config import POINT_OBJECTIVES, Config
from skillplan.tasks.ball.dynamics import (
    BallDynamics,
    LaunchProblem,
    NoiseAmplifier,
    StartSegment,
    position,
)


@dataclass
class Scene:
    """The objects a :class:`Config` describes (float64)."""

    dynamics: BallDynamics
    segment: StartSegment
    goal: Gaussian
    launch_covariance: Tensor  # [6, 6]

    @classmethod
    def from_config(cls, c: Config) -> Scene:
        dtype = torch.float64
        amplifier = NoiseAmplifier(
            c.amplifier_center, c.amplifier_std, c.amplifier_variance, c.nominal_variance
        )
        dynamics = BallDynamics(c.dt, c.friction, c.gravity, c.mass, amplifier)
        goal = Gaussian(
            torch.tensor(c.goal_mean, dtype=dtype), torch.tensor(c.goal_covariance, dtype=dtype)
        )
        launch_cov = c.launch_variance * torch.eye(6, dtype=dtype)
        return cls(dynamics, StartSegment(*c.start_segment), goal, launch_cov)

    def problem(self, c: Config, goal: Gaussian | Dirac) -> LaunchProblem:
        """The launch problem of ``c.objective`` towards ``goal``."""
        point = c.objective in POINT_OBJECTIVES
        propagator = MeanOnly() if c.objective == "deterministic" else UnscentedTransform(c.beta)
        return LaunchProblem(
            self.dynamics,
            self.segment,
            self.launch_covariance,
            goal,
            steps=c.horizon,
            max_speed=c.max_speed,
            aim=self.goal.loc if c.velocity_frame == "aim" else None,
            loss="ce" if point else c.objective,
            projection="M" if point else "I",
            propagator=propagator,
        )

    def initial_guess(self, problem: LaunchProblem, target: Tensor, max_speed: float) -> Tensor:
        """CEM's initial mean ``[1, 3]``: from the segment's middle straight at ``target [2]``,
        at the speed whose continuous stopping distance ``v^2 / (2 mu_f g)`` reaches it."""
        start = self.segment.point(target.new_zeros(()))
        offset = target - start
        d = self.dynamics
        speed = math.sqrt(2 * d.friction * d.gravity * float(offset.norm()))
        world = offset / offset.norm().clamp_min(1e-12) * speed
        if problem.aim is not None:  # the same velocity in the launch frame
            along = problem.aim - start
            along = along / along.norm()
            across = torch.stack([-along[1], along[0]])
            world = torch.stack([world @ along, world @ across])
        return torch.cat([target.new_zeros(1), world.clamp(-max_speed, max_speed)]).unsqueeze(0)


@dataclass
class Outcome:
    """Plans and their evaluation (tensors; :func:`summarize` makes the report).

    Attributes:
        launches: ``[P, 3]`` plan parameters ``(s, v_1, v_2)`` (velocity in the
            configured frame), ``P`` plans.
        velocities: ``[P, 2]`` launch velocities in world axes.
        mean_paths: ``[P, H + 1, 2]`` predicted mean positions.
        predicted_covs: ``[P, H + 1, 2, 2]`` predicted position covariances.
        targets: ``[P, 2]`` goal point of each plan (the goal mean for kl / ce).
        costs: ``[P]`` planned objective values.
        rollouts: ``[P, R, H + 1, 6]`` stochastic rollouts of each plan.
        fit: the MLE Gaussian of all terminal positions.
        kl_to_goal: ``KL(fit || goal)``.
        plan_time_s: total CEM time.
        histories: best CEM cost after each iteration, per plan.
    """

    launches: Tensor
    velocities: Tensor
    mean_paths: Tensor
    predicted_covs: Tensor
    targets: Tensor
    costs: Tensor
    rollouts: Tensor
    fit: Gaussian
    kl_to_goal: float
    plan_time_s: float
    histories: list[list[float]]


def _sample_gaussian(g: Gaussian, n: int, generator: torch.Generator) -> Tensor:
    """``n`` draws ``[n, d]`` of ``g`` from ``generator``."""
    eps = torch.randn(n, g.event_shape[0], generator=generator, dtype=g.loc.dtype)
    return g.loc + eps @ g.factor.mT


def plan_and_evaluate(config: Config, *, seed: int = 0, progress: bool = False) -> Outcome:
    """Plan ``config.objective`` with CEM, then evaluate by stochastic rollouts (Sec. 8.2)."""
    c = config
    scene = Scene.from_config(c)
    gen = seeded_generator(seed)
    if c.objective in POINT_OBJECTIVES:
        targets = _sample_gaussian(scene.goal, c.goal_samples, gen)  # [P, 2]
        goals: list[Gaussian | Dirac] = [Dirac(t) for t in targets]
    else:
        targets = scene.goal.loc.unsqueeze(0)
        goals = [scene.goal]
    plan_seeds = torch.randint(2**31 - 1, (len(goals),), generator=gen).tolist()
    solver = CEM(c.num_samples, c.num_elites, c.iterations, c.init_variance)
    launches, paths, covs, costs, histories = [], [], [], [], []
    plan_time = 0.0
    for goal, target, plan_seed in tqdm(
        list(zip(goals, targets, plan_seeds, strict=True)),
        desc=f"ball {c.objective}",
        disable=not progress,
    ):
        problem = scene.problem(c, goal)
        plan = solver.solve(
            problem, init=scene.initial_guess(problem, target, c.max_speed), seed=plan_seed
        )
        plan_time += plan.wall_time_s
        launches.append(plan.actions[0])
        paths.append(position(plan.trajectory.means))
        covs.append(plan.trajectory.covariances[..., :2, :2])
        costs.append(plan.cost)
        histories.append(plan.history)
    launch = torch.stack(launches)  # [P, 3]
    velocities = problem.velocity(launch)  # [P, 2], world axes
    x0 = problem.launch(launch).unsqueeze(-2)  # [P, 1, 6]
    x0 = x0 + _sample_gaussian(
        Gaussian(torch.zeros(6, dtype=x0.dtype), scene.launch_covariance),
        len(goals) * c.per_plan_rollouts,
        gen,
    ).reshape(len(goals), c.per_plan_rollouts, 6)
    passive = x0.new_zeros(len(goals), c.horizon, 0)
    rollouts = chain_samples(x0, passive, scene.dynamics, gen).movedim(-3, -2)  # [P, R, H + 1, 6]
    fit = fit_gaussian(position(rollouts[:, :, -1]).reshape(-1, 2))
    kl = float(kl_divergence(fit, scene.goal, "I"))
    return Outcome(
        launch,
        velocities,
        torch.stack(paths),
        torch.stack(covs),
        targets,
        torch.tensor(costs, dtype=torch.float64),
        rollouts,
        fit,
        kl,
        plan_time,
        histories,
    )
