"""Small NumPy pose helpers for the simulator side (xyzw quaternions, ``[7]`` poses).

Rotation math elsewhere is roma's. These scalar closed forms stay for the
collector, which calls them per push at thousands of pushes per second: a
quaternion to matrix took 3.8 us here against 124 us for roma on a torch scalar
(2026-12-16, 1 thread, load about 2), and they keep the collected datasets
bit-identical.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def quat_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix ``[3, 3]`` of a unit quaternion ``[4]`` (xyzw)."""
    x, y, z, w = (float(v) for v in np.asarray(q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``a * b`` of xyzw quaternions ``[4]`` (rotation ``b`` first)."""
    ax, ay, az, aw = (float(v) for v in np.asarray(a))
    bx, by, bz, bw = (float(v) for v in np.asarray(b))
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_conjugate(q: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a unit quaternion ``[4]`` (xyzw)."""
    x, y, z, w = (float(v) for v in np.asarray(q))
    return np.array([-x, -y, -z, w])


def yaw_quaternion(yaw: float) -> NDArray[np.float64]:
    """Rotation by ``yaw`` (rad) about world ``z`` (xyzw)."""
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def ee_quaternion(yaw: float) -> NDArray[np.float64]:
    """End-effector orientation (xyzw) for a horizontal push of world yaw ``yaw``.

    The end effector's ``z`` axis points along the push ``(cos yaw, sin yaw, 0)``
    and its ``x`` axis down: ``R = R_z(yaw) R_y(pi/2)``.
    """
    k = np.sqrt(0.5)
    a, b = np.sin(yaw / 2), np.cos(yaw / 2)
    return np.array([-a * k, b * k, a * k, b * k])


def to_object_frame(object_pose: ArrayLike, position: ArrayLike, quaternion: ArrayLike) -> NDArray:
    """Express a world pose in the frame of ``object_pose`` ``[7]``; returns ``[7]``."""
    obj = np.asarray(object_pose, dtype=np.float64)
    rot = quat_to_matrix(obj[3:])
    pos = rot.T @ (np.asarray(position, dtype=np.float64) - obj[:3])
    quat = quat_multiply(quat_conjugate(obj[3:]), quaternion)
    return np.concatenate([pos, quat])


def to_object_frame_batch(
    object_poses: NDArray, positions: NDArray, quaternions: NDArray
) -> NDArray:
    """Batched :func:`to_object_frame`: ``[N, 7]``, ``[N, 3]``, ``[N, 4]`` -> ``[N, 7]``."""
    x, y, z, w = np.moveaxis(object_poses[:, 3:], -1, 0)
    rot = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )  # [N, 3, 3]
    pos = np.einsum("nji,nj->ni", rot, positions - object_poses[:, :3])  # R^T (p - o)
    bx, by, bz, bw = np.moveaxis(quaternions, -1, 0)
    ax, ay, az, aw = -x, -y, -z, w  # conjugate of the object's rotation
    quat = np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
    return np.concatenate([pos, quat], axis=-1)
