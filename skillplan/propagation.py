"""Belief propagation: unscented transform, belief rollouts, Monte Carlo chaining.

The unscented transform (paper Sec. 6.1) pushes sigma points of a Gaussian belief
through noise-free dynamics and refits a Gaussian, adding the process noise
``R_t`` (paper eq. 20e). Everything is batched over leading dimensions: a batch of
``B`` candidate action sequences ``[B, T, m]`` propagates in one pass per time step.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import torch
from torch import Tensor
from torch.distributions import Distribution, constraints

from skillplan._types import Shape
from skillplan._validation import check_event_vector, check_finite
from skillplan.distributions import Gaussian
from skillplan.losses import register_cross_entropy


class Dynamics:
    """Discrete-time dynamics ``x_{t+1} = f(x_t, u_t) + w_t``, ``w_t ~ N(0, R(x_t, u_t))``.

    Subclasses implement :meth:`__call__` (noise-free, batched ``[..., n]``,
    ``[..., m]`` -> ``[..., n]``) and optionally :meth:`process_noise`
    (state-dependent allowed). :meth:`sample_step` draws the stochastic step.
    """

    state_dim: int
    action_dim: int

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        raise NotImplementedError

    def process_noise(self, x: Tensor, u: Tensor) -> Tensor | None:
        """Covariance ``R(x, u)`` ``[..., n, n]``, or ``None`` for noise-free dynamics."""
        return None

    def sample_step(self, x: Tensor, u: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """One stochastic step ``f(x, u) + chol(R(x, u)) eps``, ``[..., n]``."""
        nxt = self(x, u)
        cov = self.process_noise(x, u)
        if cov is None:
            return nxt
        eps = torch.randn(nxt.shape, generator=generator, dtype=nxt.dtype, device=nxt.device)
        return nxt + (torch.linalg.cholesky(cov) @ eps.unsqueeze(-1)).squeeze(-1)


class LinearDynamics(Dynamics):
    """``x' = A x + B u + w``, ``w ~ N(0, noise)`` (tests, benchmarks, double integrators)."""

    def __init__(self, A: Tensor, B: Tensor, noise: Tensor | None = None) -> None:
        check_finite("A", A)
        check_finite("B", B)
        if A.dim() != 2 or A.shape[0] != A.shape[1] or B.dim() != 2 or B.shape[0] != A.shape[0]:
            raise ValueError(
                f"A must be [n, n] and B [n, m], got {tuple(A.shape)}, {tuple(B.shape)}"
            )
        self.A, self.B, self.noise = A, B, noise
        self.state_dim, self.action_dim = B.shape

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        return x @ self.A.mT + u @ self.B.mT

    def process_noise(self, x: Tensor, u: Tensor) -> Tensor | None:
        return None if self.noise is None else self.noise.expand(*x.shape, x.shape[-1])


class GaussianBelief(Gaussian):
    """Gaussian belief ``N(mean, L L^T)`` given by its Cholesky factor ``scale_tril``.

    Args:
        mean: ``[..., n]``.
        scale_tril: ``[..., n, n]`` lower triangular, positive diagonal.
    """

    def __init__(self, mean: Tensor, scale_tril: Tensor, validate_args: bool | None = None) -> None:
        if validate_args is False and mean.shape[:-1] == scale_tril.shape[:-2]:
            # hot path (every rollout step builds one): shapes already agree, so skip
            # MultivariateNormal's broadcasting, which costs ~0.5 ms per construction
            self.loc = mean
            self.scale_tril = self._unbroadcasted_scale_tril = scale_tril
            Distribution.__init__(self, mean.shape[:-1], mean.shape[-1:], validate_args=False)
            return
        super().__init__(mean, scale_tril=scale_tril, validate_args=validate_args)

    @classmethod
    def from_covariance(cls, mean: Tensor, covariance: Tensor) -> GaussianBelief:
        """Belief from a covariance matrix (validated, then factorised)."""
        g = Gaussian(mean, covariance)
        return cls(mean, g.scale_tril, validate_args=False)


class ParticleBelief(Distribution):
    """Weighted particle belief ``sum_s w_s delta(x - x_s)``.

    Args:
        samples: ``[..., S, n]``.
        log_weights: optional unnormalised ``[..., S]`` (uniform by default).
    """

    arg_constraints: dict[str, constraints.Constraint] = {}
    support = constraints.real_vector
    support_is_finite = True

    def __init__(self, samples: Tensor, log_weights: Tensor | None = None) -> None:
        check_event_vector("samples", samples)
        if samples.dim() < 2:
            raise ValueError(f"samples must be [..., S, n], got {tuple(samples.shape)}")
        if log_weights is None:
            log_weights = samples.new_zeros(samples.shape[:-1])
        elif log_weights.shape != samples.shape[:-1]:
            raise ValueError(f"log_weights {tuple(log_weights.shape)} do not match samples")
        self.samples = samples
        self.log_weights = log_weights.log_softmax(-1)
        super().__init__(samples.shape[:-2], samples.shape[-1:], validate_args=False)

    @property
    def weights(self) -> Tensor:
        return self.log_weights.exp()

    @property
    def mean(self) -> Tensor:
        return (self.weights.unsqueeze(-1) * self.samples).sum(-2)

    @property
    def covariance_matrix(self) -> Tensor:
        d = self.samples - self.mean.unsqueeze(-2)
        return (self.weights[..., None, None] * d.unsqueeze(-1) * d.unsqueeze(-2)).sum(-3)

    def sample(self, sample_shape: Shape = torch.Size()) -> Tensor:
        """Resample particles by weight, ``[*sample_shape, ..., n]``."""
        shape = torch.Size(sample_shape)
        num = max(1, shape.numel())
        flat_w = self.weights.reshape(-1, self.weights.shape[-1])
        idx = torch.multinomial(flat_w, num, replacement=True)  # [B, num]
        flat_x = self.samples.reshape(-1, *self.samples.shape[-2:])
        picked = flat_x.gather(1, idx.unsqueeze(-1).expand(*idx.shape, flat_x.shape[-1]))
        picked = picked.reshape(*self.batch_shape, num, self.event_shape[0]).movedim(-2, 0)
        return picked.reshape(*shape, *self.batch_shape, self.event_shape[0])


@register_cross_entropy(ParticleBelief, Distribution)
def _ce_particles(a: ParticleBelief, b: Distribution) -> Tensor:
    """E_a[-log b] is exact for an empirical belief: the weighted mean over particles."""
    values = b.log_prob(a.samples.movedim(-2, 0)).movedim(0, -1)  # [..., S]
    return -(a.weights * values).sum(-1)


@dataclass
class BeliefTrajectory:
    """Beliefs along a rollout, batched over action sequences.

    Attributes:
        means: ``[..., T + 1, n]``.
        scale_trils: ``[..., T + 1, n, n]``. Rollouts may return both as strided views
            (stored step by step, a fixed factor broadcast): read them, don't write.
        propagator: what placed the sigma points; they are recomputed from the
            stored beliefs on first use (one batched call over all steps), so
            rollouts that never look at them do not pay for storing them.
    """

    means: Tensor
    scale_trils: Tensor
    propagator: Propagator

    @cached_property
    def _points(self) -> tuple[Tensor, Tensor]:
        return self.propagator.points(self.means, self.scale_trils)

    @property
    def sigma_points(self) -> Tensor:
        """The points constraints see, ``[..., T + 1, P, n]``."""
        return self._points[0]

    @property
    def weights(self) -> Tensor:
        """Sigma-point weights ``[P]``."""
        return self._points[1]

    @property
    def covariances(self) -> Tensor:
        return self.scale_trils @ self.scale_trils.mT

    def belief(self, t: int) -> GaussianBelief:
        """Belief at step ``t`` (negative indices count from the end)."""
        return GaussianBelief(self.means[..., t, :], self.scale_trils[..., t, :, :], False)

    @property
    def terminal(self) -> GaussianBelief:
        return self.belief(-1)

    def index(self, i: int | slice | Tensor) -> BeliefTrajectory:
        """Select action sequence(s) ``i`` from a ``[B, ...]`` batch."""
        return BeliefTrajectory(self.means[i], self.scale_trils[i], self.propagator)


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
        return self.points(belief.loc, belief._unbroadcasted_scale_tril)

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
        :func:`robust_cholesky`.
        """
        if torch.is_grad_enabled():
            return _stepwise(self, mean, scale_tril, actions, dynamics)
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
            return _stepwise(self, mean, scale_tril, actions, dynamics)
        return means.movedim(0, -2), trils.movedim(0, -3)

    def step(self, belief: Gaussian, action: Tensor, dynamics: Dynamics) -> GaussianBelief:
        """Propagate a :class:`Gaussian` belief one step."""
        mean, tril = self.propagate(belief.loc, belief._unbroadcasted_scale_tril, action, dynamics)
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


def _stepwise(
    propagator: Propagator, mean: Tensor, scale_tril: Tensor, actions: Tensor, dynamics: Dynamics
) -> tuple[Tensor, Tensor]:
    """Step-by-step rollout with ``propagator.propagate`` (autograd-safe)."""
    means, trils = [mean], [scale_tril]
    for action in actions.unbind(-2):
        mean, scale_tril = propagator.propagate(mean, scale_tril, action, dynamics)
        means.append(mean)
        trils.append(scale_tril)
    return torch.stack(means, -2), torch.stack(trils, -3)


def rollout(
    belief0: Gaussian,
    actions: Tensor,
    dynamics: Dynamics,
    propagator: Propagator | None = None,
) -> BeliefTrajectory:
    """Propagate ``belief0`` through ``actions [..., T, m]`` (one batched pass per step).

    Returns:
        :class:`BeliefTrajectory` with ``T + 1`` beliefs (initial included).
    """
    if not torch.is_tensor(actions) or not bool(actions.sum().isfinite()):
        check_finite("actions", actions)  # one reduction above; this names the problem
    if actions.dim() < 2:
        raise ValueError(f"actions must be [..., T, m], got {tuple(actions.shape)}")
    propagator = propagator or UnscentedTransform()
    batch = actions.shape[:-2]
    n = belief0.event_shape[0]
    mean = belief0.loc.expand(*batch, n)
    tril = belief0._unbroadcasted_scale_tril.expand(*batch, n, n)
    moments = getattr(propagator, "rollout_moments", None)
    if moments is not None:
        means, trils = moments(mean, tril, actions, dynamics)
    else:
        means, trils = _stepwise(propagator, mean, tril, actions, dynamics)
    return BeliefTrajectory(means, trils, propagator)


def sample_rollouts(
    x0: Tensor, actions: Tensor, dynamics: Dynamics, generator: torch.Generator | None = None
) -> Tensor:
    """Stochastic rollouts from initial states ``x0 [..., S, n]`` under ``actions [..., T, m]``.

    ``actions`` broadcast over the ``S`` rollouts. Returns states ``[..., S, T + 1, n]``.
    """
    check_finite("x0", x0)
    x, states = x0, [x0]
    for t in range(actions.shape[-2]):
        x = dynamics.sample_step(x, actions[..., t, :].unsqueeze(-2), generator)
        states.append(x)
    return torch.stack(states, -2)


class SkillModel(Protocol):
    """A learned probabilistic skill-effect model ``x' ~ p(x' | x, params)``."""

    def sample(self, x: Tensor, params: Tensor, generator: torch.Generator | None) -> Tensor: ...


def monte_carlo_chain(
    x0_samples: Tensor,
    params_seq: Tensor,
    model: SkillModel,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Chain particles through a learned model: sample, predict, sample again (Sec. 8.5).

    Args:
        x0_samples: initial particles ``[..., S, n]``.
        params_seq: skill parameters per step ``[..., T, p]``, shared by the particles.
        model: draws one successor per particle, ``sample(x [..., S, n],
            params [..., 1, p], generator) -> [..., S, n]``.

    Returns:
        Particles at every step, ``[..., T + 1, S, n]``.
    """
    check_finite("x0_samples", x0_samples)
    check_finite("params_seq", params_seq)
    x, out = x0_samples, [x0_samples]
    for t in range(params_seq.shape[-2]):
        x = model.sample(x, params_seq[..., t, :].unsqueeze(-2), generator)
        out.append(x)
    return torch.stack(out, -3)


__all__ = [
    "BeliefTrajectory",
    "Dynamics",
    "GaussianBelief",
    "LinearDynamics",
    "MeanOnly",
    "ParticleBelief",
    "Propagator",
    "SkillModel",
    "UnscentedTransform",
    "monte_carlo_chain",
    "robust_cholesky",
    "rollout",
    "sample_rollouts",
]
