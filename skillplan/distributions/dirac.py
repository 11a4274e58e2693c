"""Dirac-delta goal: a point goal as a distribution (paper Sec. 4.1, eq. 3)."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.distributions import Distribution, constraints

from skillplan._types import Shape
from skillplan._validation import check_event_vector


class Dirac(Distribution):
    """delta_g(x): all mass at ``loc`` (``[..., n]``).

    ``log_prob`` is ``+inf`` at ``loc`` and ``-inf`` elsewhere; its first two
    moments (``loc``, zero covariance) are what the M-projection closed form
    needs, giving ``-log q(g)`` (paper Sec. 6.4).
    """

    arg_constraints = {"loc": constraints.real_vector}
    support = constraints.real_vector
    has_rsample = True
    support_is_finite = True

    def __init__(self, loc: Tensor, validate_args: bool | None = None) -> None:
        self.loc = check_event_vector("loc", loc)
        super().__init__(loc.shape[:-1], loc.shape[-1:], validate_args=False)

    def expand(self, batch_shape: Shape, _instance: Distribution | None = None) -> Dirac:
        return Dirac(self.loc.expand(*batch_shape, *self.event_shape))

    @property
    def mean(self) -> Tensor:
        return self.loc

    @property
    def variance(self) -> Tensor:
        return torch.zeros_like(self.loc)

    @property
    def covariance_matrix(self) -> Tensor:
        n = self.loc.shape[-1]
        return self.loc.new_zeros(*self.loc.shape, n)

    def rsample(self, sample_shape: Shape = torch.Size()) -> Tensor:
        return self.loc.expand(self._extended_shape(torch.Size(sample_shape)))

    def log_prob(self, value: Tensor) -> Tensor:
        hit = (value == self.loc).all(-1)
        inf = torch.tensor(float("inf"), dtype=self.loc.dtype, device=self.loc.device)
        return torch.where(hit, inf, -inf)

    def entropy(self) -> Tensor:
        return torch.full(self.batch_shape, float("-inf"), dtype=self.loc.dtype)
