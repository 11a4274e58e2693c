"""Scenes whose furniture is a mesh or a URDF (``[furniture]``), with compartments as boxes.

The scene file is a cabinet scene's (:mod:`skillplan.skills.scenes.cabinet`) with a
``[furniture]`` table in place of ``[cabinet]`` (lengths in metres, world frame)::

    [furniture]
    mesh = "bookcase"        # a shipped name (data/furniture/NAME.obj) or a mesh file
                             # (OBJ, STL, PLY, GLB) relative to the scene file; or
    # urdf = "thing.urdf"    # a URDF (its collision shapes; data/furniture/NAME.urdf)
    position = [0.74, 0.0, 0.0]   # optional: the file's origin in the world (default 0)
    yaw_deg = 0.0            # optional: about world z (default 0)
    scale = 1.0              # optional: on the file's coordinates (0.001 for millimetres)
    pitch = 0.005            # optional: voxel pitch of the planner's box decomposition
    compartments = [         # each compartment's interior, world frame; [goal]
        { min = [0.74, -0.25, 0.0], max = [1.14, 0.25, 0.33] },   # compartment = i
        { min = [0.75, -0.25, 0.35], max = [1.10, 0.25, 0.66] },  # indexes them
    ]

A compartment's min ``z`` is the floor its goal poses rest on (the counter,
``z = 0``, or a shelf's top face). Goal generation rejects samples whose hull
collides with the furniture's triangles (FCL) and keeps those inside the
compartment's box (App. E.1); PyBullet collides with the same triangles as one
static concave mesh (:mod:`skillplan.skills.scenes.furniture`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from skillplan._schema import Field, parse_table
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.scenes.base import ROOM, SceneBase
from skillplan.skills.scenes.boxes import Box, Obstacles, hull_points
from skillplan.skills.scenes.furniture import (
    DEFAULT_PITCH,
    Furniture,
    Placement,
    furniture_file,
    load_furniture,
)
from skillplan.skills.scenes.goals import SUPPORT_GAP, BoardCollisionChecker

__all__ = ["FURNITURE_TABLE", "FurnitureScene", "furniture_scene"]

FURNITURE_TABLE = "furniture"
"""The scene file's table for mesh or URDF furniture."""

MAX_COMPARTMENTS = 100
"""Compartments a piece of furniture may list (each is checked against its boxes at load)."""

_SCHEMA: dict[str, Field] = {
    "mesh": Field(str, required=False),
    "urdf": Field(str, required=False),
    "position": Field(list, required=False, low=-ROOM, high=ROOM, length=3),
    "yaw_deg": Field(float, required=False, low=-360.0, high=360.0),
    "scale": Field(float, required=False, low=1e-6, high=1e3),
    "pitch": Field(float, required=False, low=0.001, high=0.05),
}
_CORNERS: dict[str, Field] = {
    "min": Field(list, low=-ROOM, high=ROOM, length=3),
    "max": Field(list, low=-ROOM, high=ROOM, length=3),
}


@dataclass(frozen=True, eq=False, kw_only=True)
class FurnitureScene(SceneBase):
    """A counter, mesh or URDF furniture, the object and its initial belief, the goal settings.

    Build one with :func:`~skillplan.skills.scenes.cabinet.load_scene`.
    """

    furniture: Furniture

    @property
    def num_compartments(self) -> int:
        return len(self.furniture.compartments)

    def compartment(self, index: int | None = None) -> Box:
        """The box given for compartment ``index`` (default: the goal's)."""
        i = self.goal_compartment if index is None else index
        n = self.num_compartments
        if not 0 <= i < n:
            raise ValueError(f"compartment {i} is out of range 0..{n - 1}")
        return self.furniture.compartments[i]

    def boxes(self) -> list[Box]:
        """The box decomposition of the furniture's solid."""
        return list(self.furniture.boxes)

    def collision_parts(self) -> list[tuple[str, trimesh.Trimesh]]:
        """The furniture's triangles: the mesh file, or each of a URDF's collision shapes."""
        return list(self.furniture.parts)

    def obstacles(self) -> Obstacles:
        """The furniture's triangles as one static concave mesh."""
        mesh = self.furniture.mesh
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        return Obstacles(meshes=((vertices, np.asarray(mesh.faces, dtype=np.int64)),))

    def meshes(self) -> trimesh.Trimesh:
        return self.furniture.mesh

    def furniture_report(self) -> dict[str, Any]:
        return self.furniture.report()

    def check_object(self, geometry: ObjectGeometry) -> None:
        """Raise ``ValueError`` if the object never fits the goal compartment
        (:meth:`~skillplan.skills.scenes.base.SceneBase.check_fit`) or its initial hull
        collides with the furniture (the goals' FCL test)."""
        self.check_fit(geometry)
        pose = self.initial_pose(geometry)
        lifted = pose + np.r_[0.0, 0.0, SUPPORT_GAP, 0.0, 0.0, 0.0, 0.0]
        hit, _ = BoardCollisionChecker(self, geometry).collides(lifted[None])
        if bool(hit[0]):
            pts = hull_points(pose, geometry)
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            raise ValueError(
                f"the furniture {self.furniture.source.name} collides with the object's initial "
                f"pose (x in [{lo[0]:.3f}, {hi[0]:.3f}], y in [{lo[1]:.3f}, {hi[1]:.3f}])"
            )


def furniture_scene(table: Any, common: dict[str, Any], source: Path | None) -> FurnitureScene:
    """A :class:`FurnitureScene` from the scene file's ``[furniture]`` table (module docstring)
    and the other tables' fields (:func:`~skillplan.skills.scenes.base.common_fields`)."""
    if not isinstance(table, dict):
        raise ValueError(f"[furniture] must be a table, got {type(table).__name__}")
    rest = {k: v for k, v in table.items() if k != "compartments"}
    if "compartments" not in table:
        raise ValueError("missing [furniture] keys ['compartments']")
    f = parse_table("[furniture]", rest, _SCHEMA)
    if ("mesh" in f) == ("urdf" in f):
        raise ValueError("[furniture] needs one of mesh or urdf")
    kind = "mesh" if "mesh" in f else "urdf"
    path = furniture_file(f[kind], ".obj" if kind == "mesh" else ".urdf", source)
    position = f.get("position", [0.0, 0.0, 0.0])
    placement = Placement(
        (position[0], position[1], position[2]),
        float(np.deg2rad(f.get("yaw_deg", 0.0))),
        f.get("scale", 1.0),
    )
    corners = _compartments(table["compartments"])
    furniture = load_furniture(kind, path, placement, corners, f.get("pitch", DEFAULT_PITCH))
    return FurnitureScene(**common, furniture=furniture)


def _compartments(value: Any) -> list[tuple[list[float], list[float]]]:
    """``[(min, max), ...]`` from ``compartments = [{min = [...], max = [...]}, ...]``."""
    if not isinstance(value, list) or not value or len(value) > MAX_COMPARTMENTS:
        raise ValueError(
            f"[furniture] compartments must be a list of 1 to {MAX_COMPARTMENTS} tables "
            "{min = [x, y, z], max = [x, y, z]}"
        )
    out = []
    for i, entry in enumerate(value):
        c = parse_table(f"[furniture] compartments[{i}]", entry, _CORNERS)
        out.append((c["min"], c["max"]))
    return out
