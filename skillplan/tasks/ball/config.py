"""Settings of the ball-rolling task (paper Sec. 8.2, App. D.2): :class:`Config`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from skillplan._checks import check_choice, check_covariance_rows, check_positive_int

OBJECTIVES = ("kl", "ce", "logpdf", "deterministic")
POINT_OBJECTIVES = ("logpdf", "deterministic")
VELOCITY_FRAMES = ("aim", "world")
PAPER_KL_TO_GOAL = {"kl": 0.796, "ce": 2.272, "logpdf": 0.770, "deterministic": 1.388}
"""``KL(fit || goal)`` the paper reports for each objective (Sec. 8.2)."""

Pair = tuple[float, float]


MAX_ROLLOUTS = 100_000
"""Most evaluation rollouts: their states ``[R, T + 1, 6]`` float64 are kept for the
fit and the figure, 4.8 kB per rollout at the paper's T = 100 (480 MB at the bound;
the paper uses 500)."""


@dataclass(frozen=True)
class Config:
    """Ball-rolling settings; defaults are the paper's (App. D.2) where it gives them.

    The scene (start segment, amplifier placement and width, goal) is not given
    numerically in the paper; ours is laid out like its Fig. 4. The ball starts on
    the segment x = 0, |y| <= 3 and rolls about 10 m to the goal
    ``N((10, 0), diag(0.18^2, 0.10^2))``; the amplifier (width 1 m) sits at
    (4.5, 1.5), beside the straight lines from the segment's upper half. Nominal
    noise alone leaves a terminal spread of about (0.06, 0.035) m std (the lower
    end of the segment); passing the amplifier about 1.2 m from its centre widens
    it to the goal's; passing over it gives about (0.25, 0.15) m.

    Attributes:
        objective: ``kl``, ``ce``, ``logpdf`` or ``deterministic``.
        rollouts: stochastic rollouts for the evaluation (paper: 500); the point
            planners split them evenly over their plans (50 x 10).
        horizon: passive steps after the launch ``H`` (paper: 100).
        dt: Euler step (paper: 0.3 s).
        mass: ball mass (paper: 0.045 kg).
        friction: Coulomb coefficient ``mu_f`` (paper: 0.04).
        gravity: ``g`` (paper: 9.8 m/s^2).
        nominal_variance: acceleration-noise variance everywhere (paper: 1e-4).
        amplifier_variance: extra variance at the amplifier's centre (paper: 0.008).
        amplifier_center: ``(x, y)`` of the amplifier.
        amplifier_std: width of its Gaussian-shaped field (m).
        start_segment: the two ends of the segment the ball starts on.
        max_speed: bound on each launch-velocity component (m/s).
        velocity_frame: coordinates of the launch velocity that CEM searches:
            ``aim`` (along / across the line from the start point to the goal
            mean) or ``world`` (x, y). Same velocities; ``aim`` decouples the
            start from the velocity, which the diagonal CEM needs (see
            :class:`~skillplan.tasks.ball.dynamics.LaunchProblem`).
        goal_mean: mean of the Gaussian goal over the terminal position.
        goal_covariance: its covariance (symmetric positive definite).
        map_low, map_high: the map's corners; goal and start must lie inside.
        launch_variance: variance of the launched state, per coordinate: the
            launch is (almost) exact; a tiny floor keeps the belief full rank.
        beta: unscented-transform spread (paper: 2).
        iterations: ``I`` (paper: 50).
        num_samples: ``N`` (paper: 500).
        num_elites: ``K`` (paper: 20).
        init_variance: ``sigma_0^2`` (paper: 0.8).
        goal_samples: point goals for ``logpdf`` and ``deterministic`` (paper: 50).
    """

    objective: str = "kl"
    rollouts: int = 500
    horizon: int = 100
    dt: float = 0.3
    mass: float = 0.045
    friction: float = 0.04
    gravity: float = 9.8
    nominal_variance: float = 1e-4
    amplifier_variance: float = 0.008
    amplifier_center: Pair = (4.5, 1.5)
    amplifier_std: float = 1.0
    start_segment: tuple[Pair, Pair] = ((0.0, -3.0), (0.0, 3.0))
    max_speed: float = 5.0
    velocity_frame: str = "aim"
    goal_mean: Pair = (10.0, 0.0)
    goal_covariance: tuple[Pair, Pair] = ((0.0324, 0.0), (0.0, 0.01))
    map_low: Pair = (-1.0, -5.0)
    map_high: Pair = (12.0, 5.0)
    launch_variance: float = 1e-6
    beta: float = 2.0
    iterations: int = 50
    num_samples: int = 500
    num_elites: int = 20
    init_variance: float = 0.8
    goal_samples: int = 50

    def __post_init__(self) -> None:
        check_choice("objective", self.objective, OBJECTIVES)
        check_choice("velocity frame", self.velocity_frame, VELOCITY_FRAMES)
        for name in (
            "rollouts",
            "horizon",
            "iterations",
            "num_samples",
            "num_elites",
            "goal_samples",
        ):
            check_positive_int(name, getattr(self, name))
        if not 2 <= self.rollouts <= MAX_ROLLOUTS:
            raise ValueError(
                f"rollouts must lie in [2, {MAX_ROLLOUTS}] (at least 2 to fit a Gaussian), "
                f"got {self.rollouts}"
            )
        if self.num_elites > self.num_samples:
            raise ValueError("num_elites must not exceed num_samples")
        for name in (
            "dt",
            "mass",
            "friction",
            "gravity",
            "nominal_variance",
            "amplifier_std",
            "max_speed",
            "launch_variance",
            "beta",
            "init_variance",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.amplifier_variance) and self.amplifier_variance >= 0):
            raise ValueError(f"amplifier_variance must be >= 0, got {self.amplifier_variance!r}")
        if self.objective in POINT_OBJECTIVES and self.rollouts % self.goal_samples:
            raise ValueError(
                f"rollouts ({self.rollouts}) must be a multiple of goal_samples "
                f"({self.goal_samples}): the {self.objective} planner splits them over its plans"
            )
        low, high = self.map_low, self.map_high
        if (
            len(low) != 2
            or len(high) != 2
            or not all(h > lo for lo, h in zip(low, high, strict=True))
        ):
            raise ValueError("map_low and map_high must be (x, y) corners with high > low")
        check_covariance_rows("goal_covariance", self.goal_covariance, 2)
        points = {"goal_mean": self.goal_mean, "amplifier_center": self.amplifier_center}
        points.update({f"start_segment end {i}": p for i, p in enumerate(self.start_segment)})
        for name, point in points.items():
            if len(point) != 2 or not all(math.isfinite(v) for v in point):
                raise ValueError(f"{name} must be a finite (x, y) pair, got {point!r}")
            if not all(lo <= v <= h for lo, v, h in zip(low, point, high, strict=True)):
                raise ValueError(
                    f"{name} {tuple(point)} lies outside the map [{self.map_low}, {self.map_high}]"
                )
        if self.start_segment[0] == self.start_segment[1]:
            raise ValueError("start_segment ends must differ")

    @classmethod
    def reduced(cls, **changes: Any) -> Config:
        """A fast setting for tests: CEM 12 x 150 (K = 10), 4 goal samples, 200 rollouts,
        horizon 40 (the ball is at rest after about 25 steps)."""
        fast: dict[str, Any] = {
            "iterations": 12,
            "num_samples": 150,
            "num_elites": 10,
            "goal_samples": 4,
            "rollouts": 200,
            "horizon": 40,
        }
        return cls(**{**fast, **changes})

    @property
    def per_plan_rollouts(self) -> int:
        """Rollouts of each plan: all of them, or an even share for the point planners."""
        if self.objective in POINT_OBJECTIVES:
            return self.rollouts // self.goal_samples
        return self.rollouts
