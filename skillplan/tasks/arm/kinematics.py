"""KUKA iiwa kinematics for the arm-reaching task (paper Sec. 8.4): batched FK and Jacobians.

The robot is ``pybullet_data/kuka_iiwa/model.urdf``, parsed by pytorch-kinematics
(``build_serial_chain_from_urdf``). FK runs the serial chain directly
(:class:`SerialChainFK`: one constant product and one closed-form z rotation per
joint, several times faster than pytorch-kinematics' general tree traversal);
``KukaIiwa(fk="pytorch_kinematics")`` runs the library's own FK, the benchmark's
baseline. A fixed *palm frame* stands in for the hand:
``link_7`` translated by :data:`PALM_OFFSET` along its z axis (the flange face is
0.045 m beyond ``link_7``'s origin, the palm centre 0.08 m beyond the flange), with
``link_7``'s orientation, so the palm's z axis is the approach direction.

Poses are ``[..., 7]`` = (position xyz, unit quaternion xyzw), as in
:mod:`skillplan.distributions.pose`.
"""

from __future__ import annotations

import os
from functools import lru_cache

import pybullet_data
import pytorch_kinematics as pk
import roma
import torch
from torch import Tensor

from skillplan._validation import check_choice, check_event_vector

URDF_RELATIVE_PATH = os.path.join("kuka_iiwa", "model.urdf")
END_LINK = "lbr_iiwa_link_7"
NUM_JOINTS = 7
PALM_OFFSET = 0.125
"""Palm centre beyond ``link_7``'s origin along its z axis, metres (flange 0.045 + palm 0.08)."""


def urdf_path() -> str:
    """Absolute path of the KUKA iiwa URDF shipped with ``pybullet_data``."""
    return os.path.join(pybullet_data.getDataPath(), URDF_RELATIVE_PATH)


@lru_cache(maxsize=4)
def _chain(dtype: torch.dtype, device: str) -> pk.SerialChain:
    with open(urdf_path()) as f:
        data = f.read()
    return pk.build_serial_chain_from_urdf(data, END_LINK).to(dtype=dtype, device=device)


def matrix_to_pose(T: Tensor) -> Tensor:
    """Homogeneous transforms ``[..., 4, 4]`` -> poses ``[..., 7]`` (quaternion xyzw, w >= 0)."""
    q = roma.rotmat_to_unitquat(T[..., :3, :3])
    q = torch.where(q[..., 3:] < 0, -q, q)
    return torch.cat((T[..., :3, 3], q), -1)


class SerialChainFK:
    """Forward kinematics of a serial chain of revolute joints about their frames' z axes.

    Frame ``f`` of the chain is ``T_f = T_{f-1} S_f Rz(q_{j(f)})`` (``S_f`` the fixed
    offset from the URDF; a fixed frame has no rotation), exactly as
    pytorch-kinematics composes it. Per frame, ``R_{f-1} S_f`` is one matrix product
    with a constant (folded into a single GEMM over the batch), and the joint
    rotation mixes its first two columns: ``(c m_0 + s m_1, c m_1 - s m_0, m_2)``.
    Every iiwa joint turns about its own z axis; other chains are refused.

    Args:
        chain: a pytorch-kinematics ``SerialChain`` (its parsed offsets and axes).
    """

    def __init__(self, chain: pk.SerialChain) -> None:
        static = chain._static_offsets  # [F, 4, 4], the URDF's origins
        types = chain.joint_type_indices.tolist()  # 0 fixed, 1 revolute
        axes = chain.axes[chain._joint_indices_clamped]  # [F, 3]
        z = torch.tensor([0.0, 0.0, 1.0], dtype=axes.dtype)
        serial = chain._direct_parent_idx.tolist() == list(range(-1, len(types) - 1))
        if not serial or any(
            t not in (0, 1) or (t == 1 and not torch.equal(a, z))
            for t, a in zip(types, axes, strict=True)
        ):
            raise ValueError(
                "SerialChainFK needs a serial chain of fixed and z-axis revolute joints"
            )
        self.offsets = static[:, :3, 3].contiguous()  # [F, 3]
        self.rotations = static[:, :3, :3].contiguous()  # [F, 3, 3]
        self.revolute = [t == 1 for t in types]
        self.joint = chain._joint_indices_clamped.tolist()

    def __call__(self, q: Tensor, last: bool = False) -> tuple[Tensor, Tensor]:
        """Rotations ``[F, B, 3, 3]`` and positions ``[F, B, 3]`` of every frame for
        joint angles ``q [B, J]`` (``last``: of the last frame only, ``[B, 3, 3]``, ``[B, 3]``)."""
        B = q.shape[0]
        cos, sin = torch.cos(q)[..., None].unbind(1), torch.sin(q)[..., None].unbind(1)  # [B, 1]
        R = self.rotations[0].expand(B, 3, 3)
        p = self.offsets[0].expand(B, 3)
        if self.revolute[0]:
            R = self._turn(R.contiguous(), cos[self.joint[0]], sin[self.joint[0]])
        rotations, positions = [R], [p]
        for f in range(1, len(self.revolute)):
            p = p + R @ self.offsets[f]
            R = R @ self.rotations[f]
            if self.revolute[f]:
                R = self._turn(R, cos[self.joint[f]], sin[self.joint[f]])
            if not last:
                rotations.append(R)
                positions.append(p)
        return (R, p) if last else (torch.stack(rotations), torch.stack(positions))

    @staticmethod
    def _turn(M: Tensor, c: Tensor, s: Tensor) -> Tensor:
        """``M Rz(q)`` for ``M [B, 3, 3]`` and ``cos q``, ``sin q`` ``[B, 1]``."""
        m0, m1 = M[..., 0], M[..., 1]
        return torch.stack(
            [torch.addcmul(m0 * c, m1, s), torch.addcmul(m1 * c, m0, s, value=-1), M[..., 2]], -1
        )


def _transform(R: Tensor, p: Tensor) -> Tensor:
    """Transforms ``[..., 4, 4]`` of rotations ``[..., 3, 3]`` and positions ``[..., 3]``."""
    T = R.new_zeros(*R.shape[:-2], 4, 4)
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, p, 1.0
    return T


FK_BACKENDS = ("serial", "pytorch_kinematics")


class KukaIiwa:
    """Batched kinematics of the 7-DOF KUKA iiwa with a fixed palm frame.

    Args:
        dtype: float dtype of every tensor (float64 for the analytic task).
        device: torch device.
        fk: ``"serial"`` (:class:`SerialChainFK`) or ``"pytorch_kinematics"`` (the
            library's general FK and Jacobian; the benchmark's baseline).

    Attributes:
        link_names: the 8 URDF link frames ``lbr_iiwa_link_0 .. _7``.
        lower, upper: joint limits from the URDF, ``[7]`` radians.
    """

    def __init__(
        self, dtype: torch.dtype = torch.float64, device: str = "cpu", fk: str = "serial"
    ) -> None:
        self.dtype, self.device = dtype, device
        self.fk = check_choice("fk", fk, FK_BACKENDS)
        self.chain = _chain(dtype, str(device))
        self.serial = SerialChainFK(self.chain)
        self.link_names: list[str] = list(self.chain.get_frame_names(exclude_fixed=False))
        low, high = self.chain.get_joint_limits()
        self.lower = torch.as_tensor(low, dtype=dtype, device=device)
        self.upper = torch.as_tensor(high, dtype=dtype, device=device)
        self.palm_offset = torch.tensor([0.0, 0.0, PALM_OFFSET], dtype=dtype, device=device)

    def _flat(self, q: Tensor) -> tuple[Tensor, torch.Size]:
        check_event_vector("joint angles", q, NUM_JOINTS)
        batch = q.shape[:-1]
        return q.reshape(-1, NUM_JOINTS).to(self.dtype), batch

    def clamp(self, q: Tensor) -> Tensor:
        """Clamp joint angles ``[..., 7]`` to the URDF limits."""
        return torch.maximum(torch.minimum(q, self.upper), self.lower)

    def within_limits(self, q: Tensor, tol: float = 1e-9) -> Tensor:
        """Whether every joint of ``q [..., 7]`` lies within its limits, ``[...]``."""
        return ((q >= self.lower - tol) & (q <= self.upper + tol)).all(-1)

    def _frames(self, flat: Tensor) -> Tensor:
        """World-from-link transforms of the 8 links, ``[8, B, 4, 4]``."""
        if self.fk == "pytorch_kinematics":
            return self.chain.forward_kinematics_tensor(flat)
        return _transform(*self.serial(flat))

    def _palm(self, flat: Tensor) -> Tensor:
        """World-from-palm transform ``[B, 4, 4]``."""
        if self.fk == "pytorch_kinematics":
            T = self.chain.forward_kinematics_tensor(flat)[-1].clone()
            T[:, :3, 3] = T[:, :3, 3] + T[:, :3, :3] @ self.palm_offset
            return T
        return _transform(*self._palm_frame(flat))

    def _palm_frame(self, flat: Tensor) -> tuple[Tensor, Tensor]:
        """Palm rotation ``[B, 3, 3]`` and position ``[B, 3]``."""
        if self.fk == "pytorch_kinematics":
            T = self._palm(flat)
            return T[:, :3, :3], T[:, :3, 3]
        R, p = self.serial(flat, last=True)
        return R, p + R @ self.palm_offset

    def link_transforms(self, q: Tensor) -> Tensor:
        """World-from-link transforms of the 8 links and the palm, ``[..., 9, 4, 4]``."""
        flat, batch = self._flat(q)
        T = self._frames(flat).movedim(0, 1)  # [B, 8, 4, 4]
        palm = T[:, -1].clone()
        palm[:, :3, 3] = palm[:, :3, 3] + palm[:, :3, :3] @ self.palm_offset
        return torch.cat((T, palm.unsqueeze(1)), 1).reshape(*batch, len(self.link_names) + 1, 4, 4)

    def link_poses(self, q: Tensor) -> Tensor:
        """Poses of the 8 links and the palm (last), ``[..., 9, 7]``."""
        return matrix_to_pose(self.link_transforms(q))

    def palm_transform(self, q: Tensor) -> Tensor:
        """World-from-palm transform ``[..., 4, 4]`` (paper eq. 36, ``p = FK(q)``)."""
        flat, batch = self._flat(q)
        return self._palm(flat).reshape(*batch, 4, 4)

    def palm_frame(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Palm rotation ``[..., 3, 3]`` and position ``[..., 3]`` (:meth:`palm_transform`'s
        blocks, without assembling the 4 x 4 matrix)."""
        flat, batch = self._flat(q)
        R, p = self._palm_frame(flat)
        return R.reshape(*batch, 3, 3), p.reshape(*batch, 3)

    def palm_pose(self, q: Tensor) -> Tensor:
        """Palm pose ``[..., 7]`` of joint angles ``q [..., 7]``; the task's ``goal_map``."""
        return matrix_to_pose(self.palm_transform(q))

    def palm_jacobian(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Geometric Jacobian of the palm in the world frame and the palm transform.

        Rows 0-2 map joint rates to the palm's linear velocity, rows 3-5 to its
        angular velocity (world frame): column ``j`` is ``(z_j x (p - o_j), z_j)`` for
        joint ``j``'s world axis ``z_j`` through its frame origin ``o_j``.

        Returns:
            ``J [..., 6, 7]`` and ``T [..., 4, 4]``.
        """
        flat, batch = self._flat(q)
        if self.fk == "pytorch_kinematics":
            J, T = self.chain.jacobian(flat, locations=self.palm_offset, ret_eef_pose=True)
            return J.reshape(*batch, 6, NUM_JOINTS), T.reshape(*batch, 4, 4)
        R, p = self.serial(flat)  # [8, B, 3, 3], [8, B, 3]
        T = _transform(R[-1], p[-1] + R[-1] @ self.palm_offset)
        joints = self.serial.revolute.index(True)
        z = R[joints:, :, :, 2].movedim(0, -1)  # each joint's z axis in the world, [B, 3, 7]
        lever = (T[:, None, :3, 3] - p[joints:].movedim(0, 1)).mT  # [B, 3, 7]
        J = torch.cat([torch.linalg.cross(z, lever, dim=-2), z], -2)
        return J.reshape(*batch, 6, NUM_JOINTS), T.reshape(*batch, 4, 4)
