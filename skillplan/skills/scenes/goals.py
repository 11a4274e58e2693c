"""Goal distributions for "object in cabinet" (App. E.1, "Generating Goal Distributions").

The pipeline, for the goal compartment of a scene (:class:`~skillplan.skills.scenes.base.SceneBase`:
the parametric cabinet or mesh or URDF furniture):

1. the object's stable poses (``geometry.poses``: upright, front, back), each placed
   with its centre of mass above the centre of the compartment floor, resting on it;
2. ``samples`` planar Gaussian perturbations ``(dx, dy, dyaw)`` of each, the yaw
   about the vertical through the centre of mass;
3. samples whose convex hull collides with the furniture are rejected (FCL through
   one ``trimesh.collision.CollisionManager`` holding its parts, reused for every
   check; the hull is moved by ``set_transform``): the cabinet's boards, or the
   furniture's concave mesh itself (and a hull wholly inside its solid, which
   crosses no triangle: :class:`BoardCollisionChecker`);
4. the remaining samples must lie inside the compartment (every hull vertex);
5. a :class:`~skillplan.distributions.PoseMixture` (Gaussian position x Bingham
   orientation) is fitted by EM with one component per stable pose that kept at
   least ``min_samples`` samples, initialised from the per-pose labels; the
   fitted spread is floored at ``goal_height_std`` in position and
   ``goal_tilt_std`` in orientation, where the resting samples have none.

A sample resting on a shelf touches that shelf's top face; the collision check
therefore lifts every sample by :data:`SUPPORT_GAP` so that contact with the
supporting surface is not a collision (side and ceiling contacts still are).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import trimesh
from numpy.typing import NDArray
from torch import Tensor

from skillplan.distributions import Bingham, PoseGaussianBingham, PoseMixture
from skillplan.fitting import fit_pose_mixture
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.scenes.base import SceneBase
from skillplan.skills.scenes.boxes import hull_points, quat_matrices

__all__ = ["SUPPORT_GAP", "BoardCollisionChecker", "GoalSet", "generate_goal", "perturbed_poses"]

SUPPORT_GAP = 1e-4
"""Lift (m) of a sample for the collision check: resting on a shelf is not colliding with it."""


@dataclass(frozen=True, eq=False)
class GoalSet:
    """A fitted goal mixture and the samples it came from (float64 tensors).

    Attributes:
        mixture: ``K``-component pose mixture over ``[..., 7]`` poses (position + xyzw).
        samples: ``[N, 7]`` kept samples (collision-free, contained).
        labels: ``[N]`` resting-pose index (into ``geometry.poses``) of each kept sample.
        pose_names: names of the kept poses, in component order.
        rejected_collision: ``[M, 7]`` samples whose hull collides with the furniture.
        rejected_outside: ``[L, 7]`` collision-free samples not inside the compartment.
        stats: counts per stage and pose, ``seconds_per_check`` of the FCL test, the seed.
    """

    mixture: PoseMixture
    samples: Tensor
    labels: Tensor
    pose_names: tuple[str, ...]
    rejected_collision: Tensor
    rejected_outside: Tensor
    stats: dict[str, Any]

    @property
    def components(self) -> Tensor:
        """``[N]`` mixture component of each kept sample (its pose's position in ``pose_names``)."""
        resting = torch.tensor([self.stats["resting"][n] for n in self.pose_names])
        return (self.labels.unsqueeze(-1) == resting).long().argmax(-1)


class BoardCollisionChecker:
    """FCL collision test of the object's convex hull against a scene's furniture.

    One ``CollisionManager`` holds the furniture's parts (the cabinet's boards, or
    a mesh's triangles) and another the hull; every check moves the hull with
    ``set_transform`` and asks ``in_collision_other``. FCL tests a convex part as a
    solid but a concave mesh by its triangles, so a hull wholly inside a thick
    part of one would pass: a pose whose every hull vertex lies inside the
    furniture's boxes (:meth:`~skillplan.skills.scenes.base.SceneBase.boxes`, which
    cover its solid) collides too.

    Args:
        scene: its :meth:`~skillplan.skills.scenes.base.SceneBase.collision_parts` are
            the obstacles.
        geometry: the object; its convex hull is the moving body.
    """

    def __init__(self, scene: SceneBase, geometry: ObjectGeometry) -> None:
        self._parts = trimesh.collision.CollisionManager()
        for name, mesh in scene.collision_parts():
            self._parts.add_object(name, mesh)
        self._object = trimesh.collision.CollisionManager()
        hull = trimesh.Trimesh(geometry.hull_vertices, geometry.hull_faces, process=False)
        self._object.add_object("object", hull)
        self._geometry = geometry
        self._boxes = scene.boxes()

    def collides(self, poses: NDArray[np.float64]) -> tuple[NDArray[np.bool_], float]:
        """Whether the hull at each pose ``[N, 7]`` collides with the furniture, ``[N]``.

        Returns:
            ``(in collision [N], seconds per check)``; the time covers
            ``set_transform`` and the collision query of each pose.
        """
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
        transforms = np.zeros((len(p), 4, 4))
        transforms[:, :3, :3] = quat_matrices(p[:, 3:])
        transforms[:, :3, 3] = p[:, :3]
        transforms[:, 3, 3] = 1.0
        out = np.zeros(len(p), dtype=bool)
        start = time.perf_counter()
        for i, t in enumerate(transforms):  # FCL answers one query at a time
            self._object.set_transform("object", t)
            out[i] = self._parts.in_collision_other(self._object)
        elapsed = time.perf_counter() - start
        return out | self._buried(p, ~out), elapsed / max(len(p), 1)

    def _buried(self, poses: NDArray[np.float64], clear: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """``[N]``: the ``clear`` poses ``[N, 7]`` whose every hull vertex is inside some box
        (all vertices tested only where the first one is inside)."""
        out = np.zeros(len(poses), dtype=bool)
        idx = np.flatnonzero(clear)
        pts = hull_points(poses[idx], self._geometry)  # [n, V, 3]
        first = self._in_boxes(pts[:, 0])  # [n]
        out[idx[first]] = self._in_boxes(pts[first]).all(-1)
        return out

    def _in_boxes(self, points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each point ``[..., 3]`` is inside some box, ``[...]``."""
        inside = np.zeros(points.shape[:-1], dtype=bool)
        for box in self._boxes:
            inside |= box.contains(points)
        return inside


def perturbed_poses(
    scene: SceneBase,
    geometry: ObjectGeometry,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Steps 1-2: ``samples`` planar perturbations of every stable pose on the compartment floor.

    The centre of mass sits at ``floor centre + (dx, dy)`` with ``(dx, dy) ~
    N(0, diag(goal_position_std^2))``; the orientation is ``R_z(yaw) * q_rest``
    with ``yaw ~ N(goal_yaw, goal_yaw_std^2)``; the origin rests at the pose's resting
    height above the floor. The paper perturbs the stable poses about yaw 0; the
    scenes centre them on the object's own yaw (``goal_yaw``, by default the
    initial one), so the goal does not reward turning the object on the way in.

    Returns:
        ``(poses [P * samples, 7], resting index [P * samples])``, pose-major.
    """
    room = scene.compartment()
    floor = float(room.lower[2])
    n, k = scene.goal_samples, len(geometry.poses)
    d = rng.standard_normal((k, n, 3)) * np.r_[scene.goal_position_std, scene.goal_yaw_std]
    rest_q = np.stack([p.quaternion for p in geometry.poses])  # [P, 4]
    heights = np.array([p.height for p in geometry.poses])  # [P]
    half = (scene.goal_yaw + d[..., 2]) / 2
    yaw_q = np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], -1)
    quat = _quat_multiply(yaw_q, rest_q[:, None, :])  # [P, n, 4]
    com = np.einsum("pnij,j->pni", quat_matrices(quat), geometry.center_mass)
    xy = room.center[:2] + d[..., :2] - com[..., :2]
    z = np.broadcast_to(floor + heights[:, None], (k, n))
    poses = np.concatenate([xy, z[..., None], quat], -1).reshape(-1, 7)
    labels = np.repeat(np.arange(k), n)
    return poses, labels


def _quat_multiply(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton products ``a * b`` of xyzw quaternions ``[..., 4]`` (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        -1,
    )


def _with_tilt_floor(mixture: PoseMixture, tilt_std: float) -> PoseMixture:
    """Cap the Bingham concentrations at ``-2 / tilt_std^2``.

    Resting samples have no tilt at all, so the MLE concentrations about the two
    tilt axes hit the fit's floor (-1e5, a 0.26 degree spread); a concentrated
    Bingham with ``Z_i`` spreads a rotation angle about its axis with variance
    ``-2 / Z_i`` (``m_i^T q = sin(angle / 2)``), so the cap gives at least
    ``tilt_std`` of spread about every axis.
    """
    c = mixture.components
    floor = -2.0 / tilt_std**2
    orientation = Bingham(c.orientation.M, c.orientation.Z.clamp_min(floor), validate_args=False)
    return PoseMixture(mixture.weights, PoseGaussianBingham(c.position, orientation))


def generate_goal(
    scene: SceneBase, geometry: ObjectGeometry | None = None, *, seed: int | None = None
) -> GoalSet:
    """Run the App. E.1 pipeline on the scene's goal compartment.

    Args:
        scene: the furniture and its ``goal_*`` settings.
        geometry: the object (default: the scene's).
        seed: seeds the perturbations (default: ``scene.goal_seed``); same seed, same goal.

    Raises:
        ValueError: if no stable pose keeps ``scene.goal_min_samples`` samples.
    """
    g = geometry or ObjectGeometry.load(scene.object)
    seed = scene.goal_seed if seed is None else int(seed)
    poses, labels = perturbed_poses(scene, g, np.random.default_rng(seed))
    lifted = poses + np.r_[0.0, 0.0, SUPPORT_GAP, 0.0, 0.0, 0.0, 0.0]
    hit, per_check = BoardCollisionChecker(scene, g).collides(lifted)
    inside = scene.contains(poses, g)
    outside = ~hit & ~inside
    ok = ~hit & inside
    names = [p.name for p in g.poses]
    counts = {
        stage: {n: int((mask & (labels == i)).sum()) for i, n in enumerate(names)}
        for stage, mask in (("collision", hit), ("outside", outside), ("contained", ok))
    }
    kept = [i for i, n in enumerate(names) if counts["contained"][n] >= scene.goal_min_samples]
    if not kept:
        raise ValueError(
            f"scene {scene.name}: no resting pose keeps {scene.goal_min_samples} samples in "
            f"compartment {scene.goal_compartment} (contained: {counts['contained']})"
        )
    keep = ok & np.isin(labels, kept)
    samples = torch.from_numpy(poses[keep])
    sample_labels = torch.from_numpy(labels[keep])
    component = torch.from_numpy(np.searchsorted(np.asarray(kept), labels[keep]))
    mixture = _with_tilt_floor(
        fit_pose_mixture(
            samples[:, :3], samples[:, 3:], len(kept), init=component, reg=scene.goal_height_std**2
        ),
        scene.goal_tilt_std,
    )
    stats: dict[str, Any] = {
        "seed": seed,
        "compartment": scene.goal_compartment,
        "generated": {n: scene.goal_samples for n in names},
        **counts,
        "kept": {names[i]: counts["contained"][names[i]] for i in kept},
        "resting": {n: i for i, n in enumerate(names)},
        "collision_checks": len(poses),
        "seconds_per_check": per_check,
    }
    return GoalSet(
        mixture=mixture,
        samples=samples,
        labels=sample_labels,
        pose_names=tuple(names[i] for i in kept),
        rejected_collision=torch.from_numpy(poses[hit]),
        rejected_outside=torch.from_numpy(poses[outside]),
        stats=stats,
    )
