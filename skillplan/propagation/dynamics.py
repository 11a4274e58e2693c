"""Discrete-time dynamics with additive Gaussian process noise (paper eq. 20e)."""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan._validation import check_finite

__all__ = ["DragPointMass", "Dynamics", "LinearDynamics"]


class Dynamics:
    """Discrete-time dynamics ``x_{t+1} = f(x_t, u_t) + w_t``, ``w_t ~ N(0, R(x_t, u_t))``.

    Subclasses implement :meth:`__call__` (noise-free, batched ``[..., n]``,
    ``[..., m]`` -> ``[..., n]``) and optionally :meth:`process_noise`
    (state-dependent allowed). :meth:`sample_step` draws the stochastic step.

    ``batch_last``: set ``True`` when :meth:`__call__` is fast on inputs whose batch
    dimensions are innermost in memory (it works per state component, ``x[..., i]``,
    and reduces over nothing, e.g. ``torch.hypot(x[..., 2], x[..., 3])`` rather than
    ``x[..., 2:4].norm(dim=-1)``); large unscented rollouts then run their batch-last
    kernel. Any dynamics give the same results either way; only speed differs.
    """

    state_dim: int
    action_dim: int
    batch_last: bool = False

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


class DragPointMass(Dynamics):
    """6-D planar point mass ``x = (p, v, a)`` with quadratic drag: a smooth nonlinear example.

    ``a' = u - drag |v| v``, ``v' = v + dt a'``, ``p' = p + dt v`` (``u``: ``[..., 2]``),
    with process noise ``noise I``; written per component into one output in the
    input's memory layout (``batch_last``), so it is as fast on the unscented rollout's
    batch-last sigma points as on a contiguous batch (tests, ``skillplan bench core``).
    """

    state_dim, action_dim = 6, 2
    batch_last = True

    def __init__(self, dt: float = 0.05, drag: float = 0.3, noise: float = 1e-4) -> None:
        self.dt, self.drag, self.noise = dt, drag, noise
        self._noise: dict[tuple[torch.dtype, torch.device], Tensor] = {}

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        out = torch.empty_like(x)
        v = x[..., 2:4]
        speed = torch.hypot(x[..., 2], x[..., 3]).unsqueeze_(-1)
        a = torch.addcmul(u, v, speed, value=-self.drag, out=out[..., 4:6])
        torch.add(x[..., 0:2], v, alpha=self.dt, out=out[..., 0:2])
        torch.add(v, a, alpha=self.dt, out=out[..., 2:4])
        return out

    def process_noise(self, x: Tensor, u: Tensor) -> Tensor:
        key = (x.dtype, x.device)
        if key not in self._noise:
            self._noise[key] = self.noise * torch.eye(6, dtype=x.dtype, device=x.device)
        return self._noise[key].expand(*x.shape, 6)
