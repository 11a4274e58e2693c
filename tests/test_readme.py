"""The README's two set-up commands are what CI and users run; its commands exist."""

from __future__ import annotations

import re
from pathlib import Path

import skillplan.cli.reproduce  # noqa: F401 - registers `reproduce` on the app
from skillplan.cli import app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def readme_commands() -> list[str]:
    return re.findall(r"```bash\n(python3 -m venv .*)\n```", README)


def test_readme_has_two_setup_commands():
    main_job, tests = readme_commands()
    assert "skillplan " in main_job
    assert "pytest" in tests


def test_ci_runs_exactly_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == readme_commands()[1]


def test_every_command_the_readme_names_exists():
    top = {c.name for c in app.registered_commands}
    groups = {
        g.name: {c.name for c in g.typer_instance.registered_commands}
        for g in app.registered_groups
    }
    code = "\n".join(re.findall(r"```[a-z]*\n(.*?)```", README, re.S))
    code += "\n" + "\n".join(re.findall(r"`([^`\n]+)`", README))
    named = re.findall(r"skillplan (plan|bench|[a-z]+)(?: ([a-z]+(?:\|[a-z|]+)?))?", code)
    assert len(named) > 10
    for command, sub in named:
        if command in groups:
            for name in sub.split("|") if sub else ():
                assert name in groups[command], f"README names skillplan {command} {name}"
        else:
            assert command in top, f"README names skillplan {command}"
    shown = {c for c, _ in named}
    assert top | set(groups) <= shown, "README tour misses a command"
