"""Reaching a pose-mixture grasp goal with the 7-DOF KUKA iiwa (Sec. 8.4, App. D.4).

Its entry points live in :mod:`~skillplan.tasks.arm.task` and are read from here on first
use (``arm.run(arm.Config())``), so that importing the light
:mod:`~skillplan.tasks.arm.config` does not load torch. Modules: chain, config, density,
dynamics, goal, ik, kinematics, planner, study, task, viz.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "PAPER",
    "SEEDINGS",
    "START_CONFIG",
    "SUGAR_BOX_DIMS",
    "ArmPlannerConfig",
    "Config",
    "IKConfig",
    "Table",
    "plan_trial",
    "run",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("skillplan.tasks.arm.task"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
