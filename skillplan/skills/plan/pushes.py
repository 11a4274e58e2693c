"""The planner's push coordinates and their geometry (torch, batched; Sec. 8.5, App. E.4).

The skill-effect model takes a push as the end effector's start and end poses in
the object frame (``[14]``). The planner searches the same five coordinates the
collector draws pushes in (:mod:`skillplan.skills.sim.sampling`), so every candidate
lies in the support of the training data:

``theta = (yaw, height, offset, clearance, travel)``

- ``yaw``: world direction of the push (rad), within the data's +/- range about ``+x``;
- ``height``: fraction in ``[0, 1]`` between the lowest push height (pusher radius
  plus margin) and the data's highest (``height_overshoot`` times the top of the
  object in its current pose), so a "low" push stays low whether the object is
  upright or lying;
- ``offset``: lateral offset across the push as a fraction in ``[-1, 1]`` of
  ``lateral_overshoot`` times the object's half-width;
- ``clearance``: start gap (m) in front of the object's extent along the push;
- ``travel``: push length (m) beyond the object's near extent.

A push is laid out against an *anchor* pose (the robot's estimate of the object's
pose when it commits to the push) and then expressed in the frame of each
belief particle (the object's true pose, which may differ): that is where the
pre-push pose can end up inside the object (App. E.4), which
:meth:`PushGeometry.prepush_penetration` measures.
"""

from __future__ import annotations

import math

import roma
import torch
from torch import Tensor

from skillplan.skills.objects.contact import hull_planes
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.sim.sampling import PushSampling

__all__ = ["THETA_NAMES", "PushGeometry"]

THETA_NAMES = ("yaw", "height", "offset", "clearance", "travel")


def ee_quaternion(yaw: Tensor) -> Tensor:
    """End-effector orientation ``[..., 4]`` (xyzw) for pushes of world yaw ``[...]``.

    Batched :func:`skillplan.skills.objects.poses.ee_quaternion`: ``z`` along the push, ``x`` down.
    """
    k = math.sqrt(0.5)
    a, b = torch.sin(yaw / 2), torch.cos(yaw / 2)
    return torch.stack([-a * k, b * k, a * k, b * k], -1)


class PushGeometry:
    """Batched push layout for one object and push distribution.

    Args:
        geometry: the object (its convex hull is what the pusher touches).
        sampling: the push distribution of the training data (bounds of ``theta``).
        pusher_radius: the end effector's tip radius (m).
        dtype: float dtype of the tensors returned.
    """

    def __init__(
        self,
        geometry: ObjectGeometry,
        sampling: PushSampling,
        pusher_radius: float,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        self.geometry, self.sampling, self.radius = geometry, sampling, float(pusher_radius)
        self.dtype = dtype
        self.hull = torch.as_tensor(geometry.hull_vertices, dtype=dtype)  # [V, 3]
        self.com = torch.as_tensor(geometry.center_mass, dtype=dtype)  # [3]
        self._hull_about_com = (self.hull - self.com).T.contiguous()  # [3, V]
        planes = torch.as_tensor(hull_planes(geometry), dtype=dtype)
        self.normals, self.offsets = planes[:, :3], planes[:, 3]  # [F, 3], [F]
        # principal axes of the hull (columns; for the bottle its frame's y, and x and z
        # turned by about 5 degrees about y by the nozzle's overhang)
        self.axes = torch.linalg.eigh(torch.cov(self.hull.T))[1]  # [3, 3]

    def bounds(self) -> tuple[Tensor, Tensor]:
        """Box bounds ``(low [5], high [5])`` of ``theta`` (the data's ranges)."""
        s = self.sampling
        yaw = math.radians(s.direction_range_deg)
        low = [-yaw, 0.0, -1.0, s.clearance[0], s.travel[0]]
        high = [yaw, 1.0, 1.0, s.clearance[1], s.travel[1]]
        return torch.tensor(low, dtype=self.dtype), torch.tensor(high, dtype=self.dtype)

    def world_hull(self, pose: Tensor) -> Tensor:
        """Hull vertices ``[..., V, 3]`` in world coordinates for poses ``[..., 7]``."""
        rot = roma.unitquat_to_rotmat(pose[..., 3:])  # [..., 3, 3]
        return pose[..., None, :3] + self.hull @ rot.transpose(-1, -2)

    def segment(self, anchor: Tensor, theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """World start ``[..., 3]``, end ``[..., 3]`` and quaternion ``[..., 4]`` of pushes.

        Args:
            anchor: ``[..., 7]`` object pose the push is laid out against.
            theta: ``[..., 5]`` push coordinates (broadcast with ``anchor``).
        """
        s, r = self.sampling, self.radius
        yaw, h, offset, clearance, travel = theta.unbind(-1)
        rot = roma.unitquat_to_rotmat(anchor[..., 3:])
        center = anchor[..., :3] + rot @ self.com
        cos, sin, zero = torch.cos(yaw), torch.sin(yaw), torch.zeros_like(yaw)
        u = torch.stack([cos, sin, zero], -1)
        n = torch.stack([-sin, cos, zero], -1)
        # the hull about the COM along u, n and z, [..., 3, V]: [u n e_z]^T R (v - com)
        rx, ry, rz = rot.unbind(-2)  # the rows of R
        cy, sy = cos.unsqueeze(-1), sin.unsqueeze(-1)
        along_u, along_n = cy * rx + sy * ry, cy * ry - sy * rx
        rows = torch.stack([along_u, along_n, rz.expand_as(along_u)], -2)
        along = rows @ self._hull_about_com
        back = (-along[..., 0, :]).amax(-1)
        half_width = along[..., 1, :].abs().amax(-1) + r
        top = center[..., 2] + along[..., 2, :].amax(-1)
        lo = r + s.height_margin
        height = lo + (torch.clamp(s.height_overshoot * top, min=lo) - lo) * h
        start = (
            center
            - (back + r + clearance).unsqueeze(-1) * u
            + (offset * s.lateral_overshoot * half_width).unsqueeze(-1) * n
        )
        start = torch.cat([start[..., :2], height.unsqueeze(-1)], -1)
        end = start + (clearance + travel).unsqueeze(-1) * u
        return start, end, ee_quaternion(yaw)

    @staticmethod
    def object_frame(pose: Tensor, start: Tensor, end: Tensor, quaternion: Tensor) -> Tensor:
        """The model's push ``[..., 14]``: start and end poses in the frame of ``pose [..., 7]``."""
        rot_t = roma.unitquat_to_rotmat(pose[..., 3:]).transpose(-1, -2)
        q = roma.quat_product(roma.quat_conjugation(pose[..., 3:]), quaternion)
        a = (rot_t @ (start - pose[..., :3]).unsqueeze(-1)).squeeze(-1)
        b = (rot_t @ (end - pose[..., :3]).unsqueeze(-1)).squeeze(-1)
        return torch.cat([a, q, b, q], -1)

    def misalignment(self, push: Tensor) -> Tensor:
        """``sin^2`` of the angle between a push ``[..., 14]`` (object frame) and the
        nearest principal axis of the object, ``[...]`` in ``[0, 2/3]``: 0 for a push
        square onto a face or along the long axis."""
        d = push[..., 7:10] - push[..., :3]
        u = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        return 1.0 - (u @ self.axes).square().amax(-1)

    def prepush_penetration(self, push: Tensor) -> Tensor:
        """How deep the pusher at its start pose is inside the object (m, ``>= 0``), ``[...]``.

        The distance of the start point to the convex hull is bounded below by the
        largest facet-plane distance ``max_f (n_f . x - d_f)`` (exact inside the
        hull and in front of a facet), so ``relu(radius - that)`` is zero for a
        pre-push pose clear of the object and grows with the overlap (App. E.4).
        """
        x = push[..., :3]
        signed = (x @ self.normals.T - self.offsets).amax(-1)
        return torch.relu(self.radius - signed)
