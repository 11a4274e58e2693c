"""Rotation and ellipsoid geometry for drawing Gaussians (numpy, float64)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from skillplan.viz._checks import Float, _lift


def _rotation_to_quaternion(rot: Float) -> Float:
    """Rotation matrices ``[N, 3, 3]`` -> unit quaternions ``[N, 4]`` (x, y, z, w).

    Shepperd's method: build the quaternion from whichever of ``w, x, y, z`` has
    the largest magnitude, which keeps it well conditioned for every rotation.
    """
    m = rot
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s10, s02, s21 = m[:, 1, 0] + m[:, 0, 1], m[:, 0, 2] + m[:, 2, 0], m[:, 2, 1] + m[:, 1, 2]
    t = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        axis=-1,
    )
    # Row k: (w, x, y, z) scaled by 4 * (w, x, y, z)[k].
    cand = np.stack(
        [
            np.stack([t[:, 0], d21, d02, d10], -1),
            np.stack([d21, t[:, 1], s10, s02], -1),
            np.stack([d02, s10, t[:, 2], s21], -1),
            np.stack([d10, s02, s21, t[:, 3]], -1),
        ],
        axis=1,
    )
    q = cand[np.arange(len(m)), t.argmax(-1)]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q[:, [1, 2, 3, 0]]


def _ellipsoids(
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
    quats = _rotation_to_quaternion(rot)
    s = np.asarray(sigmas, dtype=np.float64)
    half = (std[:, None, :] * s[None, :, None]).reshape(-1, 3)
    centers = np.repeat(_lift(means), len(s), axis=0)
    return centers, half, np.repeat(quats, len(s), axis=0)
