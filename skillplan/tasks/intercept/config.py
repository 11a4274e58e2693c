"""Intercept task settings (paper Sec. 8.3, App. D.3); see :mod:`skillplan.tasks.intercept.task`."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from skillplan._checks import check_choice, check_positive_int

if TYPE_CHECKING:
    from torch import Tensor

Point = tuple[float, float]
Disc = tuple[float, float, float]
GOAL_SPACES = ("position", "state")
ANNEAL = ("loop", "step")


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")


def _point(name: str, value: tuple[float, ...], size: int = 2) -> None:
    if len(value) != size or not all(math.isfinite(float(v)) for v in value):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")


@dataclass(frozen=True)
class Config:
    """Intercept scene and solver settings; defaults follow the paper's App. D.3 table.

    Units are metres and seconds. Solver: ``steps`` (the table's ``I``),
    ``num_samples`` (``N``), ``init_variance``/``final_variance`` (``sigma_0^2``,
    ``sigma_N^2``), ``horizon_max``/``horizon_min`` (``H_max``, ``H_min``); the
    remaining fields are the scene, which the paper does not list.

    Attributes:
        iterations_per_step: MPPI updates per MPC step (``K``, see module docstring).
        temperature: MPPI ``lambda``.
        penalty: MPPI weight on the summed obstacle violations of all sigma points.
        kl_far: KL divergence at (and beyond) which the horizon is ``horizon_max``.
        dt: integration step.
        max_accel: box bound on each acceleration component.
        agent_noise: spectral density of the agent's white-noise acceleration.
        agent_std: standard deviation of the agent's knowledge of its own position
            and velocity (self-localisation), the initial belief of every plan.
        target_model_noise: spectral density the filter's constant-velocity model
            assumes (the true target moves deterministically).
        target_velocity_std: prior standard deviation of the target's velocity.
        obs_std_min, obs_std_per_m: observation noise ``sigma(d)`` (module docstring).
        obstacles: discs ``(x, y, radius)``.
        agent_radius: clearance every sigma point keeps from the obstacles.
        capture_radius: the target counts as intercepted within this distance.
        beta: sigma-point spread of the unscented transform (paper Sec. 8.1).
        goal_space: ``"position"`` (the paper: the projected position belief is the
            goal, ``goal_map`` = agent position) or ``"state"`` (position and
            velocity: the agent also matches the target's projected velocity).
        anneal: ``"loop"`` or ``"step"``, where the variance schedule runs
            (:meth:`variances`).
    """

    steps: int = 70
    num_samples: int = 100
    init_variance: float = 0.02
    final_variance: float = 0.002
    horizon_max: int = 25
    horizon_min: int = 3
    iterations_per_step: int = 3
    temperature: float = 1.0
    penalty: float = 1e3
    kl_far: float = 300.0
    dt: float = 0.1
    max_accel: float = 1.0
    agent_start: Point = (0.0, -0.8)
    agent_noise: float = 5e-4
    agent_std: float = 0.005
    target_start: Point = (-1.0, 0.8)
    target_velocity: Point = (0.25, 0.0)
    target_model_noise: float = 1e-3
    target_velocity_std: float = 0.3
    obs_std_min: float = 0.02
    obs_std_per_m: float = 0.03
    obstacles: tuple[Disc, ...] = ((-0.45, 0.0, 0.15), (0.1, -0.05, 0.15), (0.6, 0.05, 0.15))
    agent_radius: float = 0.03
    capture_radius: float = 0.08
    beta: float = 2.0
    goal_space: str = "position"
    anneal: str = "loop"

    def __post_init__(self) -> None:
        check_choice("goal space", self.goal_space, GOAL_SPACES)
        check_choice("anneal", self.anneal, ANNEAL)
        for name in ("steps", "num_samples", "horizon_max", "horizon_min", "iterations_per_step"):
            check_positive_int(name, getattr(self, name))
        if self.horizon_min > self.horizon_max:
            raise ValueError(
                f"horizon_min ({self.horizon_min}) exceeds horizon_max ({self.horizon_max})"
            )
        for name in (
            "init_variance", "final_variance", "temperature", "kl_far", "dt", "max_accel",
            "agent_noise", "agent_std", "target_model_noise", "target_velocity_std",
            "obs_std_min", "capture_radius", "beta",
        ):  # fmt: skip
            _positive(name, getattr(self, name))
        for name in ("penalty", "obs_std_per_m", "agent_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        for name in ("agent_start", "target_start", "target_velocity"):
            _point(name, getattr(self, name))
        if not self.target_velocity[0] > 0:
            raise ValueError("the target moves left to right: target_velocity[0] must be > 0")
        for disc in self.obstacles:
            _point("obstacle", disc, 3)
            _positive("obstacle radius", disc[2])
            gap = math.dist(disc[:2], self.agent_start) - disc[2] - self.agent_radius
            if gap <= 0:
                raise ValueError(f"agent_start {self.agent_start} lies inside obstacle {disc}")

    @classmethod
    def reduced(cls) -> Config:
        """A fast setting for tests: 40 MPC steps, 2 MPPI updates per step.

        It intercepts (about step 30) but, with fewer updates, tracks less tightly.
        """
        return cls(steps=40, iterations_per_step=2)

    def observation_std(self, distance: Tensor) -> Tensor:
        """``sigma(d) = obs_std_min + obs_std_per_m * d`` (module docstring), ``[...]``."""
        return self.obs_std_min + self.obs_std_per_m * distance

    def variances(self, step: int) -> tuple[float, float]:
        """MPPI ``(sigma^2 at the first, at the last)`` update of MPC step ``step``.

        ``anneal="loop"``: linear over all ``steps * iterations_per_step`` updates of
        the closed loop; ``"step"``: from ``init_variance`` to ``final_variance``
        within every MPC step.
        """
        k = self.iterations_per_step
        if self.anneal == "step":
            return self.init_variance, self.final_variance
        total = self.steps * k

        def at(update: int) -> float:
            frac = 0.0 if total == 1 else update / (total - 1)
            return self.init_variance + frac * (self.final_variance - self.init_variance)

        return at(step * k), at(step * k + k - 1)


def obstacle_violation(config: Config) -> Callable[[Tensor], Tensor]:
    """``x [..., n] -> [..., k]``: ``r_k + agent_radius - ||p - c_k||`` (``<= 0`` clear)."""
    import torch

    discs = torch.tensor(config.obstacles, dtype=torch.float64).reshape(-1, 3)
    centres, radii = discs[:, :2], discs[:, 2] + config.agent_radius

    def fn(x: Tensor) -> Tensor:  # one hypot over [..., k]: faster than a norm over size 2
        return radii - torch.hypot(x[..., 0, None] - centres[:, 0], x[..., 1, None] - centres[:, 1])

    return fn
