"""Multivariate Gaussian goal / belief distribution (paper Sec. 4.3, eq. 5)."""

from __future__ import annotations

import math

import torch
from torch import Tensor
from torch.distributions import Distribution, MultivariateNormal

from skillplan._types import Shape
from skillplan._validation import (
    check_covariance,
    check_event_vector,
    check_scale_tril,
    check_value,
)


class Gaussian(MultivariateNormal):
    """N(x | loc, Sigma) with event shape ``(n,)``, batched over leading dimensions.

    Exactly one of ``covariance_matrix`` (``[..., n, n]``, symmetric positive
    definite) or ``scale_tril`` (``[..., n, n]`` lower Cholesky factor) is given.
    Bad parameters raise ``ValueError`` naming the problem.

    Args:
        loc: mean, ``[..., n]``.
        covariance_matrix: ``[..., n, n]``.
        scale_tril: ``[..., n, n]``.
        validate_args: check the parameters (default ``True``); internal hot
            paths pass ``False`` for factors they produced themselves.

    Attributes:
        factor: the lower Cholesky factor ``[..., n, n]`` as given (or computed from the
            covariance), not broadcast to the batch shape, so that work on a factor
            shared across the batch is done once (``scale_tril`` is its broadcast view).
    """

    support_is_finite = False
    factor: Tensor

    def __init__(
        self,
        loc: Tensor,
        covariance_matrix: Tensor | None = None,
        scale_tril: Tensor | None = None,
        validate_args: bool | None = None,
    ) -> None:
        if (covariance_matrix is None) == (scale_tril is None):
            raise ValueError("give exactly one of covariance_matrix or scale_tril")
        if validate_args is not False:
            check_event_vector("loc", loc)
            n = loc.shape[-1]
            if covariance_matrix is not None:
                check_covariance("covariance_matrix", covariance_matrix, n)
            else:
                assert scale_tril is not None
                check_scale_tril("scale_tril", scale_tril, n)
        if scale_tril is None:
            assert covariance_matrix is not None
            # the factorisation MultivariateNormal would do, kept; the covariance is the given one
            factor = torch.linalg.cholesky(covariance_matrix)
            super().__init__(loc, scale_tril=factor, validate_args=False)
            self.covariance_matrix = covariance_matrix.expand(self.batch_shape + factor.shape[-2:])
        else:
            factor = scale_tril
            super().__init__(loc, scale_tril=factor, validate_args=False)
        self.factor = factor
        self._check_values = validate_args is not False

    def log_prob(self, value: Tensor) -> Tensor:
        """``log N(value)`` ``[...]`` for ``value [..., n]`` (finite, batch broadcastable;
        checked unless built with ``validate_args=False``)."""
        if self._check_values:
            check_value("value", value, self.event_shape, self.batch_shape)
        return super().log_prob(value)

    def sigma_points(self, beta: float | None = None) -> tuple[Tensor, Tensor]:
        """Sigma points ``[..., 2n + 1, n]`` and weights ``[2n + 1]``; see :func:`sigma_points`."""
        return sigma_points(self.loc, self.factor, beta)

    def expand(self, batch_shape: Shape, _instance: Distribution | None = None) -> Gaussian:
        shape = torch.Size(batch_shape)
        n = self.event_shape[0]
        return Gaussian(
            self.loc.expand(*shape, n),
            scale_tril=self.factor.expand(*shape, n, n),
            validate_args=False,
        )


def sigma_points(
    loc: Tensor, scale_tril: Tensor, beta: float | None = None
) -> tuple[Tensor, Tensor]:
    """Symmetric sigma points and weights (paper Sec. 6.1; Julier & Uhlmann 1997).

    Points are ``loc``, then ``loc +/- beta * L[:, i]`` for each column of the
    Cholesky factor ``L``. Weights ``w_0 = 1 - n / beta^2`` and
    ``w_i = 1 / (2 beta^2)`` reproduce the mean and covariance exactly for every
    ``beta`` (``w_0`` is negative when ``beta^2 < n``). ``beta = sqrt(n)`` (the
    default) gives Hershey & Olsen's (2007) equal-weight rule with ``w_0 = 0``.

    Args:
        loc: ``[..., n]``.
        scale_tril: ``[..., n, n]``.

    Returns:
        points ``[..., 2n + 1, n]`` and weights ``[2n + 1]``.
    """
    n = loc.shape[-1]
    beta = math.sqrt(n) if beta is None else float(beta)
    if not beta > 0:
        raise ValueError(f"beta must be positive, got {beta}")
    batch = torch.broadcast_shapes(loc.shape[:-1], scale_tril.shape[:-2])
    offsets = (beta * scale_tril.mT).expand(*batch, n, n)  # row i = beta L[:, i]
    centre = loc.expand(*batch, n).unsqueeze(-2)
    points = torch.cat([centre, centre + offsets, centre - offsets], dim=-2)
    weights = loc.new_full((2 * n + 1,), 1.0 / (2 * beta**2))
    weights[0] = 1.0 - n / beta**2
    return points, weights
