"""The planning problem: dynamics + belief + goal + loss + costs + constraints.

:class:`Problem` is the paper's eq. 20 in shooting form: the decision variables
are the actions ``U [T, m]``; means and covariances follow from the unscented
rollout (eq. 20d-e) instead of being extra decision variables with equality
constraints (the paper's direct transcription). Both have the same optima; the
shooting form is smaller and every candidate it scores is dynamically consistent.
Everything is batched: ``cost(actions [B, T, m]) -> [B]``.

The belief is a Gaussian propagated by the unscented transform, or a set of
particles chained through stochastic (e.g. learned) dynamics by Monte Carlo
(Sec. 8.5, :mod:`skillplan.propagation.chaining`). Particles are scored as they are
(``terminal="particles"``: the I-projection cross-entropy, exact for the
empirical belief) or through a maximum-likelihood fit of the terminal particles
(``terminal="fit"``), which every loss and projection of the registry accepts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.distributions import Distribution

from skillplan._options import LOSSES, PROJECTIONS, TERMINALS
from skillplan._options import check_particle_scoring as check_particle_scoring
from skillplan._validation import check_choice, check_event_vector, check_positive_int
from skillplan.distributions import Gaussian
from skillplan.fitting import fit_gaussian
from skillplan.losses import METHODS, information_loss
from skillplan.propagation import (
    BeliefTrajectory,
    Dynamics,
    GaussianBelief,
    MonteCarloChain,
    ParticleBelief,
    ParticleTrajectory,
    Propagator,
    UnscentedTransform,
    robust_cholesky,
    rollout,
)

GoalMap = Callable[[Tensor], Tensor]
RunningCost = Callable[[Tensor, Tensor], Tensor]
StateCost = Callable[[Tensor], Tensor]
TerminalFit = Callable[[Tensor, Tensor], Distribution]
GoalLogProb = Callable[[Tensor], Tensor]
Trajectory = BeliefTrajectory | ParticleTrajectory
Constraint = Callable[[Trajectory, Tensor], Tensor]

LOSS_METHODS = (*METHODS, "sigma_points")


def fit_gaussian_terminal(x: Tensor, weights: Tensor) -> Distribution:
    """The default terminal fit: the maximum-likelihood Gaussian of ``x [..., S, d]``."""
    return fit_gaussian(x, weights, reg=1e-9)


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

    def __call__(self, trajectory: Trajectory, actions: Tensor) -> Tensor:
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
    trajectory: Trajectory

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
        dynamics: noise-free dynamics with process noise (:class:`Dynamics`); for a
            particle belief only its ``sample_step`` is used (a learned model).
        initial_belief: Gaussian belief over the state, or a :class:`ParticleBelief`
            (``[S, n]`` particles), batch ``[]``.
        goal: goal distribution over the goal space (state space, or the image of
            ``goal_map``).
        horizon: number of actions ``T``.
        loss: ``"ce"`` (cross-entropy) or ``"kl"``.
        projection: ``"I"`` (``E_q[-log p]``) or ``"M"`` (``E_p[-log q]``).
        goal_map: maps states ``[..., n]`` into the goal space ``[..., d]`` (car
            position, arm end-effector pose); pushed through with sigma points.
        running_cost: ``c(x [..., n], u [..., m]) -> [...]`` at steps ``0..T-1``,
            averaged over sigma points (or particles).
        state_cost: ``c(x [..., n]) -> [...]`` of every state the actions reach (steps
            ``1..T``), averaged likewise (e.g. a collision depth of the predicted state).
        constraints: callables ``(trajectory, actions [B, T, m]) -> [B, c]``, ``<= 0``.
        action_bounds: ``(low [m], high [m])``.
        propagator: belief propagation (default: unscented with ``beta = 2`` for a
            Gaussian, :class:`MonteCarloChain` for particles).
        loss_method: ``"auto"``, ``"closed"``, ``"unscented"``, ``"monte_carlo"``, or
            ``"sigma_points"`` (score the terminal sigma points mapped by
            ``goal_map`` under the goal directly; needed for goals over poses).
        goal_weight: multiplies the goal loss.
        terminal: for particle beliefs, ``"particles"`` (score the terminal particles
            under the goal: the I-projection cross-entropy only) or ``"fit"`` (score
            ``terminal_fit`` of them: any loss and projection).
        terminal_fit: ``fit(x [B, S, d], weights [B, S]) -> Distribution`` with batch
            ``[B]``, a maximum-likelihood fit in the goal space (default
            :func:`fit_gaussian_terminal`; e.g. a pose mixture for pose goals).
        goal_log_prob: for ``loss_method="sigma_points"``, an optional fused
            ``x [..., n] -> goal.log_prob(goal_map(x)) [...]`` that the loss calls
            instead of the two (it must give the same values; e.g. the arm's density
            read off palm frames, :mod:`skillplan.tasks.arm.density`).
    """

    def __init__(
        self,
        dynamics: Dynamics,
        initial_belief: Gaussian | ParticleBelief,
        goal: Distribution,
        horizon: int,
        loss: str = "ce",
        projection: str = "I",
        goal_map: GoalMap | None = None,
        running_cost: RunningCost | None = None,
        constraints: Sequence[Constraint] = (),
        action_bounds: tuple[Tensor, Tensor] | None = None,
        propagator: Propagator | MonteCarloChain | None = None,
        loss_method: str = "auto",
        goal_weight: float = 1.0,
        state_cost: StateCost | None = None,
        terminal: str = "particles",
        terminal_fit: TerminalFit | None = None,
        goal_log_prob: GoalLogProb | None = None,
    ) -> None:
        if not isinstance(initial_belief, (Gaussian, ParticleBelief)):
            raise TypeError(
                f"initial_belief must be a Gaussian or a ParticleBelief, "
                f"not {type(initial_belief).__name__}"
            )
        if initial_belief.batch_shape != ():
            raise ValueError("initial_belief must be unbatched")
        self.particles = isinstance(initial_belief, ParticleBelief)
        self.terminal = check_choice("terminal", terminal, TERMINALS)
        if self.particles:
            propagator = propagator or MonteCarloChain()
            if not isinstance(propagator, MonteCarloChain):
                raise ValueError("a particle belief is propagated by MonteCarloChain")
            if loss_method == "sigma_points":
                raise ValueError("loss_method 'sigma_points' needs a Gaussian belief")
            check_particle_scoring(terminal, loss, projection)
        elif isinstance(propagator, MonteCarloChain):
            raise ValueError("MonteCarloChain propagates a ParticleBelief, not a Gaussian")
        elif terminal != "particles" or terminal_fit is not None:
            raise ValueError("terminal and terminal_fit apply to particle beliefs only")
        self.terminal_fit = terminal_fit or fit_gaussian_terminal
        self.state_cost = state_cost
        if not isinstance(dynamics, Dynamics):
            raise TypeError(
                f"dynamics must be a skillplan Dynamics (subclass it: __call__, action_dim, "
                f"process_noise), not {type(dynamics).__name__}"
            )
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
        if goal_log_prob is not None and loss_method != "sigma_points":
            raise ValueError("goal_log_prob replaces the sigma-point loss's density only")
        self.goal_log_prob = goal_log_prob
        self.running_cost = running_cost
        self.constraints = tuple(constraints)
        self.propagator: Propagator | MonteCarloChain = propagator or UnscentedTransform(2.0)
        self.goal_weight = float(goal_weight)
        self.state_dim = initial_belief.event_shape[0]
        self.dtype: torch.dtype = initial_belief.mean.dtype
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
        return low.to(self.dtype), high.to(self.dtype)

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

    def goal_loss(self, terminal: GaussianBelief | ParticleBelief) -> Tensor:
        """Information-theoretic loss between the terminal belief and the goal, ``[B]``."""
        if isinstance(terminal, ParticleBelief):
            x = terminal.samples if self.goal_map is None else self.goal_map(terminal.samples)
            q: Distribution = (
                ParticleBelief(x, terminal.log_weights)
                if self.terminal == "particles"
                else self.terminal_fit(x, terminal.weights)
            )
            return information_loss(self.loss, q, self.goal, self.projection, self.loss_method)
        if self.loss_method == "sigma_points":
            points, weights = self._goal_transform.sigma_points(terminal)  # [B, P, n]
            if self.goal_log_prob is not None:
                return -(weights * self.goal_log_prob(points)).sum(-1)
            mapped = points if self.goal_map is None else self.goal_map(points)
            log_p = self.goal.log_prob(mapped.movedim(-2, 0)).movedim(0, -1)  # [B, P]
            return -(weights * log_p).sum(-1)
        q = self.goal_belief(terminal)
        return information_loss(self.loss, q, self.goal, self.projection, self.loss_method)

    def expected_running_cost(self, trajectory: Trajectory, actions: Tensor) -> Tensor:
        """sum_t sum_i w_i c(x_t^i, u_t) over the points of steps ``0..T-1`` (eq. 20b),
        plus ``sum_t sum_i w_i c_x(x_t^i)`` over steps ``1..T``; points are sigma points
        or particles."""
        total = actions.new_zeros(actions.shape[:-2])
        if self.running_cost is not None:
            # [B, T, P, n]; a contiguous copy is cheaper than user costs on a strided view
            points = trajectory.sigma_points[..., :-1, :, :].contiguous()
            values = self.running_cost(points, actions.unsqueeze(-2))  # [B, T, P]
            total = total + (values * trajectory.weights).sum((-2, -1))
        if self.state_cost is not None:
            values = self.state_cost(trajectory.sigma_points[..., 1:, :, :])  # [B, T, P]
            total = total + (values * trajectory.weights).sum((-2, -1))
        return total

    def rollout(self, actions: Tensor, generator: torch.Generator | None = None) -> Trajectory:
        """Beliefs along ``actions [B, T, m]``; ``generator`` drives Monte Carlo chaining."""
        if isinstance(self.propagator, MonteCarloChain):
            assert isinstance(self.initial_belief, ParticleBelief)
            return self.propagator.rollout(self.initial_belief, actions, self.dynamics, generator)
        assert isinstance(self.initial_belief, Gaussian)
        return rollout(self.initial_belief, actions, self.dynamics, self.propagator)

    def evaluate(self, actions: Tensor, generator: torch.Generator | None = None) -> Evaluation:
        """Roll out and score ``actions [B, T, m]`` (``generator``: see :meth:`rollout`)."""
        actions = self.check_actions(actions)
        trajectory = self.rollout(actions, generator)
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
