"""Belief propagation (paper Sec. 6): dynamics, beliefs, the unscented transform, rollouts
and Monte Carlo chaining.

The unscented transform (Sec. 6.1) pushes sigma points of a Gaussian belief through
noise-free dynamics and refits a Gaussian, adding the process noise ``R_t`` (eq. 20e).
Everything is batched over leading dimensions: a batch of ``B`` candidate action
sequences ``[B, T, m]`` propagates in one pass per time step. Learned stochastic
dynamics are chained through particles instead (Sec. 8.5).

- :mod:`~skillplan.propagation.dynamics`: ``Dynamics``, ``LinearDynamics``, ``DragPointMass``.
- :mod:`~skillplan.propagation.beliefs`: ``GaussianBelief``, ``ParticleBelief``.
- :mod:`~skillplan.propagation.unscented`: ``UnscentedTransform``, ``MeanOnly``, ``Propagator``.
- :mod:`~skillplan.propagation.rollout`: ``rollout``, ``BeliefTrajectory``.
- :mod:`~skillplan.propagation.chaining`: ``MonteCarloChain``, ``ParticleTrajectory``,
  ``chain_samples``.
"""

from skillplan.propagation.beliefs import GaussianBelief, ParticleBelief
from skillplan.propagation.chaining import MonteCarloChain, ParticleTrajectory, chain_samples
from skillplan.propagation.dynamics import DragPointMass, Dynamics, LinearDynamics
from skillplan.propagation.rollout import BeliefTrajectory, rollout
from skillplan.propagation.unscented import (
    MeanOnly,
    Propagator,
    UnscentedTransform,
    robust_cholesky,
)

__all__ = [
    "BeliefTrajectory",
    "DragPointMass",
    "Dynamics",
    "GaussianBelief",
    "LinearDynamics",
    "MeanOnly",
    "MonteCarloChain",
    "ParticleBelief",
    "ParticleTrajectory",
    "Propagator",
    "UnscentedTransform",
    "chain_samples",
    "robust_cholesky",
    "rollout",
]
