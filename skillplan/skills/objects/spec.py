"""An object as files, before its mesh is read: :class:`ObjectSpec` and :func:`load_object`
(the object TOML of :mod:`skillplan.skills.objects.files`, a mesh file or a shipped name).

Without NumPy or trimesh, so that ``skillplan collect --object`` refuses an unknown
name, a missing file or a bad object TOML before loading them; the mesh itself is
read by :mod:`skillplan.skills.objects.files`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skillplan._paths import OBJECTS_DIR
from skillplan._schema import Field, parse_table, read_toml, typed

__all__ = [
    "MAX_EXTENT",
    "MESH_SUFFIXES",
    "MIN_EXTENT",
    "SCALAR_KEYS",
    "ObjectSpec",
    "load_object",
    "mesh_file",
    "names_shipped_object",
    "shipped_object",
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


SCALAR_KEYS = ("mass", "density", "friction", "restitution", "scale", "pose_threshold")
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


def mesh_file(path: str | Path) -> Path:
    """``path`` if it is a file (:func:`~skillplan.skills.objects.files.load_mesh` reads it)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"mesh file {path} does not exist")
    return path


def _object_from_toml(path: Path) -> ObjectSpec:
    data = read_toml(path, "object")
    try:
        data = parse_table("", data, _OBJECT_SCHEMA)
        mesh = path.parent / data["mesh"]
        if mesh.suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f"mesh must be one of {', '.join(MESH_SUFFIXES)} files")
        mesh_file(mesh)
        values: dict[str, Any] = {k: data[k] for k in SCALAR_KEYS if k in data}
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
