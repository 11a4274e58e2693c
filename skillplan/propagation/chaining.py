"""Monte Carlo chaining: particle beliefs pushed through stochastic dynamics (Sec. 8.5).

For a learned skill-effect model the predicted distribution after a step need not
be Gaussian, so the unscented transform does not apply. Instead each particle of
the initial belief is pushed through the model one draw at a time,
``x_{t+1}^i ~ p(x' | x_t^i, u_t)``, and the terminal particles stand for the
terminal belief; a :class:`~skillplan.planning.Problem` scores them directly
(I-projection cross-entropy) or through a maximum-likelihood fit (Sec. 8.5: "we
compute the terminal distribution ... by fitting the distribution to the sample
set in a maximum likelihood fashion").

Dynamics only need :meth:`~skillplan.propagation.dynamics.Dynamics.sample_step`; analytic
dynamics with Gaussian process noise work too (their chained particles converge
to the exact predictive distribution, which the tests use).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from skillplan._validation import check_finite
from skillplan.fitting import weighted_moments
from skillplan.propagation.beliefs import ParticleBelief
from skillplan.propagation.dynamics import Dynamics

__all__ = ["MonteCarloChain", "ParticleTrajectory", "chain_samples"]


def chain_samples(
    x0: Tensor, actions: Tensor, dynamics: Dynamics, generator: torch.Generator | None = None
) -> Tensor:
    """Chain particles ``x0 [..., S, n]`` through ``actions [..., T, m]``, one draw a step.

    The actions broadcast over the ``S`` particles (one plan, many outcomes).

    Returns:
        Particles at every step, ``[..., T + 1, S, n]`` (the initial ones included).
    """
    check_finite("x0", x0)
    if actions.dim() < 2:
        raise ValueError(f"actions must be [..., T, m], got {tuple(actions.shape)}")
    check_finite("actions", actions)
    batch = torch.broadcast_shapes(x0.shape[:-2], actions.shape[:-2])
    x = x0.expand(*batch, *x0.shape[-2:])
    out = [x]
    for t in range(actions.shape[-2]):
        x = dynamics.sample_step(x, actions[..., t, :].unsqueeze(-2), generator)
        out.append(x)
    return torch.stack(out, -3)


@dataclass
class ParticleTrajectory:
    """Particle beliefs along a rollout, batched over action sequences.

    It answers what constraints and running costs read from a
    :class:`~skillplan.propagation.BeliefTrajectory`: ``sigma_points`` are the
    particles and ``weights`` their weights.

    Attributes:
        particles: ``[..., T + 1, S, n]``.
        log_weights: normalised ``[S]`` (propagation keeps the initial weights).
    """

    particles: Tensor
    log_weights: Tensor

    @property
    def sigma_points(self) -> Tensor:
        """The particles, ``[..., T + 1, S, n]``."""
        return self.particles

    @property
    def weights(self) -> Tensor:
        """Particle weights ``[S]``."""
        return self.log_weights.exp()

    @property
    def means(self) -> Tensor:
        """Weighted particle means ``[..., T + 1, n]``."""
        return self._moments()[0]

    @property
    def covariances(self) -> Tensor:
        """Weighted (biased) particle covariances ``[..., T + 1, n, n]``."""
        return self._moments()[1]

    def _moments(self) -> tuple[Tensor, Tensor]:
        weights = self.weights.expand(self.particles.shape[:-1])
        return weighted_moments(self.particles, weights)

    def belief(self, t: int) -> ParticleBelief:
        """Belief at step ``t`` (negative indices count from the end), batch ``[...]``."""
        x = self.particles[..., t, :, :]
        return ParticleBelief(x, self.log_weights.expand(x.shape[:-1]))

    @property
    def terminal(self) -> ParticleBelief:
        return self.belief(-1)

    def index(self, i: int | slice | Tensor) -> ParticleTrajectory:
        """Select action sequence(s) ``i`` from a ``[B, ...]`` batch."""
        return ParticleTrajectory(self.particles[i], self.log_weights)


class MonteCarloChain:
    """The propagator of particle beliefs: :func:`chain_samples` of their particles."""

    def rollout(
        self,
        belief: ParticleBelief,
        actions: Tensor,
        dynamics: Dynamics,
        generator: torch.Generator | None = None,
    ) -> ParticleTrajectory:
        """Chain the unbatched ``belief`` (``[S, n]`` particles) through ``actions [..., T, m]``."""
        if belief.batch_shape != ():
            raise ValueError("the initial particle belief must be unbatched ([S, n] particles)")
        particles = chain_samples(belief.samples, actions, dynamics, generator)
        return ParticleTrajectory(particles, belief.log_weights)
