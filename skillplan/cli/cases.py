"""The command line's own cases: every ``--help`` and fast argument errors.

``skillplan bench cli`` (:mod:`skillplan.bench.cli`) times them, each in a fresh
process; ``tests/test_cli_lazy.py`` checks that they cover every command.
"""

from __future__ import annotations

import typer

__all__ = ["ERROR_CASES", "help_cases"]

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
