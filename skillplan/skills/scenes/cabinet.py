"""Scene files, and the parametric cabinet (Sec. 8.5, App. E.1): boards, compartments, TOML.

A scene's furniture is either this parametric cabinet (``[cabinet]``, the short way
to write a box cabinet) or a mesh or URDF with its compartments given as boxes
(``[furniture]``, :mod:`skillplan.skills.scenes.furniture_scene`); a scene has exactly one
of the two tables. Every other table is the same for both (:mod:`skillplan.skills.scenes.base`).

The counter is the plane ``z = 0``. A cabinet stands on it beyond the bottle with
its open front facing ``-x``: two side walls, a back wall, a top board and shelf
boards, every one an axis-aligned box (no yaw). The lowest compartment has no
bottom board, its floor is the counter, so a pushed bottle can slide in.

Scene file (``data/scenes/NAME.toml``; every key below is required unless marked
optional, unknown keys and tables are errors; lengths in metres)::

    name = "cabinet-tall"
    description = "..."
    [object]                 # the object and its initial belief
    mesh = "bottle"          # optional: a shipped object's name (default "bottle"), or a
                             # mesh file or object TOML, relative to the scene file
    resting = "upright"      # the named resting pose (the bottle's: upright | front | back)
    # down = [0.0, 1.0, 0.0] # or: the object-frame direction pointing down (the nearest
                             # resting pose); give resting or down
    position = [0.66, 0.0]   # world x, y of the object's centre of mass
    yaw_deg = 0.0            # about world z, on top of the resting orientation
    position_std = 0.005     # m, per axis
    yaw_std_deg = 2.0
    [cabinet]
    opening_x = 0.78         # x of the open front (the interior starts here)
    center_y = 0.0           # y of the interior's centre
    width = 0.50             # interior extent in y
    depth = 0.36             # interior extent in x
    height = 0.62            # interior height (counter to the top board's underside)
    board = 0.02             # thickness of walls, shelves and top
    shelves = [0.33]         # lower faces of the shelf boards above the counter, increasing
    [goal]
    compartment = 0          # 0 = counter-level (between the counter and the first shelf)
    samples = 3000           # perturbed samples per stable pose
    position_std = [0.08, 0.12]   # planar perturbation std (x, y) about the floor centre
    yaw_deg = 0.0            # optional: mean yaw of the perturbations (default: the
                             # object's yaw_deg, i.e. oriented as the object stands now)
    yaw_std_deg = 40.0
    seed = 0
    min_samples = 50         # optional: a pose needs this many kept samples for a component
    height_std = 0.001       # optional: floor on the fitted position std (the samples'
                             # height is exact), added in quadrature
    tilt_std_deg = 1.0       # optional: floor on the fitted orientation spread (the
                             # samples are never tilted)

Positions of the object are those of its centre of mass (the construction of the
push collector, :func:`skillplan.skills.sim.sampling.place_object`); poses ``[..., 7]`` are
those of the object frame (origin at the bottle's bottom centre), quaternion xyzw.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from skillplan._paths import SCENES_DIR, scene_file
from skillplan._schema import Field, parse_table, read_toml
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.scenes.base import COMMON_SCHEMA, ROOM, SceneBase, common_fields
from skillplan.skills.scenes.boxes import Box, Obstacles, hull_points, quat_matrices
from skillplan.skills.scenes.furniture_scene import FURNITURE_TABLE, furniture_scene

__all__ = [
    "Box",
    "CabinetScene",
    "hull_points",
    "list_scenes",
    "load_scene",
    "quat_matrices",
    "scene_from_dict",
]


@dataclass(frozen=True, eq=False, kw_only=True)
class CabinetScene(SceneBase):
    """A counter, a cabinet with shelves, the object and its initial belief, the goal settings.

    Build one with :func:`load_scene`, which also checks it against the object.
    The cabinet's fields are the ``[cabinet]`` table (module docstring); the
    object's and the goal's are those of :class:`~skillplan.skills.scenes.base.SceneBase`.
    """

    furniture_word = "cabinet"

    opening_x: float
    center_y: float
    width: float
    depth: float
    height: float
    board: float
    shelves: tuple[float, ...]

    def __post_init__(self) -> None:
        sizes = {"width": self.width, "depth": self.depth, "height": self.height}
        sizes |= {"board": self.board}
        for key, value in sizes.items():
            if not value > 0:
                raise ValueError(f"{key} must be positive, got {value}")
        self._check_shelves()
        super().__post_init__()

    def _check_shelves(self) -> None:
        b = self.board
        for s in self.shelves:
            if s <= 0:
                raise ValueError(f"floating shelf at {s:g} m: at or below the counter")
            if s >= self.height:
                raise ValueError(
                    f"floating shelf at {s:g} m: at or above the top board "
                    f"(interior height {self.height:g} m)"
                )
            if s + b > self.height:
                raise ValueError(
                    f"shelf at {s:g} m overlaps the top board "
                    f"(its upper face {s + b:g} m > interior height {self.height:g} m)"
                )
        for lo, hi in zip(self.shelves, self.shelves[1:], strict=False):
            if hi <= lo:
                raise ValueError(f"shelves must be listed in increasing order, got {self.shelves}")
            if hi - lo < b:
                raise ValueError(
                    f"shelves at {lo:g} and {hi:g} m overlap (spacing {hi - lo:g} m "
                    f"< board thickness {b:g} m)"
                )

    # -- geometry -------------------------------------------------------------------------

    @property
    def interior(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper corners ``[3]`` of the whole interior (counter to the top board)."""
        lo = np.array([self.opening_x, self.center_y - self.width / 2, 0.0])
        hi = np.array([self.opening_x + self.depth, self.center_y + self.width / 2, self.height])
        return lo, hi

    @property
    def outer(self) -> Box:
        """The cabinet's bounding box (all boards)."""
        lo, hi = self.interior
        b = self.board
        return Box.from_bounds("cabinet", lo - np.array([0.0, b, 0.0]), hi + b)

    def boards(self) -> list[Box]:
        """Every solid board: side walls, back, top, shelves (they touch, never overlap)."""
        (x0, y0, _), (x1, y1, h) = self.interior
        b = self.board
        out = [
            Box.from_bounds("wall_left", [x0, y0 - b, 0.0], [x1 + b, y0, h]),
            Box.from_bounds("wall_right", [x0, y1, 0.0], [x1 + b, y1 + b, h]),
            Box.from_bounds("back", [x1, y0, 0.0], [x1 + b, y1, h]),
            Box.from_bounds("top", [x0, y0 - b, h], [x1 + b, y1 + b, h + b]),
        ]
        for i, s in enumerate(self.shelves):
            out.append(Box.from_bounds(f"shelf{i}", [x0, y0, s], [x1, y1, s + b]))
        return out

    def compartment(self, index: int | None = None) -> Box:
        """Interior volume of compartment ``index`` (default: the goal's).

        Floor: the counter (index 0) or the top face of the shelf below; ceiling: the
        underside of the next shelf or of the top board; sides: the walls' inner faces;
        front: ``opening_x``.
        """
        i = self.goal_compartment if index is None else index
        n = len(self.shelves) + 1
        if not 0 <= i < n:
            raise ValueError(f"compartment {i} is out of range 0..{n - 1}")
        floors = (0.0, *(s + self.board for s in self.shelves))
        ceilings = (*self.shelves, self.height)
        (x0, y0, _), (x1, y1, _) = self.interior
        return Box.from_bounds(f"compartment{i}", [x0, y0, floors[i]], [x1, y1, ceilings[i]])

    @property
    def num_compartments(self) -> int:
        return len(self.shelves) + 1

    def boxes(self) -> list[Box]:
        """The boards (:meth:`boards`): the planner's boxes are exactly the cabinet."""
        return self.boards()

    def collision_parts(self) -> list[tuple[str, trimesh.Trimesh]]:
        """Every board as a box mesh (FCL tests convex meshes as solids)."""
        return [(b.name, b.mesh()) for b in self.boards()]

    def obstacles(self) -> Obstacles:
        """The boards as PyBullet boxes."""
        return Obstacles(boxes=tuple((b.center, b.half_extents) for b in self.boards()))

    def meshes(self) -> trimesh.Trimesh:
        """All boards as one mesh (world coordinates), for Rerun and figures."""
        mesh = trimesh.util.concatenate([b.mesh() for b in self.boards()])
        assert isinstance(mesh, trimesh.Trimesh)
        return mesh

    def furniture_report(self) -> dict[str, Any]:
        return {"kind": "cabinet", "boxes": len(self.boards())}

    def check_object(self, geometry: ObjectGeometry) -> None:
        """Raise ``ValueError`` if the object cannot start where it does or never fits.

        The object must fit the goal compartment in at least one resting pose
        (:meth:`~skillplan.skills.scenes.base.SceneBase.check_fit`), and its initial
        hull (its bounding box) must stay clear of the cabinet's bounding box, in
        front of its open front.
        """
        self.check_fit(geometry)
        pts = hull_points(self.initial_pose(geometry), geometry)  # [V, 3]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        cab = self.outer
        if bool(np.all(hi > cab.lower) and np.all(lo < cab.upper)):
            raise ValueError(
                f"the cabinet (x >= {cab.lower[0]:g}, y in [{cab.lower[1]:g}, {cab.upper[1]:g}]) "
                f"overlaps the object's initial pose (x in [{lo[0]:.3f}, {hi[0]:.3f}], "
                f"y in [{lo[1]:.3f}, {hi[1]:.3f}])"
            )
        if hi[0] >= self.opening_x:
            raise ValueError(
                f"the object starts beside or behind the cabinet (its x reaches {hi[0]:.3f} m, "
                f"the open front is at opening_x = {self.opening_x:g} m): pushes go in through "
                "the front, so it must start in front of it"
            )


# -- TOML -------------------------------------------------------------------------------

_LENGTH = Field(float, high=ROOM)  # positivity: CabinetScene
_COORD = Field(float, low=-ROOM, high=ROOM)
_CABINET: dict[str, Field] = {
    "opening_x": _COORD,
    "center_y": _COORD,
    "width": _LENGTH,
    "depth": _LENGTH,
    "height": _LENGTH,
    "board": Field(float, high=0.5),
    "shelves": Field(list, low=-ROOM, high=ROOM),
}


def _parse(data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Check the common tables' keys, types and ranges; ``{table: {key: value}}``.

    The furniture's table (``[cabinet]`` or ``[furniture]``) is left to its parser.
    """
    tables = {k for k in COMMON_SCHEMA if k} | {"cabinet", FURNITURE_TABLE}
    top = {k: v for k, v in data.items() if k not in tables}
    out: dict[str, dict[str, Any]] = {}
    for table, schema in COMMON_SCHEMA.items():
        section = top if table == "" else data.get(table)
        if section is None:
            raise ValueError(f"missing table [{table}]")
        out[table] = parse_table(f"[{table}]" if table else "", section, schema)
    return out


def scene_from_dict(data: dict[str, Any], source: Path | None = None) -> SceneBase:
    """A scene from parsed TOML: a :class:`CabinetScene` for ``[cabinet]``, a
    :class:`~skillplan.skills.scenes.furniture_scene.FurnitureScene` for ``[furniture]``
    (checks that need no object geometry)."""
    has_cabinet, has_furniture = "cabinet" in data, FURNITURE_TABLE in data
    if has_cabinet and has_furniture:
        raise ValueError("a scene has one of [cabinet] or [furniture], not both")
    if not has_cabinet and not has_furniture:
        raise ValueError("missing table [cabinet] (or [furniture], a mesh or URDF)")
    p = _parse(data)
    if has_furniture:
        return furniture_scene(data[FURNITURE_TABLE], common_fields(p, source), source)
    cab = parse_table("[cabinet]", data["cabinet"], _CABINET)
    return CabinetScene(
        **common_fields(p, source),
        opening_x=cab["opening_x"],
        center_y=cab["center_y"],
        width=cab["width"],
        depth=cab["depth"],
        height=cab["height"],
        board=cab["board"],
        shelves=tuple(cab["shelves"]),
    )


def list_scenes() -> list[str]:
    """Names of the shipped scenes (``data/scenes/*.toml``)."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_scene(name_or_path: str | Path) -> SceneBase:
    """Read a scene: a bare name from ``data/scenes/``, anything else as a path.

    The scene is checked against its object (``check_object``).

    Raises:
        ValueError: one line naming the file and the problem (unknown scene, TOML
            syntax, unknown/missing keys, wrong types, non-positive sizes, overlapping
            or floating shelves, compartment out of range or too low, furniture
            overlapping the object's initial pose, a bad object, furniture or URDF
            file, a bad compartment box).
    """
    path = scene_file(name_or_path)
    data = read_toml(path, "scene")
    try:
        scene = scene_from_dict(data, source=path)
        scene.check_object(ObjectGeometry.load(scene.object))
    except ValueError as err:
        raise ValueError(f"scene {path}: {err}") from err
    return scene
