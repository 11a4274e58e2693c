"""Linear Kalman filter and the planar double-integrator models of the intercept task.

The agent of the paper's Sec. 8.3 tracks a moving target with a Kalman filter
(Kalman 1960) over a constant-velocity model and *projects* the belief to the end
of its planning horizon by running predict steps without updates. States are
ordered by derivative, ``[p_x, p_y, v_x, v_y]`` (``2 d`` entries for ``d``
spatial dimensions). Every function is batched over leading dimensions.

Predict (state ``x``, covariance ``P``, transition ``F``, process noise ``Q``)::

    x <- F x,    P <- F P F^T + Q

Update with an observation ``z = H x + v``, ``v ~ N(0, R)``::

    S = H P H^T + R,   K = P H^T S^-1,   x <- x + K (z - H x),
    P <- (I - K H) P (I - K H)^T + K R K^T      (Joseph form: stays symmetric PSD)
"""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan._validation import (
    check_covariance,
    check_event_vector,
    check_nonnegative_int,
    check_square,
)


def double_integrator(
    dt: float, dim: int = 2, dtype: torch.dtype = torch.float64
) -> tuple[Tensor, Tensor]:
    """Double integrator ``x' = A x + B a`` by semi-implicit (symplectic) Euler (Sec. 8.3).

    ``v' = v + dt a`` and then ``p' = p + dt v'``: both integrations are Euler steps,
    the position one using the updated velocity, so an acceleration moves the
    position within the same step.

    Returns:
        ``A [2d, 2d] = [[I, dt I], [0, I]]`` and ``B [2d, d] = [[dt^2 I], [dt I]]``.
    """
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    eye = torch.eye(dim, dtype=dtype)
    zero = torch.zeros(dim, dim, dtype=dtype)
    A = torch.cat([torch.cat([eye, dt * eye], 1), torch.cat([zero, eye], 1)], 0)
    B = torch.cat([dt * dt * eye, dt * eye], 0)
    return A, B


def white_noise_acceleration(
    dt: float, spectral_density: float, dim: int = 2, dtype: torch.dtype = torch.float64
) -> Tensor:
    """Process noise of a continuous white-noise acceleration of density ``q``.

    ``Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]`` ``[2d, 2d]`` (Bar-Shalom et
    al. 2001, Sec. 6.2.2), positive definite for ``q > 0``; ``q = 0`` gives zeros
    (a deterministic model). Equals filterpy's ``Q_continuous_white_noise(2, dt, q,
    block_size=d, order_by_dim=False)``.
    """
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if not spectral_density >= 0:
        raise ValueError(f"spectral density must be non-negative, got {spectral_density}")
    block = torch.tensor([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]], dtype=dtype)
    return spectral_density * torch.kron(block, torch.eye(dim, dtype=dtype))


def _check_psd(name: str, value: Tensor, size: int) -> Tensor:
    """Require a symmetric positive semi-definite ``[..., size, size]`` matrix."""
    check_square(name, value, size)
    scale = value.abs().amax(dim=(-2, -1)).clamp_min(1e-30)
    if not bool(((value - value.mT).abs().amax(dim=(-2, -1)) <= 1e-9 * scale).all()):
        raise ValueError(f"{name} is not symmetric")
    if bool((torch.linalg.eigvalsh(value).amin(-1) < -1e-9 * scale).any()):
        raise ValueError(f"{name} is not positive semi-definite")
    return value


def kalman_predict(mean: Tensor, cov: Tensor, F: Tensor, Q: Tensor) -> tuple[Tensor, Tensor]:
    """One predict step: ``(F x, F P F^T + Q)``.

    Args:
        mean: ``[..., n]``.
        cov: ``[..., n, n]`` positive definite.
        F: ``[n, n]`` transition.
        Q: ``[n, n]`` process noise, symmetric positive semi-definite.

    Returns:
        Predicted mean ``[..., n]`` and covariance ``[..., n, n]``.
    """
    _check_predict(mean, cov, F, Q)
    return _predict(mean, cov, F, Q)


def _check_predict(mean: Tensor, cov: Tensor, F: Tensor, Q: Tensor) -> None:
    n = check_event_vector("mean", mean).shape[-1]
    check_covariance("covariance", cov, n)
    check_square("F", F, n)
    _check_psd("Q", Q, n)


def _predict(mean: Tensor, cov: Tensor, F: Tensor, Q: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`kalman_predict` without the argument checks."""
    new_cov = F @ cov @ F.mT + Q
    return mean @ F.mT, 0.5 * (new_cov + new_cov.mT)


def kalman_update(
    mean: Tensor, cov: Tensor, z: Tensor, H: Tensor, R: Tensor
) -> tuple[Tensor, Tensor]:
    """One measurement update (Joseph form), see the module docstring.

    Args:
        mean: ``[..., n]``.
        cov: ``[..., n, n]`` positive definite.
        z: observation ``[..., k]``.
        H: ``[k, n]`` observation matrix.
        R: ``[..., k, k]`` observation noise, positive definite.

    Returns:
        Posterior mean ``[..., n]`` and covariance ``[..., n, n]``.
    """
    n = check_event_vector("mean", mean).shape[-1]
    check_covariance("covariance", cov, n)
    k = check_event_vector("observation", z).shape[-1]
    if H.shape != (k, n):
        raise ValueError(f"H must be [{k}, {n}], got {tuple(H.shape)}")
    check_covariance("observation noise R", R, k)
    S = H @ cov @ H.mT + R  # [..., k, k]
    gain = torch.linalg.solve(S, H @ cov).mT  # P H^T S^-1 (S, P symmetric), [..., n, k]
    innovation = z - mean @ H.mT  # [..., k]
    new_mean = mean + (gain @ innovation.unsqueeze(-1)).squeeze(-1)
    eye = torch.eye(n, dtype=cov.dtype, device=cov.device)
    joseph = eye - gain @ H
    new_cov = joseph @ cov @ joseph.mT + gain @ R @ gain.mT
    return new_mean, 0.5 * (new_cov + new_cov.mT)


def kalman_project(
    mean: Tensor, cov: Tensor, F: Tensor, Q: Tensor, steps: int, check_each_step: bool = False
) -> tuple[Tensor, Tensor]:
    """The belief ``0 .. steps`` steps ahead: predicts without updates (paper Sec. 8.3).

    Shapes as :func:`kalman_predict`. The arguments are checked once: each predicted
    covariance is positive definite when the input is and ``Q`` is semi-definite
    (``check_each_step``: checked before every predict, the old path, 2.5x slower;
    the benchmark's baseline).

    Returns:
        Means ``[steps + 1, ..., n]`` and covariances ``[steps + 1, ..., n, n]``;
        index ``h`` is the belief ``h`` steps ahead (index 0 the input).
    """
    check_nonnegative_int("steps", steps)
    _check_predict(mean, cov, F, Q)
    means, covs = [mean], [cov]
    predict = kalman_predict if check_each_step else _predict
    for _ in range(steps):
        mean, cov = predict(mean, cov, F, Q)
        means.append(mean)
        covs.append(cov)
    return torch.stack(means), torch.stack(covs)


__all__ = [
    "double_integrator",
    "kalman_predict",
    "kalman_project",
    "kalman_update",
    "white_noise_acceleration",
]
