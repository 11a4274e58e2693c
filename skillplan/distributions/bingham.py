"""Bingham distribution on S^3: a Gaussian-like density over orientations (paper Sec. 4.4).

Quaternions are ``[..., 4]`` in **xyzw** order (scalar last, the roma / PyBullet
convention). The density itself is convention-agnostic (it only sees unit
4-vectors); the convention matters where quaternions are composed, see
:mod:`skillplan.distributions.pose`.

The normaliser has no closed form. Parametrising S^3 as
``x = (cos t (cos a, sin a), sin t (cos b, sin b))`` (surface element
``cos t sin t dt da db``) and integrating both angles analytically
(``int_0^{2pi} exp(c (z1 cos^2 a + z2 sin^2 a)) da = 2 pi exp(c m12) i0e(c d12)``)
leaves, with ``u = cos^2 t``, the one-dimensional integral

    F(Z) = 2 pi^2 int_0^1 exp(u m12 + (1 - u) m34) i0e(u d12) i0e((1 - u) d34) du,

``m12 = max(z1, z2)``, ``d12 = |z1 - z2| / 2`` and likewise for ``(z3, z4)``. For
large concentrations the integrand is sharply peaked at ``u = 0`` or ``u = 1``;
it is integrated with fixed tanh-sinh (double-exponential) nodes, which cluster
doubly exponentially at both ends, in float64 and in log space (``logsumexp``), so
it is differentiable and never underflows.
"""

from __future__ import annotations

import math
from functools import lru_cache

import torch
from torch import Tensor
from torch.distributions import Distribution, constraints
from torch.distributions.utils import lazy_property

from skillplan._validation import (
    check_event_vector,
    check_square,
    check_unit_quaternion,
)

# tanh-sinh rule on t in [-T, T]: u = sigmoid(pi sinh t). With T = 4 the end nodes sit
# at u ~ 1e-37, far inside any feature a concentration of |z| < 1e30 produces; 129
# nodes reach ~1e-11 relative accuracy over Z in [-1000, 0]^3 (checked against a
# 4001-node rule, across every axis pairing).
_TS_HALF_WIDTH = 4.0
_TS_HALF_NODES = 64
_LOG_AREA_S3 = math.log(2 * math.pi**2)


@lru_cache(maxsize=8)
def _tanh_sinh_nodes(device: torch.device) -> tuple[Tensor, Tensor, Tensor]:
    """Float64 nodes ``u``, ``1 - u`` and log-weights of the tanh-sinh rule on [0, 1]."""
    t = torch.linspace(
        -_TS_HALF_WIDTH, _TS_HALF_WIDTH, 2 * _TS_HALF_NODES + 1, dtype=torch.float64, device=device
    )
    h = _TS_HALF_WIDTH / _TS_HALF_NODES
    s = math.pi * torch.sinh(t)
    log_u = torch.nn.functional.logsigmoid(s)
    log_v = torch.nn.functional.logsigmoid(-s)  # log(1 - u), accurate near u = 1
    log_w = math.log(h * math.pi) + torch.cosh(t).log() + log_u + log_v  # du/dt = pi cosh t u v
    return log_u.exp(), log_v.exp(), log_w


def _log_i0(x: Tensor) -> Tensor:
    """log I0(x), even and smooth (twice differentiable at 0, so Hessians are right at ties).

    Large ``|x|`` uses ``|x| + log i0e(|x|)`` (no overflow); small ``|x|`` uses
    ``log i0(x)``. Each branch only sees inputs from its own range (the double
    ``where``), so neither leaks inf/NaN into the gradient.
    """
    small = x.abs() < 1
    x_small = torch.where(small, x, torch.zeros_like(x))
    x_large = torch.where(small, torch.ones_like(x), x.abs())
    return torch.where(
        small, torch.special.i0(x_small).log(), x_large + torch.special.i0e(x_large).log()
    )


def bingham_log_normalizer(Z: Tensor) -> Tensor:
    """log F(Z), the log normaliser of the Bingham density on S^3.

    ``F(Z) = int_{S^3} exp(sum_i Z_i x_i^2) dx`` w.r.t. the surface measure (so
    ``F(0) = 2 pi^2``, the area of S^3). Valid for any real ``Z``; accurate to
    ~1e-10 relative over ``[-1000, 0]^4`` (better than 1e-7 up to ``|Z| ~ 1e4``).
    Computed in float64 and returned in ``Z``'s dtype; differentiable in ``Z``.

    Args:
        Z: concentrations, ``[..., 4]``.

    Returns:
        ``[...]``.
    """
    check_event_vector("Z", Z, 4)
    z = Z.to(torch.float64)
    u, v, log_w = _tanh_sinh_nodes(z.device)
    z1, z2, z3, z4 = (c.unsqueeze(-1) for c in z.unbind(-1))
    # exp(u z1 cos^2 a + u z2 sin^2 a) averaged over a is exp(u s12) I0(u d12).
    s12, d12 = (z1 + z2) / 2, (z1 - z2) / 2
    s34, d34 = (z3 + z4) / 2, (z3 - z4) / 2
    log_integrand = u * s12 + v * s34 + _log_i0(u * d12) + _log_i0(v * d34)
    log_f = _LOG_AREA_S3 + (log_integrand + log_w).logsumexp(-1)
    return log_f.to(Z.dtype)


def bingham_moment_derivatives(Z: Tensor) -> Tensor:
    """d log F / d Z_i, which equals E[(m_i^T x)^2] under ``Bingham(M, Z)``.

    These are the second moments along the axes (they sum to 1); the MLE of
    ``Z`` matches them to the data's scatter eigenvalues. Uses autograd of
    :func:`bingham_log_normalizer`; the result is differentiable in ``Z`` when
    ``Z`` requires grad (works inside ``torch.no_grad()`` too).

    Args:
        Z: concentrations, ``[..., 4]``.

    Returns:
        ``[..., 4]``.
    """
    check_event_vector("Z", Z, 4)
    keep_graph = Z.requires_grad and torch.is_grad_enabled()
    with torch.enable_grad():
        z = Z if keep_graph else Z.detach().requires_grad_(True)
        log_f = bingham_log_normalizer(z)
        (grad,) = torch.autograd.grad(log_f.sum(), z, create_graph=keep_graph)
    return grad


def _log_i0_and_ratio(x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``log I0(x)``, ``r = I1(x) / I0(x)`` (``d/dx log I0``) and ``r' = 1 - r / x - r^2``.

    From the scaled Bessel functions alone, ``log I0 = |x| + log i0e(|x|)``: no
    autograd goes through it (the closed-form derivatives below), so the kink of
    ``|x|`` at 0 does no harm. ``r' = 1/2`` at 0.
    """
    ax = x.abs()
    i0e = torch.special.i0e(ax)
    r = torch.sign(x) * torch.special.i1e(ax) / i0e
    small = ax < 1e-3
    safe = torch.where(small, torch.ones_like(x), x)
    slope = torch.where(small, 0.5 - 0.1875 * x.square(), 1 - r / safe - r.square())
    return ax + i0e.log(), r, slope


def bingham_log_normalizer_derivatives(Z: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``log F(Z)``, its gradient and its Hessian in ``Z``, in closed form over the nodes.

    With ``L_j`` the log integrand at node ``j`` and ``p = softmax(L)``:
    ``grad = E_p[dL]`` (the second moments, :func:`bingham_moment_derivatives`) and
    ``hess = E_p[d^2 L] + Cov_p[dL]`` (the covariance of the sufficient statistics).
    The same quadrature as :func:`bingham_log_normalizer`, without autograd (which
    costs hundreds of times more through the Bessel functions).

    Args:
        Z: concentrations, ``[..., 4]``.

    Returns:
        ``log F [...]``, ``grad [..., 4]``, ``hess [..., 4, 4]`` (float64).
    """
    check_event_vector("Z", Z, 4)
    z = Z.to(torch.float64)
    u, v, log_w = _tanh_sinh_nodes(z.device)
    z1, z2, z3, z4 = (c.unsqueeze(-1) for c in z.unbind(-1))
    a, b = u * (z1 - z2) / 2, v * (z3 - z4) / 2
    log_i0a, ra, sa = _log_i0_and_ratio(a)
    log_i0b, rb, sb = _log_i0_and_ratio(b)
    log_integrand = u * (z1 + z2) / 2 + v * (z3 + z4) / 2 + log_i0a + log_i0b + log_w
    log_f = _LOG_AREA_S3 + log_integrand.logsumexp(-1)
    p = log_integrand.softmax(-1)  # [..., J]
    hu, hv = (u / 2).expand_as(a), (v / 2).expand_as(b)
    d = torch.stack([hu * (1 + ra), hu * (1 - ra), hv * (1 + rb), hv * (1 - rb)], -1)
    grad = (p.unsqueeze(-1) * d).sum(-2)  # [..., 4]
    centred = d - grad.unsqueeze(-2)
    hess = (p[..., None, None] * centred.unsqueeze(-1) * centred.unsqueeze(-2)).sum(-3)
    qa, qb = (p * hu.square() * sa).sum(-1), (p * hv.square() * sb).sum(-1)
    block = torch.tensor([[1.0, -1.0], [-1.0, 1.0]], dtype=torch.float64, device=z.device)
    hess[..., :2, :2] += qa[..., None, None] * block
    hess[..., 2:, 2:] += qb[..., None, None] * block
    return log_f, grad, hess


def _orthogonality_tol(value: Tensor) -> float:
    return 1e-6 if value.dtype == torch.float64 else 1e-4


class Bingham(Distribution):
    """B(x | M, Z) = exp(sum_i Z_i (m_i^T x)^2) / F(Z) on the unit sphere S^3.

    Antipodally symmetric (``p(x) = p(-x)``), so it describes rotations given as
    unit quaternions (xyzw order) with ``q`` and ``-q`` identified. Density is
    w.r.t. the uniform surface measure on S^3 (total area ``2 pi^2``).

    Args:
        M: orthogonal ``[..., 4, 4]``; column ``m_i = M[..., :, i]`` is the axis
            with concentration ``Z_i``.
        Z: concentrations ``[..., 4]``, all ``<= 0`` with maximum exactly ``0``
            (the usual identifiability convention; subtract ``Z.max(-1)`` to get
            there). The axis with ``Z_i = 0`` is the mode; more negative means
            more concentrated about it.
        validate_args: check the parameters, and that ``log_prob`` gets unit
            quaternions (default ``True``); hot paths pass ``False``.

    Batch shape is the broadcast of ``M``'s and ``Z``'s leading dimensions;
    event shape ``(4,)``.
    """

    arg_constraints: dict[str, constraints.Constraint] = {}
    support = constraints.real_vector  # the unit sphere S^3 in R^4
    has_rsample = False
    support_is_finite = False

    def __init__(self, M: Tensor, Z: Tensor, validate_args: bool | None = None) -> None:
        self._check_values = validate_args is not False
        if self._check_values:
            check_square("M", M, 4)
            check_event_vector("Z", Z, 4)
            eye = torch.eye(4, dtype=M.dtype, device=M.device)
            err = (M.mT @ M - eye).abs()
            if not bool((err <= _orthogonality_tol(M)).all()):
                raise ValueError(f"M must be orthogonal (|M^T M - I| up to {float(err.max()):.3g})")
            if bool((Z > 0).any()):
                raise ValueError("Z must hold concentrations <= 0")
            if not bool((Z.amax(-1) == 0).all()):
                raise ValueError("Z must have maximum exactly 0 (subtract Z.max(-1) first)")
        try:
            batch = torch.broadcast_shapes(M.shape[:-2], Z.shape[:-1])
        except RuntimeError as err:
            raise ValueError(
                f"M {tuple(M.shape)} and Z {tuple(Z.shape)} have incompatible batch shapes"
            ) from err
        self.M = M.expand(*batch, 4, 4)
        self.Z = Z.expand(*batch, 4)
        super().__init__(batch, torch.Size((4,)), validate_args=False)

    def expand(
        self,
        batch_shape: torch.Size | list[int] | tuple[int, ...],
        _instance: Distribution | None = None,
    ) -> Bingham:
        shape = torch.Size(batch_shape)
        return Bingham(self.M.expand(*shape, 4, 4), self.Z.expand(*shape, 4), validate_args=False)

    @lazy_property
    def log_normalizer(self) -> Tensor:
        """log F(Z), ``[...]``."""
        return bingham_log_normalizer(self.Z)

    @lazy_property
    def moment_derivatives(self) -> Tensor:
        """d log F / d Z_i = E[(m_i^T x)^2], ``[..., 4]``."""
        return bingham_moment_derivatives(self.Z)

    @property
    def mode(self) -> Tensor:
        """The axis with ``Z_i = 0`` (one of them, if several), ``[..., 4]``; ``-mode`` too."""
        index = self.Z.argmax(-1)[..., None, None].expand(*self.batch_shape, 4, 1)
        return self.M.gather(-1, index).squeeze(-1)

    @property
    def mean(self) -> Tensor:
        """Zero, ``[..., 4]``: antipodal symmetry. Use :attr:`mode` for a representative."""
        return torch.zeros_like(self.Z)

    @property
    def second_moment(self) -> Tensor:
        """E[x x^T] = M diag(d log F / d Z) M^T, ``[..., 4, 4]``."""
        return (self.M * self.moment_derivatives.unsqueeze(-2)) @ self.M.mT

    @property
    def covariance_matrix(self) -> Tensor:
        """Equals :attr:`second_moment` (the mean is zero), ``[..., 4, 4]``."""
        return self.second_moment

    @property
    def variance(self) -> Tensor:
        return self.covariance_matrix.diagonal(dim1=-2, dim2=-1)

    def log_prob(self, value: Tensor) -> Tensor:
        """Log density of unit quaternions ``value [..., 4]`` (w.r.t. area on S^3), ``[...]``."""
        if self._check_values:
            check_unit_quaternion("value", value)
        proj = (value.unsqueeze(-2) @ self.M).squeeze(-2)  # m_i^T x, [..., 4]
        return (self.Z * proj.square()).sum(-1) - self.log_normalizer

    def entropy(self) -> Tensor:
        """log F - sum_i Z_i dlogF/dZ_i, ``[...]``."""
        return self.log_normalizer - (self.Z * self.moment_derivatives).sum(-1)

    def sample(
        self,
        sample_shape: torch.Size | list[int] | tuple[int, ...] = torch.Size(),
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Exact samples ``[*sample_shape, *batch_shape, 4]`` by ACG-envelope rejection.

        Kent, Ganeiber & Mardia (2013): in the eigenbasis the target is
        ``exp(-y^T A y)`` with ``A = -diag(Z)``; the angular central Gaussian
        ``y = w / |w|``, ``w ~ N(0, Omega^-1)``, ``Omega = I + 2 A / b`` with
        ``sum_i 1 / (b + 2 lambda_i) = 1`` bounds it, ``exp(-y^T A y) <=
        exp(-(4 - b)/2) (4/b)^2 (y^T Omega y)^-2``. Proposals are drawn in
        vectorised rounds until every requested sample is accepted.
        """
        shape = torch.Size(sample_shape)
        n = math.prod(shape)
        with torch.no_grad():
            lam = (-self.Z).reshape(-1, 4)  # [B, 4]
            b = _acg_b(lam)  # [B]
            omega = 1 + 2 * lam / b.unsqueeze(-1)  # [B, 4]
            log_bound = (4 - b) / 2 + 2 * (b / 4).log()  # -log of the envelope constant
            y = _rejection_rounds(n, lam, omega, log_bound, generator)  # [n, B, 4]
            x = (y.unsqueeze(-2) @ self.M.reshape(-1, 4, 4).mT).squeeze(-2)  # x = M y
            return x.reshape(*shape, *self.batch_shape, 4)


def _acg_b(lam: Tensor) -> Tensor:
    """Root b in (0, 4] of sum_i 1/(b + 2 lam_i) = 1 (``lam [B, 4] >= 0``), by bisection."""
    lam64 = lam.to(torch.float64)
    lo = torch.zeros(lam.shape[0], dtype=torch.float64, device=lam.device)
    hi = torch.full_like(lo, 4.0)
    for _ in range(64):  # interval 4 / 2^64: far below float64 resolution
        mid = (lo + hi) / 2
        too_small = (1 / (mid.unsqueeze(-1) + 2 * lam64)).sum(-1) > 1
        lo = torch.where(too_small, mid, lo)
        hi = torch.where(too_small, hi, mid)
    return hi.to(lam.dtype)


def _rejection_rounds(
    n: int,
    lam: Tensor,
    omega: Tensor,
    log_bound: Tensor,
    generator: torch.Generator | None,
) -> Tensor:
    """Fill ``[n, B, 4]`` with accepted ACG proposals, one vectorised round at a time."""
    num_b = lam.shape[0]
    out = lam.new_zeros(n, num_b, 4)
    filled = torch.zeros(num_b, dtype=torch.long, device=lam.device)
    std = omega.rsqrt()
    rate = 0.45  # acceptance estimate; measured >= ~0.45 even for Z ~ -1e4
    while bool((filled < n).any()):
        need = int((n - filled).max())
        num = int(need / rate * 1.1) + 16
        w = std * torch.randn(
            num, num_b, 4, dtype=lam.dtype, device=lam.device, generator=generator
        )
        y = w / w.norm(dim=-1, keepdim=True)
        y2 = y.square()
        log_ratio = -(lam * y2).sum(-1) + 2 * (omega * y2).sum(-1).log() + log_bound
        uni = torch.rand(num, num_b, dtype=lam.dtype, device=lam.device, generator=generator)
        accept = uni.log() < log_ratio  # [num, B]
        rate = max(float(accept.double().mean()), 0.05)
        slot = filled + accept.long().cumsum(0) - 1  # output row of each accepted proposal
        keep = accept & (slot < n)
        rows, cols = keep.nonzero(as_tuple=True)
        out[slot[rows, cols], cols] = y[rows, cols]
        filled = torch.clamp(filled + accept.long().sum(0), max=n)
    return out
