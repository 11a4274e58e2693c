"""Axis-aligned world boxes, static obstacles and posed hull vertices (NumPy), for the scenes.

Quaternions are xyzw; poses ``[..., 7]`` are position + quaternion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import roma
import torch
import trimesh
from numpy.typing import ArrayLike, NDArray

from skillplan.skills.objects.geometry import ObjectGeometry

__all__ = ["Box", "Obstacles", "hull_points", "quat_matrices"]


@dataclass(frozen=True, eq=False)
class Box:
    """An axis-aligned world box: ``center [3]`` and ``half_extents [3]`` (float64)."""

    name: str
    center: NDArray[np.float64]
    half_extents: NDArray[np.float64]

    @classmethod
    def from_bounds(cls, name: str, lower: ArrayLike, upper: ArrayLike) -> Box:
        lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
        return cls(name, (lo + hi) / 2, (hi - lo) / 2)

    @property
    def lower(self) -> NDArray[np.float64]:
        return self.center - self.half_extents

    @property
    def upper(self) -> NDArray[np.float64]:
        return self.center + self.half_extents

    def contains(self, points: NDArray[np.float64], atol: float = 1e-9) -> NDArray[np.bool_]:
        """Whether each point ``[..., 3]`` lies inside (within ``atol``), ``[...]``."""
        d = np.abs(np.asarray(points, dtype=np.float64) - self.center) - self.half_extents
        return np.all(d <= atol, axis=-1)

    def mesh(self) -> trimesh.Trimesh:
        """The box as a triangle mesh (world coordinates)."""
        return trimesh.creation.box(
            extents=2 * self.half_extents,
            transform=trimesh.transformations.translation_matrix(self.center),
        )


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Static world geometry for the simulator (:class:`~skillplan.skills.sim.scene.PushScene`).

    Attributes:
        boxes: axis-aligned boxes ``(center [3], half_extents [3])``.
        meshes: concave triangle meshes ``(vertices [V, 3], faces [F, 3])``.
    """

    boxes: tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...] = ()
    meshes: tuple[tuple[NDArray[np.float64], NDArray[np.int64]], ...] = ()


def quat_matrices(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices ``[..., 3, 3]`` of unit quaternions ``[..., 4]`` (xyzw)."""
    return roma.unitquat_to_rotmat(torch.from_numpy(np.asarray(q, dtype=np.float64))).numpy()


def hull_points(poses: ArrayLike, geometry: ObjectGeometry) -> NDArray[np.float64]:
    """World positions ``[..., V, 3]`` of the hull vertices at object poses ``[..., 7]``."""
    p = np.asarray(poses, dtype=np.float64)
    rot = quat_matrices(p[..., 3:])
    return np.einsum("...ij,vj->...vi", rot, geometry.hull_vertices) + p[..., None, :3]
