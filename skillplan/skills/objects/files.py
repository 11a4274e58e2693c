"""Objects as files: a mesh in metres, optional physical properties, and its identity.

An object is a mesh file (OBJ, STL, PLY or GLB, in metres, in its object frame) or
an *object TOML* naming one, with optional physical properties::

    mesh = "bottle.obj"        # relative to the TOML file
    name = "bottle"            # default: the TOML file's stem
    mass = 0.5                 # kg; or density (kg/m^3); default density 1000
    friction = 1.0             # PyBullet lateral friction of the object (default 1.0:
                               # the counter's and pusher's randomised coefficients
                               # are then the contact coefficients)
    restitution = 0.0          # default 0
    scale = 1.0                # multiplies the mesh's coordinates (0.001 for mm)
    com = [0.0, 0.0, 0.1]      # centre of mass, object frame (default: uniform density)
    pose_threshold = 0.05      # resting poses with a lower drop probability are ignored
    [poses]                    # optional names for resting poses, in this order:
    upright = [0.0, 0.0, -1.0] # the object-frame direction that points down

What the pipeline knows of an object (the collector's manifest, the model card,
the planner's check) is its *identity*: the sha256 of the mesh file's canonical
content, the float64 vertices and int64 faces as loaded without processing, with
the physical properties beside it. The identity depends on the numbers in the file
only, not on its formatting or on the library that wrote it, and no run-time path
regenerates a shipped mesh: the files under ``data/objects/`` are the objects
(``python -m skillplan.skills.objects.bottle_mesh`` is the tool that wrote the bottle).

The object as files (:class:`ObjectSpec`, :func:`load_object`) is
:mod:`skillplan.skills.objects.spec`, re-exported here; this module reads meshes.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import trimesh

from skillplan.io import atomic_write_bytes
from skillplan.skills.objects.spec import (
    MAX_EXTENT,
    MESH_SUFFIXES,
    MIN_EXTENT,
    SCALAR_KEYS,
    ObjectSpec,
    load_object,
    mesh_file,
    names_shipped_object,
    shipped_object,
)

__all__ = [
    "MESH_SUFFIXES",
    "ObjectSpec",
    "load_mesh",
    "load_object",
    "mesh_identity",
    "names_shipped_object",
    "object_mesh",
    "shipped_object",
    "write_exact_obj",
    "write_object_toml",
]


def load_mesh(path: str | Path, *, watertight: bool = True) -> trimesh.Trimesh:
    """Load a triangle mesh from ``path`` exactly as stored (no processing).

    Raises:
        ValueError: one line naming the file if it cannot be read, holds no
            triangles, or (with ``watertight``) is not watertight.
    """
    path = mesh_file(path)
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ValueError(f"mesh file {path} cannot be read: {err}") from err
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {path} holds no triangles")
    if watertight and not mesh.is_watertight:
        raise ValueError(f"mesh file {path} is not watertight")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError(f"mesh file {path} has non-finite vertex coordinates")
    return mesh


def object_mesh(spec: ObjectSpec, mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The object's mesh in metres (``spec.scale`` applied to ``mesh``, its file's mesh as
    :func:`load_mesh` reads it), watertight.

    A mesh that is not watertight is replaced by its convex hull, with a warning:
    the simulator collides the object as its convex hull anyway, and the hull gives
    the volume and the uniform-density centre of mass (of the hull, not of a concave
    shape: give ``com`` in an object TOML where that matters).

    Raises:
        ValueError: a size that suggests another unit than metres, or no volume.
    """
    if spec.scale != 1.0:
        mesh = trimesh.Trimesh(mesh.vertices * spec.scale, mesh.faces, process=False)
    extent = float(mesh.extents.max())
    if extent > MAX_EXTENT:
        hint = "millimetres" if extent > 100 * MAX_EXTENT else "another unit than metres"
        raise ValueError(
            f"mesh file {spec.mesh}: its largest extent is {extent:g} m, which suggests "
            f"{hint}; give scale = 0.001 (mm) or the right factor in an object TOML"
        )
    if extent < MIN_EXTENT:
        raise ValueError(
            f"mesh file {spec.mesh}: its largest extent is {extent:g} m, smaller than the "
            "pusher; give the mesh in metres (or scale in an object TOML)"
        )
    if not mesh.is_watertight:
        warnings.warn(
            f"mesh file {spec.mesh} is not watertight: its convex hull is used",
            stacklevel=2,
        )
        hull = mesh.convex_hull
        mesh = trimesh.Trimesh(hull.vertices, hull.faces, process=False)
    if mesh.volume <= 0:
        raise ValueError(f"mesh file {spec.mesh}: the mesh encloses no volume (inverted faces?)")
    return mesh


def mesh_identity(mesh: trimesh.Trimesh) -> str:
    """sha256 of the float64 vertices ``[V, 3]`` and int64 faces ``[F, 3]`` (little-endian)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    return h.hexdigest()


def write_object_toml(spec: ObjectSpec, path: str | Path, mesh: str) -> Path:
    """Write ``spec`` as an object TOML naming ``mesh`` (relative to ``path``), atomically.

    Numbers are written as the shortest decimals that read back to the same floats, so
    :func:`load_object` returns the same properties.
    """
    lines = [f"name = {json.dumps(spec.name)}", f"mesh = {json.dumps(mesh)}"]
    if spec.mass is not None:
        lines.append(f"mass = {spec.mass!r}")
    lines += [f"{key} = {getattr(spec, key)!r}" for key in SCALAR_KEYS if key != "mass"]
    if spec.com is not None:
        lines.append(f"com = [{', '.join(repr(float(c)) for c in spec.com)}]")
    if spec.poses:
        lines.append("[poses]")
        lines += [
            f"{json.dumps(name)} = [{', '.join(repr(float(c)) for c in down)}]"
            for name, down in spec.poses
        ]
    return atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())


def write_exact_obj(mesh: trimesh.Trimesh, path: str | Path, header: str) -> Path:
    """Write ``mesh`` as an OBJ whose numbers read back bit-identically (atomic).

    Each coordinate is written as the shortest decimal that parses back to the same
    float64 (Python's ``repr``), so :func:`load_mesh` returns the same arrays and
    :func:`mesh_identity` the same hash.
    """
    lines = [f"# {line}" for line in header.splitlines()]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(mesh.vertices, dtype=float).tolist()]
    lines += [f"f {a} {b} {c}" for a, b, c in (np.asarray(mesh.faces) + 1).tolist()]
    return atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())
