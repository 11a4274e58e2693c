"""The grasp goal of the arm-reaching task: a 6-component pose mixture about a box (Sec. 8.4).

Pre-grasp heuristic (Lu et al. 2017, as the paper uses it): align the palm with
a face of the object's bounding box. Component ``k`` belongs to face ``k`` of the
box (outward normals ``+x, -x, +y, -y, +z, -z`` in the object frame): its palm
position is the face centre moved ``pregrasp_distance`` along the outward normal,
with Gaussian noise; its palm orientation points the palm's approach axis (z)
into the face, with the palm's x axis along the face's longer edge, and Bingham
noise about the palm's own axes. The mixture is defined in the object frame and
moved to the object's pose with :meth:`PoseMixture.transformed`.

Object poses: the box rests on one of its faces on the table top, at a uniformly
random position in the table's region, with a uniformly random yaw.
"""

from __future__ import annotations

import math

import roma
import torch
from torch import Tensor

from skillplan._validation import check_event_vector, check_unit_quaternion
from skillplan.distributions import Bingham, Gaussian, PoseGaussianBingham, PoseMixture
from skillplan.distributions.pose import quaternion_left_matrix
from skillplan.tasks.arm.config import SUGAR_BOX_DIMS as SUGAR_BOX_DIMS
from skillplan.tasks.arm.config import Table as Table

FACE_NORMALS = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
"""Outward normals of the box faces in the object frame; component ``k`` faces normal ``k``."""


def grasp_mixture(
    dims: tuple[float, float, float] = SUGAR_BOX_DIMS,
    pregrasp_distance: float = 0.08,
    position_std: float = 0.01,
    concentrations: tuple[float, float, float] = (400.0, 400.0, 100.0),
    dtype: torch.dtype = torch.float64,
) -> PoseMixture:
    """The 6-component pre-grasp pose mixture in the object frame, equal weights.

    Args:
        dims: box edge lengths along the object's x, y, z, metres.
        pregrasp_distance: palm centre to face distance along the outward normal.
        position_std: isotropic standard deviation of the palm position, metres.
        concentrations: ``-Z`` of the Bingham about the palm's x, y, z axes
            (about axis ``i`` the angle has standard deviation ``sqrt(2 / c_i)``
            rad for small angles; the default is 4.1 deg of tilt, 8.1 deg about
            the approach axis).

    Returns:
        :class:`PoseMixture` with batch ``[]`` and 6 components.
    """
    if min(dims) <= 0 or pregrasp_distance < 0 or position_std <= 0 or min(concentrations) <= 0:
        raise ValueError("box dims, position_std and concentrations must be positive")
    half = torch.tensor(dims, dtype=dtype) / 2
    normals = torch.tensor(FACE_NORMALS, dtype=dtype)  # [6, 3]
    locs = normals * (half + pregrasp_distance)  # face centre + d n, [6, 3]
    rots = []
    for n in normals:
        z = -n
        in_plane = torch.tensor([float(abs(v) < 0.5) for v in n], dtype=dtype) * half
        x = torch.zeros(3, dtype=dtype)
        x[int(in_plane.argmax())] = 1.0  # the face's longer edge
        rots.append(torch.stack((x, torch.linalg.cross(z, x), z), -1))
    quats = roma.rotmat_to_unitquat(torch.stack(rots))  # [6, 4] xyzw
    covs = (position_std**2) * torch.eye(3, dtype=dtype).expand(6, 3, 3)
    Z = torch.tensor([-c for c in concentrations] + [0.0], dtype=dtype).expand(6, 4)
    components = PoseGaussianBingham(
        Gaussian(locs, covs), Bingham(quaternion_left_matrix(quats), Z)
    )
    return PoseMixture(torch.full((6,), 1 / 6, dtype=dtype), components)


def _face_down_rotations(dtype: torch.dtype) -> Tensor:
    """Rotations ``[6, 3, 3]`` that put face ``k``'s outward normal along world -z."""
    half_pi = math.pi / 2
    vecs = torch.tensor(
        [
            [0.0, half_pi, 0.0],  # +x down
            [0.0, -half_pi, 0.0],  # -x down
            [-half_pi, 0.0, 0.0],  # +y down
            [half_pi, 0.0, 0.0],  # -y down
            [math.pi, 0.0, 0.0],  # +z down
            [0.0, 0.0, 0.0],  # -z down
        ],
        dtype=dtype,
    )
    return roma.rotvec_to_rotmat(vecs)


def random_object_poses(
    num: int,
    table: Table,
    generator: torch.Generator,
    dims: tuple[float, float, float] = SUGAR_BOX_DIMS,
    dtype: torch.dtype = torch.float64,
) -> tuple[Tensor, Tensor, Tensor]:
    """``num`` resting box poses on the table.

    Returns:
        positions ``[num, 3]``, quaternions xyzw ``[num, 4]``, and the index of
        the face each rests on ``[num]``.
    """
    u = torch.rand((num, 4), generator=generator, dtype=dtype)
    face = (6 * u[:, 3]).long().clamp_max(5)
    x = table.x_range[0] + (table.x_range[1] - table.x_range[0]) * u[:, 0]
    y = table.y_range[0] + (table.y_range[1] - table.y_range[0]) * u[:, 1]
    yaw = (2 * u[:, 2] - 1) * math.pi
    yaw_rot = roma.rotvec_to_rotmat(torch.stack((0 * yaw, 0 * yaw, yaw), -1))
    rot = yaw_rot @ _face_down_rotations(dtype)[face]
    z = table.height + resting_height(rot, dims)
    return torch.stack((x, y, z), -1), roma.rotmat_to_unitquat(rot), face


def resting_height(rot: Tensor, dims: tuple[float, float, float]) -> Tensor:
    """Height of the box centre above its lowest corner for orientations ``rot [..., 3, 3]``."""
    half = torch.tensor(dims, dtype=rot.dtype, device=rot.device) / 2
    return (rot[..., 2, :].abs() * half).sum(-1)


def check_object_pose(
    position: Tensor,
    quaternion: Tensor,
    table: Table,
    dims: tuple[float, float, float] = SUGAR_BOX_DIMS,
    tol: float = 1e-3,
) -> None:
    """Raise ``ValueError`` unless the box rests on a face on the table top.

    Args:
        position: ``[3]`` box centre.
        quaternion: ``[4]`` unit xyzw.
        tol: allowed height error (m) and tilt of the down face (rad).
    """
    check_event_vector("object position", position, 3)
    check_unit_quaternion("object quaternion", quaternion, atol=1e-6)
    x, y, z = (float(v) for v in position)
    if not (
        table.x_range[0] <= x <= table.x_range[1] and table.y_range[0] <= y <= table.y_range[1]
    ):
        raise ValueError(
            f"object at ({x:.3f}, {y:.3f}) is off the table "
            f"(x in {table.x_range}, y in {table.y_range})"
        )
    rot = roma.unitquat_to_rotmat(quaternion)
    if float(rot[2].abs().max()) < math.cos(tol):
        raise ValueError("object does not rest on a face (no box axis is vertical)")
    expected = table.height + float(resting_height(rot, dims))
    if abs(z - expected) > tol:
        raise ValueError(
            f"object centre height {z:.4f} m does not rest on the table top "
            f"(expected {expected:.4f} m)"
        )
