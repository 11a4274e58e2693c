"""Furniture from a mesh file or a URDF: world geometry, compartments, box decomposition (App. E.1).

The paper assumes "object and environment meshes are given". A piece of furniture
is a mesh file (OBJ, STL, PLY or GLB, metres) or a URDF (its collision shapes,
:mod:`skillplan.skills.scenes.urdf`), placed in the world by a position, a yaw
and a scale, with compartments given as world boxes. Each use takes the geometry
it needs, all from the same triangles:

- goal generation tests the object's hull against the concave mesh itself with
  FCL (a BVH of its triangles; a URDF's primitives are convex solids);
- PyBullet collides with it as one static concave triangle mesh;
- the planner's penetration costs and the figures use its box decomposition
  (:mod:`skillplan.skills.scenes.voxel_boxes`).

A mesh need not be watertight: PyBullet's concave meshes and FCL's BVH test
triangles, not volumes; the decomposition fills what its surface encloses to
within a voxel. What is refused, in one line each: a missing, unreadable or empty
file, a size that suggests another unit than metres, more triangles than
PyBullet's static meshes hold, a compartment whose min corner is not below its max
corner, one that reaches outside the furniture's bounds, and one more than
:data:`MAX_SOLID_FRACTION` of which is the furniture's solid.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from skillplan._paths import FURNITURE_DIR
from skillplan.skills.objects.files import MESH_SUFFIXES, load_mesh
from skillplan.skills.scenes.boxes import Box
from skillplan.skills.scenes.urdf import urdf_parts
from skillplan.skills.scenes.voxel_boxes import box_decomposition, voxel_count

__all__ = [
    "DEFAULT_PITCH",
    "MAX_SOLID_FRACTION",
    "Furniture",
    "Placement",
    "furniture_file",
    "load_furniture",
]

DEFAULT_PITCH = 0.005
"""Voxel pitch (m) of the box decomposition. A face at a whole number of pitches from
the mesh's lower corner comes out 2.5 mm proud, any other face at most a voxel
diagonal (8.7 mm): a few times the 2 mm noise floor of the model's predicted
heights and below the 1 cm radius of the pusher, for 65 boxes on the shipped
bookcase (33 at 1 cm, 127 at 2.5 mm)."""

MAX_EXTENT = 10.0
"""Largest extent (m) of a piece of furniture (the scenes' room): a larger mesh is
almost always in millimetres (over 100 "m") or centimetres."""

MIN_EXTENT = 0.01
"""Smallest largest extent (m): a mesh smaller than this is in another unit than metres."""

MAX_TRIANGLES = 100_000
"""Triangles (and vertices) of a furniture mesh: PyBullet's static concave meshes hold
131072 vertices and 524288 indices."""

MAX_VOXELS = 20_000_000
"""Voxels of the decomposition's grid (a bool each, plus the fill's work arrays)."""

MAX_SOLID_FRACTION = 0.1
"""Most of a compartment's volume the furniture's solid may take (measured on its box
decomposition at the centres of a 20 x 20 x 20 lattice): a compartment is an opening,
and its corners given wrong by a board's width or more would put a board inside it."""


@dataclass(frozen=True)
class Placement:
    """Where the furniture's file goes: ``world = R_z(yaw) (scale p) + position``.

    Attributes:
        position: ``(x, y, z)`` of the file's origin in the world (m).
        yaw: about world ``z`` (radians).
        scale: on the file's coordinates (0.001 for a mesh in millimetres).
    """

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    scale: float = 1.0

    def matrix(self) -> NDArray[np.float64]:
        """The homogeneous transform ``[4, 4]`` of the placement."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        out = np.eye(4)
        out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) * self.scale
        out[:3, 3] = self.position
        return out


@dataclass(frozen=True, eq=False)
class Furniture:
    """A placed mesh or URDF with its compartments and box decomposition (world frame).

    Attributes:
        source: the mesh or URDF file.
        kind: ``"mesh"`` or ``"urdf"``.
        mesh: all of its triangles as one mesh.
        parts: ``(name, mesh)`` of each separately given part (a mesh file: one).
        compartments: the compartments' interiors.
        pitch: the decomposition's voxel pitch (m).
        boxes: the decomposition (:func:`~skillplan.skills.scenes.voxel_boxes.box_decomposition`).
    """

    source: Path
    kind: str
    mesh: trimesh.Trimesh
    parts: tuple[tuple[str, trimesh.Trimesh], ...]
    compartments: tuple[Box, ...]
    pitch: float
    boxes: tuple[Box, ...]

    def report(self) -> dict[str, Any]:
        """What it is, as JSON data."""
        return {
            "kind": self.kind,
            "file": str(self.source),
            "triangles": len(self.mesh.faces),
            "watertight": bool(self.mesh.is_watertight),
            "pitch": self.pitch,
            "boxes": len(self.boxes),
        }


def furniture_file(value: str, suffix: str, source: Path | None) -> Path:
    """The file a scene's ``mesh``/``urdf`` names: a shipped name (no ``/``, no suffix:
    ``data/furniture/NAME.obj`` or ``NAME.urdf``), or a path relative to the scene file."""
    if "/" not in value and not Path(value).suffix:
        path = FURNITURE_DIR / f"{value}{suffix}"
        if not path.is_file():
            known = sorted(p.name for p in FURNITURE_DIR.glob("*") if p.is_file())
            raise ValueError(f"unknown furniture {value!r}; shipped: {', '.join(known)}")
        return path
    return (source.parent if source is not None else Path()) / value


def load_furniture(
    kind: str,
    path: Path,
    placement: Placement,
    compartments: Sequence[tuple[ArrayLike, ArrayLike]],
    pitch: float = DEFAULT_PITCH,
) -> Furniture:
    """Read, place and check a mesh (``kind = "mesh"``) or URDF (``"urdf"``) file.

    Args:
        kind: what ``path`` is.
        path: the file.
        placement: where it goes.
        compartments: ``(min corner [3], max corner [3])`` of each compartment, world.
        pitch: the decomposition's voxel pitch (m).

    Raises:
        ValueError: one line (module docstring).
    """
    if kind == "urdf":
        if path.suffix.lower() != ".urdf":
            raise ValueError(f"urdf {path} is not a .urdf file")
        if not path.is_file():
            raise ValueError(f"urdf file {path} does not exist")
        parts = urdf_parts(path, placement.position, placement.yaw, placement.scale)
    else:
        if path.suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f"furniture mesh {path} is not one of {', '.join(MESH_SUFFIXES)}")
        raw = load_mesh(path, watertight=False)
        mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=False)
        mesh.apply_transform(placement.matrix())
        parts = [(path.stem, mesh)]
    joined = trimesh.util.concatenate([m for _, m in parts])
    assert isinstance(joined, trimesh.Trimesh)
    _check_size(path, joined, pitch)
    boxes = box_decomposition(joined, pitch, name=f"{path.stem}_")
    rooms = tuple(
        _compartment(path, i, lo, hi, joined, boxes) for i, (lo, hi) in enumerate(compartments)
    )
    return Furniture(path, kind, joined, tuple(parts), rooms, pitch, tuple(boxes))


def _check_size(path: Path, mesh: trimesh.Trimesh, pitch: float) -> None:
    """Refuse a mesh in another unit than metres, too many triangles, too many voxels."""
    extent = float(mesh.extents.max())
    if extent > MAX_EXTENT:
        hint = "millimetres" if extent > 100.0 else "centimetres"
        raise ValueError(
            f"furniture {path}: its largest extent is {extent:g} m, which suggests {hint}; "
            "give scale = 0.001 (mm), 0.01 (cm) or the right factor in [furniture]"
        )
    if extent < MIN_EXTENT:
        raise ValueError(
            f"furniture {path}: its largest extent is {extent:g} m, which suggests another "
            "unit than metres; give it in metres or set scale in [furniture]"
        )
    if max(len(mesh.faces), len(mesh.vertices)) > MAX_TRIANGLES:
        raise ValueError(
            f"furniture {path} has {len(mesh.faces)} triangles and {len(mesh.vertices)} "
            f"vertices, more than {MAX_TRIANGLES} (PyBullet's static meshes): simplify it"
        )
    voxels = voxel_count(mesh, pitch)
    if voxels > MAX_VOXELS:
        raise ValueError(
            f"furniture {path}: pitch {pitch:g} m needs {voxels} voxels (at most {MAX_VOXELS}); "
            "give a coarser pitch in [furniture]"
        )


def _compartment(
    path: Path, i: int, lo: ArrayLike, hi: ArrayLike, mesh: trimesh.Trimesh, boxes: list[Box]
) -> Box:
    """Compartment ``i`` as a box, checked against the furniture (module docstring)."""
    lower, upper = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    where = f"furniture {path}: compartment {i}"
    if not bool(np.all(lower < upper)):
        raise ValueError(
            f"{where}: its min corner {lower.tolist()} must be below its max corner "
            f"{upper.tolist()} on every axis"
        )
    b_lo, b_hi = mesh.bounds
    if bool(np.any(lower < b_lo - 1e-6) or np.any(upper > b_hi + 1e-6)):
        raise ValueError(
            f"{where} ({lower.tolist()} to {upper.tolist()}) reaches outside the furniture's "
            f"bounds ({np.round(b_lo, 4).tolist()} to {np.round(b_hi, 4).tolist()})"
        )
    room = Box.from_bounds(f"compartment{i}", lower, upper)
    n = 20
    t = (np.arange(n) + 0.5) / n
    grid = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    points = lower + grid * (upper - lower)  # [n^3, 3]
    solid = np.zeros(len(points), dtype=bool)
    for box in boxes:
        solid |= box.contains(points)
    fraction = float(solid.mean())
    if fraction > MAX_SOLID_FRACTION:
        raise ValueError(
            f"{where} ({lower.tolist()} to {upper.tolist()}) is {fraction:.0%} the furniture's "
            f"solid (at most {MAX_SOLID_FRACTION:.0%}): give the corners of an opening"
        )
    return room
