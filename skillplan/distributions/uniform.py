"""Uniform distribution over an axis-aligned box: a goal set (paper Sec. 4.2, eq. 4)."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.distributions import Distribution, constraints

from skillplan._types import Shape
from skillplan._validation import check_event_vector


class Uniform(Distribution):
    """U_A(x) = 1/vol(A) on the box ``A = [low, high]`` (``[..., n]`` each), 0 outside.

    Event shape ``(n,)`` (unlike ``torch.distributions.Uniform``, which is
    element-wise). Mean ``(low + high) / 2``, covariance ``diag((high - low)^2 / 12)``.
    """

    arg_constraints = {"low": constraints.real_vector, "high": constraints.real_vector}
    has_rsample = True
    support_is_finite = True

    def __init__(self, low: Tensor, high: Tensor, validate_args: bool | None = None) -> None:
        check_event_vector("low", low)
        check_event_vector("high", high)
        if low.shape[-1] != high.shape[-1]:
            raise ValueError(f"low {tuple(low.shape)} and high {tuple(high.shape)} differ in size")
        if not bool((high > low).all()):
            raise ValueError("Uniform box needs high > low in every coordinate")
        self.low, self.high = torch.broadcast_tensors(low, high)
        super().__init__(self.low.shape[:-1], self.low.shape[-1:], validate_args=False)

    @constraints.dependent_property(is_discrete=False, event_dim=1)
    def support(self) -> constraints.Constraint:
        return constraints.independent(constraints.interval(self.low, self.high), 1)

    def expand(self, batch_shape: Shape, _instance: Distribution | None = None) -> Uniform:
        shape = (*batch_shape, *self.event_shape)
        return Uniform(self.low.expand(shape), self.high.expand(shape))

    @property
    def mean(self) -> Tensor:
        return (self.low + self.high) / 2

    @property
    def variance(self) -> Tensor:
        return (self.high - self.low).pow(2) / 12

    @property
    def covariance_matrix(self) -> Tensor:
        return torch.diag_embed(self.variance)

    def contains(self, value: Tensor) -> Tensor:
        """Boolean ``[...]``: whether each ``value [..., n]`` lies in the box."""
        return ((value >= self.low) & (value <= self.high)).all(-1)

    def rsample(self, sample_shape: Shape = torch.Size()) -> Tensor:
        shape = self._extended_shape(torch.Size(sample_shape))
        u = torch.rand(shape, dtype=self.low.dtype, device=self.low.device)
        return self.low + u * (self.high - self.low)

    def log_prob(self, value: Tensor) -> Tensor:
        inside = self.contains(value)
        return torch.where(inside, -self.entropy(), torch.full_like(self.entropy(), -torch.inf))

    def entropy(self) -> Tensor:
        """log vol(A), ``[...]``."""
        return (self.high - self.low).log().sum(-1)
