"""Planar navigation with Dubins-car primitives among spherical obstacles (Sec. 8.1, App. D.1).

Its entry points live in :mod:`~skillplan.tasks.dubins.task` and are read from here on first
use (``dubins.run(dubins.Config())``), so that importing the light
:mod:`~skillplan.tasks.dubins.config` does not load torch. Modules: config, figure, goals,
map, problem, task, world.
"""

from skillplan.tasks import task_exports

__all__ = [
    "Config",
    "Seed",
    "Setup",
    "bounds_constraint",
    "build",
    "clearance",
    "obstacle_constraint",
    "position",
    "route_seeds",
    "run",
    "solve",
]

__getattr__, __dir__ = task_exports(__name__, __all__)
