"""The command line: help, version, exit codes, JSON reports."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from skillplan import __version__
from skillplan.cli import app

runner = CliRunner()


def test_help_and_version():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "bench" in result.output
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_every_command_help_has_an_example():
    invocations = [[], *([c.name or ""] for c in app.registered_commands)]
    for group in app.registered_groups:
        invocations.append([group.name or ""])
        invocations += [
            [group.name or "", c.name or ""] for c in group.typer_instance.registered_commands
        ]
    for args in invocations:
        result = runner.invoke(app, [*args, "--help"])
        assert result.exit_code == 0, result.output
        assert "Example" in result.output, f"skillplan {' '.join(args)} --help lacks an example"
    assert len(invocations) > 10


def test_bench_core_quick_writes_a_report(tmp_path):
    out = tmp_path / "bench.json"
    result = runner.invoke(app, ["bench", "core", "--quick", "--json", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    # float64, batched against per-sequence: the same sums in another order (observed
    # 0 to 4e-15 on means of order 1), so rounding only
    assert report["unscented_rollout"]["max_abs_difference"] < 1e-10
    assert report["seed"] == 0


def test_bench_plan_quick_reports_old_and_new_with_the_load(tmp_path):
    out = tmp_path / "bench.json"
    result = runner.invoke(
        app, ["bench", "plan", "--quick", "--task", "intercept", "--json", str(out)]
    )
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert set(report["load_average"]) == {"before", "after"} and report["threads"] >= 1
    rates = report["intercept"]
    assert rates["mpc_steps_per_s"] > 0 and rates["mpc_steps_per_s_old"] > 0
    assert rates["same_horizons"]


def test_value_errors_exit_2_with_one_line():
    """Through the real console entry point: one line on stderr, exit code 2."""
    code = (
        "import sys; from skillplan.cli import main, common\n"
        "@common.bench_app.command('boom')\n"
        "def boom():\n"
        "    '''Example: boom'''\n"
        "    raise ValueError('covariance_matrix is not positive definite')\n"
        "sys.argv = ['skillplan', 'bench', 'boom']\n"
        "main()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines == ["skillplan: error: covariance_matrix is not positive definite"]


def test_unknown_option_is_a_usage_error():
    result = runner.invoke(app, ["bench", "core", "--no-such-option"])
    assert result.exit_code == 2


USAGE_ERRORS = [
    (["solve", "--particles", "abc"], "Invalid value for '--particles'"),
    (["train", "--out", "m.safetensors"], "Missing option '--data'"),
    (["plan", "ball", "--no-such-option"], "No such option: --no-such-option"),
    (["plan", "ball", "--goal-cov"], "'--goal-cov' requires an argument"),
    (["collect", "--out"], "'--out' requires an argument"),
    (["plan", "nonsense"], "No such command 'nonsense'"),
]


def test_usage_errors_exit_2_with_one_line():
    """Click's usage errors through the real entry point: one line naming the flag, not a box."""
    from tests.tasks.check import CLI_ERRORS_SCRIPT

    cases = [args for args, _ in USAGE_ERRORS]
    script = CLI_ERRORS_SCRIPT.format(cases=cases, command=[])
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    for (code, err), (args, message) in zip(results, USAGE_ERRORS, strict=True):
        assert code == 2, (args, err)
        assert err.count("\n") == 1 and err.startswith("skillplan: error: "), (args, err)
        assert message in err, (args, err)


def test_bare_group_still_prints_its_help():
    proc = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "plan"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "ball" in proc.stdout and "dubins" in proc.stdout
    assert proc.stderr == ""


def test_the_command_line_loads_without_the_heavy_libraries():
    """``skillplan --help`` answers before torch, NumPy, PyBullet, Rerun, trimesh or SciPy
    load: the command modules import them when a command runs."""
    code = (
        "import sys; import skillplan.cli; "
        "heavy = ['torch', 'numpy', 'pybullet', 'rerun', 'trimesh', 'scipy']; "
        "print([m for m in heavy if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    help_run = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "--help"], capture_output=True, text=True
    )
    assert help_run.returncode == 0 and "solve" in help_run.stdout


def test_unknown_devices_are_refused_by_name():
    from skillplan.cli.common import check_device

    for bad in ("meta", "gpu", "cuda:x", "cpu "):
        with pytest.raises(ValueError, match="unknown device"):
            check_device(bad)
    assert check_device("cpu").type == "cpu"


def test_summary_by_default_and_the_full_report_with_json_dash(tmp_path):
    """stdout: a few lines with the headline numbers of the report written to --json PATH;
    with --json - the report itself, the same as the file (wall times aside)."""
    import skillplan.cli.plan_ball  # noqa: F401  (registers ``plan ball``)

    out = tmp_path / "ball.json"
    args = ["plan", "ball", "--reduced", "--no-progress"]
    summary = runner.invoke(app, [*args, "--json", str(out)])
    assert summary.exit_code == 0, summary.output
    report = json.loads(out.read_text())
    lines = summary.stdout.splitlines()
    assert len(lines) <= 4 and f"KL(fit || goal) = {report['kl_to_goal']:.3g}" in lines[0]
    full = runner.invoke(app, [*args, "--json", "-"])
    assert full.exit_code == 0, full.output
    again = json.loads(full.stdout)
    times = {"plan_time_s", "wall_time_s"}
    assert {k: v for k, v in again.items() if k not in times} == {
        k: v for k, v in report.items() if k not in times
    }


def test_bench_core_names_its_phases_on_stderr():
    proc = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "bench", "core", "--quick"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert proc.stderr.splitlines() == [
        "unscented rollout: batched against a Python loop",
        "one MPPI iteration: ours against pytorch_mppi",
    ]
    assert proc.stdout.startswith("seed 0, threads 1\nunscented_rollout: batch 20")


def test_writing_a_recording_prints_no_rerun_banner(tmp_path):
    """Rerun's analytics notice ("Welcome to Rerun! ...", 20 lines) comes from its own
    ``rerun`` CLI on a first run (``rerun analytics disable`` opts out); our commands use
    the SDK only, which neither prints it nor writes analytics files. Checked with a fresh
    home (the autouse fixture points HOME and XDG_* at a temp dir)."""
    import os

    rrd = tmp_path / "ball.rrd"
    args = ["plan", "ball", "--reduced", "--no-progress", "--rerun", str(rrd)]
    proc = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", *args], capture_output=True, text=True
    )
    assert proc.returncode == 0 and rrd.stat().st_size > 0, proc.stderr
    assert proc.stderr == ""
    homes = [os.environ["HOME"], os.environ["XDG_CONFIG_HOME"], os.environ["XDG_DATA_HOME"]]
    assert not [p for home in homes for p in Path(home).rglob("*") if "rerun" in p.name.lower()]


def _report(*args: str) -> tuple[dict, str]:
    """``skillplan ARGS --json -`` in a subprocess: (report, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", *args, "--json", "-"],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout), proc.stderr


def test_one_spelling_for_vectors_and_for_the_fast_settings():
    """Vectors are one comma-separated argument in every command; --quick is --reduced."""
    goal = ["--goal-center", "10,0.5", "--goal-cov", "0.04,0,0,0.01", "--no-progress"]
    quick, _ = _report("plan", "ball", "--quick", *goal)
    reduced, _ = _report("plan", "ball", "--reduced", *goal)
    assert quick["goal_mean"] == [10.0, 0.5] and quick["goal_cov"] == [[0.04, 0.0], [0.0, 0.01]]
    assert quick["config"] == reduced["config"]
    dubins, err = _report("plan", "dubins", "--quick", "--goal-center", "2.2,0", "--no-progress")
    assert dubins["config"]["goal_center"] == [2.2, 0.0] and dubins["config"]["horizon"] == 15
    assert err == ""  # --no-progress: no bar


def test_plan_arm_has_reduced_and_no_progress():
    report, err = _report("plan", "arm", "--reduced", "--no-progress")
    assert report["config"]["object_poses"] == 2 and report["config"]["trials"] == 1
    assert report["config"]["goal_samples"] == 20 and err == ""
