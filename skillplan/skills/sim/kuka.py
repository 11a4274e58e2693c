"""The KUKA iiwa as the pusher (``skillplan collect --pusher kuka``).

The arm is ``pybullet_data/kuka_iiwa/model.urdf`` with its base at the world origin
on the counter, plus a fingertip: a rod of the pusher's radius ending in a sphere,
fixed to the flange (link 7) along its ``z`` axis, so the arm pushes with the same
tip geometry as the kinematic end effector. The fingertip follows the push segment
by inverse kinematics: before the push the joints are reset to the IK solution of
the start pose (iterated from a fixed home configuration, hence deterministic);
during the push every step's IK solution of the profile point is the target of
the joint position motors. After the push the arm is reset to its home
configuration, upright above its base and clear of the bottle. The arm does not
collide with the counter (it is mounted on it; low horizontal pushes would
otherwise scrape the flange along the surface).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pybullet_data
from numpy.typing import NDArray

from skillplan.skills.objects.poses import quat_multiply
from skillplan.skills.sim.bullet import pb

if TYPE_CHECKING:
    from skillplan.skills.sim.config import SimConfig

__all__ = ["HOME", "KukaPusher", "fingertip_urdf"]

HOME = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
"""Retracted configuration: the arm upright above its base."""

_SEED = (0.0, 0.7, 0.0, -1.5, 0.0, 0.9, 0.0)
"""IK seed for pushing: elbow up, flange in front of the base."""

_ROLLS = tuple(
    np.array([0.0, 0.0, np.sin(a / 2), np.cos(a / 2)]) for a in (0.0, np.pi / 2, -np.pi / 2, np.pi)
)
"""Rolls of the fingertip about its own axis (the push direction), tried in order."""

_TIP_OFFSET = 0.145  # fingertip centre along the flange's z axis (m)


def fingertip_urdf(radius: float) -> str:
    """The iiwa URDF with a fingertip link (absolute mesh paths, so it loads from anywhere)."""
    src = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"
    text = src.read_text().replace('filename="meshes/', f'filename="{src.parent}/meshes/')
    rod = _TIP_OFFSET - 0.045
    tip = f"""
  <joint name="fingertip_joint" type="fixed">
    <parent link="lbr_iiwa_link_7"/>
    <child link="fingertip"/>
    <origin rpy="0 0 0" xyz="0 0 {_TIP_OFFSET}"/>
  </joint>
  <link name="fingertip">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry><sphere radius="{radius}"/></geometry>
    </collision>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 {-rod / 2}"/>
      <geometry><cylinder radius="{0.8 * radius}" length="{rod}"/></geometry>
    </collision>
  </link>
</robot>"""
    return text.replace("</robot>", tip)


class KukaPusher:
    """The iiwa with a fingertip, driven along the push segment by IK.

    Args:
        client: PyBullet client id.
        radius: fingertip radius (m).
        sim: simulator settings (time step).
        counter: body id of the counter (collisions with it are disabled).
    """

    TIP = 7  # link index of the fingertip
    link = TIP  # the link whose friction is the pusher friction

    def __init__(self, client: int, radius: float, sim: SimConfig, counter: int) -> None:
        self._c = client
        self._dt = sim.time_step
        self._quat = np.array([0.0, 0.0, 0.0, 1.0])
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "iiwa_fingertip.urdf"
            path.write_text(fingertip_urdf(radius))
            self.body = pb.loadURDF(
                str(path),
                useFixedBase=True,
                flags=pb.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=client,
            )
        self.joints = list(range(7))
        for link in range(-1, self.TIP + 1):
            pb.setCollisionFilterPair(self.body, counter, link, -1, 0, physicsClientId=client)
        info = [pb.getJointInfo(self.body, j, physicsClientId=client) for j in self.joints]
        self._lower = [i[8] for i in info]
        self._upper = [i[9] for i in info]
        self._force = [i[10] for i in info]
        self._set_joints(HOME)
        self._hold(HOME)

    def _set_joints(self, q: tuple[float, ...] | list[float]) -> None:
        for j, v in zip(self.joints, q, strict=True):
            pb.resetJointState(self.body, j, v, 0.0, physicsClientId=self._c)

    def _hold(self, q: tuple[float, ...] | list[float]) -> None:
        pb.setJointMotorControlArray(
            self.body,
            self.joints,
            pb.POSITION_CONTROL,
            targetPositions=list(q),
            forces=self._force,
            physicsClientId=self._c,
        )

    def _ik(self, position: NDArray, quaternion: NDArray, iterations: int) -> list[float]:
        q = pb.calculateInverseKinematics(
            self.body,
            self.TIP,
            list(position),
            list(quaternion),
            maxNumIterations=iterations,
            residualThreshold=1e-8,
            physicsClientId=self._c,
        )
        return np.clip(q[:7], self._lower, self._upper).tolist()

    def tip_pose(self) -> tuple[NDArray, NDArray]:
        """World position ``[3]`` and orientation ``[4]`` (xyzw) of the fingertip."""
        state = pb.getLinkState(
            self.body, self.TIP, computeForwardKinematics=True, physicsClientId=self._c
        )
        return np.asarray(state[4]), np.asarray(state[5])

    def _solve(self, position: NDArray, quaternion: NDArray) -> tuple[float, list[float]]:
        """IK from the fixed seed, refined by re-solving from the solution; (error, q)."""
        self._set_joints(_SEED)
        q = list(_SEED)
        for _ in range(4):
            q = self._ik(position, quaternion, 200)
            self._set_joints(q)
        return float(np.linalg.norm(self.tip_pose()[0] - position)), q

    def reset(self, position: NDArray, quaternion: NDArray) -> None:
        """Reset the joints to the IK solution of the start pose.

        The fingertip is symmetric about its axis, so its roll is free: the rolls
        0, 90, -90 and 180 degrees about the push direction are tried in turn and
        the first that the joint limits admit (tip error below 1 mm) is used for
        the whole push (else the one with the smallest error).
        """
        best: tuple[float, list[float], NDArray] | None = None
        for roll in _ROLLS:
            quat = quat_multiply(quaternion, roll)
            err, q = self._solve(position, quat)
            if best is None or err < best[0]:
                best = (err, q, quat)
            if err < 1e-3:
                break
        assert best is not None
        _, q, self._quat = best
        self._set_joints(q)
        self._hold(q)

    def follow(self, positions: NDArray, velocities: NDArray, quaternion: NDArray) -> float:
        """Each step, the joint motors' targets are the IK solution of that step's point."""
        worst = 0.0
        gains = [0.5] * 7
        for p, due in zip(positions, positions - velocities * self._dt, strict=True):
            worst = max(worst, float(np.linalg.norm(self.tip_pose()[0] - due)))
            pb.setJointMotorControlArray(
                self.body,
                self.joints,
                pb.POSITION_CONTROL,
                targetPositions=self._ik(p, self._quat, 20),
                forces=self._force,
                positionGains=gains,
                physicsClientId=self._c,
            )
            pb.stepSimulation(physicsClientId=self._c)
        return worst

    def retract(self) -> None:
        self._set_joints(HOME)
        self._hold(HOME)
