"""``skillplan bench cli``: how fast the command line answers (issue 15: within 0.5 s).

Each case is one ``python -m skillplan.cli ARGS`` in a fresh process, timed from
start to exit (the cases: :mod:`skillplan.cli.cases`, ``--help`` of the root and of
every command, and argument errors, each refused before torch loads). The cases run in
turns (case 1, case 2, ..., then again), so that a change in the machine's load hits all
alike; the figure of a case is its median. ``before`` times the same cases against
another source tree (e.g. ``git archive OLD | tar -x -C /tmp/old``) in the same turns.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import skillplan
from skillplan._checks import check_positive_int
from skillplan._paths import source_tree
from skillplan.timing import load_average

__all__ = ["bench_cli"]


def _run(tree: Path, args: tuple[str, ...], cwd: str) -> tuple[float, int, str]:
    """Wall time, exit code and stderr of ``python -m skillplan.cli ARGS`` run from ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        check=False,
    )
    return time.perf_counter() - start, proc.returncode, proc.stderr


def bench_cli(
    cases: Sequence[tuple[str, ...]],
    *,
    repeats: int = 5,
    before: Path | None = None,
) -> dict[str, Any]:
    """Median wall times of the cases (see the module doc), in turns, with ``before``'s.

    Args:
        cases: the arguments of each case (``{tmp}``: an empty temporary directory);
            those ending in ``--help`` count as help, the others as errors.
        repeats: turns over all cases.
        before: another source tree, timed in the same turns.

    Returns:
        ``{"cases": {"skillplan ARGS": {"median_s", "times_s", "exit_code", "one_line",
        and with before: "before_median_s", "ratio", "same_stderr"}}, "help_max_s",
        "error_max_s", "repeats", "python", "load_average"}``; ``one_line``: the
        error was one ``skillplan: error:`` line.
    """
    check_positive_int("repeats", repeats)
    trees = {"after": Path(skillplan.__file__).resolve().parents[1]}
    if before is not None:
        trees["before"] = source_tree(before)
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        cases = [tuple(a.replace("{tmp}", tmp) for a in c) for c in cases]
        runs: dict[tuple[str, tuple[str, ...]], list[tuple[float, int, str]]] = {
            (t, c): [] for t in trees for c in cases
        }
        for _ in range(repeats):
            for case in cases:
                for name, tree in trees.items():
                    runs[name, case].append(_run(tree, case, tmp))
        report_cases = {}
        for case in cases:
            after = runs["after", case]
            times = [t for t, _, _ in after]
            code, err = after[-1][1], after[-1][2].replace(tmp, "{tmp}")
            row: dict[str, Any] = {
                "median_s": statistics.median(times),
                "times_s": times,
                "exit_code": code,
                "one_line": code == 0 or (err.count("\n") == 1 and err.startswith("skillplan: ")),
            }
            if before is not None:
                old = runs["before", case]
                row["before_median_s"] = statistics.median(t for t, _, _ in old)
                row["ratio"] = row["before_median_s"] / row["median_s"]
                row["same_stderr"] = old[-1][2].replace(tmp, "{tmp}") == err
            label = "skillplan " + " ".join(case).replace(tmp, "TMP")
            report_cases[label] = row
    helped = [r["median_s"] for k, r in report_cases.items() if k.endswith("--help")]
    errors = [r["median_s"] for k, r in report_cases.items() if not k.endswith("--help")]
    return {
        "cases": report_cases,
        "help_max_s": max(helped),
        "error_max_s": max(errors),
        "repeats": repeats,
        "before": None if before is None else str(before),
        "python": sys.version.split()[0],
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "load_average": {"before": load_before, "after": load_average()},
    }
