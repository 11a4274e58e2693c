"""Dubins car dynamics and the obstacle worlds of the planar navigation task (paper Sec. 8.1).

The car's state is ``x = (p_x, p_y, phi)`` in SE(2); an action ``u = (v, r)`` is held
for ``dt`` (Kobilarov 2012's arc primitives): a straight segment of length ``v dt``
when ``r = 0``, otherwise an arc of radius ``v / r`` turning by ``r dt``. A world holds
circular obstacles, a rectangular workspace, the start, the default goal geometry,
named *routes* (via points that seed the solver in each homotopy class) and a
*gate*: the line ``x = gate_x`` across which a path's homotopy class is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from skillplan._validation import check_positive_int
from skillplan.propagation import Dynamics

# Below this half turn angle |r dt / 2| the sinc is evaluated by its Taylor series.
_SERIES_BELOW = 1e-2


def _sinc(a: Tensor) -> Tensor:
    """``sin(a) / a`` with ``sinc(0) = 1``, smooth (finite gradients) through ``a = 0``.

    Uses ``1 - a^2/6 + a^4/120`` for ``|a| < 1e-2`` (truncation error below
    ``a^6 / 5040 < 2e-16``) and a guarded division elsewhere, so neither branch of
    ``torch.where`` produces a NaN gradient. Without autograd, ``torch.sinc`` gives
    the same values in two operations instead of eight (its own gradient loses
    accuracy near 0, so autograd takes the series).
    """
    if not torch.is_grad_enabled():
        return torch.sinc(a * (1 / math.pi))
    small = a.abs() < _SERIES_BELOW
    safe = torch.where(small, torch.ones_like(a), a)
    a2 = a * a
    return torch.where(small, 1 - a2 / 6 * (1 - a2 / 20), torch.sin(safe) / safe)


class DubinsCar(Dynamics):
    """Arc-primitive Dubins car ``x' = f(x, u) + w``, ``w ~ N(0, alpha I)`` (paper Sec. 8.1).

    Integrating ``p_x' = v cos(phi)``, ``p_y' = v sin(phi)``, ``phi' = r`` exactly over
    ``dt`` with ``(v, r)`` held gives the chord of the arc::

        p'   = p + v dt sinc(r dt / 2) [cos(phi + r dt / 2), sin(phi + r dt / 2)]
        phi' = phi + r dt

    (``sinc(a) = sin(a) / a``): the straight step ``v dt (cos phi, sin phi)`` at
    ``r = 0`` and the arc of radius ``v / r`` otherwise, in a handful of tensor
    operations per step, batched over leading dimensions.

    Args:
        dt: step duration (paper: 0.3).
        noise_variance: isotropic process-noise variance ``alpha`` (paper: 0.002).
    """

    state_dim = 3
    action_dim = 2
    batch_last = True  # measured: the batch-last UT kernel runs large batches 1.5-1.8x faster

    def __init__(self, dt: float = 0.3, noise_variance: float = 0.002) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        if not noise_variance >= 0:
            raise ValueError(f"noise_variance must be non-negative, got {noise_variance}")
        self.dt = float(dt)
        self.noise_variance = float(noise_variance)
        self._noise: dict[tuple[torch.dtype, torch.device], Tensor] = {}

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        """``x [..., 3]``, ``u [..., 2]`` (broadcast) -> ``[..., 3]``.

        Per-action terms are computed on ``u``'s shape, before broadcasting to ``x``.
        """
        half = u[..., 1:] * (0.5 * self.dt)  # [..., 1]
        chord = _sinc(half) * u[..., :1] * self.dt
        heading = x[..., 2:] + half
        move = torch.cat([torch.cos(heading), torch.sin(heading)], -1) * chord  # [..., 2]
        return torch.cat([x[..., :2] + move, heading + half], -1)

    def process_noise(self, x: Tensor, u: Tensor) -> Tensor | None:
        """``alpha I``, ``[..., 3, 3]`` (``None`` when ``alpha = 0``): a broadcast view of
        one ``3 x 3`` tensor per dtype and device, made on first use."""
        if self.noise_variance == 0:
            return None
        key = (x.dtype, x.device)
        if key not in self._noise:
            self._noise[key] = self.noise_variance * torch.eye(3, dtype=x.dtype, device=x.device)
        batch = x.shape[:-1]
        if batch != u.shape[:-1]:
            batch = torch.broadcast_shapes(batch, u.shape[:-1])
        return self._noise[key].expand(*batch, 3, 3)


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

    def obstacle_tensors(self, dtype: torch.dtype = torch.float64) -> tuple[Tensor, Tensor]:
        """Obstacle centres ``[K, 2]`` and radii ``[K]``."""
        data = torch.tensor(self.obstacles, dtype=dtype).reshape(-1, 3)
        return data[:, :2], data[:, 2]

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``[..., 2]`` lie within the workspace bounds, ``[...]``."""
        (x0, x1), (y0, y1) = self.bounds
        return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)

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


def signed_distance(xy: Tensor, centers: Tensor, radii: Tensor) -> Tensor:
    """Signed distance of points ``[..., 2]`` to each circle ``[K]``: ``[..., K]``, < 0 inside."""
    x, y = xy[..., 0, None], xy[..., 1, None]  # [..., 1]: one hypot over [..., K]
    return torch.hypot(x - centers[:, 0], y - centers[:, 1]) - radii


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


def follow_route(
    dynamics: DubinsCar,
    start: Tensor,
    via: tuple[Point, ...],
    target: Point,
    horizon: int,
    v_max: float,
    r_max: float,
    switch_radius: float = 0.3,
) -> Tensor:
    """Seed actions ``[T, 2]``: steer the noise-free car through ``via`` to ``target``.

    Pure pursuit: turn towards the current waypoint at up to ``r_max``, drive at
    ``v_max cos(heading error)`` (never backwards, slowing so as not to overshoot the
    target), switch to the next waypoint within ``switch_radius``, and stand still
    once at the target, so the car travels early and gathers only process noise
    while standing. Deterministic; a loop over the time steps of one trajectory.
    """
    check_positive_int("horizon", horizon)
    dt = dynamics.dt
    x = start.detach().to(torch.float64).clone()
    waypoints = [*via, target]
    k = 0
    actions = torch.zeros(horizon, 2, dtype=torch.float64)
    for t in range(horizon):
        delta = torch.tensor(waypoints[k], dtype=torch.float64) - x[:2]
        while k < len(waypoints) - 1 and float(delta.norm()) < switch_radius:
            k += 1
            delta = torch.tensor(waypoints[k], dtype=torch.float64) - x[:2]
        dist = float(delta.norm())
        error = math.atan2(float(delta[1]), float(delta[0])) - float(x[2])
        error = (error + math.pi) % (2 * math.pi) - math.pi
        r = max(-r_max, min(r_max, error / dt))
        v = v_max * max(0.0, math.cos(error))
        if k == len(waypoints) - 1:
            v = min(v, dist / dt)
            if dist < 1e-3:
                v, r = 0.0, 0.0
        actions[t, 0], actions[t, 1] = v, r
        x = dynamics(x, actions[t])
    return actions
