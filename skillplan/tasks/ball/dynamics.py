"""Ball rolling with Coulomb friction and a heteroscedastic noise amplifier (paper Sec. 8.2).

The state is ``x = (p, v, a)`` in R^6 (planar position, velocity, acceleration;
Vanderbei 2001). Friction ``F = -mu_f ||N|| v / ||v||`` with ``N = (0, 0, m g)``
gives ``a = F / m = -mu_f g v / ||v||``, integrated by forward Euler with step
``dt``. The only control is the launch at ``t = 0`` (a point on the start segment
and the initial velocity); :class:`LaunchProblem` makes that one parameter vector
the plan and runs the passive dynamics over the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.distributions import Distribution

from skillplan.planning import Evaluation, GoalMap, Problem
from skillplan.propagation import Dynamics, GaussianBelief, MonteCarloChain, Propagator, rollout

STATE_DIM = 6
LAUNCH_DIM = 3  # (s, v_1, v_2)


def position(x: Tensor) -> Tensor:
    """Goal map: the planar position ``[..., 2]`` of states ``[..., 6]``."""
    return x[..., 0:2]


@dataclass(frozen=True)
class NoiseAmplifier:
    """Acceleration-noise variance field ``alpha + alpha' exp(-d^2 / 2)`` (paper Sec. 8.2).

    ``d`` is the Mahalanobis distance of the position to ``center`` under the
    isotropic width ``std``: the amplifier is a Gaussian-shaped bump that adds up
    to ``peak`` (paper App. D.2: 0.008) to the nominal variance ``nominal``
    (0.0001) as the ball nears its centre.

    Attributes:
        center: ``(x, y)`` of the amplifier.
        std: width of the bump (metres).
        peak: ``alpha'``, the added variance at the centre.
        nominal: ``alpha``, the variance everywhere.
    """

    center: tuple[float, float]
    std: float
    peak: float
    nominal: float

    def variance(self, p: Tensor) -> Tensor:
        """Acceleration-noise variance per axis at positions ``p [..., 2]`` -> ``[...]``."""
        c = p.new_tensor(self.center)
        d2 = ((p - c) / self.std).pow(2).sum(-1)
        return self.nominal + self.peak * torch.exp(-0.5 * d2)

    def distance(self, p: Tensor) -> Tensor:
        """Euclidean distance ``[...]`` of positions ``p [..., 2]`` to the centre."""
        return (p - p.new_tensor(self.center)).norm(dim=-1)


class BallDynamics(Dynamics):
    """Passive ball dynamics ``x_{t+1} = f(x_t) + w_t`` over states ``[..., 6]``.

    Forward Euler: ``p' = p + dt v``, ``v' = v + dt a``, and ``a'`` is the friction
    acceleration at ``v'``. When a full friction step ``mu_f g dt`` would reverse
    the velocity, the acceleration is capped at the one that stops the ball within
    the step, so the ball stops cleanly instead of oscillating:

        a(v) = -(v / dt) min(1, mu_f g dt / ||v||),
        v' + dt a(v') = v' relu(1 - mu_f g dt / ||v'||).

    This is continuous in ``v`` and differentiable except at ``||v|| = mu_f g dt`` and ``v = 0``.
    Process noise ``w_t ~ N(0, sigma^2(p_t) I)`` enters the acceleration only,
    with the amplifier's state-dependent variance (heteroscedastic, Sec. 8.2).
    The action is unused (``action_dim = 0``): control happens at the launch.

    Args:
        dt: Euler step (paper: 0.3 s).
        friction: ``mu_f`` (paper: 0.04).
        gravity: ``g`` (paper: 9.8 m/s^2).
        mass: ``m`` (paper: 0.045 kg; it cancels in ``a = F / m``).
        amplifier: the noise field.
    """

    state_dim, action_dim = STATE_DIM, 0

    def __init__(
        self, dt: float, friction: float, gravity: float, mass: float, amplifier: NoiseAmplifier
    ) -> None:
        self.dt, self.friction, self.gravity, self.mass = dt, friction, gravity, mass
        self.amplifier = amplifier

    @property
    def speed_loss(self) -> float:
        """``mu_f g dt``: the speed friction removes in one step (m/s)."""
        return self.friction * self.gravity * self.dt

    def friction_acceleration(self, v: Tensor) -> Tensor:
        """Capped Coulomb friction ``F / m`` ``[..., 2]`` at velocities ``v [..., 2]``."""
        force = self.friction * self.mass * self.gravity  # ||F|| = mu_f ||N||
        speed = v.norm(dim=-1, keepdim=True)
        cap = (force / self.mass * self.dt / speed.clamp_min(1e-12)).clamp(max=1.0)
        return -(v / self.dt) * cap

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        p, v, a = x[..., 0:2], x[..., 2:4], x[..., 4:6]
        v_next = v + self.dt * a
        return torch.cat([p + self.dt * v, v_next, self.friction_acceleration(v_next)], -1)

    def noise_variance(self, x: Tensor) -> Tensor:
        """Per-axis acceleration-noise variance ``[...]`` at states ``x [..., 6]``."""
        return self.amplifier.variance(position(x))

    def process_noise(self, x: Tensor, u: Tensor) -> Tensor:
        """``R(x) = diag(0, 0, 0, 0, sigma^2(p), sigma^2(p))`` ``[..., 6, 6]``."""
        var = self.noise_variance(x)
        diag = torch.cat([torch.zeros_like(x[..., :4]), var[..., None].expand(*var.shape, 2)], -1)
        return torch.diag_embed(diag)

    def sample_step(self, x: Tensor, u: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """``f(x) + (0, 0, sigma(p) eps)`` with ``eps ~ N(0, I_2)`` (``R`` is singular)."""
        nxt = self(x, u)
        eps = torch.randn((*nxt.shape[:-1], 2), generator=generator, dtype=x.dtype)
        w = self.noise_variance(x).sqrt().unsqueeze(-1) * eps.to(x.device)
        return torch.cat([nxt[..., :4], nxt[..., 4:] + w], -1)

    def launch_state(self, p0: Tensor, v0: Tensor) -> Tensor:
        """State ``[..., 6]`` of a ball launched at ``p0 [..., 2]`` with ``v0 [..., 2]``."""
        return torch.cat([p0, v0, self.friction_acceleration(v0)], -1)


def euler_stopping_distance(speed: float, dt: float, friction: float, gravity: float) -> float:
    """Distance the noise-free Euler scheme rolls from ``speed`` until it stops.

    The speed falls by ``c = mu_f g dt`` per step, ``v_k = max(v_0 - k c, 0)``,
    and forward Euler moves ``dt v_k`` per step, so with ``K = ceil(v_0 / c)``
    moving steps the distance is ``dt (K v_0 - c K (K - 1) / 2)``; it tends to the
    continuous ``v_0^2 / (2 mu_f g)`` as ``dt -> 0``.
    """
    c = friction * gravity * dt
    k = math.ceil(speed / c)
    return dt * (k * speed - c * k * (k - 1) / 2)


class StartSegment:
    """The segment the ball starts on, ``p(s) = mid + s half``, ``s`` in ``[-1, 1]``.

    Args:
        a: one end ``(x, y)``.
        b: the other end.
    """

    def __init__(self, a: tuple[float, float], b: tuple[float, float]) -> None:
        self.a, self.b = a, b

    def point(self, s: Tensor) -> Tensor:
        """Positions ``[..., 2]`` at parameters ``s [...]`` (clamped to the segment)."""
        a, b = s.new_tensor(self.a), s.new_tensor(self.b)
        t = (s.clamp(-1.0, 1.0) + 1) / 2
        return a + t.unsqueeze(-1) * (b - a)


class LaunchProblem(Problem):
    """Plan the launch ``u = (s, v_1, v_2)``, then roll the passive dynamics for ``steps``.

    The decision variable is one parameter vector, posed as a horizon-1 action
    sequence ``[B, 1, 3]`` so every solver applies unchanged. :meth:`evaluate`
    turns each launch into an initial Gaussian belief (the launched state, with
    the small ``launch_covariance``), rolls it ``steps`` passive steps with the
    problem's propagator, and scores the terminal belief against the goal like
    :class:`~skillplan.planning.Problem`. The returned trajectory has
    ``steps + 1`` beliefs (the launch included).

    The velocity ``(v_1, v_2)`` is given in world axes (``aim=None``) or in the
    launch frame of ``aim``: along and across the line from the start point to
    ``aim``. The two are the same velocity in different coordinates; the launch
    frame decouples the start from the velocity, which a diagonal sampler needs
    (in world axes, moving the start requires turning the velocity with it).

    Args:
        dynamics: the passive ball.
        segment: where the ball may start.
        launch_covariance: ``[6, 6]`` covariance of the launched state.
        goal: distribution over terminal positions.
        steps: the passive horizon ``H`` (paper: 100).
        max_speed: bound on each launch-velocity component.
        aim: ``[2]`` point the launch frame faces, or ``None`` for world axes.
        loss, projection, propagator, goal_map: as :class:`~skillplan.planning.Problem`.
    """

    def __init__(
        self,
        dynamics: BallDynamics,
        segment: StartSegment,
        launch_covariance: Tensor,
        goal: Distribution,
        steps: int,
        max_speed: float,
        aim: Tensor | None = None,
        loss: str = "kl",
        projection: str = "I",
        propagator: Propagator | None = None,
        goal_map: GoalMap | None = position,
    ) -> None:
        dtype = launch_covariance.dtype
        centre = segment.point(torch.zeros((), dtype=dtype))
        still = dynamics.launch_state(centre, torch.zeros(2, dtype=dtype))
        nominal = GaussianBelief.from_covariance(still, launch_covariance)
        super().__init__(
            dynamics,
            nominal,
            goal,
            horizon=1,
            loss=loss,
            projection=projection,
            goal_map=goal_map,
            propagator=propagator,
        )
        self.ball, self.segment, self.steps = dynamics, segment, steps
        self.aim = None if aim is None else aim.to(dtype)
        self.launch_tril = nominal.factor
        self.action_dim = LAUNCH_DIM
        bound = torch.tensor([1.0, max_speed, max_speed], dtype=dtype)
        self.action_bounds = self._check_bounds((-bound, bound))

    def velocity(self, actions: Tensor) -> Tensor:
        """World-frame launch velocities ``[..., 2]`` of launch parameters ``[..., 3]``."""
        v = actions[..., 1:3]
        if self.aim is None:
            return v
        offset = self.aim - self.segment.point(actions[..., 0])
        along = offset / offset.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        across = torch.stack([-along[..., 1], along[..., 0]], -1)
        return v[..., :1] * along + v[..., 1:] * across

    def launch(self, actions: Tensor) -> Tensor:
        """Launched states ``[..., 6]`` of launch parameters ``[..., 3]``."""
        return self.ball.launch_state(self.segment.point(actions[..., 0]), self.velocity(actions))

    def evaluate(self, actions: Tensor, generator: torch.Generator | None = None) -> Evaluation:
        """Launch, roll out ``steps`` passive steps and score ``actions [B, 1, 3]``."""
        actions = self.check_actions(actions)
        assert not isinstance(self.propagator, MonteCarloChain)
        x0 = self.launch(actions[..., 0, :])  # [B, 6]
        belief0 = GaussianBelief(x0, self.launch_tril.expand(*x0.shape, 6), validate_args=False)
        passive = x0.new_zeros(*x0.shape[:-1], self.steps, 0)
        trajectory = rollout(belief0, passive, self.dynamics, self.propagator)
        goal_loss = self.goal_weight * self.goal_loss(trajectory.terminal)
        running = torch.zeros_like(goal_loss)
        constraints = x0.new_zeros(*x0.shape[:-1], 0)
        return Evaluation(goal_loss + running, goal_loss, running, constraints, trajectory)
