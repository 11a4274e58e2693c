"""Beliefs over states: a Gaussian given by its Cholesky factor, and weighted particles."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.distributions import Distribution, constraints

from skillplan._types import Shape
from skillplan._validation import check_event_vector
from skillplan.distributions import Gaussian
from skillplan.fitting import weighted_moments
from skillplan.losses import register_cross_entropy

__all__ = ["GaussianBelief", "ParticleBelief"]


class GaussianBelief(Gaussian):
    """Gaussian belief ``N(mean, L L^T)`` given by its Cholesky factor ``scale_tril``.

    Args:
        mean: ``[..., n]``.
        scale_tril: ``[..., n, n]`` lower triangular, positive diagonal.
    """

    def __init__(self, mean: Tensor, scale_tril: Tensor, validate_args: bool | None = None) -> None:
        if validate_args is False and mean.shape[:-1] == scale_tril.shape[:-2]:
            # hot path (every rollout step builds one): shapes already agree, so skip
            # MultivariateNormal's broadcasting, which costs ~0.5 ms per construction; its
            # methods read the factor under the name its __init__ gives it
            self.loc = mean
            self.scale_tril = self.factor = self._unbroadcasted_scale_tril = scale_tril
            self._check_values = False
            Distribution.__init__(self, mean.shape[:-1], mean.shape[-1:], validate_args=False)
            return
        super().__init__(mean, scale_tril=scale_tril, validate_args=validate_args)

    @classmethod
    def from_covariance(cls, mean: Tensor, covariance: Tensor) -> GaussianBelief:
        """Belief from a covariance matrix (validated, then factorised)."""
        g = Gaussian(mean, covariance)
        return cls(mean, g.scale_tril, validate_args=False)


class ParticleBelief(Distribution):
    """Weighted particle belief ``sum_s w_s delta(x - x_s)``.

    Args:
        samples: ``[..., S, n]``.
        log_weights: optional unnormalised ``[..., S]`` (uniform by default).
    """

    arg_constraints: dict[str, constraints.Constraint] = {}
    support = constraints.real_vector
    support_is_finite = True

    def __init__(self, samples: Tensor, log_weights: Tensor | None = None) -> None:
        check_event_vector("samples", samples)
        if samples.dim() < 2:
            raise ValueError(f"samples must be [..., S, n], got {tuple(samples.shape)}")
        if log_weights is None:
            log_weights = samples.new_zeros(samples.shape[:-1])
        elif log_weights.shape != samples.shape[:-1]:
            raise ValueError(f"log_weights {tuple(log_weights.shape)} do not match samples")
        self.samples = samples
        self.log_weights = log_weights.log_softmax(-1)
        super().__init__(samples.shape[:-2], samples.shape[-1:], validate_args=False)

    @property
    def weights(self) -> Tensor:
        return self.log_weights.exp()

    @property
    def mean(self) -> Tensor:
        return weighted_moments(self.samples, self.weights)[0]

    @property
    def covariance_matrix(self) -> Tensor:
        return weighted_moments(self.samples, self.weights)[1]

    def sample(self, sample_shape: Shape = torch.Size()) -> Tensor:
        """Resample particles by weight, ``[*sample_shape, ..., n]``."""
        shape = torch.Size(sample_shape)
        num = max(1, shape.numel())
        flat_w = self.weights.reshape(-1, self.weights.shape[-1])
        idx = torch.multinomial(flat_w, num, replacement=True)  # [B, num]
        flat_x = self.samples.reshape(-1, *self.samples.shape[-2:])
        picked = flat_x.gather(1, idx.unsqueeze(-1).expand(*idx.shape, flat_x.shape[-1]))
        picked = picked.reshape(*self.batch_shape, num, self.event_shape[0]).movedim(-2, 0)
        return picked.reshape(*shape, *self.batch_shape, self.event_shape[0])


@register_cross_entropy(ParticleBelief, Distribution)
def _ce_particles(a: ParticleBelief, b: Distribution) -> Tensor:
    """E_a[-log b] is exact for an empirical belief: the weighted mean over particles."""
    values = b.log_prob(a.samples.movedim(-2, 0)).movedim(0, -1)  # [..., S]
    return -(a.weights * values).sum(-1)
