"""KUKA iiwa kinematics for the arm-reaching task (paper Sec. 8.4): batched FK and Jacobians.

The robot is ``pybullet_data/kuka_iiwa/model.urdf``, parsed by pytorch-kinematics
(``build_serial_chain_from_urdf``). A fixed *palm frame* stands in for the hand:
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

from skillplan._validation import check_event_vector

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


class KukaIiwa:
    """Batched kinematics of the 7-DOF KUKA iiwa with a fixed palm frame.

    Args:
        dtype: float dtype of every tensor (float64 for the analytic task).
        device: torch device.

    Attributes:
        link_names: the 8 URDF link frames ``lbr_iiwa_link_0 .. _7``.
        lower, upper: joint limits from the URDF, ``[7]`` radians.
    """

    def __init__(self, dtype: torch.dtype = torch.float64, device: str = "cpu") -> None:
        self.dtype, self.device = dtype, device
        self.chain = _chain(dtype, str(device))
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

    def link_transforms(self, q: Tensor) -> Tensor:
        """World-from-link transforms of the 8 links and the palm, ``[..., 9, 4, 4]``."""
        flat, batch = self._flat(q)
        T = self.chain.forward_kinematics_tensor(flat).movedim(0, 1)  # [B, 8, 4, 4]
        palm = T[:, -1].clone()
        palm[:, :3, 3] = palm[:, :3, 3] + palm[:, :3, :3] @ self.palm_offset
        return torch.cat((T, palm.unsqueeze(1)), 1).reshape(*batch, len(self.link_names) + 1, 4, 4)

    def link_poses(self, q: Tensor) -> Tensor:
        """Poses of the 8 links and the palm (last), ``[..., 9, 7]``."""
        return matrix_to_pose(self.link_transforms(q))

    def palm_transform(self, q: Tensor) -> Tensor:
        """World-from-palm transform ``[..., 4, 4]`` (paper eq. 36, ``p = FK(q)``)."""
        flat, batch = self._flat(q)
        T = self.chain.forward_kinematics_tensor(flat)[-1].clone()  # [B, 4, 4]
        T[:, :3, 3] = T[:, :3, 3] + T[:, :3, :3] @ self.palm_offset
        return T.reshape(*batch, 4, 4)

    def palm_pose(self, q: Tensor) -> Tensor:
        """Palm pose ``[..., 7]`` of joint angles ``q [..., 7]``; the task's ``goal_map``."""
        return matrix_to_pose(self.palm_transform(q))

    def palm_jacobian(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Geometric Jacobian of the palm in the world frame and the palm transform.

        Rows 0-2 map joint rates to the palm's linear velocity, rows 3-5 to its
        angular velocity (world frame).

        Returns:
            ``J [..., 6, 7]`` and ``T [..., 4, 4]``.
        """
        flat, batch = self._flat(q)
        J, T = self.chain.jacobian(flat, locations=self.palm_offset, ret_eef_pose=True)
        return J.reshape(*batch, 6, NUM_JOINTS), T.reshape(*batch, 4, 4)
