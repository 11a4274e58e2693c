"""Mixture models in log space (paper Sec. 4.5, eq. 7)."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.distributions import Categorical, Distribution, constraints

from skillplan._types import Shape
from skillplan._validation import (
    check_covariance,
    check_event_vector,
    check_probabilities,
    check_value,
)
from skillplan.distributions.gaussian import Gaussian


class Mixture(Distribution):
    """sum_k w_k p_k(x) over a batched family of ``K`` components.

    ``components`` is one distribution whose rightmost batch dimension is the
    component index (``batch_shape = [..., K]``), as in
    ``torch.distributions.MixtureSameFamily``; any family works (Gaussians,
    boxes, pose densities). Densities are combined with ``logsumexp``.

    Args:
        weights: non-negative ``[..., K]`` (normalised here).
        components: distribution with ``batch_shape[-1] == K``.
    """

    arg_constraints: dict[str, constraints.Constraint] = {}
    has_rsample = False

    def __init__(
        self, weights: Tensor, components: Distribution, validate_args: bool | None = None
    ) -> None:
        check_probabilities("weights", weights)
        self._init(weights.log() - weights.sum(-1, keepdim=True).log(), components)

    @classmethod
    def from_logits(cls, logits: Tensor, components: Distribution) -> Mixture:
        """Mixture with unnormalised log-weights ``logits [..., K]``."""
        if logits.dim() < 1 or bool(torch.isnan(logits).any() | (logits == torch.inf).any()):
            raise ValueError("logits must be [..., K] without NaN or +inf (-inf drops a component)")
        if bool((logits == -torch.inf).all(-1).any()):
            raise ValueError("logits must keep at least one component (all are -inf)")
        mixture = cls.__new__(cls)
        mixture._init(logits.log_softmax(-1), components)
        return mixture

    def _init(self, log_weights: Tensor, components: Distribution) -> None:
        if not isinstance(components, Distribution) or len(components.batch_shape) < 1:
            raise ValueError("components must be a distribution with batch_shape [..., K]")
        k = components.batch_shape[-1]
        if log_weights.shape[-1] != k:
            raise ValueError(f"{log_weights.shape[-1]} weights for {k} components")
        self.log_weights = log_weights  # [..., K]
        self.components = components
        batch = torch.broadcast_shapes(log_weights.shape[:-1], components.batch_shape[:-1])
        super().__init__(batch, components.event_shape, validate_args=False)

    @property
    def weights(self) -> Tensor:
        return self.log_weights.exp()

    @property
    def num_components(self) -> int:
        return self.log_weights.shape[-1]

    @property
    def support_is_finite(self) -> bool:
        return bool(getattr(self.components, "support_is_finite", False))

    @property
    def support(self) -> constraints.Constraint | None:
        return self.components.support

    def _pad(self, value: Tensor) -> Tensor:
        """[..., *event] -> [..., 1, *event] so components broadcast over K."""
        return value.unsqueeze(-1 - len(self.event_shape))

    def component_log_prob(self, value: Tensor) -> Tensor:
        """log w_k + log p_k(value), ``[..., K]``."""
        return self.components.log_prob(self._pad(value)) + self.log_weights

    def log_prob(self, value: Tensor) -> Tensor:
        check_value("value", value, self.event_shape, self.batch_shape)
        return self.component_log_prob(value).logsumexp(-1)

    def responsibilities(self, value: Tensor) -> Tensor:
        """Posterior component probabilities p(k | value), ``[..., K]``."""
        return self.component_log_prob(value).softmax(-1)

    def sample(self, sample_shape: Shape = torch.Size()) -> Tensor:
        shape = torch.Size(sample_shape)
        with torch.no_grad():
            log_w = self.log_weights.expand(*self.batch_shape, self.num_components)
            index = Categorical(logits=log_w).sample(shape)  # [S, ...]
            draws = self.components.expand(
                torch.Size((*self.batch_shape, self.num_components))
            ).sample(shape)  # [S, ..., K, *event]
            event_dims = len(self.event_shape)
            gather = index.reshape(*index.shape, 1, *([1] * event_dims))
            gather = gather.expand(*index.shape, 1, *self.event_shape)
            return draws.gather(-1 - event_dims, gather).squeeze(-1 - event_dims)

    @property
    def mean(self) -> Tensor:
        w = self.weights.unsqueeze(-1)  # [..., K, 1]
        return (w * self.components.mean).sum(-2)

    @property
    def covariance_matrix(self) -> Tensor:
        """Law of total covariance: sum_k w_k (S_k + m_k m_k^T) - m m^T."""
        w = self.weights[..., None, None]  # [..., K, 1, 1]
        means = self.components.mean  # [..., K, n]
        covs = self.components.covariance_matrix  # type: ignore[attr-defined]  # [..., K, n, n]
        second = (w * (covs + means.unsqueeze(-1) * means.unsqueeze(-2))).sum(-3)
        mean = self.mean
        return second - mean.unsqueeze(-1) * mean.unsqueeze(-2)

    @property
    def variance(self) -> Tensor:
        return self.covariance_matrix.diagonal(dim1=-2, dim2=-1)

    def expand(self, batch_shape: Shape, _instance: Distribution | None = None) -> Mixture:
        k = self.num_components
        comps = self.components.expand(torch.Size((*batch_shape, k)))
        return type(self).from_logits(self.log_weights.expand(*batch_shape, k), comps)


class GMM(Mixture):
    """Gaussian mixture sum_k w_k N(x | mu_k, Sigma_k).

    Args:
        weights: ``[..., K]`` non-negative.
        locs: ``[..., K, n]``.
        covariance_matrices: ``[..., K, n, n]`` symmetric positive definite.
    """

    def __init__(
        self,
        weights: Tensor,
        locs: Tensor,
        covariance_matrices: Tensor,
        validate_args: bool | None = None,
    ) -> None:
        check_event_vector("locs", locs)
        if locs.dim() < 2:
            raise ValueError(f"locs must have shape [..., K, n], got {tuple(locs.shape)}")
        check_covariance("covariance_matrices", covariance_matrices, locs.shape[-1])
        super().__init__(weights, Gaussian(locs, covariance_matrices, validate_args=False))

    @property
    def locs(self) -> Tensor:
        return self.components.mean

    @property
    def covariance_matrices(self) -> Tensor:
        assert isinstance(self.components, Gaussian)
        return self.components.covariance_matrix
