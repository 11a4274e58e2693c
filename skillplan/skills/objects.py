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
(``python -m skillplan.skills.bottle_mesh`` is the tool that wrote the bottle).
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from skillplan._paths import OBJECTS_DIR
from skillplan._schema import Field, parse_table, read_toml, typed
from skillplan.io import atomic_write_bytes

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

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb")
"""Mesh file types an object may be given as."""

DEFAULT_DENSITY = 1000.0
"""kg/m^3 when an object gives neither mass nor density (water; most plastics are within 30 %)."""

MAX_EXTENT = 1.0
"""Largest object extent (m) accepted: a fingertip pushes objects of a few centimetres to
tens of centimetres; a larger number is almost always a mesh in millimetres."""

MIN_EXTENT = 0.01
"""Smallest largest-extent (m) accepted: below the pusher's diameter (a mesh in kilometres?)."""


@dataclass(frozen=True)
class ObjectSpec:
    """An object: its mesh file and physical properties (module docstring for the TOML).

    Attributes:
        name: the file's stem (``bottle`` for the shipped bottle).
        mesh: the mesh file.
        mass: kg, or ``None`` for ``density`` times the volume.
        density: kg/m^3, used when ``mass`` is ``None``.
        friction, restitution: PyBullet lateral friction and restitution of the object.
        scale: factor on the mesh's coordinates.
        com: ``(x, y, z)`` centre of mass in the object frame, or ``None`` (uniform density).
        pose_threshold: drop probability below which a resting pose is ignored.
        poses: ``((name, (dx, dy, dz)), ...)`` named resting poses by their down direction.
        source: the file the object was read from (a TOML or the mesh), for messages.
    """

    name: str
    mesh: Path
    mass: float | None = None
    density: float = DEFAULT_DENSITY
    friction: float = 1.0
    restitution: float = 0.0
    scale: float = 1.0
    com: tuple[float, float, float] | None = None
    pose_threshold: float = 0.05
    poses: tuple[tuple[str, tuple[float, float, float]], ...] = ()
    source: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        where = f"object {self.name}"
        for key in ("density", "friction", "restitution", "scale", "pose_threshold"):
            value = getattr(self, key)
            if not (isinstance(value, float | int) and math.isfinite(value)):
                raise ValueError(f"{where}: {key} must be a finite number, got {value!r}")
        if self.mass is not None and not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"{where}: mass must be positive, got {self.mass!r}")
        if not (self.density > 0 and self.scale > 0 and self.friction >= 0):
            raise ValueError(f"{where}: density and scale must be positive, friction >= 0")
        if not 0 <= self.restitution <= 1:
            raise ValueError(f"{where}: restitution must lie in [0, 1], got {self.restitution}")
        if not 0 <= self.pose_threshold < 1:
            raise ValueError(f"{where}: pose_threshold must lie in [0, 1)")
        if self.com is not None and (
            len(self.com) != 3 or not all(math.isfinite(c) for c in self.com)
        ):
            raise ValueError(f"{where}: com must be 3 finite numbers, got {self.com!r}")
        for pose, down in self.poses:
            if len(down) != 3 or not all(math.isfinite(c) for c in down) or not any(down):
                raise ValueError(f"{where}: pose {pose!r} needs a non-zero direction [x, y, z]")

    def physics(self) -> dict[str, Any]:
        """The properties besides the mesh (recorded with its identity)."""
        return {
            "mass": self.mass,
            "density": self.density,
            "friction": self.friction,
            "restitution": self.restitution,
            "scale": self.scale,
            "com": None if self.com is None else list(self.com),
        }


def shipped_object(name: str) -> Path:
    """The file of the shipped object ``name``: ``data/objects/NAME.toml``, else ``NAME.obj``.

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    for suffix in (".toml", ".obj"):
        path = OBJECTS_DIR / f"{name}{suffix}"
        if path.is_file():
            return path
    known = ", ".join(sorted({p.stem for p in OBJECTS_DIR.iterdir() if p.suffix == ".toml"}))
    raise ValueError(f"unknown object {name!r}; shipped objects: {known}")


_SCALAR_KEYS = ("mass", "density", "friction", "restitution", "scale", "pose_threshold")
_OBJECT_SCHEMA = {
    "mesh": Field(str),
    "name": Field(str, required=False),
    "mass": Field(float, required=False, low=0.0, high=1e3),
    "density": Field(float, required=False, low=0.0, high=1e5),
    "friction": Field(float, required=False, low=0.0, high=10.0),
    "restitution": Field(float, required=False, low=0.0, high=1.0),
    "scale": Field(float, required=False, low=0.0, high=1e3),
    "com": Field(list, required=False, low=-MAX_EXTENT, high=MAX_EXTENT, length=3),
    "pose_threshold": Field(float, required=False, low=0.0, high=1.0),
    "poses": Field(dict, required=False),
}
_DOWN = Field(list, low=-1e6, high=1e6, length=3)


def _object_from_toml(path: Path) -> ObjectSpec:
    data = read_toml(path, "object")
    try:
        data = parse_table("", data, _OBJECT_SCHEMA)
        mesh = path.parent / data["mesh"]
        if mesh.suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f"mesh must be one of {', '.join(MESH_SUFFIXES)} files")
        values: dict[str, Any] = {k: data[k] for k in _SCALAR_KEYS if k in data}
        if "com" in data:
            values["com"] = tuple(data["com"])
        values["poses"] = tuple(
            (name, tuple(typed(f"[poses] {name}", down, _DOWN)))
            for name, down in data.get("poses", {}).items()
        )
        return ObjectSpec(name=data.get("name", path.stem), mesh=mesh, source=path, **values)
    except ValueError as err:
        raise ValueError(f"object {path}: {err}") from err


def names_shipped_object(text: str) -> bool:
    """Whether ``text`` names a shipped object rather than a file: no ``/``, no mesh or
    TOML suffix (the rule of ``--object`` and of a scene's ``mesh``)."""
    return "/" not in text and Path(text).suffix.lower() not in (*MESH_SUFFIXES, ".toml")


def load_object(source: str | Path) -> ObjectSpec:
    """An object from a mesh file, an object TOML or a shipped object's name.

    Raises:
        ValueError: one line naming the file: a missing file, an unknown name or
            suffix, TOML errors, wrong types or values.
    """
    if names_shipped_object(str(source)):
        return load_object(shipped_object(str(source)))
    path = Path(source)
    suffix = path.suffix.lower()
    if path.is_dir():
        raise ValueError(f"object {path} is a directory, not a mesh or object TOML file")
    if not path.is_file():
        raise ValueError(f"object file {path} does not exist")
    if suffix == ".toml":
        return _object_from_toml(path)
    if suffix not in MESH_SUFFIXES:
        raise ValueError(
            f"object {path}: give a mesh ({', '.join(MESH_SUFFIXES)}) or an object TOML"
        )
    return ObjectSpec(name=path.stem, mesh=path, source=path)


def load_mesh(path: str | Path, *, watertight: bool = True) -> trimesh.Trimesh:
    """Load a triangle mesh from ``path`` exactly as stored (no processing).

    Raises:
        ValueError: one line naming the file if it cannot be read, holds no
            triangles, or (with ``watertight``) is not watertight.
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
    lines += [f"{key} = {getattr(spec, key)!r}" for key in _SCALAR_KEYS if key != "mass"]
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
