"""Reaching a pose-mixture grasp goal with the 7-DOF KUKA iiwa (Sec. 8.4, App. D.4).

Its entry points live in :mod:`~skillplan.tasks.arm.task` and are read from here on first
use (``arm.run(arm.Config())``), so that importing the light
:mod:`~skillplan.tasks.arm.config` does not load torch. Modules: chain, config, density,
dynamics, goal, ik, kinematics, planner, study, task, viz.
"""

from skillplan.tasks import task_exports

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

__getattr__, __dir__ = task_exports(__name__, __all__)
