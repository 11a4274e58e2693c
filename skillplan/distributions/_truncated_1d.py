"""Standard normal truncated to ``[alpha, beta]``, element-wise in torch (differentiable).

The closed-form log-mass, mean and variance, and the exact quantile function behind
``TruncatedGaussian``'s diagonal-covariance case. Every interval is handled in its
lower-tail orientation, so boxes far in either tail stay accurate.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

__all__ = ["LOG_SQRT_2PI", "standard_icdf", "standard_moments"]

LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
"""``log sqrt(2 pi)``, the normal density's log-normaliser per dimension."""
# Below this standardised variance the 1-D closed form cancels; use quadrature.
_LOCAL_VARIANCE = 0.1


def _log_phi(x: Tensor) -> Tensor:
    """log N(x | 0, 1); ``-inf`` at ``+/-inf`` with a zero (not NaN) gradient."""
    finite = torch.isfinite(x)
    safe = torch.where(finite, x, torch.zeros_like(x))
    return torch.where(finite, -0.5 * safe * safe - LOG_SQRT_2PI, torch.full_like(x, -math.inf))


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


def standard_moments(alpha: Tensor, beta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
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


def standard_icdf(alpha: Tensor, beta: Tensor, u: Tensor) -> Tensor:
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
