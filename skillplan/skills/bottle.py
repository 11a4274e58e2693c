"""The shipped cleaner-bottle object, its geometry and its resting poses.

The paper pushes the YCB cleaner bottle (Sec. 8.5, App. E.1): it rests upright or on
either of its two large flat sides. Here the bottle is a mesh file shipped with the
repository (``data/objects/bottle.obj``, written once by
:mod:`skillplan.skills.bottle_mesh`): a body with a stadium cross-section (flat
front and back faces, fully rounded narrow ends, so it cannot rest on a narrow
side), a shoulder, a neck and a sprayer head (slanted top, nozzle and trigger).

Object frame: origin at the centre of the bottom face, ``+z`` up the bottle, ``x``
along the 0.08 m width (the nozzle points to ``+x``), ``y`` along the 0.05 m depth
(the large flat faces have normals ``+y`` and ``-y``).

Resting poses are selected by geometry (App. E.1 uses trimesh's stable poses, whose
drop probabilities rank upright low): every facet of the convex hull on which the
centre of mass projects inside the facet is statically stable, and the facets are
ranked by their tipping energy barrier (how far the centre of mass must rise to
roll over the facet's nearest edge), a quantity that does not depend on how the
object is dropped. Quaternions are ``xyzw`` (PyBullet / roma order).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import roma
import torch
import trimesh
from numpy.typing import ArrayLike, NDArray

from skillplan.skills.objects import load_mesh, mesh_identity, shipped_object

__all__ = [
    "POSE_NAMES",
    "BottleGeometry",
    "BottleSpec",
    "RestingPose",
    "classify_poses",
    "resting_poses",
]

POSE_NAMES = ("upright", "front", "back")
"""Names of the three dominant resting poses, in the order :func:`resting_poses` returns."""


@dataclass(frozen=True)
class BottleSpec:
    """Dimensions (metres) and mass (kg) of the bottle.

    The shipped mesh was generated from the default dimensions: a 0.08 x 0.05 x
    0.25 m bottle of 0.5 kg (a part-filled spray cleaner), with a uniform-density
    centre of mass. ``segments`` is the number of polygon sides of a full circle;
    ``seam`` the height of the mold seam ridges on the narrow sides.
    """

    width: float = 0.08
    depth: float = 0.05
    body_height: float = 0.16
    shoulder_height: float = 0.025
    neck_radius: float = 0.014
    neck_top: float = 0.21
    head_back: float = -0.03
    head_front: float = 0.025
    head_half_depth: float = 0.016
    head_bottom: float = 0.205
    height: float = 0.25
    head_front_top: float = 0.237
    nozzle_radius: float = 0.006
    nozzle_tip: float = 0.036
    mass: float = 0.5
    segments: int = 24
    seam: float = 0.002

    def __post_init__(self) -> None:
        if not 0 < self.depth < self.width:
            raise ValueError("bottle depth must be positive and smaller than its width")
        if not 0 < self.body_height < self.neck_top < self.height:
            raise ValueError("bottle heights must satisfy 0 < body_height < neck_top < height")
        if self.mass <= 0:
            raise ValueError(f"bottle mass must be positive, got {self.mass}")
        if self.segments < 8:
            raise ValueError("bottle segments must be at least 8")
        if not 0 <= self.seam < self.width / 2 - self.depth / 2:
            raise ValueError("bottle seam must be non-negative and smaller than the flat sides")


@dataclass(frozen=True)
class RestingPose:
    """A statically stable way for the bottle to lie on a horizontal surface.

    Attributes:
        name: ``upright``, ``front`` or ``back`` for the three dominant poses.
        normal: outward normal ``[3]`` (object frame) of the supporting hull facet.
        quaternion: ``[4]`` xyzw rotation object -> world that puts ``normal`` along
            world ``-z`` (minimal rotation; yaw is free on top of it).
        height: height ``z`` of the object-frame origin above the surface when resting.
        barrier: tipping energy barrier (m): the rise of the centre of mass needed to
            roll over the facet's nearest edge.
        area: area of the supporting facet (m^2).
    """

    name: str
    normal: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    height: float
    barrier: float
    area: float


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


def _facet_barrier(
    hull: trimesh.Trimesh, facet: NDArray[np.int64], normal: NDArray[np.float64], com: NDArray
) -> float:
    """Tipping energy barrier of a hull facet, or ``-inf`` if the facet is unstable.

    With the facet on the ground the centre of mass sits at height ``d`` above it;
    rolling over a boundary edge at in-plane distance ``e`` from the projected
    centre of mass lifts it to ``sqrt(d^2 + e^2)``. The facet is stable iff the
    projection lies inside the facet polygon (every ``e > 0``).
    """
    verts = hull.vertices[hull.faces[facet].ravel()]
    d = float(normal @ (verts[0] - com))  # > 0: facet plane lies beyond the COM
    basis = np.linalg.svd(np.eye(3) - np.outer(normal, normal))[0][:, :2]
    pts = (verts - com) @ basis  # in-plane coordinates, COM projection at the origin
    hull2 = trimesh.convex.hull_points(pts) if len(pts) > 2 else pts
    ring = np.vstack([hull2, hull2[:1]])
    edges = np.diff(ring, axis=0)
    lengths = np.linalg.norm(edges, axis=1)
    keep = lengths > 1e-12
    # signed distance of the origin to each edge line, positive inside (CCW ring)
    signed = (edges[keep, 0] * (-ring[:-1][keep, 1]) - edges[keep, 1] * (-ring[:-1][keep, 0])) / (
        lengths[keep]
    )
    if np.sum(signed < 0) > np.sum(signed > 0):  # clockwise ring
        signed = -signed
    e = float(signed.min())
    if e <= 0:
        return float("-inf")
    return float(np.hypot(d, e) - d)


def resting_poses(
    mesh: trimesh.Trimesh, count: int = 3, center_mass: ArrayLike | None = None
) -> list[RestingPose]:
    """The ``count`` most stable resting poses of ``mesh``, selected by geometry.

    Every facet of the convex hull on which the centre of mass projects inside is
    a statically stable support; the facets are sorted by tipping energy barrier
    (largest first). For the shipped bottle the first three are upright and
    the two large flat sides, named ``upright``, ``front`` (resting on ``+y``)
    and ``back`` (resting on ``-y``), in that order.

    Args:
        mesh: watertight object mesh in its object frame.
        count: how many poses to return.
        center_mass: ``[3]``; defaults to the uniform-density centre of mass.

    Returns:
        ``count`` :class:`RestingPose` (fewer if the hull has fewer stable facets).
    """
    com = np.asarray(mesh.center_mass if center_mass is None else center_mass, dtype=np.float64)
    hull = mesh.convex_hull
    candidates = []
    for facet, normal, area in zip(hull.facets, hull.facets_normal, hull.facets_area, strict=True):
        barrier = _facet_barrier(hull, facet, normal, com)
        if np.isfinite(barrier):
            candidates.append((barrier, np.asarray(normal, dtype=np.float64), float(area)))
    candidates.sort(key=lambda c: -c[0])
    poses: list[RestingPose] = []
    for barrier, normal, area in candidates[:count]:
        quat = _min_rotation_to_down(normal)
        rot = roma.unitquat_to_rotmat(torch.from_numpy(quat)).numpy()
        height = float(-(hull.vertices @ rot.T)[:, 2].min())
        if abs(normal[2] + 1) < 1e-6:
            name = "upright"
        elif abs(abs(normal[1]) - 1) < 1e-6:
            name = "front" if normal[1] > 0 else "back"
        else:
            name = f"facet{len(poses)}"
        poses.append(RestingPose(name, normal, quat, height, barrier, area))
    order = {n: i for i, n in enumerate(POSE_NAMES)}
    poses.sort(key=lambda p: order.get(p.name, len(order)))
    return poses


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
        poses: resting poses from :func:`resting_poses`.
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
class BottleGeometry:
    """Everything the scene, the push sampler and the no-op check need about the bottle.

    Attributes:
        spec: the dimensions the mesh was generated from, and the mass.
        mesh_path: the mesh file (``data/objects/bottle.obj``).
        mesh: the watertight mesh (object frame), as stored in the file.
        hull_vertices: ``[V, 3]`` convex-hull vertices (object frame); PyBullet's
            collision shape and the FCL swept-volume check both use this hull.
        hull_faces: ``[F, 3]`` hull triangles.
        center_mass: ``[3]`` uniform-density centre of mass (object frame).
        inertia: ``[3]`` principal moments (kg m^2) about the centre of mass for
            ``spec.mass``; the hull of the bottle is symmetric enough that the
            principal axes are the object axes (products of inertia
            below 1 % of the moments).
        poses: the three dominant :class:`RestingPose` (upright, front, back).
    """

    spec: BottleSpec
    mesh_path: Path
    mesh: trimesh.Trimesh
    hull_vertices: NDArray[np.float64]
    hull_faces: NDArray[np.int64]
    center_mass: NDArray[np.float64]
    inertia: NDArray[np.float64]
    poses: tuple[RestingPose, ...]

    @classmethod
    def build(cls, spec: BottleSpec | None = None) -> BottleGeometry:
        """Load the shipped bottle mesh and derive the geometry (cached per spec).

        Raises:
            ValueError: if ``spec`` has other dimensions than the shipped mesh
                (only the mass may differ).
        """
        spec = spec or BottleSpec()
        if replace(spec, mass=BottleSpec.mass) != BottleSpec():
            raise ValueError(
                "the shipped bottle mesh has the default BottleSpec dimensions; write a mesh "
                "for others with python -m skillplan.skills.bottle_mesh OUT.obj"
            )
        return _geometry(spec)

    @property
    def digest(self) -> str:
        """:func:`~skillplan.skills.objects.mesh_identity` of the mesh file's content."""
        return mesh_identity(self.mesh)


@functools.lru_cache(maxsize=8)
def _geometry(spec: BottleSpec) -> BottleGeometry:
    path = shipped_object("bottle")
    mesh = load_mesh(path)
    hull = mesh.convex_hull
    com = np.asarray(mesh.center_mass, dtype=np.float64)
    inertia = np.diag(mesh.moment_inertia) * (spec.mass / mesh.mass)
    poses = tuple(resting_poses(mesh, 3, com))
    if tuple(p.name for p in poses) != POSE_NAMES:
        raise RuntimeError(f"bottle resting poses are {[p.name for p in poses]}, not {POSE_NAMES}")
    return BottleGeometry(
        spec=spec,
        mesh_path=path,
        mesh=mesh,
        hull_vertices=np.asarray(hull.vertices, dtype=np.float64),
        hull_faces=np.asarray(hull.faces, dtype=np.int64),
        center_mass=com,
        inertia=np.asarray(inertia, dtype=np.float64),
        poses=poses,
    )
