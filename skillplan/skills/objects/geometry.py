"""What the pipeline needs to know about an object: hull, mass, inertia, resting poses.

:class:`ObjectGeometry` is built from an :class:`~skillplan.skills.objects.files.ObjectSpec`
(any watertight mesh, or its convex hull). Its resting poses are trimesh's stable
poses (App. E.1: "compute the stable poses of the object using trimesh"): the hull
facets the object comes to rest on when dropped, with the quasi-static probability
of landing on each. Poses the spec names come first, in its order (the shipped
bottle: ``upright``, ``front``, ``back``); the others follow by probability, those
below the spec's ``pose_threshold`` ignored.
Quaternions are ``xyzw`` (PyBullet / roma order).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import roma
import torch
import trimesh
from numpy.typing import ArrayLike, NDArray

from skillplan._paths import OBJECTS_DIR
from skillplan.skills.objects.files import (
    ObjectSpec,
    load_mesh,
    load_object,
    mesh_identity,
    object_mesh,
)

__all__ = [
    "ObjectGeometry",
    "RestingPose",
    "classify_poses",
    "recorded_identity",
    "shipped_name",
    "stable_poses",
]

NAMED_POSE_TOLERANCE_DEG = 10.0
"""A named pose's down direction must lie this close to a stable pose's."""


@dataclass(frozen=True)
class RestingPose:
    """A statically stable way for the object to lie on a horizontal surface.

    Attributes:
        name: the spec's name for it, or ``pose<i>`` (``i`` its rank by probability).
        normal: outward normal ``[3]`` (object frame) of the supporting hull facet:
            the object-frame direction that points down.
        quaternion: ``[4]`` xyzw rotation object -> world that puts ``normal`` along
            world ``-z`` (minimal rotation; yaw is free on top of it).
        height: height ``z`` of the object-frame origin above the surface when resting.
        probability: trimesh's quasi-static probability of coming to rest in it when dropped.
    """

    name: str
    normal: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    height: float
    probability: float


def _min_rotation_to_down(normal: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smallest rotation taking the unit vector ``normal`` to ``(0, 0, -1)``, xyzw ``[4]``."""
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(normal, down)
    sin, cos = np.linalg.norm(axis), float(normal @ down)
    if sin < 1e-12:
        rotvec = np.zeros(3) if cos > 0 else np.array([np.pi, 0.0, 0.0])
    else:
        rotvec = axis / sin * np.arctan2(sin, cos)
    return roma.rotvec_to_unitquat(torch.from_numpy(rotvec)).numpy()


def _support_normals(
    mesh: trimesh.Trimesh, com: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """trimesh's stable poses as support normals ``[K, 3]`` and probabilities ``[K]``.

    A normal is taken from the hull's coplanar facet it belongs to where there is
    one (the facet's own normal, so a pose does not depend on which of the facet's
    triangles trimesh's topple graph ended on).
    """
    hull = mesh.convex_hull
    transforms, probabilities = trimesh.poses.compute_stable_poses(
        mesh, center_mass=com, sigma=0.0, n_samples=1
    )
    normals = -np.asarray(transforms)[:, 2, :3]  # world -z in the object frame: -R[2]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    facets = np.asarray(hull.facets_normal, dtype=np.float64).reshape(-1, 3)
    if len(facets):
        nearest = (normals @ facets.T).argmax(axis=1)
        same = np.linalg.norm(facets[nearest] - normals, axis=1) < 1e-6
        normals = np.where(same[:, None], facets[nearest], normals)
    return normals, np.asarray(probabilities, dtype=np.float64)


def stable_poses(
    mesh: trimesh.Trimesh,
    com: ArrayLike,
    threshold: float = 0.05,
    named: tuple[tuple[str, tuple[float, float, float]], ...] = (),
) -> tuple[RestingPose, ...]:
    """The object's resting poses (module docstring).

    Args:
        mesh: the object's mesh (object frame, metres).
        com: ``[3]`` centre of mass, inside the hull.
        threshold: poses with a lower probability are ignored (unless named).
        named: ``((name, down [3]), ...)``: these poses first, in this order, each the
            stable pose nearest to ``down``; then the others, by probability.

    Raises:
        ValueError: if the centre of mass lies outside the hull, no pose reaches
            ``threshold``, or a named direction is no stable pose.
    """
    com = np.asarray(com, dtype=np.float64)
    hull = mesh.convex_hull
    # inside every hull face's plane (trimesh's own test; it loops forever otherwise)
    if not bool((((com - hull.triangles_center) * hull.face_normals).sum(1) < 0).all()):
        raise ValueError(f"the centre of mass {com.tolist()} lies outside the object's hull")
    normals, probabilities = _support_normals(mesh, com)
    chosen: list[tuple[str, int]] = []
    for name, down in named:
        d = np.asarray(down, dtype=np.float64)
        angles = np.degrees(np.arccos(np.clip(normals @ (d / np.linalg.norm(d)), -1, 1)))
        k = int(angles.argmin())
        if angles[k] > NAMED_POSE_TOLERANCE_DEG:
            raise ValueError(
                f"pose {name!r}: no stable pose has its down direction within "
                f"{NAMED_POSE_TOLERANCE_DEG:g} degrees of {list(down)}"
            )
        if k in (i for _, i in chosen):
            raise ValueError(f"pose {name!r} names the same stable pose as another name")
        chosen.append((name, k))
    rest = [
        int(k) for k in np.argsort(-probabilities, kind="stable") if k not in dict(chosen).values()
    ]
    chosen += [
        (f"pose{len(chosen) + r}", k)
        for r, k in enumerate(k for k in rest if probabilities[k] >= threshold)
    ]
    if not chosen:
        raise ValueError(
            f"no resting pose has a probability of at least {threshold:g} "
            f"(the most likely has {probabilities.max():.3g}): lower pose_threshold"
        )
    poses = []
    for name, k in chosen:
        normal = normals[k]
        quat = _min_rotation_to_down(normal)
        rot = roma.unitquat_to_rotmat(torch.from_numpy(quat)).numpy()
        height = float(-(hull.vertices @ rot.T)[:, 2].min())
        poses.append(RestingPose(name, normal, quat, height, float(probabilities[k])))
    return tuple(poses)


def classify_poses(
    quaternions: ArrayLike,
    poses: list[RestingPose],
    heights: ArrayLike | None = None,
    *,
    angle_tol_deg: float = 10.0,
    height_tol: float = 0.01,
) -> NDArray[np.int64]:
    """Index of the resting pose each orientation is in, or ``-1`` (half-toppled, floating).

    An orientation is in resting pose ``k`` when the world's down direction, seen
    in the object frame, lies within ``angle_tol_deg`` of the pose's support
    normal, and (if ``heights`` is given) the object-frame origin sits within
    ``height_tol`` of the pose's resting height.

    Args:
        quaternions: ``[..., 4]`` xyzw object -> world.
        poses: resting poses from :func:`stable_poses`.
        heights: optional ``[...]`` height of the object origin above the surface.

    Returns:
        ``[...]`` int64 pose indices (``-1`` for none).
    """
    q = np.asarray(quaternions, dtype=np.float64)
    x, y, z, w = np.moveaxis(q.reshape(-1, 4), -1, 0)
    # world down in the object frame = -(third row of R), in closed form
    down_obj = -np.stack(
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1
    )
    normals = np.stack([p.normal for p in poses])  # [K, 3]
    cosines = down_obj @ normals.T  # [N, K]
    best = cosines.argmax(axis=1)
    ok = cosines[np.arange(len(best)), best] >= np.cos(np.deg2rad(angle_tol_deg))
    if heights is not None:
        h = np.asarray(heights, dtype=np.float64).reshape(-1)
        rest = np.array([p.height for p in poses])[best]
        ok &= np.abs(h - rest) <= height_tol
    return np.where(ok, best, -1).reshape(q.shape[:-1])


@dataclass(frozen=True, eq=False)
class ObjectGeometry:
    """Everything the scene, the push sampler and the planner need about an object.

    Attributes:
        spec: the object's file and physical properties.
        digest: :func:`~skillplan.skills.objects.files.mesh_identity` of the mesh file's content.
        mesh: the mesh in metres (object frame; the convex hull if the file's mesh
            is not watertight).
        hull_vertices: ``[V, 3]`` convex-hull vertices (object frame); PyBullet's
            collision shape and the FCL swept-volume check both use this hull.
        hull_faces: ``[F, 3]`` hull triangles.
        center_mass: ``[3]`` centre of mass (object frame).
        mass: kg.
        inertia: ``[3]`` moments (kg m^2) about the centre of mass along the object
            axes (the diagonal of the inertia tensor for uniform density; products
            of inertia are not modelled: give objects in their principal axes).
        poses: the :class:`RestingPose` s, by name order or probability.
    """

    spec: ObjectSpec
    digest: str
    mesh: trimesh.Trimesh
    hull_vertices: NDArray[np.float64]
    hull_faces: NDArray[np.int64]
    center_mass: NDArray[np.float64]
    mass: float
    inertia: NDArray[np.float64]
    poses: tuple[RestingPose, ...]

    @classmethod
    def load(cls, source: ObjectSpec | str | Path = "bottle") -> ObjectGeometry:
        """The geometry of an object (a spec, a file or a shipped name; cached per spec).

        Raises:
            ValueError: one line naming the file (see :func:`~skillplan.skills.objects.files.
                load_object`, :func:`~skillplan.skills.objects.files.object_mesh`,
                :func:`stable_poses`).
        """
        spec = source if isinstance(source, ObjectSpec) else load_object(source)
        return _geometry(spec)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def mesh_path(self) -> Path:
        return self.spec.mesh

    def identity(self) -> dict[str, object]:
        """The object's name, mesh identity and physical properties (manifests and cards)."""
        return {"name": self.name, "mesh_sha256": self.digest, **self.spec.physics()}

    def pose_index(self, name: str) -> int:
        """Index of the resting pose called ``name``.

        Raises:
            ValueError: listing the names there are.
        """
        names = [p.name for p in self.poses]
        if name not in names:
            raise ValueError(f"object {self.name} has no resting pose {name!r}; it has {names}")
        return names.index(name)

    def nearest_pose(self, down: ArrayLike) -> int:
        """Index of the resting pose whose down direction is nearest to ``down [3]``."""
        d = np.asarray(down, dtype=np.float64)
        if d.shape != (3,) or not np.isfinite(d).all() or not d.any():
            raise ValueError(f"down must be a non-zero direction [x, y, z], got {d.tolist()}")
        normals = np.stack([p.normal for p in self.poses])
        return int((normals @ (d / np.linalg.norm(d))).argmax())


def recorded_identity(spec: ObjectSpec) -> dict[str, object]:
    """What a dataset records of an object: :meth:`ObjectGeometry.identity`, the named
    poses and the pose threshold (everything that changes the pushes collected)."""
    return {
        **ObjectGeometry.load(spec).identity(),
        "pose_threshold": spec.pose_threshold,
        "poses": {name: list(down) for name, down in spec.poses},
    }


def shipped_name(recorded: dict[str, object]) -> str | None:
    """The name of the shipped object a dataset recorded (:func:`recorded_identity`), if any."""
    for path in sorted(OBJECTS_DIR.glob("*.toml")):
        if recorded_identity(load_object(path)) == recorded:
            return path.stem
    return None


@functools.lru_cache(maxsize=16)
def _geometry(spec: ObjectSpec) -> ObjectGeometry:
    try:
        raw = load_mesh(spec.mesh, watertight=False)
        mesh = object_mesh(spec, raw)
        com = np.asarray(mesh.center_mass if spec.com is None else spec.com, dtype=np.float64)
        poses = stable_poses(mesh, com, spec.pose_threshold, spec.poses)
    except ValueError as err:
        raise ValueError(f"object {spec.source or spec.mesh}: {err}") from err
    mass = spec.mass if spec.mass is not None else spec.density * float(mesh.volume)
    hull = mesh.convex_hull
    inertia = np.diag(mesh.moment_inertia) * (mass / mesh.mass)
    return ObjectGeometry(
        spec=spec,
        digest=mesh_identity(raw),
        mesh=mesh,
        hull_vertices=np.asarray(hull.vertices, dtype=np.float64),
        hull_faces=np.asarray(hull.faces, dtype=np.int64),
        center_mass=com,
        mass=float(mass),
        inertia=np.asarray(inertia, dtype=np.float64),
        poses=poses,
    )
