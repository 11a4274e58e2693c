"""Argument checks shared by every public constructor: tensors here, plain values in
:mod:`skillplan._checks` (re-exported).

Each check raises ``ValueError`` naming the argument and the problem, so bad
input fails loudly at construction instead of producing NaNs deep in a solver.
"""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan._checks import check_choice as check_choice
from skillplan._checks import check_nonnegative_int as check_nonnegative_int
from skillplan._checks import check_positive_int as check_positive_int


def check_finite(name: str, value: Tensor) -> Tensor:
    """Raise ``ValueError`` if ``value`` holds NaN or +/-inf."""
    if not torch.is_tensor(value):
        raise ValueError(f"{name} must be a tensor, got {type(value).__name__}")
    if value.is_floating_point() and not bool(torch.isfinite(value).all()):
        raise ValueError(f"{name} contains NaN or inf")
    return value


def check_event_vector(name: str, value: Tensor, size: int | None = None) -> Tensor:
    """Require ``value`` to be a finite tensor with at least one dimension ``[..., n]``."""
    check_finite(name, value)
    if value.dim() < 1:
        raise ValueError(f"{name} must have shape [..., n], got a scalar")
    if size is not None and value.shape[-1] != size:
        raise ValueError(f"{name} must have last dimension {size}, got shape {tuple(value.shape)}")
    return value


def check_square(name: str, value: Tensor, size: int | None = None) -> Tensor:
    """Require ``value`` to have shape ``[..., n, n]`` (and ``n == size`` if given)."""
    check_finite(name, value)
    if value.dim() < 2 or value.shape[-1] != value.shape[-2]:
        raise ValueError(f"{name} must have shape [..., n, n], got {tuple(value.shape)}")
    if size is not None and value.shape[-1] != size:
        raise ValueError(f"{name} must be {size}x{size}, got {tuple(value.shape)}")
    return value


def _tol(value: Tensor) -> float:
    return 1e-6 if value.dtype == torch.float64 else 1e-4


def check_covariance(name: str, cov: Tensor, size: int | None = None) -> Tensor:
    """Require a symmetric positive-definite ``[..., n, n]`` matrix."""
    check_square(name, cov, size)
    scale = cov.abs().amax(dim=(-2, -1), keepdim=True).clamp_min(1e-30)
    if not bool(((cov - cov.mT).abs() <= _tol(cov) * scale).all()):
        raise ValueError(f"{name} is not symmetric")
    _, info = torch.linalg.cholesky_ex(cov)
    if bool((info != 0).any()):
        raise ValueError(f"{name} is not positive definite")
    return cov


def check_scale_tril(name: str, scale_tril: Tensor, size: int | None = None) -> Tensor:
    """Require a lower-triangular ``[..., n, n]`` factor with a positive diagonal."""
    check_square(name, scale_tril, size)
    if not bool((scale_tril.triu(1) == 0).all()):
        raise ValueError(f"{name} is not lower triangular")
    if not bool((scale_tril.diagonal(dim1=-2, dim2=-1) > 0).all()):
        raise ValueError(f"{name} must have a positive diagonal (covariance not positive definite)")
    return scale_tril


def check_unit_quaternion(name: str, quat: Tensor, atol: float = 1e-3) -> Tensor:
    """Require ``[..., 4]`` quaternions of unit norm (within ``atol``)."""
    check_event_vector(name, quat, 4)
    norms = quat.norm(dim=-1)
    if not bool(((norms - 1).abs() <= atol).all()):
        worst = float((norms - 1).abs().max())
        raise ValueError(f"{name} must hold unit quaternions (norm off by up to {worst:.3g})")
    return quat


def check_probabilities(name: str, weights: Tensor) -> Tensor:
    """Require non-negative ``[..., K]`` weights with a positive sum."""
    check_event_vector(name, weights)
    if bool((weights < 0).any()):
        raise ValueError(f"{name} must be non-negative")
    if bool((weights.sum(-1) <= 0).any()):
        raise ValueError(f"{name} must have a positive sum")
    return weights


def check_value(
    name: str, value: Tensor, event_shape: torch.Size, batch_shape: torch.Size
) -> Tensor:
    """Require a finite ``[..., *event_shape]`` tensor whose batch broadcasts with ``batch_shape``
    (the argument of a ``log_prob``)."""
    n = len(event_shape)
    if n == 1:
        check_event_vector(name, value, event_shape[0])
    elif check_finite(name, value).dim() < n or value.shape[value.dim() - n :] != event_shape:
        raise ValueError(
            f"{name} must have shape [..., {', '.join(map(str, event_shape))}], "
            f"got {tuple(value.shape)}"
        )
    try:
        torch.broadcast_shapes(value.shape[: value.dim() - n], batch_shape)
    except RuntimeError:
        raise ValueError(
            f"{name} has batch shape {tuple(value.shape[: value.dim() - n])}, which does not "
            f"broadcast with the distribution's {tuple(batch_shape)}"
        ) from None
    return value
