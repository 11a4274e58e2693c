"""Belief rollouts: a Gaussian belief pushed through a sequence of actions (Sec. 6.1).

:func:`rollout` drives a :class:`~skillplan.propagation.unscented.Propagator` over the
horizon, batched over ``B`` candidate action sequences ``[B, T, m]``, and returns the
:class:`BeliefTrajectory` (means, Cholesky factors and the sigma points that the
collision constraints see).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import torch
from torch import Tensor

from skillplan._validation import check_finite
from skillplan.distributions import Gaussian
from skillplan.propagation.beliefs import GaussianBelief
from skillplan.propagation.dynamics import Dynamics
from skillplan.propagation.unscented import (
    Propagator,
    UnscentedTransform,
    stepwise_rollout,
)


@dataclass
class BeliefTrajectory:
    """Beliefs along a rollout, batched over action sequences.

    Attributes:
        means: ``[..., T + 1, n]``.
        scale_trils: ``[..., T + 1, n, n]``. Rollouts may return both as strided views
            (stored step by step, batch innermost, a fixed factor broadcast): read
            them, don't write.
        propagator: what placed the sigma points; they are recomputed from the
            stored beliefs on first use (one batched call over all steps), so
            rollouts that never look at them do not pay for storing them.
    """

    means: Tensor
    scale_trils: Tensor
    propagator: Propagator

    @cached_property
    def _points(self) -> tuple[Tensor, Tensor]:
        return self.propagator.points(self.means, self.scale_trils)

    @property
    def sigma_points(self) -> Tensor:
        """The points constraints see, ``[..., T + 1, P, n]``."""
        return self._points[0]

    @property
    def weights(self) -> Tensor:
        """Sigma-point weights ``[P]``."""
        return self._points[1]

    @property
    def covariances(self) -> Tensor:
        return self.scale_trils @ self.scale_trils.mT

    def belief(self, t: int) -> GaussianBelief:
        """Belief at step ``t`` (negative indices count from the end)."""
        return GaussianBelief(self.means[..., t, :], self.scale_trils[..., t, :, :], False)

    @property
    def terminal(self) -> GaussianBelief:
        return self.belief(-1)

    def index(self, i: int | slice | Tensor) -> BeliefTrajectory:
        """Select action sequence(s) ``i`` from a ``[B, ...]`` batch."""
        return BeliefTrajectory(self.means[i], self.scale_trils[i], self.propagator)


def rollout(
    belief0: Gaussian,
    actions: Tensor,
    dynamics: Dynamics,
    propagator: Propagator | None = None,
) -> BeliefTrajectory:
    """Propagate ``belief0`` through ``actions [..., T, m]`` (one batched pass per step).

    Returns:
        :class:`BeliefTrajectory` with ``T + 1`` beliefs (initial included).
    """
    if not torch.is_tensor(actions) or not bool(actions.sum().isfinite()):
        check_finite("actions", actions)  # one reduction above; this names the problem
    if actions.dim() < 2:
        raise ValueError(f"actions must be [..., T, m], got {tuple(actions.shape)}")
    propagator = propagator or UnscentedTransform()
    batch = actions.shape[:-2]
    n = belief0.event_shape[0]
    mean = belief0.loc.expand(*batch, n)
    tril = belief0.factor.expand(*batch, n, n)
    moments = getattr(propagator, "rollout_moments", None)
    if moments is not None:
        means, trils = moments(mean, tril, actions, dynamics)
    else:
        means, trils = stepwise_rollout(propagator, mean, tril, actions, dynamics)
    return BeliefTrajectory(means, trils, propagator)


__all__ = ["BeliefTrajectory", "rollout"]
