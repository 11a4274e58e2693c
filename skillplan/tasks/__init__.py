"""The paper's analytic tasks (Sec. 8.1-8.4), one module each.

Every task module follows one contract, which ``tests/tasks/check.py`` checks:

- ``Config``: a frozen dataclass whose defaults are the paper's settings
  (appendix D tables); ``Config.reduced()`` gives a fast setting for tests.
- ``run(config, *, seed=0, rerun=None, progress=False) -> Report``: plans (and
  evaluates) the task, returns a :class:`~skillplan.report.Report` (a JSON-serialisable
  ``dict``) with the keys its test in ``tests/tasks/`` requires plus ``seed`` and
  ``config``; ``rerun`` is an ``.rrd`` path. Same seed, same report (wall times aside).
  Bad input raises ``ValueError``.

Their timings (``skillplan bench plan``) live in :mod:`skillplan.bench.plan`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import Any

TASKS = ("dubins", "ball", "intercept", "arm")


def check_task(name: str) -> str:
    """Refuse a name that is not in the registry (without importing any task)."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; expected one of {', '.join(TASKS)}")
    return name


def get_task(name: str) -> ModuleType:
    """Import a task module by registry name."""
    return importlib.import_module(f"skillplan.tasks.{check_task(name)}")


def task_exports(
    package: str, names: list[str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A task package's ``__getattr__`` and ``__dir__`` (PEP 562): ``names`` are read from its
    ``task`` module on first use, so that importing the package or its light ``config``
    does not load torch; any other name is refused without importing anything."""

    def getattr_(name: str) -> Any:
        if name in names:
            return getattr(importlib.import_module(f"{package}.task"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def dir_() -> list[str]:
        return sorted(names)

    return getattr_, dir_
