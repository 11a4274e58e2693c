"""The PyBullet push scene: a counter, the generated cleaner bottle and a pusher (Sec. 8.5).

The paper collects pushes with a motion-planned arm in Isaac Gym (App. E.2); here
PyBullet stands in. The default pusher (``"ee"``) is the end effector alone: a
sphere of the fingertip's radius, velocity-controlled along the push segment
(its velocity is reset every step to the profile's velocity plus a correction of
the tracking error, so contacts with the bottle are resolved by the solver as
physical pushes, and the heavy sphere is effectively kinematic;
:mod:`skillplan.skills.sim.pushers`). ``"kuka"`` drives the KUKA iiwa's fingertip along
the same segment by inverse kinematics (:mod:`skillplan.skills.sim.kuka`).

Each push starts from the same saved simulator state (``restoreState``), with a
fixed time step, a fixed number of solver iterations and deterministic
overlapping pairs, so a push replays bit for bit from its seed in any process.
The bottle collides as the convex hull of its mesh, with its uniform-density
centre of mass and principal inertia. After the push the pusher is withdrawn and
the bottle settles. Pushes whose executed swept pusher misses the bottle's hull
(an FCL test) leave it untouched and are not simulated.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType

import numpy as np
from numpy.typing import NDArray

from skillplan.skills.objects.geometry import ObjectGeometry, classify_poses
from skillplan.skills.objects.poses import quat_to_matrix
from skillplan.skills.sim.bullet import pb
from skillplan.skills.sim.config import PUSHERS, SceneConfig, SimConfig
from skillplan.skills.sim.noop import SweptVolumeCheck
from skillplan.skills.sim.pushers import Pusher, SpherePusher, push_profile
from skillplan.skills.sim.sampling import PushSample

__all__ = [
    "PUSHERS",
    "PushResult",
    "PushScene",
    "SceneConfig",
    "SimConfig",
    "push_profile",
]


@dataclass(frozen=True, eq=False)
class PushResult:
    """Outcome of one simulated push.

    Attributes:
        final_pose: ``[7]`` world pose of the object frame after settling.
        final_resting: resting-pose index of the final pose, ``-1`` if none.
        steps: simulator steps taken (0 when the push missed and was not simulated).
        settled: whether the bottle came to rest in time.
        tracking_error: largest distance of the pusher's tip from the executed
            segment during the push (m); large where the arm cannot follow it.
    """

    final_pose: NDArray[np.float64]
    final_resting: int
    steps: int
    settled: bool
    tracking_error: float


class PushScene:
    """A PyBullet ``DIRECT`` client holding the push scene; reused between pushes.

    Args:
        config: the scene.
        obstacles: static axis-aligned boxes ``(center [3], half_extents [3])`` in
            world coordinates (e.g. a cabinet's boards); the data collector has none.
        obstacle_friction: their lateral friction coefficient, and the meshes'.
        meshes: static concave triangle meshes ``(vertices [V, 3], faces [F, 3])`` in
            world coordinates (furniture given as a mesh: Bullet's BVH triangle mesh).

    Example:
        >>> with PushScene(SceneConfig()) as scene:  # doctest: +SKIP
        ...     result = scene.execute(sample_push(seed, scene.geometry, ...))
    """

    def __init__(
        self,
        config: SceneConfig,
        obstacles: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]] = (),
        obstacle_friction: float = 0.5,
        meshes: Sequence[tuple[NDArray[np.float64], NDArray[np.int64]]] = (),
    ) -> None:
        self.config = config
        self.geometry = ObjectGeometry.load(config.object)
        self.swept = SweptVolumeCheck(self.geometry, config.pusher_radius + config.miss_margin)
        sim = config.sim
        c = self._c = pb.connect(pb.DIRECT)
        pb.setGravity(0.0, 0.0, -sim.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=sim.time_step,
            numSolverIterations=sim.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.counter = pb.createMultiBody(0.0, plane, physicsClientId=c)
        self.obstacles = [self._box(center, half, obstacle_friction) for center, half in obstacles]
        self.obstacles += [self._mesh(v, f, obstacle_friction) for v, f in meshes]
        g = self.geometry
        hull = pb.createCollisionShape(
            pb.GEOM_MESH, vertices=(g.hull_vertices - g.center_mass).tolist(), physicsClientId=c
        )
        # The base frame is the centre-of-mass frame (vertices are given about it).
        self.body = pb.createMultiBody(g.mass, hull, physicsClientId=c)
        pb.changeDynamics(
            self.body,
            -1,
            localInertiaDiagonal=g.inertia.tolist(),
            lateralFriction=config.object.friction,
            restitution=config.object.restitution,
            rollingFriction=config.rolling_friction,
            spinningFriction=config.spinning_friction,
            linearDamping=0.0,
            angularDamping=0.0,
            physicsClientId=c,
        )
        self.pusher: Pusher
        if config.pusher == "ee":
            self.pusher = SpherePusher(c, config.pusher_radius, sim, self.counter)
        else:
            from skillplan.skills.sim.kuka import KukaPusher

            self.pusher = KukaPusher(c, config.pusher_radius, sim, self.counter)
        self._state = pb.saveState(physicsClientId=c)

    def _box(self, center: NDArray, half_extents: NDArray, friction: float) -> int:
        half = np.asarray(half_extents, dtype=np.float64)
        if half.shape != (3,) or not bool((half > 0).all()):
            raise ValueError(f"obstacle half extents must be 3 positive numbers, got {half}")
        shape = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=self._c
        )
        body = pb.createMultiBody(
            0.0,
            shape,
            basePosition=np.asarray(center, dtype=np.float64).tolist(),
            physicsClientId=self._c,
        )
        pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=self._c)
        return int(body)

    def _mesh(self, vertices: NDArray, faces: NDArray, friction: float) -> int:
        v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ValueError(
                f"an obstacle mesh needs vertices [V, 3] and faces [F, 3], got {v.shape}, {f.shape}"
            )
        shape = pb.createCollisionShape(
            pb.GEOM_MESH,
            vertices=v.tolist(),
            indices=f.reshape(-1).tolist(),
            flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=self._c,
        )
        body = pb.createMultiBody(0.0, shape, physicsClientId=self._c)
        # Bullet pads a triangle mesh by a 1 mm margin (measured: the bottle rests 2.0 mm
        # above a mesh shelf, 1.0 mm above the counter or a box, the hull's own margin);
        # without it the mesh's faces are where its triangles are, as a box's are
        pb.changeDynamics(
            body, -1, lateralFriction=friction, collisionMargin=0.0, physicsClientId=self._c
        )
        return int(body)

    @property
    def client(self) -> int:
        """The PyBullet client id."""
        return self._c

    # -- poses -------------------------------------------------------------------------
    def place(self, pose: NDArray[np.float64], counter_friction: float | None = None) -> None:
        """Restore the saved state and put the bottle at rest at world ``pose`` ``[7]``.

        ``restoreState`` restores bodies, not the contact manifolds that Bullet keeps
        between steps (with their warm-starting impulses), so a push could depend on
        the previous one's final contacts (measured: 1 push in a few hundred). The
        bottle is therefore first lifted clear and a collision pass drops every
        contact point, making each push independent of what ran before.
        """
        c = self._c
        pb.restoreState(self._state, physicsClientId=c)
        pb.resetBasePositionAndOrientation(
            self.body, (0.0, 0.0, 10.0), (0, 0, 0, 1), physicsClientId=c
        )
        pb.performCollisionDetection(physicsClientId=c)
        if counter_friction is not None:
            pb.changeDynamics(self.counter, -1, lateralFriction=counter_friction, physicsClientId=c)
        com = pose[:3] + quat_to_matrix(pose[3:]) @ self.geometry.center_mass
        pb.resetBasePositionAndOrientation(self.body, com, pose[3:], physicsClientId=c)
        pb.resetBaseVelocity(self.body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=c)

    def object_pose(self) -> NDArray[np.float64]:
        """Current world pose ``[7]`` of the bottle's object frame."""
        com, quat = pb.getBasePositionAndOrientation(self.body, physicsClientId=self._c)
        q = np.asarray(quat, dtype=np.float64)
        return np.concatenate([np.asarray(com) - quat_to_matrix(q) @ self.geometry.center_mass, q])

    def resting(self, pose: NDArray[np.float64]) -> int:
        """Resting-pose index of world ``pose`` ``[7]`` (``-1``: none)."""
        return int(classify_poses(pose[3:], list(self.geometry.poses), pose[2]))

    # -- simulation --------------------------------------------------------------------
    def settle(self, max_time: float | None = None) -> tuple[int, bool]:
        """Step until the bottle rests in a resting pose; returns ``(steps, settled)``."""
        sim = self.config.sim
        limit = int(
            np.ceil((sim.max_settle_time if max_time is None else max_time) / sim.time_step)
        )
        still = 0
        for step in range(1, limit + 1):
            pb.stepSimulation(physicsClientId=self._c)
            lin, ang = pb.getBaseVelocity(self.body, physicsClientId=self._c)
            slow = (
                lin[0] ** 2 + lin[1] ** 2 + lin[2] ** 2 < sim.settle_linear**2
                and ang[0] ** 2 + ang[1] ** 2 + ang[2] ** 2 < sim.settle_angular**2
            )
            still = still + 1 if slow else 0
            if still >= sim.settle_steps and self.resting(self.object_pose()) >= 0:
                return step, True
        return limit, False

    def execute(self, sample: PushSample) -> PushResult:
        """Simulate the executed push of ``sample`` from the saved state."""
        if not self.swept.hits(sample.initial_pose, sample.exec_start, sample.exec_end):
            pose = sample.initial_pose.copy()
            return PushResult(pose, sample.resting, 0, True, 0.0)
        c, sim = self._c, self.config.sim
        self.place(sample.initial_pose, sample.counter_friction)
        pb.changeDynamics(
            self.pusher.body,
            self.pusher.link,
            lateralFriction=sample.pusher_friction,
            physicsClientId=c,
        )
        delta = sample.exec_end - sample.exec_start
        distance = float(np.linalg.norm(delta))
        u = delta / distance
        arc = push_profile(distance, sample.speed, self.config.sampling.acceleration, sim.time_step)
        speed = np.diff(arc, prepend=0.0) / sim.time_step
        self.pusher.reset(sample.exec_start, sample.exec_quaternion)
        error = self.pusher.follow(
            sample.exec_start + arc[:, None] * u, speed[:, None] * u, sample.exec_quaternion
        )
        self.pusher.retract()
        steps, settled = self.settle()
        pose = self.object_pose()
        return PushResult(pose, self.resting(pose), len(arc) + steps, settled, error)

    def close(self) -> None:
        """Disconnect the PyBullet client."""
        if self._c >= 0:
            pb.disconnect(physicsClientId=self._c)
            self._c = -1

    def __enter__(self) -> PushScene:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
