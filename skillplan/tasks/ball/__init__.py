"""Rolling a ball to a goal region on a table with friction and a noise amplifier (Sec. 8.2,
App. D.2).

Its entry points live in :mod:`~skillplan.tasks.ball.task` and are read from here on first
use (``ball.run(ball.Config())``), so that importing the light
:mod:`~skillplan.tasks.ball.config` does not load torch. Modules: config, dynamics, plan,
task, viz.
"""

from skillplan.tasks import task_exports

__all__ = [
    "OBJECTIVES",
    "PAPER_KL_TO_GOAL",
    "POINT_OBJECTIVES",
    "VELOCITY_FRAMES",
    "Config",
    "Outcome",
    "Scene",
    "plan_and_evaluate",
    "run",
    "summarize",
]

__getattr__, __dir__ = task_exports(__name__, __all__)
