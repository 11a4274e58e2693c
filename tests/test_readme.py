"""The README's two set-up commands are what CI and users run; its commands exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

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


def test_installs_use_the_constraints_and_they_satisfy_the_ranges():
    """Every dependency is pinned in constraints.txt, within pyproject.toml's range."""
    import tomllib

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    for command in readme_commands():
        assert "-c constraints.txt" in command
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = [r for group in project["optional-dependencies"].values() for r in group]
    for text in project["dependencies"] + extras:
        req = Requirement(text)
        if req.name == "torch":  # pinned by the install command itself
            continue
        assert canonicalize_name(req.name) in pins, f"{req.name} is not in constraints.txt"
        assert req.specifier.contains(pins[canonicalize_name(req.name)]), str(req)


def test_gitignore_lists_no_tracked_file():
    import shutil
    import subprocess

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    ignored = subprocess.run(
        ["git", "ls-files", "--cached", "--ignored", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert ignored == []


def test_the_python_version_agrees_across_pyproject_and_readme():
    """``requires-python``, the classifiers, the tools' target and the README name one
    minimum version; it is the one whose standard library has ``tomllib``."""
    import re
    import tomllib

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    minimum = pyproject["project"]["requires-python"].removeprefix(">=")
    assert minimum == "3.11"  # tomllib is in the standard library from 3.11
    classifiers = pyproject["project"]["classifiers"]
    versions = [c.rsplit(" :: ", 1)[1] for c in classifiers if re.search(r":: 3\.\d+$", c)]
    assert min(versions, key=lambda v: tuple(map(int, v.split(".")))) == minimum
    assert pyproject["tool"]["ruff"]["target-version"] == "py" + minimum.replace(".", "")
    assert pyproject["tool"]["mypy"]["python_version"] == minimum
    assert f"Python {minimum} or newer" in README
    assert f'`requires-python = ">={minimum}"`' in README
