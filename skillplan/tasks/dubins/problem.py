"""The Dubins NLP of a config (paper eq. 20, App. D.1): belief, goal, constraints, Problem.

:func:`build` turns a :class:`~skillplan.tasks.dubins.config.Config` into a
:class:`Setup`: the :class:`~skillplan.planning.Problem` with the obstacle constraints on
the mean and every sigma point (eq. 20g), the workspace bounds on the mean (eq. 20c), the
goal over the terminal position, and the point route seeds drive to.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.distributions import Distribution

from skillplan.planning import Problem, StateConstraint
from skillplan.propagation import GaussianBelief, UnscentedTransform
from skillplan.tasks.dubins.config import Config
from skillplan.tasks.dubins.goals import classifier_samples, gmm_modes, make_goal
from skillplan.tasks.dubins.map import DubinsCar, DubinsWorld, signed_distance

__all__ = ["Setup", "bounds_constraint", "build", "obstacle_constraint", "position"]


def obstacle_constraint(
    centers: Tensor, radii: Tensor, margin: float
) -> Callable[[Tensor], Tensor]:
    """``x [..., 3] -> margin - sdf(x) [..., 1]``: feasible (``<= 0``) when clear by ``margin``."""

    def fn(x: Tensor) -> Tensor:
        return margin - signed_distance(x[..., :2], centers, radii).amin(-1, keepdim=True)

    return fn


def bounds_constraint(world: DubinsWorld, margin: float) -> Callable[[Tensor], Tensor]:
    """``x [..., 3] -> [..., 1]``: ``margin`` plus the largest excursion outside the bounds."""
    (x0, x1), (y0, y1) = world.bounds
    low = torch.tensor([x0, y0], dtype=torch.float64)
    high = torch.tensor([x1, y1], dtype=torch.float64)

    def fn(x: Tensor) -> Tensor:
        p = x[..., :2]
        return margin + torch.cat([low - p, p - high], -1).amax(-1, keepdim=True)

    return fn


def position(x: Tensor) -> Tensor:
    """The goal map: state ``[..., 3]`` -> position ``[..., 2]``."""
    return x[..., :2]


@dataclass
class Setup:
    """Everything :func:`run` builds before solving.

    Attributes:
        problem: the NLP (paper eq. 20) as a :class:`~skillplan.planning.Problem`.
        goal: goal distribution over positions.
        dynamics: the car.
        target: the point route seeds drive to ``(x, y)``.
        positives, negatives: classifier training samples (``None`` for other goals).
    """

    problem: Problem
    goal: Distribution
    dynamics: DubinsCar
    target: tuple[float, float]
    positives: Tensor | None = None
    negatives: Tensor | None = None


def build(config: Config, seed: int = 0) -> Setup:
    """The problem, goal and seed target of ``config``; ``seed`` trains the classifier."""
    world = config.world
    dynamics = DubinsCar(config.dt, config.noise_variance)
    start = torch.tensor(config.initial_state, dtype=torch.float64)
    belief = GaussianBelief.from_covariance(
        start, config.initial_variance * torch.eye(3, dtype=torch.float64)
    )
    positives = negatives = None
    data = None
    if config.goal == "classifier":
        positives, negatives = classifier_samples(
            world,
            config.center,
            config.classifier_positives,
            config.classifier_negatives,
            seed,
        )
        data = (positives, negatives)
    goal = make_goal(
        config.goal,
        world,
        config.center,
        config.covariance,
        classifier_data=data,
        classifier_epochs=config.classifier_epochs,
        seed=seed,
    )
    centers, radii = world.obstacle_tensors()
    r_max = math.tan(config.psi_max)
    constraints = [
        StateConstraint(obstacle_constraint(centers, radii, config.clearance_margin)),
        StateConstraint(bounds_constraint(world, config.clearance_margin), on="mean"),
    ]
    problem = Problem(
        dynamics,
        belief,
        goal,
        config.horizon,
        loss=config.loss,
        projection=str(config.projection),
        goal_map=position,
        constraints=constraints,
        action_bounds=(
            torch.tensor([0.0, -r_max], dtype=torch.float64),
            torch.tensor([config.v_max, r_max], dtype=torch.float64),
        ),
        propagator=UnscentedTransform(config.beta),
    )
    return Setup(
        problem, goal, dynamics, _seed_target(config, goal, positives), positives, negatives
    )


def _seed_target(
    config: Config, goal: Distribution, positives: Tensor | None
) -> tuple[float, float]:
    """Where route seeds drive: the goal's mean, the mode ``init_mode``, the positives' mean."""
    if config.goal == "gmm":
        mode = gmm_modes(config.world, config.center)[config.init_mode]
        return float(mode[0]), float(mode[1])
    if config.goal == "classifier":
        assert positives is not None
        mean = positives.mean(0)
        return float(mean[0]), float(mean[1])
    if config.goal == "truncated":
        mean = goal.mean
        return float(mean[0]), float(mean[1])
    return config.center
