"""The default pusher: the end effector alone, and the push's velocity profile.

The scene drives any :class:`Pusher` along the executed push segment: the
kinematic end effector :class:`SpherePusher` here (``--pusher ee``) or the KUKA
iiwa of :mod:`skillplan.skills.sim.kuka` (``--pusher kuka``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from skillplan.skills.sim.bullet import pb

if TYPE_CHECKING:
    from skillplan.skills.sim.config import SimConfig

__all__ = ["Pusher", "SpherePusher", "push_profile"]


def push_profile(distance: float, speed: float, acceleration: float, dt: float) -> NDArray:
    """Arc length ``[S]`` along a trapezoidal velocity profile, sampled every ``dt``.

    Accelerates at ``acceleration`` to ``speed``, cruises, and decelerates to rest
    at ``distance`` (a triangle profile when the distance is too short to cruise).
    The last sample is exactly ``distance``.
    """
    t_acc = speed / acceleration
    if acceleration * t_acc**2 > distance:
        t_acc = float(np.sqrt(distance / acceleration))
        speed = acceleration * t_acc
    t_cruise = (distance - acceleration * t_acc**2) / speed
    total = 2 * t_acc + t_cruise
    t = np.arange(1, int(np.ceil(total / dt)) + 1) * dt
    s = np.where(
        t < t_acc,
        0.5 * acceleration * t**2,
        np.where(
            t < t_acc + t_cruise,
            0.5 * acceleration * t_acc**2 + speed * (t - t_acc),
            distance - 0.5 * acceleration * np.clip(total - t, 0.0, None) ** 2,
        ),
    )
    s[-1] = distance
    return s


class Pusher(Protocol):
    """What the scene needs from a pusher (the sphere here, the arm in ``kuka``).

    ``body`` and ``link`` name the PyBullet link that touches the bottle (its
    friction is the pusher friction).
    """

    body: int
    link: int

    def reset(self, position: NDArray, quaternion: NDArray) -> None:
        """Put the tip at ``position`` with ``quaternion``, at rest."""

    def follow(self, positions: NDArray, velocities: NDArray, quaternion: NDArray) -> float:
        """Drive the tip along ``positions`` ``[S, 3]`` (one per step, due at its end)
        at ``velocities`` ``[S, 3]``, stepping the simulation once per row.

        Returns the largest distance of the tip from where it should have been (m).
        """

    def retract(self) -> None:
        """Withdraw from the bottle (the arm lifting away after the push)."""


class SpherePusher:
    """A heavy sphere whose velocity is set every step to follow the push segment."""

    PARK = (0.0, 0.0, -5.0)
    link = -1

    def __init__(self, client: int, radius: float, sim: SimConfig, counter: int) -> None:
        self._c = client
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=radius, physicsClientId=client)
        self.body = pb.createMultiBody(
            sim.pusher_mass, shape, basePosition=self.PARK, physicsClientId=client
        )
        pb.changeDynamics(
            self.body, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=client
        )
        pb.setCollisionFilterPair(self.body, counter, -1, -1, 0, physicsClientId=client)
        self._dt = sim.time_step
        self._gain = 1.0 / (sim.tracking_steps * sim.time_step)
        self._lift = sim.gravity * sim.time_step  # gravity feed-forward on the vertical speed

    def reset(self, position: NDArray, quaternion: NDArray) -> None:
        pb.resetBasePositionAndOrientation(self.body, position, quaternion, physicsClientId=self._c)
        pb.resetBaseVelocity(self.body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=self._c)

    def follow(self, positions: NDArray, velocities: NDArray, quaternion: NDArray) -> float:
        """Each step: velocity = planned velocity + gain x (where it should be - where it is)."""
        c, body, gain, zero = self._c, self.body, self._gain, (0.0, 0.0, 0.0)
        due = (positions - velocities * self._dt).tolist()  # where the tip should be now
        base = velocities.copy()
        base[:, 2] += self._lift
        worst = 0.0
        for (dx, dy, dz), (bx, by, bz) in zip(due, base.tolist(), strict=True):
            x, y, z = pb.getBasePositionAndOrientation(body, physicsClientId=c)[0]
            ex, ey, ez = dx - x, dy - y, dz - z
            worst = max(worst, ex * ex + ey * ey + ez * ez)
            command = (bx + gain * ex, by + gain * ey, bz + gain * ez)
            pb.resetBaseVelocity(body, command, zero, physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
        return float(np.sqrt(worst))

    def retract(self) -> None:
        self.reset(np.asarray(self.PARK), np.array([0.0, 0.0, 0.0, 1.0]))
