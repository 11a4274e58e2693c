"""The worlds of the Dubins task (paper Sec. 8.1) and its goal families, as plain numbers.

A world holds circular obstacles, a rectangular workspace, the start, the default
goal geometry, named *routes* (via points that seed the solver in each homotopy
class) and a *gate*: the line ``x = gate_x`` across which a path's homotopy class
is read. Nothing here imports torch or NumPy at module level, so that
:class:`~skillplan.tasks.dubins.config.Config` checks a start or a goal against the
world before ``skillplan plan dubins`` loads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    from torch import Tensor

__all__ = [
    "DEFAULT_PROJECTION",
    "DEFAULT_WORLD",
    "FINITE_SUPPORT",
    "GOALS",
    "REDUCED_WORLD",
    "DubinsWorld",
    "gmm_means",
    "goal_box",
]

GOALS = ("uniform", "dirac", "gaussian", "truncated", "classifier", "gmm")
FINITE_SUPPORT = ("uniform", "dirac", "truncated")
DEFAULT_PROJECTION = {
    "uniform": "M",
    "dirac": "M",
    "gaussian": "I",
    "truncated": "M",
    "classifier": "I",
    "gmm": "I",
}

Point = tuple[float, float]
Matrix2 = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class DubinsWorld:
    """Obstacles, workspace, start, default goal geometry, routes and homotopy gate.

    Attributes:
        obstacles: ``(x, y, radius)`` per circular obstacle.
        bounds: ``((x_min, x_max), (y_min, y_max))``; the mean path stays inside.
        start: initial mean ``(p_x, p_y, phi)``.
        goal_center: centre of the goal box, the Dirac point and the Gaussian mean.
        goal_half_widths: half side lengths of the goal box.
        goal_covariance: covariance of the Gaussian (and truncated Gaussian) goal.
        gmm_separation: distance between the two GMM modes, placed at
            ``goal_center +/- (0, separation / 2)``.
        gmm_covariance: covariance of each GMM component.
        routes: ``(name, via points)`` per homotopy class.
        gate_x: the line ``x = gate_x`` that every route crosses.
        gate_labels: names of the intervals of the gate, from low to high ``y``,
            separated by the obstacles that cut it (one more label than those).
    """

    obstacles: tuple[tuple[float, float, float], ...]
    bounds: tuple[Point, Point]
    start: tuple[float, float, float]
    goal_center: Point
    goal_half_widths: Point
    goal_covariance: Matrix2
    gmm_separation: float
    gmm_covariance: Matrix2
    routes: tuple[tuple[str, tuple[Point, ...]], ...]
    gate_x: float
    gate_labels: tuple[str, ...]

    def __post_init__(self) -> None:
        (x0, x1), (y0, y1) = self.bounds
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"world bounds must satisfy max > min, got {self.bounds}")
        if any(r <= 0 for _, _, r in self.obstacles):
            raise ValueError("obstacle radii must be positive")
        if not self.routes:
            raise ValueError("a world needs at least one route")
        if len(self.gate_labels) != len(self.gate_obstacles()) + 1:
            raise ValueError(
                f"{len(self.gate_obstacles())} obstacles cut the gate x = {self.gate_x}, so "
                f"it needs {len(self.gate_obstacles()) + 1} labels, got {len(self.gate_labels)}"
            )

    @property
    def route_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.routes)

    def route(self, name: str) -> tuple[Point, ...]:
        """Via points of route ``name``."""
        for route_name, points in self.routes:
            if route_name == name:
                return points
        raise ValueError(f"unknown route {name!r}; expected one of {', '.join(self.route_names)}")

    def obstacle_tensors(self) -> tuple[Tensor, Tensor]:
        """Obstacle centres ``[K, 2]`` and radii ``[K]`` (float64)."""
        import torch

        data = torch.tensor(self.obstacles, dtype=torch.float64).reshape(-1, 3)
        return data[:, :2], data[:, 2]

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``[..., 2]`` lie within the workspace bounds, ``[...]``."""
        (x0, x1), (y0, y1) = self.bounds
        return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)

    def contains(self, point: Point) -> bool:
        """Whether one point ``(x, y)`` lies within the workspace bounds."""
        (x0, x1), (y0, y1) = self.bounds
        return x0 <= point[0] <= x1 and y0 <= point[1] <= y1

    def gate_obstacles(self) -> list[tuple[float, float, float]]:
        """Obstacles that cut the gate line, sorted by ``y``."""
        cut = (o for o in self.obstacles if abs(o[0] - self.gate_x) < o[2])
        return sorted(cut, key=lambda o: o[1])

    def homotopy(self, path_xy: np.ndarray) -> str:
        """Homotopy label of a mean path ``[T, 2]``: the gate interval of its first crossing.

        The crossing height is interpolated between the two steps that straddle
        ``x = gate_x`` and compared with the chords the gate obstacles cut from the
        gate line. ``"none"``: the path never crosses; ``"collision"``: it crosses
        through an obstacle.
        """
        import numpy as np

        x = path_xy[:, 0] - self.gate_x
        crossings = np.flatnonzero((x[:-1] < 0) != (x[1:] < 0))
        if len(crossings) == 0:
            return "none"
        i = int(crossings[0])
        frac = x[i] / (x[i] - x[i + 1])
        y = float(path_xy[i, 1] + frac * (path_xy[i + 1, 1] - path_xy[i, 1]))
        below = 0
        for ox, oy, r in self.gate_obstacles():
            half = math.sqrt(r * r - (ox - self.gate_x) ** 2)
            if abs(y - oy) <= half:
                return "collision"
            below += y > oy
        return self.gate_labels[below]


# The paper's map is not published; this one (metres) is built to show its behaviours.
# Two discs at x = 1.6 leave a 0.5 m gap at y = 0: the sigma points pass it at
# beta = 0.2 (spread about 0.05 m there) but not at beta = 2 (about 0.55 m), which
# must go round the upper disc ("above"). Passing below the larger lower disc is possible
# but long and tight against the bounds, so it has no route (its label stays on the gate).
DEFAULT_WORLD = DubinsWorld(
    obstacles=((1.6, 0.95, 0.7), (1.6, -1.55, 1.3)),
    bounds=((-1.0, 7.0), (-4.0, 4.0)),
    start=(0.0, 0.0, 0.0),
    goal_center=(4.6, 0.0),
    goal_half_widths=(1.6, 2.4),
    goal_covariance=((0.15, 0.05), (0.05, 0.4)),
    gmm_separation=5.0,
    gmm_covariance=((0.25, 0.0), (0.0, 0.25)),
    routes=(
        ("gap", ((1.6, 0.0),)),
        ("above", ((0.6, 1.9), (1.6, 2.6))),
    ),
    gate_x=1.6,
    gate_labels=("below", "gap", "above"),
)

# A smaller world for the reduced (T = 15) setting: the same layout at about half scale.
REDUCED_WORLD = DubinsWorld(
    obstacles=((0.8, 0.475, 0.35), (0.8, -0.675, 0.55)),
    bounds=((-0.5, 3.0), (-2.0, 2.0)),
    start=(0.0, 0.0, 0.0),
    goal_center=(2.2, 0.0),
    goal_half_widths=(0.6, 1.1),
    goal_covariance=((0.04, 0.01), (0.01, 0.1)),
    gmm_separation=2.0,
    gmm_covariance=((0.06, 0.0), (0.0, 0.06)),
    routes=(
        ("gap", ((0.8, 0.0),)),
        ("above", ((0.3, 0.95), (0.8, 1.25))),
    ),
    gate_x=0.8,
    gate_labels=("below", "gap", "above"),
)


def goal_box(world: DubinsWorld, center: Point) -> tuple[Point, Point]:
    """Corners ``(low, high)`` of the goal box about ``center``."""
    (cx, cy), (hx, hy) = center, world.goal_half_widths
    return (cx - hx, cy - hy), (cx + hx, cy + hy)


def gmm_means(world: DubinsWorld, center: Point) -> tuple[Point, Point]:
    """The two GMM means: ``center -/+ (0, separation / 2)``."""
    cx, cy = center
    half = world.gmm_separation / 2
    return (cx, cy - half), (cx, cy + half)
