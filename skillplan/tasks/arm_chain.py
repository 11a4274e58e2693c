"""The iiwa chain as 4 x 4 factors: FK, palm Jacobian and rotation log for small batches.

The IK's fast path (:func:`~skillplan.tasks.arm_ik.levenberg_marquardt_fast`) runs
batches of a few targets, where each tensor operation's fixed cost dominates;
these compute what :meth:`KukaIiwa.palm_jacobian` and ``roma.rotmat_to_rotvec``
compute, to rounding, in fewer operations:

* the joint factors ``S_f Rz(q_f)`` are built for every joint at once and
  composed with one batched product per joint;
* a rotation's quaternion is the largest row of ``4 q q^T``, an affine map of the
  rotation matrix (:func:`~skillplan.distributions.pose.quaternion_outer`) applied
  as one matrix product (Markley 2008; ``roma.rotmat_to_unitquat`` computes the
  same rows entry by entry).
"""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan.distributions.pose import quaternion_outer
from skillplan.tasks.arm_kinematics import KukaIiwa


class ChainFactors:
    """Constant factors of the chain ``T_f = T_{f-1} S_f Rz(q_{j(f)})`` as 4 x 4 matrices.

    ``S Rz(q) = cos q S P + sin q S Q + S E`` with ``P = diag(1, 1, 0, 0)``,
    ``E = diag(0, 0, 1, 1)`` and ``Q`` the generator of z rotations, so every
    joint's factor is two fused multiply-adds of constants.

    Attributes:
        cos_part, sin_part, fixed_part: ``S P``, ``S Q``, ``S E`` per joint, ``[J, 4, 4]``
            (the fixed frames before a joint folded into its ``S``).
        tail: the fixed frames after the last joint times the palm offset, ``[4, 4]``.
        joint: the joint angle each factor turns by.
        outer0, outer_slopes: ``4 q q^T`` as ``outer0 + vec(R) @ outer_slopes``,
            ``[16]`` and ``[9, 16]`` (:func:`quaternion_outer`).
    """

    def __init__(self, robot: KukaIiwa) -> None:
        chain = robot.serial
        dtype, device = robot.dtype, robot.device
        eye = torch.eye(4, dtype=dtype, device=device)
        frames = eye.expand(len(chain.revolute), 4, 4).clone()
        frames[:, :3, :3], frames[:, :3, 3] = chain.rotations, chain.offsets
        pending, joints = eye, []
        for frame, revolute in zip(frames, chain.revolute, strict=True):
            pending = pending @ frame
            if revolute:
                joints.append(pending)
                pending = eye
        S = torch.stack(joints)  # [J, 4, 4]
        Q = torch.zeros(4, 4, dtype=dtype, device=device)
        Q[0, 1], Q[1, 0] = -1.0, 1.0
        self.cos_part = S * torch.tensor([1.0, 1.0, 0.0, 0.0], dtype=dtype, device=device)
        self.sin_part = S @ Q
        self.fixed_part = S - self.cos_part
        palm = eye.clone()
        palm[:3, 3] = robot.palm_offset
        self.tail = pending @ palm
        self.joint = [j for j, r in zip(chain.joint, chain.revolute, strict=True) if r]
        zero = torch.zeros(3, 3, dtype=dtype, device=device)
        basis = torch.eye(9, dtype=dtype, device=device).reshape(9, 3, 3)
        self.outer0 = quaternion_outer(zero).reshape(16)
        self.outer_slopes = quaternion_outer(basis).reshape(9, 16) - self.outer0


def palm_jacobian(factors: ChainFactors, q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Palm Jacobian ``[B, 6, 7]`` (world frame, linear rows first) and the palm's
    rotation ``[B, 3, 3]`` and position ``[B, 3]``, for ``q [B, 7]``."""
    angles = q[:, factors.joint, None, None]  # [B, J, 1, 1]
    local = torch.addcmul(factors.fixed_part, factors.sin_part, torch.sin(angles))
    local = torch.addcmul(local, factors.cos_part, torch.cos(angles))  # [B, J, 4, 4]
    frames = [local[:, 0]]
    for A in local.unbind(1)[1:]:
        frames.append(torch.bmm(frames[-1], A))
    palm = frames[-1] @ factors.tail
    stacked = torch.stack(frames, -1)  # [B, 4, 4, J]
    z, origins = stacked[:, :3, 2], stacked[:, :3, 3]  # [B, 3, J]
    p = palm[:, :3, 3]
    J = torch.cat((torch.linalg.cross(z, p.unsqueeze(-1) - origins, dim=1), z), 1)
    return J, palm[:, :3, :3], p


def rotation_log(factors: ChainFactors, R: Tensor) -> Tensor:
    """Rotation vectors ``[B, 3]`` of rotations ``R [B, 3, 3]`` (``roma.rotmat_to_rotvec``).

    The row of ``4 q q^T`` with the largest diagonal entry is ``4 q_i q``, a positive
    multiple of ``q``; the angle ``2 atan2(|v|, |w|)`` and axis ``v / |v|`` of
    ``(v, w)`` need no normalisation (``w <= 0`` flips to the shortest arc).
    """
    outer = torch.addmm(factors.outer0, R.reshape(-1, 9), factors.outer_slopes)  # [B, 16]
    best = outer[:, ::5].argmax(-1, keepdim=True)  # the largest of 4 q_i^2
    x = outer.view(-1, 4, 4).gather(1, best.unsqueeze(-1).expand(-1, 1, 4)).squeeze(1)
    v, w = x[:, :3], x[:, 3:]
    norm = v.norm(dim=-1, keepdim=True)
    scale = torch.atan2(norm, w.abs()).div_(norm.clamp_min_(1e-300))
    return v * torch.where(w > 0, scale, -scale).mul_(2)
