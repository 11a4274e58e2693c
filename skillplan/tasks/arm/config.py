"""Settings of the arm-reaching task (paper Sec. 8.4, App. D.4): :class:`Config` and the
planner, IK and table settings it holds.

Apart from :mod:`skillplan.tasks.arm.task` (which re-exports them) so that the values are
checked before torch loads; the checks that need the robot or the goal mixture run
after them, importing what they need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from skillplan._checks import check_choice, check_positive_int

__all__ = [
    "SEEDINGS",
    "START_CONFIG",
    "SUGAR_BOX_DIMS",
    "ArmPlannerConfig",
    "Config",
    "IKConfig",
    "Table",
]

SEEDINGS = ("reachable", "modes", "none")
"""MPPI starts (:mod:`~skillplan.tasks.arm.planner`): IK seeds of the reachable
components' modes, of every component's, or none (the paper's zero start)."""

SUGAR_BOX_DIMS = (0.038, 0.089, 0.175)
"""YCB 004_sugar_box bounding box, metres, along the object frame's x, y, z."""


@dataclass(frozen=True)
class Table:
    """A horizontal table top ``z = height`` over ``x_range x y_range`` (robot base frame)."""

    height: float = 0.0
    x_range: tuple[float, float] = (0.4, 0.8)
    y_range: tuple[float, float] = (-0.4, 0.4)

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("x_range", self.x_range), ("y_range", self.y_range)):
            if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise ValueError(f"table {name} must be finite with high > low, got {(lo, hi)}")
        if not math.isfinite(self.height):
            raise ValueError("table height must be finite")


@dataclass(frozen=True)
class ArmPlannerConfig:
    """The belief, bounds and solver of the reach (paper App. D.4 for MPPI)."""

    horizon: int = 10
    iterations: int = 30
    num_samples: int = 500
    init_variance: float = 0.002
    final_variance: float = 0.0001
    temperature: float = 1.0
    max_joint_step: float = 0.25
    initial_joint_std: float = 0.002
    process_noise_std: float = 0.001
    sigma_beta: float = 3.0
    seeding: str = "reachable"
    starts_kept: int = 1
    seed_ik_restarts: int = 3


@dataclass
class IKConfig:
    """IK protocol: attempts, LM iterations and the FK success tolerance."""

    restarts: int = 10
    iterations: int = 100
    position_tol: float = 1e-3
    angle_tol: float = 1e-2


START_CONFIG = (0.0, 0.3, 0.0, -1.6, 0.0, 1.2, 0.0)
"""Joint angles of the start pose: palm 0.43 m above the table centre, facing down."""


@dataclass(frozen=True)
class Config:
    """Arm-reaching settings; defaults are the paper's (Sec. 8.4, App. D.4).

    Attributes:
        object_poses: random object poses (paper: 100).
        trials: planner seeds per object pose (paper: 10).
        goal_samples: goal samples per pose and per component in the study (paper: 100).
        object_pose: optional user pose ``(x, y, z, qx, qy, qz, qw)`` of the box
            instead of random poses (needs ``object_poses == 1``); it must rest
            on a face on the table, with a unit quaternion.
        start_config: the arm's initial joint angles.
        planner: belief, bounds and MPPI settings.
        ik: the IK reachability protocol.
        table: table top and the region object poses are drawn from.
        dims: box edges (YCB 004 sugar box); pregrasp_distance, position_std,
            concentrations: the goal mixture (:func:`grasp_mixture`).
        reach_quantile: chi^2_6 quantile of the "reached a component" region.
    """

    object_poses: int = 100
    trials: int = 10
    goal_samples: int = 100
    object_pose: tuple[float, ...] | None = None
    start_config: tuple[float, ...] = START_CONFIG
    planner: ArmPlannerConfig = field(default_factory=ArmPlannerConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    table: Table = field(default_factory=Table)
    dims: tuple[float, float, float] = SUGAR_BOX_DIMS
    pregrasp_distance: float = 0.08
    position_std: float = 0.01
    concentrations: tuple[float, float, float] = (400.0, 400.0, 100.0)
    reach_quantile: float = 0.99

    def __post_init__(self) -> None:
        for name in ("object_poses", "trials", "goal_samples"):
            check_positive_int(name, getattr(self, name))
        for name in ("horizon", "iterations", "num_samples", "starts_kept", "seed_ik_restarts"):
            check_positive_int(f"planner.{name}", getattr(self.planner, name))
        check_choice("planner.seeding", self.planner.seeding, SEEDINGS)
        check_positive_int("ik.restarts", self.ik.restarts)
        check_positive_int("ik.iterations", self.ik.iterations)
        p = self.planner
        positive = {
            "planner.init_variance": p.init_variance,
            "planner.final_variance": p.final_variance,
            "planner.temperature": p.temperature,
            "planner.max_joint_step": p.max_joint_step,
            "planner.initial_joint_std": p.initial_joint_std,
            "planner.process_noise_std": p.process_noise_std,
            "planner.sigma_beta": p.sigma_beta,
            "ik.position_tol": self.ik.position_tol,
            "ik.angle_tol": self.ik.angle_tol,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        if p.sigma_beta**2 < 7:
            raise ValueError("planner.sigma_beta must be >= sqrt(7) (non-negative centre weight)")
        if len(self.start_config) != 7:
            raise ValueError(f"start_config needs 7 joint angles, got {len(self.start_config)}")
        if not 0 < self.reach_quantile < 1:
            raise ValueError(f"reach_quantile must lie in (0, 1), got {self.reach_quantile}")
        if self.object_pose is not None:
            if len(self.object_pose) != 7:
                raise ValueError("object_pose must be (x, y, z, qx, qy, qz, qw)")
            if self.object_poses != 1:
                raise ValueError("object_pose fixes one object pose: set object_poses to 1")
        self._check_geometry()

    def _check_geometry(self) -> None:
        """The checks that need the robot's URDF and the goal mixture (torch), after
        the plain-value ones: joint limits, the object's resting pose, the mixture."""
        import torch

        from skillplan.tasks.arm.goal import check_object_pose, grasp_mixture
        from skillplan.tasks.arm.kinematics import KukaIiwa

        q0 = torch.tensor(self.start_config, dtype=torch.float64)
        if not bool(KukaIiwa().within_limits(q0)):
            raise ValueError("start_config violates the joint limits")
        if self.object_pose is not None:
            pose = torch.tensor(self.object_pose, dtype=torch.float64)
            check_object_pose(pose[:3], pose[3:], self.table, self.dims)
        grasp_mixture(self.dims, self.pregrasp_distance, self.position_std, self.concentrations)

    @classmethod
    def reduced(cls) -> Config:
        """2 object poses x 1 trial, 20 goal samples, small MPPI and IK budgets (tests)."""
        planner = ArmPlannerConfig(iterations=8, num_samples=64)
        return cls(
            object_poses=2, trials=1, goal_samples=20, planner=planner, ik=IKConfig(restarts=3)
        )
