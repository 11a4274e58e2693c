"""SE(3) helpers for the skill-effect models: 6D rotations, pose deltas, tangent Gaussians.

Rotations use the continuous 6D representation of Zhou et al. (2019) that App. E.3
adopts: the first two columns of the rotation matrix, mapped back to SO(3) by
Gram-Schmidt (:func:`roma.special_gramschmidt`). Quaternions are ``xyzw`` (roma /
PyBullet order); poses are ``[..., 7]`` = position + quaternion.

A pose change is expressed in the **initial object frame** (a body-frame delta):
``p' = p + R dp`` and ``R' = R dR``. Given the push parameters (also in the object
frame) and the resting pose, this delta does not depend on where on the counter or
at which yaw the object stands, which is what makes it learnable from a few
thousand pushes.

The tangent-space Gaussian (:func:`tangent_gaussian_log_prob`) is a density over
``(dp, dR)`` with respect to Lebesgue measure on R^3 times the Haar measure on
SO(3) normalised to agree with Lebesgue measure on so(3) at the identity (total
volume 8 pi^2). With the mean rotation ``M`` and ``w = log(M^T dR)`` the density is
``N([dp - mu, w]; 0, Sigma) / J(|w|)`` where ``J(t) = 2 (1 - cos t) / t^2`` is the
Jacobian of the exponential map: without the ``1 / J`` factor the number would be
a density w.r.t. the tangent-space Lebesgue measure at ``M``, which differs from
component to component, and a mixture of such numbers would not be a density at
all. The Gaussian's mass beyond ``|w| = pi`` (where ``log`` wraps) is neglected,
which is exact to within ``exp(-pi^2 / (2 sigma^2))`` for rotation scales
``sigma`` well below pi. Because the Haar measure is invariant and translations
preserve volume, the same number is the density of the final pose given the
initial pose.
"""

from __future__ import annotations

import math

import roma
import torch
from torch import Tensor

__all__ = [
    "apply_delta",
    "from_6d",
    "log_exp_jacobian",
    "pose_delta",
    "pose_to_matrix",
    "sample_tangent_gaussian",
    "tangent_gaussian_log_prob",
    "to_6d",
]

_LOG_2PI = math.log(2.0 * math.pi)


def to_6d(rotmat: Tensor) -> Tensor:
    """6D representation ``[..., 6]`` of rotation matrices ``[..., 3, 3]``.

    The first two columns, flattened row by row (``R00, R01, R10, R11, R20, R21``).
    """
    return rotmat[..., :, :2].reshape(*rotmat.shape[:-2], 6)


def from_6d(x: Tensor) -> Tensor:
    """Rotation matrices ``[..., 3, 3]`` from 6D vectors ``[..., 6]`` by Gram-Schmidt."""
    return roma.special_gramschmidt(x.reshape(*x.shape[:-1], 3, 2))


def pose_to_matrix(pose: Tensor) -> tuple[Tensor, Tensor]:
    """Split poses ``[..., 7]`` into positions ``[..., 3]`` and rotations ``[..., 3, 3]``."""
    quat = pose[..., 3:] / pose[..., 3:].norm(dim=-1, keepdim=True)
    return pose[..., :3], roma.unitquat_to_rotmat(quat)


def pose_delta(initial: Tensor, final: Tensor) -> tuple[Tensor, Tensor]:
    """Change of pose in the initial object frame: ``dp = R^T (p' - p)``, ``dR = R^T R'``.

    Args:
        initial, final: ``[..., 7]`` world poses.

    Returns:
        ``dp [..., 3]`` and ``dR [..., 3, 3]``.
    """
    p, r = pose_to_matrix(initial)
    q, s = pose_to_matrix(final)
    rt = r.transpose(-1, -2)
    return (rt @ (q - p).unsqueeze(-1)).squeeze(-1), rt @ s


def apply_delta(initial: Tensor, dp: Tensor, dr: Tensor) -> Tensor:
    """Final world poses ``[..., 7]`` from an object-frame delta (inverse of :func:`pose_delta`).

    Args:
        initial: ``[..., 7]`` world poses.
        dp: ``[..., 3]`` translation in the initial object frame.
        dr: ``[..., 3, 3]`` rotation in the initial object frame.
    """
    p, r = pose_to_matrix(initial)
    pos = p + (r @ dp.unsqueeze(-1)).squeeze(-1)
    quat = roma.rotmat_to_unitquat(r @ dr)
    return torch.cat([pos, quat], dim=-1)


def log_exp_jacobian(rotvec: Tensor) -> Tensor:
    """``log J(|w|)`` with ``J(t) = 2 (1 - cos t) / t^2 = sinc(t / 2)^2`` (Haar vs so(3)).

    Args:
        rotvec: ``[..., 3]`` tangent vectors ``w``.

    Returns:
        ``[...]``; 0 at ``w = 0``, ``log(4 / pi^2)`` at ``|w| = pi``.
    """
    angle = rotvec.norm(dim=-1)
    return 2.0 * torch.log(torch.sinc(angle / (2.0 * math.pi)))


def _residual(dp: Tensor, dr: Tensor, loc: Tensor, rot: Tensor) -> Tensor:
    """Tangent residual ``[dp - mu, log(M^T dR)]`` ``[..., 6]``."""
    w = roma.rotmat_to_rotvec(rot.transpose(-1, -2) @ dr)
    return torch.cat([dp - loc, w], dim=-1)


def tangent_gaussian_log_prob(
    dp: Tensor, dr: Tensor, loc: Tensor, rot: Tensor, scale_tril: Tensor
) -> Tensor:
    """Log density of an SE(3) tangent-space Gaussian (see the module docstring).

    Args:
        dp: ``[..., 3]`` translations; dr: ``[..., 3, 3]`` rotations.
        loc: ``[..., 3]`` mean translation; rot: ``[..., 3, 3]`` mean rotation.
        scale_tril: ``[..., 6, 6]`` Cholesky factor of the tangent covariance
            (translation first, then rotation).

    Returns:
        ``[...]`` log density w.r.t. Lebesgue x Haar (Haar scaled to so(3) at the identity).
    """
    xi = _residual(dp, dr, loc, rot)  # [..., 6]
    z = torch.linalg.solve_triangular(scale_tril, xi.unsqueeze(-1), upper=False).squeeze(-1)
    log_det = scale_tril.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    gauss = -0.5 * (z * z).sum(-1) - log_det - 3.0 * _LOG_2PI
    return gauss - log_exp_jacobian(xi[..., 3:])


def sample_tangent_gaussian(
    loc: Tensor, rot: Tensor, scale_tril: Tensor, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """One draw ``(dp [..., 3], dR [..., 3, 3])`` per batch element: ``dR = M exp(w)``.

    Args:
        loc: ``[..., 3]``; rot: ``[..., 3, 3]``; scale_tril: ``[..., 6, 6]``.
        generator: torch generator for the standard normal draws.
    """
    eps = torch.randn((*loc.shape[:-1], 6), generator=generator, dtype=loc.dtype, device=loc.device)
    xi = (scale_tril @ eps.unsqueeze(-1)).squeeze(-1)
    return loc + xi[..., :3], rot @ roma.rotvec_to_rotmat(xi[..., 3:])
