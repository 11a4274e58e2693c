"""Propagators: one step of a Gaussian belief through the dynamics (paper Sec. 6.1).

:class:`UnscentedTransform` (sigma points, eq. 20d-e) and :class:`MeanOnly` (the
deterministic planner's fixed covariance), both answering the :class:`Propagator`
protocol that :func:`skillplan.propagation.rollout` drives.
"""

from __future__ import annotations

import math
from typing import Protocol

import torch
from torch import Tensor

from skillplan.distributions import Gaussian
from skillplan.propagation.beliefs import GaussianBelief
from skillplan.propagation.dynamics import Dynamics

__all__ = [
    "BATCH_LAST_MIN",
    "MeanOnly",
    "Propagator",
    "UnscentedTransform",
    "robust_cholesky",
    "stepwise_rollout",
]

BATCH_LAST_MIN = 64
"""Batch size from which :meth:`UnscentedTransform.rollout_moments` runs the batch-last
kernel for dynamics that declare ``batch_last`` (below it, per-op overhead dominates)."""


def robust_cholesky(cov: Tensor) -> Tensor:
    """Cholesky factor of a ``[..., n, n]`` covariance, adding jitter if needed.

    Only the lower triangle is read, so a covariance symmetric up to rounding needs
    no explicit symmetrisation.
    """
    L, info = torch.linalg.cholesky_ex(cov)
    if bool(info.any()):
        eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
        scale = cov.diagonal(dim1=-2, dim2=-1).abs().mean(-1)[..., None, None].clamp_min(1e-12)
        for exponent in (-9, -7, -5, -3):
            L, info = torch.linalg.cholesky_ex(cov + (10.0**exponent) * scale * eye)
            if not bool(info.any()):
                break
        else:
            raise ValueError("propagated covariance is not positive definite (NaN dynamics?)")
    return L


class Propagator(Protocol):
    """Maps a Gaussian belief, given as ``(mean [..., n], scale_tril [..., n, n])``,
    through one step of the dynamics; ``points`` are the states constraints see.

    A propagator may also offer ``rollout_moments(mean, scale_tril, actions,
    dynamics) -> (means [..., T + 1, n], scale_trils [..., T + 1, n, n])`` for a whole
    action sequence at once; :func:`rollout` uses it when present.
    """

    def points(self, mean: Tensor, scale_tril: Tensor) -> tuple[Tensor, Tensor]: ...

    def propagate(
        self,
        mean: Tensor,
        scale_tril: Tensor,
        action: Tensor,
        dynamics: Dynamics,
        points: tuple[Tensor, Tensor] | None = None,
    ) -> tuple[Tensor, Tensor]:
        """One step; ``points`` are this belief's ``points(mean, scale_tril)`` if known."""
        ...


class UnscentedTransform:
    """Unscented belief propagation (paper Sec. 6.1, eq. 20d-e).

    Sigma points ``mean``, ``mean +/- beta L[:, i]`` with weights ``w_0 = 1 - n/beta^2``,
    ``w_i = 1/(2 beta^2)``: mean and covariance are exact for linear dynamics at
    every ``beta``. The propagated covariance is taken about the transformed centre
    point (Julier & Uhlmann's modified form), ``sum_{i>0} w_i (y_i - y_0)(y_i - y_0)^T``,
    which stays positive semi-definite even when ``w_0 < 0`` (small ``beta``), plus
    the process noise ``R(mean_t, u_t)``. ``beta`` also places the points collision
    constraints are applied to (paper Sec. 8.1).
    """

    def __init__(self, beta: float = 2.0) -> None:
        if not beta > 0:
            raise ValueError(f"beta must be positive, got {beta}")
        self.beta = float(beta)

    def weights(self, n: int, like: Tensor) -> Tensor:
        """Sigma-point weights ``[2n + 1]`` in ``like``'s dtype and device."""
        w = like.new_full((2 * n + 1,), 0.5 / self.beta**2)
        w[0] = 1.0 - n / self.beta**2
        return w

    def points(self, mean: Tensor, scale_tril: Tensor) -> tuple[Tensor, Tensor]:
        """Sigma points ``[..., 2n + 1, n]`` and weights ``[2n + 1]``."""
        n = mean.shape[-1]
        batch = mean.shape[:-1]
        if batch != scale_tril.shape[:-2]:
            batch = torch.broadcast_shapes(batch, scale_tril.shape[:-2])
        if torch.is_grad_enabled():
            centre, columns = mean.unsqueeze(-2), scale_tril.mT  # row i of columns = L[:, i]
            plus = torch.add(centre, columns, alpha=self.beta)
            minus = torch.sub(centre, columns, alpha=self.beta)
            points = torch.cat([centre.expand(*batch, 1, n), plus, minus], -2)
        else:  # the same values, written into one buffer instead of concatenated
            points = self._write_points(mean, scale_tril, mean.new_empty(*batch, 2 * n + 1, n))
        return points, self.weights(n, mean)

    def _write_points(self, mean: Tensor, scale_tril: Tensor, out: Tensor) -> Tensor:
        """Sigma points into ``out [..., 2n + 1, n]`` (no autograd)."""
        n = mean.shape[-1]
        centre, columns = mean.unsqueeze(-2), scale_tril.mT
        out[..., 0, :] = mean
        torch.add(centre, columns, alpha=self.beta, out=out[..., 1 : n + 1, :])
        torch.sub(centre, columns, alpha=self.beta, out=out[..., n + 1 :, :])
        return out

    def sigma_points(self, belief: Gaussian) -> tuple[Tensor, Tensor]:
        """Sigma points of a :class:`Gaussian` belief (see :meth:`points`)."""
        return self.points(belief.loc, belief.factor)

    def transform(self, points: Tensor, weights: Tensor) -> tuple[Tensor, Tensor]:
        """Mean ``[..., d]`` and covariance ``[..., d, d]`` of moved ``points [..., P, d]``
        (weights as :meth:`weights`: they sum to one, equal off the centre)."""
        return _centred_moments(points, float(weights[1]), None)

    def propagate(
        self,
        mean: Tensor,
        scale_tril: Tensor,
        action: Tensor,
        dynamics: Dynamics,
        points: tuple[Tensor, Tensor] | None = None,
    ) -> tuple[Tensor, Tensor]:
        """One step for ``(mean [..., n], scale_tril [..., n, n])`` under ``action [..., m]``."""
        sigma = self.points(mean, scale_tril)[0] if points is None else points[0]
        moved = dynamics(sigma, action.unsqueeze(-2))  # [..., P, n]
        noise = dynamics.process_noise(mean, action)
        new_mean, cov = _centred_moments(moved, 0.5 / self.beta**2, noise)
        return new_mean, robust_cholesky(cov)

    def rollout_moments(
        self, mean: Tensor, scale_tril: Tensor, actions: Tensor, dynamics: Dynamics
    ) -> tuple[Tensor, Tensor]:
        """Beliefs after every action of ``actions [..., T, m]``: means ``[..., T + 1, n]``
        and factors ``[..., T + 1, n, n]`` (``mean``, ``scale_tril`` batched like ``actions``).

        Without autograd, each step writes into buffers allocated once (step-major, laid
        out as LAPACK reads and writes them) and the Cholesky errors are checked once at
        the end; if any step needed jitter, the rollout reruns step by step with
        :func:`robust_cholesky`. Dynamics that declare ``batch_last``, in batches of at
        least :data:`BATCH_LAST_MIN`, run the batch-last kernel instead (same moments;
        means and factors then come back as views of ``[T + 1, n, (n,) N]`` storage).
        """
        if torch.is_grad_enabled():
            return stepwise_rollout(self, mean, scale_tril, actions, dynamics)
        if getattr(dynamics, "batch_last", False) and math.prod(mean.shape[:-1]) >= BATCH_LAST_MIN:
            moments = _batch_last_rollout(self.beta, mean, scale_tril, actions, dynamics)
        else:
            moments = self._buffered_rollout(mean, scale_tril, actions, dynamics)
        return (
            stepwise_rollout(self, mean, scale_tril, actions, dynamics)
            if moments is None
            else moments
        )

    def _buffered_rollout(
        self, mean: Tensor, scale_tril: Tensor, actions: Tensor, dynamics: Dynamics
    ) -> tuple[Tensor, Tensor] | None:
        """:meth:`rollout_moments` without autograd; ``None`` if a step needs jitter."""
        T, n, batch = actions.shape[-2], mean.shape[-1], mean.shape[:-1]
        means = mean.new_empty(T + 1, *batch, n)
        trils = mean.new_empty(T + 1, *batch, n, n).mT  # trils[t]: batched column-major
        info = torch.empty(T, *batch, dtype=torch.int32, device=mean.device)
        sigma = mean.new_empty(*batch, 2 * n + 1, n)
        gram_in = mean.new_ones(*batch, 2 * n, n + 1)
        cov = mean.new_empty(*batch, n, n).mT  # column-major, as LAPACK reads it
        w = 0.5 / self.beta**2
        means[0], trils[0] = mean, scale_tril
        for t, action in enumerate(actions.unbind(-2)):
            self._write_points(means[t], trils[t], sigma)
            moved = dynamics(sigma, action.unsqueeze(-2))
            noise = dynamics.process_noise(means[t], action)
            _centred_moments(moved, w, noise, gram_in, means[t + 1], cov)
            torch.linalg.cholesky_ex(cov, out=(trils[t + 1], info[t]))
        if bool(info.any()):
            return None
        return means.movedim(0, -2), trils.movedim(0, -3)

    def step(self, belief: Gaussian, action: Tensor, dynamics: Dynamics) -> GaussianBelief:
        """Propagate a :class:`Gaussian` belief one step."""
        mean, tril = self.propagate(belief.loc, belief.factor, action, dynamics)
        return GaussianBelief(mean, tril, validate_args=False)


def _centred_moments(
    moved: Tensor,
    w: float,
    noise: Tensor | None,
    gram_in: Tensor | None = None,
    mean_out: Tensor | None = None,
    cov_out: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Unscented moments of moved points ``y [..., 2n + 1, k]`` whose off-centre weights
    are ``w`` (all summing to one): mean ``y_0 + w sum_i d_i`` and covariance
    ``w sum_i d_i d_i^T + noise`` with ``d_i = y_i - y_0``.

    ``[d | 1]^T [d | 1]`` gives both sums in one batched GEMM. ``gram_in`` is an
    optional ``[..., 2n, k + 1]`` buffer whose last column holds ones (no autograd);
    ``mean_out`` and ``cov_out`` receive the moments.
    """
    k = moved.shape[-1]
    if gram_in is None:
        d = moved[..., 1:, :] - moved[..., :1, :]
        gram_in = torch.cat([d, torch.ones_like(d[..., :1])], -1)
    else:
        torch.sub(moved[..., 1:, :], moved[..., :1, :], out=gram_in[..., :k])
    gram = gram_in.mT @ gram_in  # [..., k + 1, k + 1]
    mean = torch.add(moved[..., 0, :], gram[..., :k, k], alpha=w, out=mean_out)
    scatter = gram[..., :k, :k]
    if noise is None:
        cov = torch.mul(scatter, w, out=cov_out)
    else:
        cov = torch.add(noise, scatter, alpha=w, out=cov_out)
    return mean, cov


class MeanOnly:
    """Noise-free propagation of the mean with the covariance held fixed.

    The deterministic point planner of the paper's Sec. 8.2 and the fixed
    covariance of Sec. 8.4; its only "sigma point" is the mean.
    """

    def points(self, mean: Tensor, scale_tril: Tensor) -> tuple[Tensor, Tensor]:
        return mean.unsqueeze(-2), mean.new_ones(1)

    def propagate(
        self,
        mean: Tensor,
        scale_tril: Tensor,
        action: Tensor,
        dynamics: Dynamics,
        points: tuple[Tensor, Tensor] | None = None,
    ) -> tuple[Tensor, Tensor]:
        new_mean = dynamics(mean, action)
        return new_mean, scale_tril.expand(*new_mean.shape, new_mean.shape[-1])

    def rollout_moments(
        self, mean: Tensor, scale_tril: Tensor, actions: Tensor, dynamics: Dynamics
    ) -> tuple[Tensor, Tensor]:
        """Means ``[..., T + 1, n]`` (stored step-major) and the fixed factor, broadcast
        to ``[..., T + 1, n, n]`` without copies."""
        steps = [mean]
        for action in actions.unbind(-2):
            steps.append(dynamics(steps[-1], action))
        means = torch.stack(steps).movedim(0, -2)
        return means, scale_tril.unsqueeze(-3).expand(*means.shape, means.shape[-1])


def _batch_last_rollout(
    beta: float, mean: Tensor, scale_tril: Tensor, actions: Tensor, dynamics: Dynamics
) -> tuple[Tensor, Tensor] | None:
    """The unscented rollout with the batch innermost in memory (no autograd).

    Every buffer is ``[..., N]``-contiguous over the ``N`` flattened batch entries, so
    each tensor op runs over long contiguous runs: sigma points ``[n, P, N]`` (handed
    to the dynamics as a ``[..., P, n]`` view), moment sums ``sum_p d_jp d_kp`` per
    column ``k`` of the lower triangle, and a right-looking Cholesky written as a loop
    over the ``n`` columns, each op batched over ``N``. Same moments as
    :func:`_centred_moments`; returns ``None`` where a pivot is not positive (LAPACK's
    failure test), so the caller can rerun with jitter.
    """
    T, n, batch = actions.shape[-2], mean.shape[-1], mean.shape[:-1]
    N, P, w = math.prod(batch), 2 * n + 1, 0.5 / beta**2
    acts = actions.reshape(N, T, actions.shape[-1]).permute(1, 2, 0).contiguous()  # [T, m, N]
    means = mean.new_empty(T + 1, n, N)
    trils = mean.new_empty(T + 1, n, n, N)
    sigma, d = mean.new_empty(n, P, N), mean.new_empty(n, P - 1, N)
    sums = mean.new_zeros(n, n, N)  # lower triangle: sum_p d_p d_p^T; upper stays 0
    work = mean.new_empty(n, n, N)  # noise + w * sums, factorised in place
    L = mean.new_zeros(n, n, N)  # the step's factor; upper stays 0
    prod, pivot, dsum = mean.new_empty(n, P - 1, N), mean.new_empty(N), mean.new_empty(n, N)
    means[0] = mean.reshape(N, n).T
    L.copy_(scale_tril.reshape(N, n, n).permute(1, 2, 0))
    trils[0] = L
    # [..., P, n], [T + 1, ..., n] and [T, ..., m] views the dynamics see
    x = sigma.permute(2, 1, 0).unflatten(0, batch)
    states = means.mT.unflatten(1, batch)
    controls = acts.mT.unflatten(1, batch)
    points = controls.unsqueeze(-2)
    centre, plus, minus = sigma[:, 0], sigma[:, 1 : n + 1], sigma[:, n + 1 :]
    columns = [(d[k:], d[k], prod[: n - k], sums[k:, k]) for k in range(n)]
    factor = [(work[k, k], work[k:, k], L[k:, k]) for k in range(n)]
    trailing = [
        (work[k + 1 :, k + 1 :], L[k + 1 :, k, None], L[None, k + 1 :, k]) for k in range(n - 1)
    ]
    for t in range(T):
        mu = means[t]
        centre.copy_(mu)
        mu_ = mu.unsqueeze(1)
        torch.add(mu_, L, alpha=beta, out=plus)
        torch.sub(mu_, L, alpha=beta, out=minus)
        y = _flat(dynamics(x, points[t]), (*batch, P, n)).permute(2, 1, 0)  # [n, P, N]
        noise = dynamics.process_noise(states[t], controls[t])
        torch.sub(y[:, 1:], y[:, :1], out=d)
        torch.add(y[:, 0], torch.sum(d, 1, out=dsum), alpha=w, out=means[t + 1])
        for dk, d_k, pk, sk in columns:
            torch.sum(torch.mul(dk, d_k, out=pk), 1, out=sk)
        if noise is None:
            torch.mul(sums, w, out=work)
        else:
            noise = _flat(noise, (*batch, n, n)).permute(1, 2, 0)  # [n, n, N]
            torch.add(noise, sums, alpha=w, out=work)
        for k, (a_kk, a_k, l_k) in enumerate(factor):
            torch.mul(a_k, torch.rsqrt(a_kk, out=pivot), out=l_k)
            if k < n - 1:
                rest, col, row = trailing[k]
                torch.addcmul(rest, col, row, value=-1, out=rest)
        trils[t + 1] = L
    if not bool(trils.diagonal(dim1=1, dim2=2).mT.amin() > 0):  # amin propagates NaN
        return None
    return (
        means.permute(2, 0, 1).unflatten(0, batch),
        trils.permute(3, 0, 1, 2).unflatten(0, batch),
    )


def _flat(value: Tensor, shape: tuple[int, ...]) -> Tensor:
    """``value`` broadcast to ``shape = [..., a, b]`` and seen as ``[N, a, b]``."""
    if value.shape != shape:
        value = torch.broadcast_to(value, shape)
    return value if value.dim() == 3 else value.reshape(-1, *shape[-2:])


def stepwise_rollout(
    propagator: Propagator, mean: Tensor, scale_tril: Tensor, actions: Tensor, dynamics: Dynamics
) -> tuple[Tensor, Tensor]:
    """Step-by-step rollout with ``propagator.propagate`` (autograd-safe, Sec. 6.1).

    ``mean [..., n]`` and ``scale_tril [..., n, n]`` batched like ``actions [..., T, m]``;
    returns means ``[..., T + 1, n]`` and factors ``[..., T + 1, n, n]``.
    """
    means, trils = [mean], [scale_tril]
    for action in actions.unbind(-2):
        mean, scale_tril = propagator.propagate(mean, scale_tril, action, dynamics)
        means.append(mean)
        trils.append(scale_tril)
    return torch.stack(means, -2), torch.stack(trils, -3)
