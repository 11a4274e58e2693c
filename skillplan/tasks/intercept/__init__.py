"""Intercepting a moving target by MPPI in model-predictive control (Sec. 8.3, App. D.3).

Its entry points live in :mod:`~skillplan.tasks.intercept.task` and are read from here on
first use (``intercept.run(intercept.Config())``), so that importing the light
:mod:`~skillplan.tasks.intercept.config` does not load torch. Modules: config, kalman, loop,
task, viz.
"""

from skillplan.tasks import task_exports

__all__ = ["Config", "Episode", "run", "simulate", "study", "summarize"]

__getattr__, __dir__ = task_exports(__name__, __all__)
