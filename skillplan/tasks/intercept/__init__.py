"""Intercepting a moving target by MPPI in model-predictive control (Sec. 8.3, App. D.3).

Its entry points live in :mod:`~skillplan.tasks.intercept.task` and are read from here on
first use (``intercept.run(intercept.Config())``), so that importing the light
:mod:`~skillplan.tasks.intercept.config` does not load torch. Modules: config, kalman, loop,
task, viz.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["Config", "Episode", "run", "simulate", "study", "summarize"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("skillplan.tasks.intercept.task"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
