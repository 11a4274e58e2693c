"""``skillplan reproduce``: its table holds the numbers the individual commands report.

Each run of the reproduction records the CLI command it equals; these tests run
that command on its own (in-process for the fast subset, in fresh processes for
the whole quick reproduction) and compare every number behind every row with the
command's ``--json`` report.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import skillplan.cli.reproduce  # noqa: F401 - registers the command on the app
from skillplan._paths import DATA_DIR
from skillplan.cli import app, main
from skillplan.reproduce.experiments import EXPERIMENTS, SUMMARIES, plan_runs, reproduce
from skillplan.reproduce.table import COLUMNS, lookup, markdown_table

ROOT = DATA_DIR.parent
PAPER = (
    Path(__file__).resolve().parents[1]
    / ".."
    / "shared"
    / "paper"
    / "planning-to-goal-distributions.tex"
)
"""The paper's source, where CI keeps it: ``../shared/paper/`` from the project root."""
runner = CliRunner()


def _run_reproduce(tmp_path: Path, *args: str) -> dict[str, Any]:
    out = tmp_path / "reproduce.json"
    result = runner.invoke(
        app, ["reproduce", "--quick", "--no-progress", *args, "--json", str(out)]
    )
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    # the printed table is the report's rows, and quick settings say that rows may miss
    assert markdown_table(report["rows"]) in result.output
    assert "rows that miss the paper's figure (NOT reached, lower rates) are expected" in (
        result.output
    )
    return report


def _in_process(command: str, out: Path) -> dict[str, Any]:
    args = shlex.split(command)
    assert args[0] == "skillplan"
    result = runner.invoke(app, [*args[1:], "--json", str(out)])
    assert result.exit_code == 0, result.output
    return json.loads(out.read_text())


def _in_subprocess(command: str, out: Path) -> dict[str, Any]:
    args = shlex.split(command)[1:]
    cmd = [sys.executable, "-m", "skillplan.cli", *args, "--json", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=900)
    return json.loads(out.read_text())


def _check_rows(report: dict[str, Any], individual: dict[str, dict[str, Any]]) -> int:
    """Compare every row value with the report of the run it came from; returns the count."""
    checked = 0
    for row in report["rows"]:
        assert set(COLUMNS) <= row.keys()
        assert row["values"], f"row {row['metric']!r} carries no numbers"
        for key, value in row["values"].items():
            run, path = key.split(":") if ":" in key else (row["run"], key)
            assert lookup(individual[run], path) == value, (row["metric"], key)
            checked += 1
    return checked


def test_quick_subset_matches_the_individual_commands(tmp_path):
    report = _run_reproduce(tmp_path, "--only", "ball/kl", "--only", "dubins/uniform")
    assert [r["name"] for r in report["runs"]] == ["dubins/uniform", "ball/kl"]
    assert report["failed"] == [] and report["seed"] == 0 and report["quick"]
    commands = {r["name"]: r["command"] for r in report["runs"]}
    assert "--reduced" in commands["ball/kl"] and "--seed 0" in commands["ball/kl"]
    individual = {
        name: _in_process(cmd, tmp_path / f"{name.replace('/', '-')}.json")
        for name, cmd in commands.items()
    }
    assert _check_rows(report, individual) >= 8
    ball = next(r for r in report["rows"] if r["run"] == "ball/kl")
    assert ball["paper"] == f"{individual['ball/kl']['paper_kl_to_goal']:.3f}"
    assert ball["ours"] == f"{individual['ball/kl']['kl_to_goal']:.3f}"


def test_e3_rows_are_the_trained_models_comparison(tmp_path):
    """Train a tiny model (training/tiny.toml on the sample data) and read its card back."""
    model = tmp_path / "tiny.safetensors"
    train = tmp_path / "train.json"
    args = ["train", "--data", str(DATA_DIR / "push-sample"), "--no-progress"]
    args += ["--config", str(ROOT / "training" / "tiny.toml"), "--out", str(model)]
    result = runner.invoke(app, [*args, "--json", str(train)])
    assert result.exit_code == 0, result.output
    report = _run_reproduce(tmp_path, "--only", "e3", "--model", str(model))
    rows = report["rows"]
    assert [r["run"] for r in rows][:3] == ["e3/card"] * 3
    assert _check_rows(report, {"e3/card": json.loads(train.read_text())}) >= 12
    assert all(r["source"].startswith("App. E.3") for r in rows)


def test_unknown_names_exit_2_with_one_line(monkeypatch, capsys):
    with pytest.raises(ValueError, match=r"'nosuch'.*ball/kl"):
        reproduce(quick=True, only=["nosuch"])
    argv = ["skillplan", "reproduce", "--quick", "--only", "dubins/nosuch"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as exit_info:
        main()
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "dubins/nosuch" in lines[0], lines


def test_every_experiment_has_runs_with_commands():
    for quick in (True, False):
        runs = plan_runs(quick)
        assert {r.experiment for r in runs} == set(EXPERIMENTS)
        assert len({r.name for r in runs}) == len(runs)
        for run in runs:
            command = run.command(3)
            if run.experiment == "e3":
                assert command is None  # read from the model card
                continue
            assert command is not None and command.endswith("--seed 3")
            assert ("--reduced" in command) == (quick and run.experiment != "arm"), command
    names = {r.name for r in plan_runs(True)}
    assert all(set(needed) <= names for needed in SUMMARIES)


@pytest.mark.skipif(
    not PAPER.exists(), reason=f"the paper's source is not at {PAPER.resolve()} (../shared/paper/)"
)
def test_paper_numbers_are_the_papers(tmp_path):
    """Every number quoted from the paper occurs in its source."""
    text = PAPER.read_text()
    from skillplan.tasks.arm.task import PAPER as ARM
    from skillplan.tasks.ball.task import PAPER_KL_TO_GOAL

    for value in [*ARM.values(), *PAPER_KL_TO_GOAL.values()]:
        assert f"{value:g}" in text, value


@pytest.mark.slow
def test_quick_reproduction_matches_every_command(tmp_path):
    """The whole ``reproduce --quick``, each run's command in a fresh process."""
    report = _run_reproduce(tmp_path)
    assert report["failed"] == []
    assert {r["experiment"] for r in report["rows"]} == set(EXPERIMENTS)
    individual = {}
    for run in report["runs"]:
        name = run["name"]
        if run["command"] is None:  # the E.3 card
            individual[name] = json.loads((DATA_DIR / "models" / "push-mdn3.json").read_text())
        else:
            individual[name] = _in_subprocess(
                run["command"], tmp_path / f"{name}.json".replace("/", "-")
            )
    assert _check_rows(report, individual) > 50


def test_a_failing_run_is_reported_and_exits_1(tmp_path):
    out = tmp_path / "r.json"
    missing = tmp_path / "none.safetensors"
    args = ["reproduce", "--quick", "--only", "e3", "--model", str(missing), "--json", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 1
    report = json.loads(out.read_text())
    assert report["failed"] == ["e3/card"]
    (row,) = report["rows"]
    assert row["ours"].startswith("error:") and "none.json" in row["ours"]
    assert report["runs"][0]["error"].startswith("ValueError")
