"""Rotation and ellipsoid geometry for drawing Gaussians (numpy, float64)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import roma
import torch

from skillplan.viz._checks import Float, lift_3d

__all__ = ["sigma_ellipsoids"]


def sigma_ellipsoids(
    means: torch.Tensor, covs: torch.Tensor, sigmas: Sequence[float]
) -> tuple[Float, Float, Float]:
    """Centers, half-sizes and quaternions ``[N * S, 3|3|4]`` of sigma-ellipsoids.

    Instance order is mean-major: all ``sigmas`` of mean 0, then mean 1, ...
    For ``d = 2`` the third half-size is 0 (a flat ellipse in the ``z = 0`` plane).
    """
    n, d = means.shape
    evals, evecs = torch.linalg.eigh(0.5 * (covs + covs.mT))
    # A proper rotation: flip the last eigenvector where det = -1.
    flip = torch.linalg.det(evecs) < 0
    evecs[flip, :, -1] *= -1
    rot = np.tile(np.eye(3), (n, 1, 1))
    rot[:, :d, :d] = evecs.numpy()
    std = np.zeros((n, 3))
    std[:, :d] = evals.clamp_min(0).sqrt().numpy()
    quats = roma.rotmat_to_unitquat(torch.from_numpy(rot)).numpy()
    s = np.asarray(sigmas, dtype=np.float64)
    half = (std[:, None, :] * s[None, :, None]).reshape(-1, 3)
    centers = np.repeat(lift_3d(means), len(s), axis=0)
    return centers, half, np.repeat(quats, len(s), axis=0)
