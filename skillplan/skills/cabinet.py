"""Cabinet scenes for "object in cabinet" (Sec. 8.5, App. E.1): boards, compartments, TOML.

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
push collector, :func:`skillplan.skills.sampling._place`); poses ``[..., 7]`` are
those of the object frame (origin at the bottle's bottom centre), quaternion xyzw.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from skillplan._paths import SCENES_DIR, scene_file
from skillplan._schema import Field, parse_table, read_toml
from skillplan.skills.boxes import Box, hull_points, quat_matrices
from skillplan.skills.object_geometry import ObjectGeometry
from skillplan.skills.objects import ObjectSpec, load_object, names_shipped_object
from skillplan.skills.sampling import _place

__all__ = [
    "Box",
    "CabinetScene",
    "hull_points",
    "list_scenes",
    "load_scene",
    "quat_matrices",
    "scene_from_dict",
]


@dataclass(frozen=True, eq=False)
class CabinetScene:
    """A counter, a cabinet with shelves, the object and its initial belief, the goal settings.

    Build one with :func:`load_scene`, which also checks it against the object.
    Angles are stored in radians; see the module docstring for the meaning of each
    field (``object_*`` = ``[object]``, ``goal_*`` = ``[goal]``, the rest ``[cabinet]``).
    """

    name: str
    description: str
    source: Path | None
    object: ObjectSpec
    object_resting: str | None
    object_down: tuple[float, float, float] | None
    object_position: NDArray[np.float64]
    object_yaw: float
    position_std: float
    yaw_std: float
    opening_x: float
    center_y: float
    width: float
    depth: float
    height: float
    board: float
    shelves: tuple[float, ...]
    goal_compartment: int
    goal_samples: int
    goal_position_std: NDArray[np.float64]
    goal_yaw_std: float
    goal_yaw: float
    goal_seed: int
    goal_min_samples: int = 50
    goal_height_std: float = 1e-3
    goal_tilt_std: float = float(np.deg2rad(1.0))

    def __post_init__(self) -> None:
        sizes = {"width": self.width, "depth": self.depth, "height": self.height}
        sizes |= {"board": self.board, "object position_std": self.position_std}
        sizes |= {"goal height_std": self.goal_height_std}
        sizes |= {"goal tilt_std_deg": float(np.rad2deg(self.goal_tilt_std))}
        for key, value in sizes.items():
            if not value > 0:
                raise ValueError(f"{key} must be positive, got {value}")
        if self.yaw_std < 0:
            raise ValueError(f"object yaw_std_deg must be >= 0, got {np.rad2deg(self.yaw_std)}")
        if self.goal_position_std.shape != (2,) or not bool(np.all(self.goal_position_std > 0)):
            raise ValueError(
                f"goal position_std must be 2 positive values, got {self.goal_position_std}"
            )
        if not self.goal_yaw_std >= 0:
            raise ValueError("goal yaw_std_deg must be >= 0")
        if self.goal_samples <= 0 or self.goal_min_samples <= 0:
            raise ValueError("goal samples and min_samples must be positive integers")
        if self.object_position.shape != (2,) or not np.all(np.isfinite(self.object_position)):
            raise ValueError("object position must be two finite numbers [x, y]")
        if (self.object_resting is None) == (self.object_down is None):
            raise ValueError("[object] needs one of resting (a pose name) or down = [x, y, z]")
        self._check_shelves()
        n = len(self.shelves) + 1
        if not 0 <= self.goal_compartment < n:
            raise ValueError(
                f"goal compartment {self.goal_compartment} is out of range: "
                f"the cabinet has {n} compartments (0..{n - 1})"
            )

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

    def resting_index(self, geometry: ObjectGeometry) -> int:
        """Index of the initial resting pose: the named one, or the nearest to ``down``."""
        if self.object_down is not None:
            return geometry.nearest_pose(self.object_down)
        assert self.object_resting is not None  # one of the two (__post_init__)
        return geometry.pose_index(self.object_resting)

    def initial_pose(self, geometry: ObjectGeometry) -> NDArray[np.float64]:
        """World pose ``[7]`` of the object frame for the mean initial belief.

        The resting quaternion composed with ``object_yaw`` about world ``z``, the
        centre of mass above ``object_position``, resting on the counter.
        """
        index = self.resting_index(geometry)
        return _place(geometry, index, self.object_position, self.object_yaw)

    def contains(
        self, poses: ArrayLike, geometry: ObjectGeometry, index: int | None = None
    ) -> NDArray[np.bool_]:
        """Whether every hull vertex at each pose ``[N, 7]`` is inside the compartment, ``[N]``."""
        inside = self.compartment(index).contains(hull_points(poses, geometry))
        return np.asarray(inside.all(axis=-1), dtype=np.bool_)

    def meshes(self) -> trimesh.Trimesh:
        """All boards as one mesh (world coordinates), for Rerun and figures."""
        mesh = trimesh.util.concatenate([b.mesh() for b in self.boards()])
        assert isinstance(mesh, trimesh.Trimesh)
        return mesh

    def check_object(self, geometry: ObjectGeometry) -> None:
        """Raise ``ValueError`` if the object cannot start where it does or never fits.

        The object must fit the goal compartment in at least one resting pose (its
        height below the compartment's, its footprint inside the floor at some yaw,
        tried every 5 degrees), and its initial hull (its bounding box) must stay
        clear of the cabinet's bounding box, in front of its open front.
        """
        room = self.compartment()
        size = 2 * room.half_extents  # x (depth), y (width), z (height)
        yaws = np.deg2rad(np.arange(0.0, 180.0, 5.0))
        turn = np.stack([np.cos(yaws), -np.sin(yaws), np.sin(yaws), np.cos(yaws)], -1)
        fits = False
        for p in geometry.poses:
            pts = hull_points(np.r_[0.0, 0.0, p.height, p.quaternion], geometry)
            planar = pts[:, :2] @ turn.reshape(-1, 2, 2).transpose(0, 2, 1)  # [Y, V, 2]
            extent = planar.max(axis=1) - planar.min(axis=1)  # [Y, 2]
            floor = bool(((extent[:, 0] < size[0]) & (extent[:, 1] < size[1])).any())
            fits |= floor and float(pts[:, 2].max()) < size[2]
        if not fits:
            raise ValueError(
                f"object {geometry.name} fits goal compartment {self.goal_compartment} "
                f"({size[0]:g} x {size[1]:g} x {size[2]:g} m, depth x width x height) in no "
                "resting pose"
            )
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

ROOM = 10.0
"""Largest plausible coordinate or size (m): a counter-top scene within reach of one
robot arm; anything larger is a typo (a cabinet 1e6 m deep, an object at x = 1e9)."""

MAX_GOAL_SAMPLES = 100_000
"""Goal samples per stable pose: each is tested for containment with all of its hull
vertices (``[samples, V, 3]`` float64 per pose) and fitted; the shipped scenes use 3000."""

_LENGTH = Field(float, high=ROOM)  # positivity: CabinetScene
_COORD = Field(float, low=-ROOM, high=ROOM)
_SCHEMA: dict[str, dict[str, Field]] = {
    "": {"name": Field(str), "description": Field(str)},
    "object": {
        "mesh": Field(str, required=False),
        "resting": Field(str, required=False),
        "down": Field(list, required=False, low=-1e6, high=1e6, length=3),
        "position": Field(list, low=-ROOM, high=ROOM, length=2),
        "yaw_deg": Field(float, low=-360.0, high=360.0),
        "position_std": Field(float, high=1.0),
        "yaw_std_deg": Field(float, high=180.0),
    },
    "cabinet": {
        "opening_x": _COORD,
        "center_y": _COORD,
        "width": _LENGTH,
        "depth": _LENGTH,
        "height": _LENGTH,
        "board": Field(float, high=0.5),
        "shelves": Field(list, low=-ROOM, high=ROOM),
    },
    "goal": {
        "compartment": Field(int),
        "samples": Field(int, high=MAX_GOAL_SAMPLES),
        "position_std": Field(list, high=ROOM, length=2),
        "yaw_deg": Field(float, required=False, low=-360.0, high=360.0),
        "yaw_std_deg": Field(float, high=180.0),
        "seed": Field(int, low=0, high=2**63 - 1),
        "min_samples": Field(int, required=False, high=MAX_GOAL_SAMPLES),
        "height_std": Field(float, required=False, high=1.0),
        "tilt_std_deg": Field(float, required=False, high=90.0),
    },
}


def _parse(data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Check tables, keys, types and ranges against the schema; ``{table: {key: value}}``."""
    tables = {k for k in _SCHEMA if k}
    top = {k: v for k, v in data.items() if k not in tables}
    out: dict[str, dict[str, Any]] = {}
    for table, schema in _SCHEMA.items():
        section = top if table == "" else data.get(table)
        if section is None:
            raise ValueError(f"missing table [{table}]")
        out[table] = parse_table(f"[{table}]" if table else "", section, schema)
    return out


def scene_from_dict(data: dict[str, Any], source: Path | None = None) -> CabinetScene:
    """A :class:`CabinetScene` from parsed TOML (geometry-independent checks only)."""
    p = _parse(data)
    obj, cab, goal = p["object"], p["cabinet"], p["goal"]
    down = obj.get("down")
    extra = {}
    if "min_samples" in goal:
        extra["goal_min_samples"] = goal["min_samples"]
    if "height_std" in goal:
        extra["goal_height_std"] = goal["height_std"]
    if "tilt_std_deg" in goal:
        extra["goal_tilt_std"] = float(np.deg2rad(goal["tilt_std_deg"]))
    return CabinetScene(
        name=p[""]["name"],
        description=p[""]["description"],
        source=source,
        object=_scene_object(obj.get("mesh", "bottle"), source),
        object_resting=obj.get("resting"),
        object_down=None if down is None else (down[0], down[1], down[2]),
        object_position=np.asarray(obj["position"], dtype=np.float64),
        object_yaw=float(np.deg2rad(obj["yaw_deg"])),
        position_std=obj["position_std"],
        yaw_std=float(np.deg2rad(obj["yaw_std_deg"])),
        opening_x=cab["opening_x"],
        center_y=cab["center_y"],
        width=cab["width"],
        depth=cab["depth"],
        height=cab["height"],
        board=cab["board"],
        shelves=tuple(cab["shelves"]),
        goal_compartment=goal["compartment"],
        goal_samples=goal["samples"],
        goal_position_std=np.asarray(goal["position_std"], dtype=np.float64),
        goal_yaw_std=float(np.deg2rad(goal["yaw_std_deg"])),
        goal_yaw=float(np.deg2rad(goal.get("yaw_deg", obj["yaw_deg"]))),
        goal_seed=goal["seed"],
        **extra,
    )


def _scene_object(value: str, source: Path | None) -> ObjectSpec:
    """The object a scene's ``mesh`` names: a shipped name, or a file beside the scene."""
    if source is not None and not names_shipped_object(value):
        return load_object(source.parent / value)
    return load_object(value)


def list_scenes() -> list[str]:
    """Names of the shipped scenes (``data/scenes/*.toml``)."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_scene(name_or_path: str | Path) -> CabinetScene:
    """Read a scene: a bare name from ``data/scenes/``, anything else as a path.

    The scene is checked against its object (:meth:`CabinetScene.check_object`).

    Raises:
        ValueError: one line naming the file and the problem (unknown scene, TOML
            syntax, unknown/missing keys, wrong types, non-positive sizes, overlapping
            or floating shelves, compartment out of range or too low, a cabinet
            overlapping the object's initial pose, a bad object file or pose).
    """
    path = scene_file(name_or_path)
    data = read_toml(path, "scene")
    try:
        scene = scene_from_dict(data, source=path)
        scene.check_object(ObjectGeometry.load(scene.object))
    except ValueError as err:
        raise ValueError(f"scene {path}: {err}") from err
    return scene
