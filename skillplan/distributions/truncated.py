"""Gaussian truncated to an axis-aligned box (paper Sec. 4.3, eq. 6).

The density is ``N(x | loc, Sigma) / Z`` inside ``[low, high]`` and zero outside, with
``Z = P(low <= X <= high)`` for ``X ~ N(loc, Sigma)``. The normaliser and the first two
moments are exact: closed forms per coordinate when ``Sigma`` is diagonal (``n = 1``
included), otherwise the Tallis (1961) / Manjunath & Wilhelm (2012) moment formulas
with multivariate-normal box probabilities, computed once at construction in float64:
Genz's bivariate algorithm (``scipy``) for 2-D boxes, adaptive quadrature over it for
3-D boxes, Genz's quasi-Monte Carlo (``scipy``, fixed seed, relative 1e-7) beyond.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Distribution, MultivariateNormal, constraints

from skillplan._types import Shape
from skillplan._validation import check_covariance, check_event_vector
from skillplan.distributions._truncated_1d import LOG_SQRT_2PI, standard_icdf, standard_moments
from skillplan.distributions._truncated_box import tallis_moments

# Rejection sampling refuses boxes holding less Gaussian mass than this.
MIN_REJECTION_MASS = 1e-4
# Candidate vectors drawn per rejection round (bounds memory).
_MAX_CANDIDATES = 1 << 21


def _check_bound(name: str, value: Tensor) -> Tensor:
    """Require a ``[..., n]`` tensor without NaN (``+/-inf`` allowed: an open side)."""
    if not torch.is_tensor(value):
        raise ValueError(f"{name} must be a tensor, got {type(value).__name__}")
    if value.dim() < 1:
        raise ValueError(f"{name} must have shape [..., n], got a scalar")
    if value.is_floating_point() and bool(torch.isnan(value).any()):
        raise ValueError(f"{name} contains NaN")
    return value


class TruncatedGaussian(Distribution):
    """N(x | loc, Sigma) restricted to the box ``[low, high]`` and renormalised (eq. 6).

    Event shape ``(n,)``, batched over the broadcast leading dimensions of the
    parameters. Bounds may be ``+/-inf`` (an open side). The density is zero outside
    the box, so ``support_is_finite`` is ``True`` (only the M-projection applies).

    ``mean``, ``covariance_matrix`` and ``variance`` are the exact moments of the
    *truncated* law; ``loc`` and ``base_covariance_matrix`` are the parameters of the
    untruncated Gaussian. ``log_normalizer`` is ``log P(low <= X <= high)``,
    ``X ~ N(loc, Sigma)``.

    Diagonal ``Sigma`` (``n = 1`` included): closed forms in torch (differentiable,
    stable far in the tails), exact inverse-CDF ``rsample``. General ``Sigma``: the
    Tallis moments with Genz box probabilities, computed once here in float64 (a loop
    over batch elements), and exact rejection sampling from ``N(loc, Sigma)``, which
    refuses boxes holding less than ``MIN_REJECTION_MASS`` of the Gaussian mass;
    those samples carry no gradient (``has_rsample`` is ``False``).

    Args:
        loc: untruncated mean, ``[..., n]``.
        covariance_matrix: untruncated covariance ``Sigma``, ``[..., n, n]``, symmetric
            positive definite.
        low: lower bounds, ``[..., n]`` (``-inf`` allowed).
        high: upper bounds, ``[..., n]`` (``+inf`` allowed), ``high > low``.
        validate_args: check the parameters (default ``True``).
    """

    arg_constraints = {"loc": constraints.real_vector}
    support_is_finite = True

    def __init__(
        self,
        loc: Tensor,
        covariance_matrix: Tensor,
        low: Tensor,
        high: Tensor,
        validate_args: bool | None = None,
    ) -> None:
        if validate_args is not False:
            check_event_vector("loc", loc)
            n = loc.shape[-1]
            check_covariance("covariance_matrix", covariance_matrix, n)
            for name, bound in (("low", low), ("high", high)):
                _check_bound(name, bound)
                if bound.shape[-1] != n:
                    raise ValueError(
                        f"{name} must have last dimension {n}, got shape {tuple(bound.shape)}"
                    )
            for name, value in (
                ("loc", loc),
                ("covariance_matrix", covariance_matrix),
                ("low", low),
                ("high", high),
            ):
                if not value.is_floating_point():
                    raise ValueError(f"{name} must be a floating-point tensor, got {value.dtype}")
        try:
            batch = torch.broadcast_shapes(
                loc.shape[:-1], covariance_matrix.shape[:-2], low.shape[:-1], high.shape[:-1]
            )
        except RuntimeError as err:
            raise ValueError(
                f"TruncatedGaussian parameter batch shapes do not broadcast: {err}"
            ) from None
        if validate_args is not False and not bool((high > low).all()):
            raise ValueError("TruncatedGaussian box needs high > low in every coordinate")
        n = loc.shape[-1]
        dtype = torch.promote_types(
            torch.promote_types(loc.dtype, covariance_matrix.dtype),
            torch.promote_types(low.dtype, high.dtype),
        )
        self.loc = loc.to(dtype).expand(*batch, n)
        self.base_covariance_matrix = covariance_matrix.to(dtype).expand(*batch, n, n)
        self.low = low.to(dtype).expand(*batch, n)
        self.high = high.to(dtype).expand(*batch, n)
        self.scale_tril = torch.linalg.cholesky(self.base_covariance_matrix)
        cov = self.base_covariance_matrix
        self.factorised = n == 1 or not bool(
            (cov - torch.diag_embed(cov.diagonal(0, -2, -1))).any()
        )
        if self.factorised:
            self.log_normalizer, self._mean, self._covariance = self._diagonal_moments()
        else:
            self.log_normalizer, self._mean, self._covariance = self._general_moments()
        super().__init__(batch, torch.Size([n]), validate_args=False)

    # -- construction helpers ------------------------------------------------------------

    def _standardised_bounds(self) -> tuple[Tensor, Tensor, Tensor]:
        """``(sd, alpha, beta)`` per coordinate in float64, ``[..., n]`` each."""
        loc = self.loc.double()
        sd = self.base_covariance_matrix.double().diagonal(0, -2, -1).sqrt()
        return sd, (self.low.double() - loc) / sd, (self.high.double() - loc) / sd

    def _diagonal_moments(self) -> tuple[Tensor, Tensor, Tensor]:
        sd, alpha, beta = self._standardised_bounds()
        log_z, mean, var = standard_moments(alpha, beta)
        dtype = self.loc.dtype
        return (
            log_z.sum(-1).to(dtype),
            (self.loc.double() + sd * mean).to(dtype),
            torch.diag_embed(sd * sd * var).to(dtype),
        )

    def _general_moments(self) -> tuple[Tensor, Tensor, Tensor]:
        n = self.loc.shape[-1]
        batch = self.loc.shape[:-1]
        loc = self.loc.detach().double().cpu().reshape(-1, n).numpy()
        cov = self.base_covariance_matrix.detach().double().cpu().reshape(-1, n, n).numpy()
        low = self.low.detach().double().cpu().reshape(-1, n).numpy()
        high = self.high.detach().double().cpu().reshape(-1, n).numpy()
        # Batches often repeat one goal (broadcast parameters): solve each distinct one once.
        rows = np.concatenate([loc, cov.reshape(len(loc), -1), low, high], axis=1)
        distinct, inverse = np.unique(rows, axis=0, return_inverse=True)
        log_z = np.empty(len(distinct))
        mean = np.empty((len(distinct), n))
        covariance = np.empty((len(distinct), n, n))
        for i, row in enumerate(distinct):  # distinct batch elements, never samples
            mu, sigma = row[:n], row[n : n + n * n].reshape(n, n)
            lo, hi = row[n + n * n : 2 * n + n * n], row[2 * n + n * n :]
            sigma = (sigma + sigma.T) / 2
            log_z[i], m, covariance[i] = tallis_moments(lo - mu, hi - mu, sigma)
            mean[i] = mu + m
        inverse = inverse.reshape(-1)
        log_z, mean, covariance = log_z[inverse], mean[inverse], covariance[inverse]

        def back(x: np.ndarray, shape: torch.Size) -> Tensor:
            return torch.from_numpy(x).reshape(batch + shape).to(self.loc)

        return (
            back(log_z, torch.Size()),
            back(mean, torch.Size([n])),
            back(covariance, torch.Size([n, n])),
        )

    # -- torch.distributions interface ---------------------------------------------------

    @constraints.dependent_property(is_discrete=False, event_dim=1)
    def support(self) -> constraints.Constraint:
        return constraints.independent(constraints.interval(self.low, self.high), 1)

    @property
    def has_rsample(self) -> bool:  # type: ignore[override]
        return self.factorised

    def expand(
        self, batch_shape: Shape, _instance: Distribution | None = None
    ) -> TruncatedGaussian:
        new = self._get_checked_instance(TruncatedGaussian, _instance)
        shape = torch.Size(batch_shape)
        n = self.event_shape[0]
        new.loc = self.loc.expand(*shape, n)
        new.base_covariance_matrix = self.base_covariance_matrix.expand(*shape, n, n)
        new.scale_tril = self.scale_tril.expand(*shape, n, n)
        new.low = self.low.expand(*shape, n)
        new.high = self.high.expand(*shape, n)
        new.factorised = self.factorised
        new.log_normalizer = self.log_normalizer.expand(shape)
        new._mean = self._mean.expand(*shape, n)
        new._covariance = self._covariance.expand(*shape, n, n)
        super(TruncatedGaussian, new).__init__(shape, self.event_shape, validate_args=False)
        return new

    @property
    def mean(self) -> Tensor:
        """Exact truncated mean, ``[..., n]``."""
        return self._mean

    @property
    def covariance_matrix(self) -> Tensor:
        """Exact truncated covariance, ``[..., n, n]``."""
        return self._covariance

    @property
    def variance(self) -> Tensor:
        """Diagonal of ``covariance_matrix``, ``[..., n]``."""
        return self._covariance.diagonal(0, -2, -1)

    def contains(self, value: Tensor) -> Tensor:
        """Boolean ``[...]``: whether each ``value [..., n]`` lies in the box."""
        return ((value >= self.low) & (value <= self.high)).all(-1)

    def log_prob(self, value: Tensor) -> Tensor:
        """log N(value | loc, Sigma) - log Z inside the box, ``-inf`` outside; ``[...]``."""
        base = MultivariateNormal(self.loc, scale_tril=self.scale_tril, validate_args=False)
        inside = self.contains(value)
        safe = torch.where(inside.unsqueeze(-1), value, self.loc)
        lp = base.log_prob(safe) - self.log_normalizer
        return torch.where(inside, lp, torch.full_like(lp, -math.inf))

    def entropy(self) -> Tensor:
        """Closed form from the moments, ``[...]``.

        ``H = log Z + log|2 pi Sigma| / 2 + tr(Sigma^-1 (C + d d^T)) / 2`` with ``C`` the
        truncated covariance and ``d = mean - loc``.
        """
        n = self.event_shape[0]
        d = (self._mean - self.loc).unsqueeze(-1)
        second = self._covariance + d @ d.mT
        solved = torch.cholesky_solve(second, self.scale_tril)
        half_log_det = self.scale_tril.diagonal(0, -2, -1).log().sum(-1)
        trace = solved.diagonal(0, -2, -1).sum(-1)
        return self.log_normalizer + half_log_det + n * LOG_SQRT_2PI + 0.5 * trace

    def rsample(self, sample_shape: Shape = torch.Size()) -> Tensor:
        """Samples ``[*sample_shape, ..., n]``; reparameterised when ``Sigma`` is diagonal.

        Diagonal: inverse CDF per coordinate. General: rejection sampling (no gradient).
        """
        shape = self._extended_shape(torch.Size(sample_shape))
        if not self.factorised:
            return self._rejection_sample(torch.Size(sample_shape))
        sd, alpha, beta = self._standardised_bounds()
        u = torch.rand(shape, dtype=torch.float64, device=self.loc.device)
        z = standard_icdf(alpha, beta, u)
        x = self.loc.double() + sd * z
        x = torch.minimum(torch.maximum(x, self.low.double()), self.high.double())
        return x.to(self.loc.dtype)

    def sample(self, sample_shape: Shape = torch.Size()) -> Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def _rejection_sample(self, sample_shape: torch.Size) -> Tensor:
        mass = self.log_normalizer.detach().double().exp()
        if bool((mass < MIN_REJECTION_MASS).any()):
            worst = float(mass.min())
            raise ValueError(
                f"TruncatedGaussian box holds only {worst:.3g} of the Gaussian mass "
                f"(< {MIN_REJECTION_MASS:g}); rejection sampling would be too slow"
            )
        n = self.event_shape[0]
        count = int(sample_shape.numel())
        with torch.no_grad():
            loc = self.loc.double().reshape(-1, n)
            tril = self.scale_tril.double().reshape(-1, n, n)
            low = self.low.double().reshape(-1, n)
            high = self.high.double().reshape(-1, n)
            mass = mass.reshape(-1)
            elements = loc.shape[0]
            out = loc.new_empty(count, elements, n)
            filled = torch.zeros(elements, dtype=torch.long, device=loc.device)
            while bool((filled < count).any()):
                need = (count - filled).double()
                rows = int((need / mass).max() * 1.2) + 16
                rows = max(1, min(rows, _MAX_CANDIDATES // max(elements, 1)))
                eps = torch.randn(rows, elements, n, dtype=torch.float64, device=loc.device)
                cand = loc + (tril @ eps.unsqueeze(-1)).squeeze(-1)
                inside = ((cand >= low) & (cand <= high)).all(-1)  # [rows, elements]
                rank = inside.long().cumsum(0)
                take = inside & (rank <= (count - filled))
                rows_idx, elem_idx = take.nonzero(as_tuple=True)
                dest = filled[elem_idx] + rank[rows_idx, elem_idx] - 1
                out[dest, elem_idx] = cand[rows_idx, elem_idx]
                filled = filled + take.long().sum(0)
        return out.reshape(*sample_shape, *self.batch_shape, n).to(self.loc.dtype)
