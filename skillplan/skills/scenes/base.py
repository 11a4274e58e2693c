"""What every "object in furniture" scene shares (Sec. 8.5, App. E.1): object, belief, goal.

A scene is the object with its initial belief, a piece of furniture with
compartments (the parametric cabinet, :class:`~skillplan.skills.scenes.cabinet.CabinetScene`,
or a mesh or URDF, :class:`~skillplan.skills.scenes.furniture_scene.FurnitureScene`) and the
goal settings. :class:`SceneBase` holds the object and goal fields and fixes what
the rest of the pipeline asks of the furniture, so that goal generation, the
planner's costs, PyBullet execution, figures and Rerun never ask which kind it is:

- :meth:`~SceneBase.compartment`: a compartment's interior as an axis-aligned box;
- :meth:`~SceneBase.collision_parts`: the meshes FCL tests the object's hull against
  (goal generation, App. E.1);
- :meth:`~SceneBase.boxes`: the solid as axis-aligned boxes (the planner's
  penetration costs, the figures);
- :meth:`~SceneBase.obstacles`: what PyBullet collides with;
- :meth:`~SceneBase.meshes`: the furniture as one world mesh (Rerun).

Angles are stored in radians; ``object_*`` fields are the scene file's
``[object]`` table, ``goal_*`` its ``[goal]`` table.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from skillplan._schema import Field
from skillplan.skills.objects.files import ObjectSpec, load_object, names_shipped_object
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.scenes.boxes import Box, Obstacles, hull_points
from skillplan.skills.sim.sampling import place_object

__all__ = ["COMMON_SCHEMA", "MAX_GOAL_SAMPLES", "ROOM", "SceneBase", "common_fields"]

ROOM = 10.0
"""Largest plausible coordinate or size (m): a counter-top scene within reach of one
robot arm; anything larger is a typo (a cabinet 1e6 m deep, an object at x = 1e9)."""

MAX_GOAL_SAMPLES = 100_000
"""Goal samples per stable pose: each is tested for containment with all of its hull
vertices (``[samples, V, 3]`` float64 per pose) and fitted; the shipped scenes use 3000."""


@dataclass(frozen=True, eq=False, kw_only=True)
class SceneBase(abc.ABC):
    """The object, its initial belief and the goal settings of a scene; the furniture's interface.

    Subclasses add the furniture's fields and implement the abstract methods.
    """

    furniture_word: ClassVar[str] = "furniture"
    """How messages name the furniture ("the cabinet has 2 compartments")."""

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
        sizes = {"object position_std": self.position_std, "goal height_std": self.goal_height_std}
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
        n = self.num_compartments
        if not 0 <= self.goal_compartment < n:
            raise ValueError(
                f"goal compartment {self.goal_compartment} is out of range: "
                f"the {self.furniture_word} has {n} compartments (0..{n - 1})"
            )

    # -- the furniture ---------------------------------------------------------------------

    @property
    @abc.abstractmethod
    def num_compartments(self) -> int:
        """How many compartments the furniture has."""

    @abc.abstractmethod
    def compartment(self, index: int | None = None) -> Box:
        """Interior of compartment ``index`` (default: the goal's); its floor is ``lower[2]``."""

    @abc.abstractmethod
    def boxes(self) -> list[Box]:
        """The furniture's solid as axis-aligned boxes (the planner's penetration costs)."""

    @abc.abstractmethod
    def collision_parts(self) -> list[tuple[str, trimesh.Trimesh]]:
        """Named world meshes that FCL tests the object's hull against (App. E.1)."""

    @abc.abstractmethod
    def obstacles(self) -> Obstacles:
        """The furniture as PyBullet's static bodies."""

    @abc.abstractmethod
    def meshes(self) -> trimesh.Trimesh:
        """The furniture as one mesh (world coordinates), for Rerun."""

    @abc.abstractmethod
    def furniture_report(self) -> dict[str, Any]:
        """What the furniture is, as JSON data (``skillplan solve``'s ``furniture``)."""

    @abc.abstractmethod
    def check_object(self, geometry: ObjectGeometry) -> None:
        """Raise ``ValueError`` if the object cannot start where it does or never fits."""

    # -- the object ------------------------------------------------------------------------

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
        return place_object(geometry, index, self.object_position, self.object_yaw)

    def contains(
        self, poses: ArrayLike, geometry: ObjectGeometry, index: int | None = None
    ) -> NDArray[np.bool_]:
        """Whether every hull vertex at each pose ``[N, 7]`` is inside the compartment, ``[N]``."""
        inside = self.compartment(index).contains(hull_points(poses, geometry))
        return np.asarray(inside.all(axis=-1), dtype=np.bool_)

    def check_fit(self, geometry: ObjectGeometry) -> None:
        """Raise ``ValueError`` unless the object fits the goal compartment in some resting pose.

        Its height below the compartment's and its footprint inside the floor at
        some yaw, tried every 5 degrees.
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


# -- TOML -------------------------------------------------------------------------------

COMMON_SCHEMA: dict[str, dict[str, Field]] = {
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
"""The tables every scene file has, whatever its furniture (keys and ranges)."""


def common_fields(p: dict[str, dict[str, Any]], source: Path | None) -> dict[str, Any]:
    """:class:`SceneBase` keyword arguments from the checked tables ``p`` (of COMMON_SCHEMA)."""
    obj, goal = p["object"], p["goal"]
    down = obj.get("down")
    out: dict[str, Any] = {}
    if "min_samples" in goal:
        out["goal_min_samples"] = goal["min_samples"]
    if "height_std" in goal:
        out["goal_height_std"] = goal["height_std"]
    if "tilt_std_deg" in goal:
        out["goal_tilt_std"] = float(np.deg2rad(goal["tilt_std_deg"]))
    return out | {
        "name": p[""]["name"],
        "description": p[""]["description"],
        "source": source,
        "object": _scene_object(obj.get("mesh", "bottle"), source),
        "object_resting": obj.get("resting"),
        "object_down": None if down is None else (down[0], down[1], down[2]),
        "object_position": np.asarray(obj["position"], dtype=np.float64),
        "object_yaw": float(np.deg2rad(obj["yaw_deg"])),
        "position_std": obj["position_std"],
        "yaw_std": float(np.deg2rad(obj["yaw_std_deg"])),
        "goal_compartment": goal["compartment"],
        "goal_samples": goal["samples"],
        "goal_position_std": np.asarray(goal["position_std"], dtype=np.float64),
        "goal_yaw_std": float(np.deg2rad(goal["yaw_std_deg"])),
        "goal_yaw": float(np.deg2rad(goal.get("yaw_deg", obj["yaw_deg"]))),
        "goal_seed": goal["seed"],
    }


def _scene_object(value: str, source: Path | None) -> ObjectSpec:
    """The object a scene's ``mesh`` names: a shipped name, or a file beside the scene."""
    if source is not None and not names_shipped_object(value):
        return load_object(source.parent / value)
    return load_object(value)
