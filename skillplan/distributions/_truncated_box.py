"""Multivariate-normal box probabilities and the Tallis moments, in float64 numpy.

Behind ``TruncatedGaussian``'s general-covariance case: ``P(a <= X <= b)`` for
``X ~ N(0, cov)`` (closed form, Genz's bivariate algorithm, quadrature or Genz's
quasi-Monte Carlo by dimension) and the exact truncated mean and covariance of
Tallis (1961) / Manjunath & Wilhelm (2012).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import integrate, special
from scipy.stats import multivariate_normal

from skillplan.distributions._truncated_1d import LOG_SQRT_2PI

__all__ = ["tallis_moments"]

# Relative accuracy asked of the quasi-Monte Carlo box probabilities (dimension >= 4).
_QMC_RELEPS = 1e-7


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
    return float(-0.5 * y @ y - np.log(np.diag(chol)).sum() - len(x) * LOG_SQRT_2PI)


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


def tallis_moments(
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
