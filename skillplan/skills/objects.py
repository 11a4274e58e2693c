"""Object meshes as data: loading a mesh file, its identity, and the shipped objects.

An object is a mesh file in metres, in its object frame. What the pipeline knows
of an object (the collector's manifest, the model card, the planner's check) is
its *identity*: the sha256 of the file's canonical content, the float64 vertices
and int64 faces as loaded without processing. The identity depends on the numbers
in the file only, not on its formatting or on the library that wrote it, and no
run-time path regenerates a shipped mesh: the files under ``data/objects/`` are the
objects (``python -m skillplan.skills.bottle_mesh`` is the tool that wrote the bottle).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import trimesh

from skillplan._paths import OBJECTS_DIR
from skillplan.io import atomic_write_bytes

__all__ = ["load_mesh", "mesh_identity", "shipped_object", "write_exact_obj"]


def shipped_object(name: str) -> Path:
    """Path of the shipped object ``name`` (``data/objects/NAME.obj``).

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    path = OBJECTS_DIR / f"{name}.obj"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in OBJECTS_DIR.glob("*.obj")))
        raise ValueError(f"unknown object {name!r}; shipped objects: {known}")
    return path


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Load a watertight triangle mesh from ``path`` exactly as stored (no processing).

    Raises:
        ValueError: one line naming the file if it cannot be read, holds no
            triangles, or is not watertight.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"mesh file {path} does not exist")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ValueError(f"mesh file {path} cannot be read: {err}") from err
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {path} holds no triangles")
    if not mesh.is_watertight:
        raise ValueError(f"mesh file {path} is not watertight")
    return mesh


def mesh_identity(mesh: trimesh.Trimesh) -> str:
    """sha256 of the float64 vertices ``[V, 3]`` and int64 faces ``[F, 3]`` (little-endian)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    return h.hexdigest()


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
