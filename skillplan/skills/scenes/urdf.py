"""A URDF's collision geometry as world triangle meshes, read back through PyBullet.

The URDF is loaded into a ``DIRECT`` client with a fixed base at the scene's
placement, every joint at its zero position; each link's collision shapes
(``getCollisionShapeData``: boxes, spheres, cylinders, capsules, meshes) are
triangulated and moved to the world by the link's inertial frame (where PyBullet
puts its collision frames) and the shape's local frame. PyBullet does the URDF's
kinematics; nothing else parses it, besides a first look (:func:`check_urdf`)
that names what PyBullet only prints: broken XML and missing mesh files.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from skillplan.skills.objects.files import load_mesh
from skillplan.skills.scenes.boxes import quat_matrices
from skillplan.skills.sim.bullet import pb, quiet

__all__ = ["URDF_MESH_SUFFIXES", "check_urdf", "urdf_parts"]

URDF_MESH_SUFFIXES = (".obj", ".stl")
"""Mesh files a URDF's collision shapes may name (those PyBullet's URDF loader reads)."""

_SECTIONS = 32  # polygon sides of a cylinder or capsule; spheres: an icosphere of 320 faces


def check_urdf(path: Path) -> None:
    """Refuse, in one line, a URDF that is not XML, has no collision geometry or names a
    collision mesh that is not an OBJ or STL file beside it (``package://`` is not resolved)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise ValueError(f"urdf {path} is not valid XML: {err}") from None
    except OSError as err:
        raise ValueError(f"urdf {path} cannot be read: {err.strerror}") from None
    if root.tag != "robot":
        raise ValueError(f"urdf {path}: its root element is <{root.tag}>, not <robot>")
    collisions = root.findall("link/collision")
    if not collisions:
        raise ValueError(f"urdf {path} has no <collision> geometry")
    for mesh in root.findall("link/collision/geometry/mesh"):
        name = mesh.get("filename", "")
        if name.startswith("package://"):
            raise ValueError(
                f"urdf {path}: mesh {name!r}: package:// paths are not resolved; give the "
                "mesh's path relative to the URDF"
            )
        file = path.parent / name.removeprefix("file://")
        if file.suffix.lower() not in URDF_MESH_SUFFIXES:
            raise ValueError(f"urdf {path}: mesh {name!r} is not an OBJ or STL file")
        if not file.is_file():
            raise ValueError(f"urdf {path}: collision mesh {name!r} does not exist ({file})")


def urdf_parts(
    path: Path, position: ArrayLike, yaw: float, scale: float
) -> list[tuple[str, trimesh.Trimesh]]:
    """The collision shapes of the URDF at ``path`` as world meshes, named ``link/index``.

    Args:
        path: the URDF file.
        position: ``[3]`` world position of its base link's frame.
        yaw: rotation of the base about world ``z`` (radians).
        scale: PyBullet's ``globalScaling``.

    Raises:
        ValueError: one line (:func:`check_urdf`, or PyBullet cannot load it).
    """
    check_urdf(path)
    with quiet():
        c = pb.connect(pb.DIRECT)
    try:
        try:
            with quiet():
                body = pb.loadURDF(
                    str(path),
                    basePosition=np.asarray(position, dtype=np.float64).tolist(),
                    baseOrientation=[0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))],
                    useFixedBase=True,
                    globalScaling=float(scale),
                    flags=pb.URDF_USE_IMPLICIT_CYLINDER,
                    physicsClientId=c,
                )
        except pb.error:
            raise ValueError(f"urdf {path}: PyBullet cannot load it") from None
        names = {-1: pb.getBodyInfo(body, physicsClientId=c)[0].decode()}
        for j in range(pb.getNumJoints(body, physicsClientId=c)):
            names[j] = pb.getJointInfo(body, j, physicsClientId=c)[12].decode()
        parts = []
        for link, name in names.items():
            if link < 0:
                frame = pb.getBasePositionAndOrientation(body, physicsClientId=c)
            else:
                frame = pb.getLinkState(body, link, physicsClientId=c)[:2]  # inertial frame
            for i, shape in enumerate(pb.getCollisionShapeData(body, link, physicsClientId=c)):
                pos, orn = pb.multiplyTransforms(*frame, shape[5], shape[6])
                mesh = _shape_mesh(path, name, shape[2], shape[3], shape[4])
                mesh.apply_transform(_matrix(pos, orn))
                parts.append((f"{name}/{i}", mesh))
        return parts
    finally:
        pb.disconnect(physicsClientId=c)


def _matrix(position: ArrayLike, quaternion: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous transform ``[4, 4]`` of a position ``[3]`` and an xyzw quaternion ``[4]``."""
    out = np.eye(4)
    out[:3, :3] = quat_matrices(np.asarray(quaternion, dtype=np.float64))
    out[:3, 3] = position
    return out


def _shape_mesh(
    path: Path, link: str, kind: int, dims: tuple[float, ...], file: bytes
) -> trimesh.Trimesh:
    """One collision shape in its own frame (PyBullet's ``dimensions`` for each ``kind``)."""
    if kind == pb.GEOM_BOX:  # dims: the full extents
        return trimesh.creation.box(extents=dims)
    if kind == pb.GEOM_SPHERE:  # dims[0]: the radius
        return trimesh.creation.icosphere(subdivisions=2, radius=dims[0])
    if kind == pb.GEOM_CYLINDER:  # dims: length, radius
        return trimesh.creation.cylinder(radius=dims[1], height=dims[0], sections=_SECTIONS)
    if kind == pb.GEOM_CAPSULE:
        return trimesh.creation.capsule(height=dims[0], radius=dims[1], count=[_SECTIONS] * 2)
    if kind == pb.GEOM_MESH:  # dims: the mesh's scale, file: as the URDF names it
        mesh = load_mesh(path.parent / file.decode().removeprefix("file://"), watertight=False)
        return trimesh.Trimesh(mesh.vertices * np.asarray(dims), mesh.faces, process=False)
    raise ValueError(f"urdf {path}: link {link!r} has a collision shape of PyBullet type {kind}")
