"""``skillplan bench cli``: how fast the command line answers (issue 15: within 0.5 s).

Each case is one ``python -m skillplan.cli ARGS`` in a fresh process, timed from
start to exit: ``--help`` of the root and of every command, and argument errors (at
least one per command, each refused before torch loads). The cases run in turns
(case 1, case 2, ..., then again), so that a change in the machine's load hits all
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
from pathlib import Path
from typing import Any

import typer

from skillplan._checks import check_positive_int
from skillplan._paths import source_tree

__all__ = ["ERROR_CASES", "bench_cli", "help_cases"]

ERROR_CASES: tuple[tuple[str, ...], ...] = (
    ("solve", "--scene", "nosuch"),
    ("solve", "--execute", "-1"),
    ("solve", "--particles", "1000000000"),
    ("solve", "--model", "{tmp}/missing.safetensors"),
    ("plan", "dubins", "--goal-center", "100,0"),
    ("plan", "ball", "--goal-cov", "0.01,0.02,0.02,0.01"),
    ("plan", "intercept", "--horizon-min", "30"),
    ("plan", "arm", "--seeding", "nope"),
    ("collect", "--out", "{tmp}/data", "--pushes", "1000000000000"),
    ("collect", "--out", "{tmp}/data", "--pushes", "10", "--object", "nosuch"),
    ("train", "--data", "{tmp}/missing", "--out", "{tmp}/m.safetensors"),
    ("train", "--data", "{tmp}", "--out", "{tmp}/m.safetensors", "--config", "nope"),
    ("reproduce", "--only", "nosuch"),
    ("bench", "core", "--json", "{tmp}"),
    ("bench", "plan", "--task", "nope"),
    ("bench", "solve", "--scene", "nosuch"),
    ("bench", "collect", "--pusher", "nope"),
    ("bench", "cli", "--repeats", "0"),
    ("solve", "--seed", "x"),  # a usage error (Typer's), for comparison
)
"""Argument errors, one or more per command; ``{tmp}``: an empty temporary directory."""


def help_cases(app: typer.Typer) -> list[tuple[str, ...]]:
    """``--help`` of the root, of each group and of every command of ``app``."""
    cases: list[tuple[str, ...]] = [("--help",)]
    cases += [(c.name or "", "--help") for c in app.registered_commands]
    for group in app.registered_groups:
        commands = group.typer_instance.registered_commands if group.typer_instance else []
        cases.append((group.name or "", "--help"))
        cases += [(group.name or "", c.name or "", "--help") for c in commands]
    return cases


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
    app: typer.Typer,
    *,
    repeats: int = 5,
    quick: bool = False,
    before: Path | None = None,
) -> dict[str, Any]:
    """Median wall times of the cases (see the module doc), in turns, with ``before``'s.

    Args:
        app: the command line whose commands' ``--help`` are timed.
        repeats: turns over all cases (``quick``: one turn, the root ``--help`` and
            the argument errors only).
        before: another source tree, timed in the same turns.

    Returns:
        ``{"cases": {"skillplan ARGS": {"median_s", "times_s", "exit_code", "one_line",
        and with before: "before_median_s", "ratio", "same_stderr"}}, "help_max_s",
        "error_max_s", "repeats", "python", "load_average"}``; ``one_line``: the
        error was one ``skillplan: error:`` line.
    """
    check_positive_int("repeats", repeats)
    trees = {"after": Path(__file__).resolve().parents[2]}
    if before is not None:
        trees["before"] = source_tree(before)
    from skillplan.timing import load_average  # torch, in this process only

    helps = [("--help",)] if quick else help_cases(app)
    repeats = 1 if quick else repeats
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        cases = [*helps, *(tuple(a.replace("{tmp}", tmp) for a in c) for c in ERROR_CASES)]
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
