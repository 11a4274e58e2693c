"""The iiwa chain in two fast forms: 4 x 4 factors for small batches, batch-last for large ones.

The IK's fast path (:func:`~skillplan.tasks.arm.ik.levenberg_marquardt_fast`) runs
batches of a few targets, where each tensor operation's fixed cost dominates;
:class:`ChainFactors`, :func:`palm_jacobian` and :func:`rotation_log` compute what
:meth:`KukaIiwa.palm_jacobian` and ``roma.rotmat_to_rotvec`` compute, to rounding,
in fewer operations:

* the joint factors ``S_f Rz(q_f)`` are built for every joint at once and
  composed with one batched product per joint;
* a rotation's quaternion is the largest row of ``4 q q^T``, an affine map of the
  rotation matrix (:func:`~skillplan.distributions.pose.quaternion_outer`) applied
  as one matrix product (Markley 2008; ``roma.rotmat_to_unitquat`` computes the
  same rows entry by entry).

The planner's loss needs the palm frames of 500 x 15 sigma points per MPPI
iteration: :class:`BatchLastFK` keeps that batch innermost in memory.
"""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan.distributions.pose import quaternion_outer
from skillplan.tasks.arm.kinematics import KukaIiwa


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
        joints = [j for j, r in zip(chain.joint, chain.revolute, strict=True) if r]
        self.joint = torch.tensor(joints, device=device)
        zero = torch.zeros(3, 3, dtype=dtype, device=device)
        basis = torch.eye(9, dtype=dtype, device=device).reshape(9, 3, 3)
        self.outer0 = quaternion_outer(zero).reshape(16)
        self.outer_slopes = quaternion_outer(basis).reshape(9, 16) - self.outer0


def palm_jacobian(factors: ChainFactors, q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Palm Jacobian ``[B, 6, 7]`` (world frame, linear rows first) and the palm's
    rotation ``[B, 3, 3]`` and position ``[B, 3]``, for ``q [B, 7]``."""
    angles = q.index_select(1, factors.joint)[..., None, None]  # [B, J, 1, 1]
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


class BatchLastFK:
    """Palm frames of many joint configurations, the batch innermost in memory.

    Frame ``f`` is ``R_f = R_{f-1} S_f Rz(q)``, ``p_f = p_{f-1} + R_{f-1} o_f``; with
    ``R [3, 3, N]``, one matrix product ``[S_f | o_f]^T R_{f-1}`` per frame gives
    ``R_{f-1} S_f`` and ``R_{f-1} o_f`` over contiguous rows of ``N``, and the joint
    turn mixes two of its columns; every result goes into buffers kept per ``N``.
    The palm offset is a last fixed frame. :meth:`KukaIiwa.palm_frame`'s values to
    rounding, laid out for :class:`~skillplan.tasks.arm.density.PalmGoalDensity`.
    """

    def __init__(self, robot: KukaIiwa) -> None:
        chain = robot.serial
        eye = torch.eye(3, dtype=robot.dtype, device=robot.device)
        rotations = [*chain.rotations, eye]
        offsets = [*chain.offsets, robot.palm_offset]
        self.factors = [
            torch.cat((S, o.unsqueeze(-1)), -1).mT.contiguous()  # [4, 3]
            for S, o in zip(rotations, offsets, strict=True)
        ]
        self.joint = [j if r else None for j, r in zip(chain.joint, chain.revolute, strict=True)]
        self.joint.append(None)
        self.eye = eye.unsqueeze(-1)  # [3, 3, 1]
        self._buffers: dict[int, tuple[Tensor, ...]] = {}

    def __call__(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Palm rotations ``[3, 3, N]`` and positions ``[3, N]`` of ``q [N, 7]`` (views of
        buffers that the next call of the same ``N`` overwrites)."""
        N = q.shape[0]
        if N not in self._buffers:
            new = q.new_empty
            self._buffers[N] = (new(7, N), new(7, N), new(3, 4, N), new(3, 3, N), new(3, N))
        cos, sin, X, R, p = self._buffers[N]
        torch.cos(q.mT, out=cos)
        torch.sin(q.mT, out=sin)
        for f, (G, j) in enumerate(zip(self.factors, self.joint, strict=True)):
            # [3, 4, N]: R_{f-1} S_f and R_{f-1} o_f (frame 0 starts from the identity)
            M = torch.matmul(G, self.eye).expand(3, 4, N) if f == 0 else torch.matmul(G, R, out=X)
            if f == 0:
                p.copy_(M[:, 3])
            else:
                p.add_(M[:, 3])
            if j is None:
                R.copy_(M[:, :3])
            else:
                c, s = cos[j], sin[j]
                torch.mul(M[:, 0], c, out=R[:, 0]).addcmul_(M[:, 1], s)
                torch.mul(M[:, 1], c, out=R[:, 1]).addcmul_(M[:, 0], s, value=-1)
                R[:, 2].copy_(M[:, 2])
        return R, p

    def positions(self, q: Tensor) -> Tensor:
        """Palm positions ``[..., 3]`` of joint angles ``q [..., 7]`` (a new tensor)."""
        return self(q.reshape(-1, q.shape[-1]))[1].mT.reshape(*q.shape[:-1], 3).clone()
