"""The one kind of result every task's ``run`` and ``skillplan.skills.plan.solve.solve``
return: :class:`Report`, a JSON-serialisable mapping of report keys (the tests of each
task, ``tests/tasks/test_*.py``, and ``tests/skills/test_solve.py`` hold the keys each
promises).

Plumbing (layer 0): neither torch nor NumPy at import.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from skillplan.io import atomic_write_json, report_text

__all__ = ["Report", "ReportKeys"]

ReportKeys = Mapping[str, Any]
"""A report read as keys: a :class:`Report`, or its JSON read back."""


class Report(dict[str, Any]):
    """A run's outcome as report keys: a ``dict``, so ``report["key"]`` reads it.

    Values are JSON data; tensors and arrays are written as lists, non-finite floats
    as strings (:func:`skillplan.io.report_text`).
    """

    def to_json(self) -> str:
        """The report as indented JSON text, ending in a newline."""
        return report_text(self)

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_json` to ``path`` atomically (:mod:`skillplan.io`)."""
        return atomic_write_json(path, self)
