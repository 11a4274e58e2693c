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
import warnings

import numpy as np
import torch
from scipy import integrate, special
from scipy.stats import multivariate_normal
from torch import Tensor
from torch.distributions import Distribution, MultivariateNormal, constraints
from torch.types import _size

from skillplan._validation import check_covariance, check_event_vector

_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)

# Rejection sampling refuses boxes holding less Gaussian mass than this.
MIN_REJECTION_MASS = 1e-4
# Relative accuracy asked of the quasi-Monte Carlo box probabilities (dimension >= 4).
_QMC_RELEPS = 1e-7
# Below this standardised variance the 1-D closed form cancels; use quadrature.
_LOCAL_VARIANCE = 0.1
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


# ----------------------------------------------------------------------------------------
# Standard normal truncated to [alpha, beta], element-wise in torch (differentiable).
# ----------------------------------------------------------------------------------------


def _log_phi(x: Tensor) -> Tensor:
    """log N(x | 0, 1); ``-inf`` at ``+/-inf`` with a zero (not NaN) gradient."""
    finite = torch.isfinite(x)
    safe = torch.where(finite, x, torch.zeros_like(x))
    return torch.where(finite, -0.5 * safe * safe - _LOG_SQRT_2PI, torch.full_like(x, -math.inf))


def _log_ndtr(x: Tensor) -> Tensor:
    """log Phi(x), exact at ``+/-inf`` with a zero (not NaN) gradient there."""
    finite = torch.isfinite(x)
    safe = torch.where(finite, x, torch.zeros_like(x))
    inf_value = torch.where(x > 0, torch.zeros_like(x), torch.full_like(x, -math.inf))
    return torch.where(finite, torch.special.log_ndtr(safe), inf_value)


def _lower_tail(alpha: Tensor, beta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Reflect ``[alpha, beta]`` to ``[-beta, -alpha]`` where that is the lower tail.

    Phi is accurate (relatively) only for negative arguments, so every box is
    handled in the orientation with ``lo + hi <= 0``. Returns ``(flip, lo, hi)``.
    """
    flip = (alpha + beta) > 0  # NaN for (-inf, inf) -> no flip
    return flip, torch.where(flip, -beta, alpha), torch.where(flip, -alpha, beta)


def _standard_log_mass(alpha: Tensor, beta: Tensor) -> Tensor:
    """log(Phi(beta) - Phi(alpha)), stable far in either tail."""
    _, lo, hi = _lower_tail(alpha, beta)
    l_lo, l_hi = _log_ndtr(lo), _log_ndtr(hi)
    return l_hi + torch.log(-torch.expm1(l_lo - l_hi))


def _standard_moments(alpha: Tensor, beta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``(log Z, mean, variance)`` of N(0, 1) truncated to ``[alpha, beta]``, element-wise.

    Closed form ``mean = ra - rb``, ``var = 1 + (alpha - mean) ra - (beta - mean) rb``
    with ``ra = phi(alpha) / Z``, ``rb = phi(beta) / Z``. Where the variance is small
    (narrow or far-tail boxes) those terms cancel, so there the mean and variance come
    from ``_local_moments`` instead, which sums centred moments directly.
    """
    log_z = _standard_log_mass(alpha, beta)
    ra = torch.exp(_log_phi(alpha) - log_z)
    rb = torch.exp(_log_phi(beta) - log_z)
    mean = ra - rb
    zero = torch.zeros_like(mean)
    ta = torch.where(
        torch.isfinite(alpha), (torch.where(torch.isfinite(alpha), alpha, zero) - mean) * ra, zero
    )
    tb = torch.where(
        torch.isfinite(beta), (torch.where(torch.isfinite(beta), beta, zero) - mean) * rb, zero
    )
    var = 1 + ta - tb
    small = var < _LOCAL_VARIANCE
    if bool(small.any()):
        local_mean, local_var = _local_moments(alpha, beta)
        mean = torch.where(small, local_mean, mean)
        var = torch.where(small, local_var, var)
    return log_z, mean, var.clamp_min(0)


def _local_moments(alpha: Tensor, beta: Tensor) -> tuple[Tensor, Tensor]:
    """``(mean, variance)`` of N(0, 1) on ``[alpha, beta]`` by Gauss-Legendre quadrature.

    In the lower-tail orientation the density peaks at ``p = min(hi, 0)``; the box is
    cut to where the density is within ``e^-50`` of its peak (at most 20 wide, so
    64 nodes integrate ``exp(-x^2 / 2)`` there to round-off) and the centred moments
    are summed directly, without the cancellation of the closed form.
    """
    flip, lo, hi = _lower_tail(alpha, beta)
    peak = hi.clamp_max(0)
    left = 100 / (torch.sqrt(peak * peak + 100) - peak)  # t |p| + t^2 / 2 = 50
    a = torch.maximum(lo, peak - left)
    b = torch.minimum(hi, peak + 10)
    nodes, weights = (torch.from_numpy(v).to(alpha) for v in np.polynomial.legendre.leggauss(64))
    half = ((b - a) / 2).unsqueeze(-1)
    x = (a + b).unsqueeze(-1) / 2 + half * nodes
    w = weights * torch.exp(-0.5 * (x * x - (peak * peak).unsqueeze(-1)))
    w = w / w.sum(-1, keepdim=True)
    mean = (w * x).sum(-1)
    var = (w * (x - mean.unsqueeze(-1)) ** 2).sum(-1)
    return torch.where(flip, -mean, mean), var


def _log_ndtri(log_p: Tensor) -> Tensor:
    """Inverse of log Phi (no gradient): ``ndtri(exp(log_p))`` or a tail expansion + Newton."""
    with torch.no_grad():
        deep = log_p < -700  # exp(log_p) would underflow
        z = torch.special.ndtri(torch.exp(log_p.clamp_min(-700)))
        # log Phi(z) ~ -z^2/2 - log(-z) - log sqrt(2 pi) as z -> -inf.
        t = (-2 * log_p).clamp_min(1400)
        z_tail = -torch.sqrt(t - torch.log(t) - math.log(2 * math.pi))
        for _ in range(4):
            slope = torch.exp(_log_phi(z_tail) - _log_ndtr(z_tail))
            z_tail = z_tail - (_log_ndtr(z_tail) - log_p.clamp_max(-700)) / slope
        return torch.where(deep, z_tail, z)


def _standard_icdf(alpha: Tensor, beta: Tensor, u: Tensor) -> Tensor:
    """Quantile ``u`` of N(0, 1) truncated to ``[alpha, beta]`` (exact, reparameterisable).

    Solves ``log Phi(z) = log(Phi(lo) + u (Phi(hi) - Phi(lo)))`` in the lower-tail
    orientation, in log space so boxes far in the tails work. The final Newton step
    keeps the right-hand side attached, so gradients with respect to ``alpha``,
    ``beta`` follow the implicit-function theorem.
    """
    flip, lo, hi = _lower_tail(alpha, beta)
    l_lo, l_hi = _log_ndtr(lo), _log_ndtr(hi)
    u = u.clamp_min(torch.finfo(u.dtype).tiny)
    log_p = l_hi + torch.log(u + (1 - u) * torch.exp(l_lo - l_hi))
    z0 = torch.minimum(torch.maximum(_log_ndtri(log_p.detach()), lo.detach()), hi.detach())
    with torch.no_grad():
        slope = torch.exp(_log_phi(z0) - _log_ndtr(z0))
    step = (log_p - _log_ndtr(z0)) / slope
    step = torch.where(torch.isfinite(step), step, torch.zeros_like(step))
    z = torch.minimum(torch.maximum(z0 + step, lo), hi)
    return torch.where(flip, -z, z)


# ----------------------------------------------------------------------------------------
# General covariance: box probabilities and the Tallis moments in float64 numpy.
# ----------------------------------------------------------------------------------------


def _reflect(
    a: np.ndarray, b: np.ndarray, cov: np.ndarray, upper: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reflect coordinates so every box lies in the lower (``a + b <= 0``) or upper tail."""
    with np.errstate(invalid="ignore"):  # (-inf, inf) gives NaN -> no reflection
        sign = np.where((a + b < 0) if upper else (a + b > 0), -1.0, 1.0)
    lo = np.where(sign < 0, -b, a)
    hi = np.where(sign < 0, -a, b)
    return lo, hi, cov * np.outer(sign, sign)


def _box_prob(a: np.ndarray, b: np.ndarray, cov: np.ndarray) -> float:
    """P(a <= X <= b) for ``X ~ N(0, cov)`` (``d = len(a)``, ``d = 0`` gives 1).

    Each box is first reflected into the orientation its method resolves best in
    the tails. Diagonal ``cov`` (``d = 1`` included): product of 1-D masses from
    lower-tail ``ndtr``. ``d = 2``: Genz's bivariate algorithm (upper orthants,
    ~1e-15 absolute). ``d = 3``: adaptive quadrature over bivariate masses (relative
    1e-10). ``d >= 4``: Genz's randomised quasi-Monte Carlo with a fixed seed, rerun
    to a relative error of ``_QMC_RELEPS`` (3 standard errors).
    """
    d = len(a)
    if d == 0:
        return 1.0
    lo, hi, cov = _reflect(a, b, cov, upper=d == 2)
    if d == 1 or not np.any(cov - np.diag(np.diag(cov))):
        if d == 2:
            lo, hi, cov = _reflect(lo, hi, cov, upper=False)
        sd = np.sqrt(np.diag(cov))
        return float(np.prod(special.ndtr(hi / sd) - special.ndtr(lo / sd)))
    if d == 3:
        return _box_prob_by_quadrature(lo, hi, cov)
    zero = np.zeros(d)

    def mvn(abseps: float) -> float:
        value = multivariate_normal.cdf(
            hi, zero, cov, lower_limit=lo, abseps=abseps, releps=0.0, rng=np.random.default_rng(0)
        )
        return float(value)

    p = mvn(1e-6)
    if d >= 4 and p > 0:
        p = mvn(max(_QMC_RELEPS * p, 1e-300))
    return max(p, 0.0)


def _box_prob_by_quadrature(lo: np.ndarray, hi: np.ndarray, cov: np.ndarray) -> float:
    """P(lo <= X <= hi), ``X ~ N(0, cov)``, as a 1-D integral of conditional box masses.

    ``P = int_{Phi(lo_0 / s)}^{Phi(hi_0 / s)} P(rest in box | X_0 = s ndtri(u)) du``
    (adaptive Gauss-Kronrod, relative tolerance 1e-10, round-off warnings silenced:
    far in the tails the bivariate masses limit it). The bounds must be in the
    lower-tail orientation (``lo + hi <= 0``) so the ``u`` interval is resolved.
    """
    sd0 = math.sqrt(cov[0, 0])
    gain = cov[1:, 0] / cov[0, 0]
    cond_cov = cov[1:, 1:] - np.outer(gain, cov[0, 1:])
    cond_cov = (cond_cov + cond_cov.T) / 2
    u_lo, u_hi = special.ndtr(lo[0] / sd0), special.ndtr(hi[0] / sd0)

    def integrand(u: float) -> float:
        shift = gain * (sd0 * special.ndtri(u))
        return _box_prob(lo[1:] - shift, hi[1:] - shift, cond_cov)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        value, _ = integrate.quad(integrand, u_lo, u_hi, epsabs=0.0, epsrel=1e-10, limit=200)
    return max(float(value), 0.0)


def _gauss_log_density(x: np.ndarray, cov: np.ndarray) -> float:
    """log N(x | 0, cov) for a finite ``x``."""
    chol = np.linalg.cholesky(cov)
    y = np.linalg.solve(chol, x)
    return float(-0.5 * y @ y - np.log(np.diag(chol)).sum() - len(x) * _LOG_SQRT_2PI)


def _marginal_density(
    idx: list[int], x: np.ndarray, a: np.ndarray, b: np.ndarray, cov: np.ndarray, log_z: float
) -> float:
    """Density of the truncated law's marginal over ``idx`` at ``x`` (0 if ``x`` is infinite).

    Gaussian marginal density times the box probability of the other coordinates
    given ``X[idx] = x``, over ``Z``.
    """
    if not np.all(np.isfinite(x)):
        return 0.0
    rest = [i for i in range(len(a)) if i not in idx]
    s_ii = cov[np.ix_(idx, idx)]
    s_ri = cov[np.ix_(rest, idx)]
    gain = np.linalg.solve(s_ii, s_ri.T).T  # [r, k]
    shift = gain @ x
    cond_cov = cov[np.ix_(rest, rest)] - gain @ s_ri.T
    cond_cov = (cond_cov + cond_cov.T) / 2
    p = _box_prob(a[rest] - shift, b[rest] - shift, cond_cov)
    if p <= 0:
        return 0.0
    return math.exp(_gauss_log_density(x, s_ii) - log_z) * p


def _tallis_moments(
    a: np.ndarray, b: np.ndarray, cov: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """``(log Z, E[X], Cov[X])`` of ``N(0, cov)`` truncated to ``[a, b]`` (float64).

    Manjunath & Wilhelm (2012), eqs. (10) and (16), with ``F_k``/``F_kq`` the one- and
    two-dimensional marginal densities of the truncated law::

        E[X_i]     = sum_k S_ik (F_k(a_k) - F_k(b_k))
        E[X_i X_j] = S_ij + sum_k S_ik S_jk (a_k F_k(a_k) - b_k F_k(b_k)) / S_kk
                     + sum_k S_ik sum_{q != k} (S_jq - S_kq S_jk / S_kk) D_kq
        D_kq       = F_kq(a_k, a_q) - F_kq(a_k, b_q) - F_kq(b_k, a_q) + F_kq(b_k, b_q)
    """
    n = len(a)
    z = _box_prob(a, b, cov)
    if not z > 0:
        raise ValueError(
            "TruncatedGaussian box [low, high] holds no Gaussian mass at float64 precision"
        )
    log_z = math.log(z)
    fa = np.array([_marginal_density([k], a[k : k + 1], a, b, cov, log_z) for k in range(n)])
    fb = np.array([_marginal_density([k], b[k : k + 1], a, b, cov, log_z) for k in range(n)])
    diag = np.diag(cov)
    mean = cov @ (fa - fb)
    with np.errstate(invalid="ignore"):
        edge = np.where(np.isfinite(a), a * fa, 0.0) - np.where(np.isfinite(b), b * fb, 0.0)
    second = cov + (cov * (edge / diag)) @ cov.T
    if n >= 2:
        d_kq = np.zeros((n, n))
        for k in range(n):
            for q in range(k + 1, n):
                corners = 0.0
                for xk, sk in ((a[k], 1.0), (b[k], -1.0)):
                    for xq, sq in ((a[q], 1.0), (b[q], -1.0)):
                        point = np.array([xk, xq])
                        corners += sk * sq * _marginal_density([k, q], point, a, b, cov, log_z)
                d_kq[k, q] = d_kq[q, k] = corners
        t = d_kq @ cov  # t_kj = sum_q D_kq S_qj
        u = np.diag(t)  # u_k = sum_q S_kq D_kq
        second = second + cov @ t - (cov * (u / diag)) @ cov.T
    second = (second + second.T) / 2
    return log_z, mean, second - np.outer(mean, mean)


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
        log_z, mean, var = _standard_moments(alpha, beta)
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
            log_z[i], m, covariance[i] = _tallis_moments(lo - mu, hi - mu, sigma)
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
        self, batch_shape: _size, _instance: Distribution | None = None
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
        return self.log_normalizer + half_log_det + n * _LOG_SQRT_2PI + 0.5 * trace

    def rsample(self, sample_shape: _size = torch.Size()) -> Tensor:
        """Samples ``[*sample_shape, ..., n]``; reparameterised when ``Sigma`` is diagonal.

        Diagonal: inverse CDF per coordinate. General: rejection sampling (no gradient).
        """
        shape = self._extended_shape(torch.Size(sample_shape))
        if not self.factorised:
            return self._rejection_sample(torch.Size(sample_shape))
        sd, alpha, beta = self._standardised_bounds()
        u = torch.rand(shape, dtype=torch.float64, device=self.loc.device)
        z = _standard_icdf(alpha, beta, u)
        x = self.loc.double() + sd * z
        x = torch.minimum(torch.maximum(x, self.low.double()), self.high.double())
        return x.to(self.loc.dtype)

    def sample(self, sample_shape: _size = torch.Size()) -> Tensor:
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
