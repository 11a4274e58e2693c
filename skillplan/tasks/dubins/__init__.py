"""Planar navigation with Dubins-car primitives among spherical obstacles (Sec. 8.1, App. D.1).

Its entry points live in :mod:`~skillplan.tasks.dubins.task` and are read from here on first
use (``dubins.run(dubins.Config())``), so that importing the light
:mod:`~skillplan.tasks.dubins.config` does not load torch. Modules: config, figure, goals,
map, problem, task, world.
"""

from __future__ import annotations

import importlib
from typing import Any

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


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("skillplan.tasks.dubins.task"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
