"""Argument checks and conversions shared by the logging helpers.

Each takes the argument's name and raises ``ValueError`` naming it when a value
has the wrong type, shape or range; array-likes come back as finite float64 CPU
tensors, or as the numpy arrays Rerun takes.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any, TypeAlias

import numpy as np
import torch
from numpy.typing import NDArray

from skillplan._validation import check_finite

ArrayLike: TypeAlias = Any
"""A torch tensor, numpy array or nested sequence of numbers."""
Float: TypeAlias = NDArray[np.float64]

__all__ = [
    "ArrayLike",
    "Float",
    "as_colors",
    "as_points",
    "as_radii",
    "as_sigmas",
    "as_tensor",
    "check_int",
    "check_positive",
    "check_psd",
    "lift_3d",
    "shape_error",
]


def check_int(name: str, value: Any) -> int:
    """``value`` as an ``int`` (anything with ``__index__``, not ``bool``)."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None


def as_tensor(name: str, value: ArrayLike) -> torch.Tensor:
    """``value`` as a finite float64 CPU tensor (gradients detached)."""
    try:
        if torch.is_tensor(value):
            t = value.detach().cpu()
        else:
            t = torch.as_tensor(np.asarray(value))
        if t.is_complex() or not (t.is_floating_point() or t.dtype == torch.bool or _is_int(t)):
            raise TypeError
        t = t.to(torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(
            f"{name} must be a real numeric tensor or array, got {type(value).__name__}"
        ) from None
    return check_finite(name, t)


def _is_int(t: torch.Tensor) -> bool:
    return not t.is_floating_point() and not t.is_complex() and t.dtype != torch.bool


def shape_error(name: str, expected: str, t: torch.Tensor) -> ValueError:
    """The ``ValueError`` for a ``[..., d]`` argument of the wrong shape."""
    return ValueError(f"{name} must have shape {expected} with d in (2, 3), got {tuple(t.shape)}")


def as_points(name: str, value: ArrayLike, expected: str, ndim: int) -> torch.Tensor:
    """Tensor of shape ``[..., d]`` with ``ndim`` dims and ``d`` in (2, 3)."""
    t = as_tensor(name, value)
    if t.dim() != ndim or t.shape[-1] not in (2, 3):
        raise shape_error(name, expected, t)
    return t


def lift_3d(t: torch.Tensor) -> Float:
    """``[..., 2]`` or ``[..., 3]`` -> numpy ``[..., 3]`` with ``z = 0`` for 2-D."""
    a = t.numpy()
    if a.shape[-1] == 2:
        a = np.concatenate([a, np.zeros((*a.shape[:-1], 1))], axis=-1)
    return a


def check_positive(name: str, value: float) -> float:
    """``value`` as a strictly positive finite ``float``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def as_radii(name: str, value: ArrayLike | None, n: int) -> NDArray[np.float32] | None:
    """``None``, a scalar or ``[n]`` strictly positive radii -> float32 ``[1]`` or ``[n]``."""
    if value is None:
        return None
    t = as_tensor(name, value)
    if t.dim() == 0:
        t = t.reshape(1)
    if t.dim() != 1 or t.shape[0] not in (1, n):
        raise ValueError(f"{name} must be a scalar or have shape [{n}], got {tuple(t.shape)}")
    if bool((t <= 0).any()):
        raise ValueError(f"{name} must be positive")
    return t.numpy().astype(np.float32)


def as_colors(name: str, value: ArrayLike | None, n: int = 1) -> NDArray[np.uint8] | None:
    """``None``, one color ``[3|4]`` or ``n`` colors ``[n, 3|4]`` -> uint8 RGBA ``[1|n, 4]``."""
    if value is None:
        return None
    raw = value.detach().cpu() if torch.is_tensor(value) else np.asarray(value)
    is_int = _is_int(raw) if torch.is_tensor(raw) else np.issubdtype(raw.dtype, np.integer)
    t = as_tensor(name, raw)
    shape = tuple(t.shape)
    if t.dim() == 1:
        t = t.reshape(1, -1)
    if t.dim() != 2 or t.shape[-1] not in (3, 4) or t.shape[0] not in (1, n):
        expected = "[3] or [4]" if n == 1 else f"[3], [4], [{n}, 3] or [{n}, 4]"
        raise ValueError(f"{name} must have shape {expected}, got {shape}")
    if is_int:
        if bool(((t < 0) | (t > 255)).any()):
            raise ValueError(f"{name} holds integers, which must lie in 0..255")
    else:
        if bool(((t < 0) | (t > 1)).any()):
            raise ValueError(f"{name} holds floats, which must lie in [0, 1]")
        t = torch.round(t * 255)
    rgba = t.numpy().astype(np.uint8)
    if rgba.shape[-1] == 3:
        rgba = np.concatenate([rgba, np.full((rgba.shape[0], 1), 255, np.uint8)], axis=-1)
    return rgba


def check_psd(name: str, cov: torch.Tensor) -> torch.Tensor:
    """Require symmetric positive *semi*-definite ``[..., d, d]`` (degenerate is drawn flat)."""
    scale = cov.abs().amax(dim=(-2, -1), keepdim=True).clamp_min(1e-300)
    tol = 1e-6
    if not bool(((cov - cov.mT).abs() <= tol * scale).all()):
        raise ValueError(f"{name} is not symmetric")
    evals = torch.linalg.eigvalsh(0.5 * (cov + cov.mT))
    if bool((evals < -tol * scale[..., 0]).any()):
        raise ValueError(f"{name} is not positive semi-definite")
    return cov


def as_sigmas(name: str, value: float | Sequence[float]) -> list[float]:
    """One or more positive sigma levels (ellipse scales) as a non-empty list."""
    values = [value] if isinstance(value, int | float) else list(value)
    if not values:
        raise ValueError(f"{name} must hold at least one value")
    return [check_positive(name, v) for v in values]
