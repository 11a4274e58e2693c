"""Rolling a ball to a goal region on a table with friction and a noise amplifier (Sec. 8.2,
App. D.2).

Its entry points live in :mod:`~skillplan.tasks.ball.task` and are read from here on first
use (``ball.run(ball.Config())``), so that importing the light
:mod:`~skillplan.tasks.ball.config` does not load torch. Modules: config, dynamics, plan,
task, viz.
"""

from __future__ import annotations

import importlib
from typing import Any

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


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("skillplan.tasks.ball.task"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
