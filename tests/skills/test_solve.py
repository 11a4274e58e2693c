"""``skillplan solve`` end to end (reduced search) and its bad-input errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from skillplan._paths import SCENES_DIR
from skillplan.skills.model.checkpoint import card_path
from skillplan.skills.plan.solve import DEFAULT_MODEL
from tests.tasks.check import check_cli_errors
from tests.test_viz import read_rrd


def run_solve(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "solve", "--no-progress", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )


def test_reduced_solve_end_to_end(tmp_path):
    """Plan (tiny CEM), execute twice in PyBullet, write JSON, Rerun and a figure."""
    out, rrd, png = tmp_path / "solve.json", tmp_path / "solve.rrd", tmp_path / "solve.png"
    run_solve(
        "--reduced",
        "--max-steps",
        "2",
        "--execute",
        "2",
        "--seed",
        "3",
        "--json",
        str(out),
        "--rerun",
        str(rrd),
        "--figure",
        str(png),
    )
    report = json.loads(out.read_text())
    assert report["scene"] == "cabinet-tall" and report["seed"] == 3
    assert 1 <= report["num_steps"] == len(report["steps"]) <= 2
    for step in report["steps"]:
        assert step["skill"] == "push" and set(step["params"]) >= {"yaw", "height", "travel"}
    assert report["executions"] == 2 and 0.0 <= report["executed_success_rate"] <= 1.0
    assert 0.0 <= report["predicted_success"] <= 1.0
    assert report["goal"]["poses"] == ["upright", "front", "back"]
    assert report["wall_time_s"] > 0 and "predicted_cross_entropy" in report
    rec = read_rrd(rrd)
    entities = rec["entities"]
    for path in (
        "/world/scene/cabinet",
        "/world/goal/samples",
        "/world/goal/components/0",
        "/world/plan/particles",
        "/world/plan/push",
        "/world/executed/final",
    ):
        assert path in entities, path
    assert max(entities["/world/plan/particles"]["step"]) == report["num_steps"]
    assert png.stat().st_size > 10_000


def test_same_seed_same_plan(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for path in (a, b):
        run_solve("--reduced", "--max-steps", "1", "--seed", "5", "--json", str(path))
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["steps"] == rb["steps"] and ra["cost"] == rb["cost"]


def test_accepted_flag_and_an_out_of_reach_goal(tmp_path):
    """A cabinet 1 m beyond any push: not accepted, not reachable, one warning line each;
    a reachable plan above --accept is accepted without a warning."""
    tall = (SCENES_DIR / "cabinet-tall.toml").read_text()
    far = tmp_path / "far.toml"
    far.write_text(tall.replace("opening_x = 0.72", "opening_x = 1.7"))
    out = tmp_path / "far.json"
    done = run_solve("--reduced", "--max-steps", "1", "--scene", str(far), "--json", str(out))
    report = json.loads(out.read_text())
    assert report["predicted_success"] == 0.0
    assert report["accepted"] is False and report["reachable"] is False
    warnings = [ln for ln in done.stderr.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "out of reach" in warnings[0]
    out = tmp_path / "tall.json"
    done = run_solve("--reduced", "--max-steps", "1", "--accept", "0.5", "--json", str(out))
    report = json.loads(out.read_text())
    assert report["predicted_success"] >= 0.5 and report["accepted"] is True
    assert "warning" not in done.stderr


def test_replan_executes_closed_loop(tmp_path):
    out = tmp_path / "replan.json"
    args = ["--reduced", "--scene", "cabinet-dense", "--execute", "2", "--replan"]
    run_solve(*args, "--json", str(out))
    report = json.loads(out.read_text())
    assert report["replan"] is True and report["executions"] == 2
    assert report["num_steps"] == 2 and report["replanned_executions"] == 2


@pytest.fixture()
def bad_inputs(tmp_path) -> list[list[str]]:
    tall = (SCENES_DIR / "cabinet-tall.toml").read_text()
    overlapping = tmp_path / "overlap.toml"
    overlapping.write_text(tall.replace("shelves = [0.33]", "shelves = [0.33, 0.34]"))
    floating = tmp_path / "floating.toml"
    floating.write_text(tall.replace("shelves = [0.33]", "shelves = [0.33, 0.9]"))
    other = tmp_path / "other.safetensors"
    shutil.copy(DEFAULT_MODEL, other)
    card = json.loads(card_path(DEFAULT_MODEL).read_text())
    card["object"]["mesh_sha256"] = "0" * 64
    card_path(other).write_text(json.dumps(card))
    return [
        ["--scene", "kitchen"],
        ["--scene", str(overlapping)],
        ["--scene", str(floating)],
        ["--model", str(other)],
        ["--model", str(tmp_path / "missing.safetensors")],
        ["--max-steps", "0"],
        ["--execute", "-1"],
        ["--replan"],
        ["--loss", "kl"],
        ["--projection", "X", "--terminal", "fit"],
        ["--terminal", "mean"],
    ]


def test_bad_input_exits_2_with_one_line(bad_inputs):
    check_cli_errors(["solve", "--reduced", "--no-progress"], bad_inputs)


def test_bench_solve_quick(tmp_path):
    out = tmp_path / "bench.json"
    subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "bench", "solve", "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    rows = json.loads(out.read_text())["cem_iteration"]
    assert {(r["particles"], r["steps"]) for r in rows} == {(8, 1), (8, 2), (16, 1), (16, 2)}
    assert all(r["cem_iteration_s"] > 0 for r in rows)


@pytest.mark.slow
def test_bench_solve_before_another_tree(tmp_path):
    """This tree against itself, reduced: both sides solve the same plan (same seed)."""
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "bench.json"
    args = ["bench", "solve", "--quick", "--before", str(root), "--repeats", "1"]
    done = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", *args, "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    (row,) = json.loads(out.read_text())["rows"]
    assert row["runs"]["now"][0]["theta"] == row["runs"]["before"][0]["theta"]
    assert row["plan_time_s"]["now"] > 0 and row["ratio"] > 0
    assert "cabinet-tall seed 0: plan" in done.stdout


def test_bench_solve_before_a_directory_without_the_package(tmp_path):
    bad = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "bench", "solve", "--before", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "holds no skillplan package" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
