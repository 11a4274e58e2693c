"""The planning problem: dynamics + belief + goal + loss + costs + constraints.

:class:`Problem` is the paper's eq. 20 in shooting form: the decision variables
are the actions ``U [T, m]``; means and covariances follow from the unscented
rollout (eq. 20d-e) instead of being extra decision variables with equality
constraints (the paper's direct transcription). Both have the same optima; the
shooting form is smaller and every candidate it scores is dynamically consistent.
Everything is batched: ``cost(actions [B, T, m]) -> [B]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.distributions import Distribution

from skillplan._validation import check_choice, check_event_vector, check_positive_int
from skillplan.distributions import Gaussian
from skillplan.losses import LOSSES, METHODS, PROJECTIONS, information_loss
from skillplan.propagation import (
    BeliefTrajectory,
    Dynamics,
    GaussianBelief,
    Propagator,
    UnscentedTransform,
    robust_cholesky,
    rollout,
)

GoalMap = Callable[[Tensor], Tensor]
RunningCost = Callable[[Tensor, Tensor], Tensor]
Constraint = Callable[[BeliefTrajectory, Tensor], Tensor]

LOSS_METHODS = (*METHODS, "sigma_points")


class StateConstraint:
    """Pointwise state constraint ``g(x) <= 0`` on sigma points (or means) of every step.

    Args:
        fn: ``x [..., n] -> [..., k]`` values, feasible when ``<= 0`` (e.g. minus
            the signed distance to each obstacle, paper Sec. 8.1).
        on: ``"sigma_points"`` (mean and every sigma point, paper eq. 20g) or ``"mean"``.
        steps: ``"all"`` or ``"terminal"``.
    """

    def __init__(
        self, fn: Callable[[Tensor], Tensor], on: str = "sigma_points", steps: str = "all"
    ) -> None:
        self.fn = fn
        self.on = check_choice("constraint target", on, ("sigma_points", "mean"))
        self.steps = check_choice("constraint steps", steps, ("all", "terminal"))

    def __call__(self, trajectory: BeliefTrajectory, actions: Tensor) -> Tensor:
        pts = (
            trajectory.sigma_points if self.on == "sigma_points" else trajectory.means[..., None, :]
        )
        if self.steps == "terminal":
            pts = pts[..., -1:, :, :]
        values = self.fn(pts)  # [B, T + 1, P, k]
        return values.flatten(-3)


@dataclass
class Evaluation:
    """Scores of a batch of action sequences.

    Attributes:
        cost: total objective ``[B]``.
        goal_loss: information-theoretic goal term ``[B]`` (paper eq. 20a).
        running_cost: expected running cost ``[B]`` (eq. 20b).
        constraints: values ``[B, C]``, feasible where ``<= 0``.
        trajectory: the beliefs, batch ``[B]``.
    """

    cost: Tensor
    goal_loss: Tensor
    running_cost: Tensor
    constraints: Tensor
    trajectory: BeliefTrajectory

    def select(self, i: int) -> Evaluation:
        """Sequence ``i`` of the batch, kept as a batch of one."""
        keep = slice(i, i + 1)
        return Evaluation(
            self.cost[keep],
            self.goal_loss[keep],
            self.running_cost[keep],
            self.constraints[keep],
            self.trajectory.index(keep),
        )

    @property
    def violation(self) -> Tensor:
        """Largest constraint violation per sequence ``[B]`` (0 when feasible)."""
        if self.constraints.shape[-1] == 0:
            return torch.zeros_like(self.cost)
        return self.constraints.clamp_min(0).amax(-1)


class Problem:
    """Plan ``T`` actions so the terminal belief matches a goal distribution.

    Args:
        dynamics: noise-free dynamics with process noise (:class:`Dynamics`).
        initial_belief: Gaussian belief over the state, batch ``[]``.
        goal: goal distribution over the goal space (state space, or the image of
            ``goal_map``).
        horizon: number of actions ``T``.
        loss: ``"ce"`` (cross-entropy) or ``"kl"``.
        projection: ``"I"`` (``E_q[-log p]``) or ``"M"`` (``E_p[-log q]``).
        goal_map: maps states ``[..., n]`` into the goal space ``[..., d]`` (car
            position, arm end-effector pose); pushed through with sigma points.
        running_cost: ``c(x [..., n], u [..., m]) -> [...]``, averaged over sigma points.
        constraints: callables ``(trajectory, actions [B, T, m]) -> [B, c]``, ``<= 0``.
        action_bounds: ``(low [m], high [m])``.
        propagator: belief propagation (default unscented, ``beta = 2``).
        loss_method: ``"auto"``, ``"closed"``, ``"unscented"``, ``"monte_carlo"``, or
            ``"sigma_points"`` (score the terminal sigma points mapped by
            ``goal_map`` under the goal directly; needed for goals over poses).
        goal_weight: multiplies the goal loss.
    """

    def __init__(
        self,
        dynamics: Dynamics,
        initial_belief: Gaussian,
        goal: Distribution,
        horizon: int,
        loss: str = "ce",
        projection: str = "I",
        goal_map: GoalMap | None = None,
        running_cost: RunningCost | None = None,
        constraints: Sequence[Constraint] = (),
        action_bounds: tuple[Tensor, Tensor] | None = None,
        propagator: Propagator | None = None,
        loss_method: str = "auto",
        goal_weight: float = 1.0,
    ) -> None:
        if not isinstance(initial_belief, Gaussian) or initial_belief.batch_shape != ():
            raise ValueError("initial_belief must be an unbatched Gaussian")
        self.dynamics = dynamics
        self.initial_belief = initial_belief
        self.goal = goal
        self.horizon = check_positive_int("horizon", horizon)
        self.loss = check_choice("loss", loss, LOSSES)
        self.projection = check_choice("projection", projection, PROJECTIONS)
        self.loss_method = check_choice("loss method", loss_method, LOSS_METHODS)
        if loss_method == "sigma_points" and (loss != "ce" or projection != "I"):
            raise ValueError("loss_method 'sigma_points' computes the I-projection cross-entropy")
        if projection == "I" and getattr(goal, "support_is_finite", False):
            raise ValueError(
                f"{type(goal).__name__} goal has finite support: the I-projection is infinite "
                "off the support; use projection='M' (paper Sec. 5.2.4)"
            )
        self.goal_map = goal_map
        self.running_cost = running_cost
        self.constraints = tuple(constraints)
        self.propagator: Propagator = propagator or UnscentedTransform(2.0)
        self.goal_weight = float(goal_weight)
        self.state_dim = initial_belief.event_shape[0]
        self.action_dim = dynamics.action_dim
        self.action_bounds = None if action_bounds is None else self._check_bounds(action_bounds)
        beta = getattr(self.propagator, "beta", math.sqrt(self.state_dim))
        if loss_method == "sigma_points" and beta**2 < self.state_dim:
            raise ValueError(
                f"loss_method 'sigma_points' needs beta >= sqrt(n) = "
                f"{math.sqrt(self.state_dim):.3g} (beta = {beta} gives the centre point a "
                "negative weight, which would reward low goal density at the mean)"
            )
        self._goal_transform = UnscentedTransform(beta)

    def _check_bounds(self, bounds: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
        low, high = bounds
        check_event_vector("action low bound", low, self.action_dim)
        check_event_vector("action high bound", high, self.action_dim)
        if not bool((high > low).all()):
            raise ValueError("action bounds need high > low")
        dtype = self.initial_belief.loc.dtype
        return low.to(dtype), high.to(dtype)

    @property
    def dtype(self) -> torch.dtype:
        return self.initial_belief.loc.dtype

    def clip(self, actions: Tensor) -> Tensor:
        """Clamp ``actions [..., T, m]`` to the action bounds."""
        if self.action_bounds is None:
            return actions
        return torch.maximum(torch.minimum(actions, self.action_bounds[1]), self.action_bounds[0])

    def check_actions(self, actions: Tensor) -> Tensor:
        """Validate ``[B, T, m]`` (or ``[T, m]``) and cast to the problem dtype."""
        expected = (self.horizon, self.action_dim)
        if actions.dim() not in (2, 3) or tuple(actions.shape[-2:]) != expected:
            raise ValueError(
                f"actions must be [B, {expected[0]}, {expected[1]}], got {tuple(actions.shape)}"
            )
        return actions.to(self.dtype)

    def goal_belief(self, terminal: GaussianBelief) -> GaussianBelief:
        """Terminal belief in the goal space (``goal_map`` through sigma points)."""
        if self.goal_map is None:
            return terminal
        points, weights = self._goal_transform.sigma_points(terminal)
        mean, cov = self._goal_transform.transform(self.goal_map(points), weights)
        return GaussianBelief(mean, robust_cholesky(cov), validate_args=False)

    def goal_loss(self, terminal: GaussianBelief) -> Tensor:
        """Information-theoretic loss between the terminal belief and the goal, ``[B]``."""
        if self.loss_method == "sigma_points":
            points, weights = self._goal_transform.sigma_points(terminal)  # [B, P, n]
            mapped = points if self.goal_map is None else self.goal_map(points)
            log_p = self.goal.log_prob(mapped.movedim(-2, 0)).movedim(0, -1)  # [B, P]
            return -(weights * log_p).sum(-1)
        q = self.goal_belief(terminal)
        return information_loss(self.loss, q, self.goal, self.projection, self.loss_method)

    def expected_running_cost(self, trajectory: BeliefTrajectory, actions: Tensor) -> Tensor:
        """sum_t sum_i w_i c(x_t^i, u_t) over sigma points of steps ``0..T-1`` (eq. 20b)."""
        if self.running_cost is None:
            return actions.new_zeros(actions.shape[:-2])
        # [B, T, P, n]; a contiguous copy is cheaper than user costs on a strided view
        points = trajectory.sigma_points[..., :-1, :, :].contiguous()
        values = self.running_cost(points, actions.unsqueeze(-2))  # [B, T, P]
        return (values * trajectory.weights).sum((-2, -1))

    def evaluate(self, actions: Tensor) -> Evaluation:
        """Roll out and score ``actions [B, T, m]``."""
        actions = self.check_actions(actions)
        trajectory = rollout(self.initial_belief, actions, self.dynamics, self.propagator)
        goal_loss = self.goal_weight * self.goal_loss(trajectory.terminal)
        running = self.expected_running_cost(trajectory, actions)
        values = [c(trajectory, actions) for c in self.constraints]
        constraints = torch.cat(values, -1) if values else actions.new_zeros(*actions.shape[:-2], 0)
        return Evaluation(goal_loss + running, goal_loss, running, constraints, trajectory)

    def cost(self, actions: Tensor) -> Tensor:
        """Objective ``[B]`` of ``actions [B, T, m]``."""
        return self.evaluate(actions).cost

    def constraint_values(self, actions: Tensor) -> Tensor:
        """Constraint values ``[B, C]`` (``<= 0`` feasible)."""
        return self.evaluate(actions).constraints
