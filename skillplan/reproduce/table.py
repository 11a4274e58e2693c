"""Rows of the ``skillplan reproduce`` table and their Markdown rendering."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["COLUMNS", "Row", "lookup", "markdown_table"]

COLUMNS = ("experiment", "metric", "paper", "source", "ours")


@dataclass
class Row:
    """One line of the table.

    Attributes:
        experiment: e.g. ``ball``.
        run: the run that produced it (``ball/kl``); summary rows name their inputs.
        metric: what is compared.
        paper: the paper's figure or stated outcome.
        source: where the paper says it (section, figure, appendix).
        ours: our figure, formatted.
        values: the report entries behind ``ours``, keyed by their dotted path in
            the run's report (``e3.middle.topple_frac``): what a test compares
            against the individual command's ``--json`` report.
        command: the equivalent CLI command (``None`` for file reads and summaries).
        seed: the seed of the run.
    """

    experiment: str
    run: str
    metric: str
    paper: str
    source: str
    ours: str
    values: dict[str, Any] = field(default_factory=dict)
    command: str | None = None
    seed: int | None = None


def lookup(report: Mapping[str, Any], path: str) -> Any:
    """``report["a"]["b"]`` for ``path = "a.b"``; ``KeyError`` naming the missing key."""
    value: Any = report
    for key in path.split("."):
        if not isinstance(value, dict) or key not in value:
            raise KeyError(f"report has no {path!r} (missing {key!r})")
        value = value[key]
    return value


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows (``Row`` as dicts) as a GitHub Markdown table with :data:`COLUMNS`."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(str(r[c])) for c in COLUMNS) + " |" for r in rows]
    return "\n".join(lines)
