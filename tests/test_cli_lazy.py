"""An instant command line (issue 15): ``--help`` and argument errors before the heavy imports.

Each test runs the real entry point in a fresh interpreter and reads ``sys.modules``
afterwards: importing ``skillplan.cli``, building every command's help and refusing
each argument error below must not load torch, PyBullet, Rerun, trimesh, SciPy,
matplotlib or Ray. The refusals are the exact lines the commands printed before their
imports were made lazy (commit 185f92d), so the laziness changes no behaviour.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from skillplan._paths import DATA_DIR, OBJECTS_DIR, SCENES_DIR, TRAINING_DIR

HEAVY = ["torch", "pybullet", "rerun", "trimesh", "scipy", "matplotlib", "ray"]
SAMPLE = DATA_DIR / "push-sample"

_HELP_SCRIPT = """
import json, sys
from typer.testing import CliRunner
from skillplan.cli import app
from skillplan.cli.cases import help_cases
runner = CliRunner()
codes = {" ".join(case): runner.invoke(app, list(case)).exit_code for case in help_cases(app)}
print(json.dumps({"codes": codes, "loaded": [m for m in HEAVY if m in sys.modules]}))
"""

_ERRORS_SCRIPT = """
import contextlib, io, json, sys
from skillplan.cli import main
out = []
for args in json.loads(sys.argv[1]):
    sys.argv = ["skillplan", *args]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code
    out.append([code, err.getvalue(), [m for m in HEAVY if m in sys.modules]])
print(json.dumps(out))
"""


def _python(script: str, *args: str) -> object:
    code = f"HEAVY = {HEAVY!r}\n{script}"
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=True
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_command_line_and_every_help_load_no_heavy_library():
    result = _python(_HELP_SCRIPT + "\n")
    assert isinstance(result, dict)
    assert len(result["codes"]) > 15 and set(result["codes"].values()) == {0}, result["codes"]
    assert result["loaded"] == [], "skillplan --help loads " + ", ".join(result["loaded"])


LIGHT = [
    "skillplan._checks",
    "skillplan._options",
    "skillplan.tasks.arm.config",
    "skillplan.tasks.ball.config",
    "skillplan.tasks.dubins.config",
    "skillplan.tasks.intercept.config",
    "skillplan.skills.data.collect_spec",
    "skillplan.skills.model.card",
    "skillplan.skills.model.spec",
    "skillplan.skills.objects.spec",
    "skillplan.skills.plan.config",
    "skillplan.skills.sim.push_sampling",
    "skillplan.skills.sim.config",
    "skillplan.skills.plan.solve_options",
    "skillplan.skills.model.train_config",
    "skillplan.reproduce.experiments",
]


def test_the_settings_modules_import_neither_torch_nor_numpy():
    script = f"import {', '.join(LIGHT)}\nimport json, sys\n"
    script += "print(json.dumps([m for m in [*HEAVY, 'numpy'] if m in sys.modules]))\n"
    assert _python(script) == []


def _names(directory: Path, suffix: str = ".toml") -> str:
    return ", ".join(sorted(p.stem for p in directory.glob(f"*{suffix}")))


def _cases(tmp: Path) -> list[tuple[list[str], str]]:
    """(arguments, the whole line on stderr) for each command."""
    out, bad_object = tmp / "m.safetensors", tmp / "mug.toml"
    bad_object.write_text('mesh = "mug.obj"\nmass = 0.3\n')
    train = ["train", "--data", str(SAMPLE), "--out", str(out)]
    collect = ["collect", "--out", str(tmp / "d"), "--pushes", "10"]
    runs = (
        "arm, arm/study, ball, ball/ce, ball/deterministic, ball/kl, ball/logpdf, dubins, "
        "dubins/classifier, dubins/dirac, dubins/dirac-beta0.2, dubins/gaussian, "
        "dubins/gmm-I-mode0, dubins/gmm-I-mode1, dubins/gmm-M, dubins/truncated, "
        "dubins/uniform, e3, e3/card, intercept, intercept/seeds, solve, solve/cabinet-dense, "
        "solve/cabinet-tall"
    )
    return [
        (["solve", "--scene", "nosuch"], f"unknown scene 'nosuch'; shipped: {_names(SCENES_DIR)}"),
        (
            ["solve", "--scene", str(tmp / "none.toml")],
            f"scene file {tmp / 'none.toml'} does not exist",
        ),
        (["solve", "--model", str(out)], f"model checkpoint {out} does not exist"),
        (["solve", "--execute", "-1"], "--execute must be >= 0, got -1"),
        (
            ["solve", "--execute", str(10**9)],
            "execute must be an integer in [0, 10000], got 1000000000",
        ),
        (
            ["solve", "--particles", str(10**9)],
            "num_samples x particles = 256000000000 exceeds 1048576 model evaluations per push "
            "step (about 2.7 GB of network activations)",
        ),
        (
            ["solve", "--loss", "kl"],
            "terminal='particles' gives the I-projection cross-entropy only (particles have no "
            "density for loss='kl', projection='I'); use terminal='fit'",
        ),
        (
            ["solve", "--replan", "--execute", "2", "--backend", "ray"],
            "closed-loop executions (--replan) run with --backend local only",
        ),
        (["solve", "--device", "meta"], "unknown device 'meta'; use cpu, cuda or cuda:N"),
        (
            ["plan", "dubins", "--goal-center", "100,0"],
            "goal outside the world: point (100, 0) of the uniform goal lies outside the bounds "
            "((-1.0, 7.0), (-4.0, 4.0))",
        ),
        (
            ["plan", "dubins", "--goal", "uniform", "--projection", "I"],
            "the uniform goal has finite support: its I-projection is infinite off the support; "
            "use projection M (paper Sec. 5.2.4)",
        ),
        (
            ["plan", "ball", "--goal-cov", "0.01,0.02,0.02,0.01"],
            "goal_covariance is not positive definite",
        ),
        (
            ["plan", "ball", "--goal-center", "10"],
            "--goal-center must be 2 comma-separated numbers, got '10'",
        ),
        (
            ["plan", "intercept", "--horizon-min", "30"],
            "horizon_min (30) exceeds horizon_max (25)",
        ),
        (["plan", "intercept", "--seeds", "0"], "seeds must be a positive integer, got 0"),
        (
            ["plan", "arm", "--seeding", "nope"],
            "unknown planner.seeding 'nope'; expected one of reachable, modes, none",
        ),
        (
            ["plan", "arm", "--object-pose", "0.6,0,0.019,0,0,0,1"],
            "object_pose fixes one object pose: set object_poses to 1",
        ),
        (
            ["collect", "--out", str(tmp / "d"), "--pushes", str(10**12)],
            "pushes x (1 + noops) = 6e+12 rows exceed 1e+08: train holds every row in memory "
            "(281 B each, 28 GB at the bound)",
        ),
        ([*collect, "--pusher", "nope"], "unknown pusher 'nope'; expected one of ee, kuka"),
        ([*collect, "--focus", "2"], "focus must lie in [0, 1], got 2.0"),
        (
            [*collect, "--object", "nosuch"],
            f"unknown object 'nosuch'; shipped objects: {_names(OBJECTS_DIR)}",
        ),
        (
            [*collect, "--object", str(bad_object)],
            f"object {bad_object}: mesh file {tmp / 'mug.obj'} does not exist",
        ),
        ([*collect, "--workers", "0"], "workers must be a positive integer, got 0"),
        (
            ["train", "--data", str(tmp / "none"), "--out", str(out)],
            f"{tmp / 'none'} holds no manifest.json: not a push dataset",
        ),
        (
            [*train, "--config", "nope"],
            f"unknown training config 'nope'; shipped: {_names(TRAINING_DIR)}",
        ),
        (
            [*train, "--components", str(10**6)],
            "a model with components 1000000 and hidden [256, 256] has 7.97e+09 parameters, "
            "more than the 1e+08 that fit (weights, gradients and AdamW state)",
        ),
        (
            ["train", "--data", str(SAMPLE), "--out", str(tmp / "m.pt")],
            f"--out must name a .safetensors file, got {tmp / 'm.pt'}",
        ),
        (
            ["reproduce", "--only", "nosuch"],
            f"unknown experiment or run 'nosuch'; expected one of {runs}",
        ),
        (["reproduce", "--backend", "nope"], "unknown backend 'nope'; expected one of local, ray"),
        (["bench", "core", "--json", str(tmp)], f"--json {tmp} is a directory"),
        (
            ["bench", "plan", "--task", "nope"],
            "unknown task 'nope'; expected one of dubins, ball, intercept, arm",
        ),
        (
            ["bench", "solve", "--scene", "nosuch"],
            f"unknown scene 'nosuch'; shipped: {_names(SCENES_DIR)}",
        ),
        (
            ["bench", "collect", "--pusher", "nope"],
            "unknown pusher 'nope'; expected one of ee, kuka",
        ),
        (["bench", "cli", "--repeats", "0"], "repeats must be a positive integer, got 0"),
        (
            ["bench", "cli", "--before", str(tmp)],
            f"--before {tmp} holds no skillplan package (skillplan/__init__.py)",
        ),
    ]


def test_argument_errors_answer_in_the_same_line_before_the_heavy_imports(tmp_path: Path):
    cases = _cases(tmp_path)
    results = _python(_ERRORS_SCRIPT, json.dumps([args for args, _ in cases]))
    assert isinstance(results, list)
    for (code, err, loaded), (args, line) in zip(results, cases, strict=True):
        assert code == 2, (args, err)
        assert err == f"skillplan: error: {line}\n", args
        assert loaded == [], f"skillplan {' '.join(args)} loaded {', '.join(loaded)}"
    assert not (tmp_path / "d").exists() and not (tmp_path / "m.safetensors").exists()


def test_every_command_has_a_fast_argument_error(tmp_path: Path):
    """The cases above and ``bench cli``'s cover every command."""
    from skillplan.cli import app
    from skillplan.cli.cases import ERROR_CASES, help_cases

    commands = {case[:-1] for case in help_cases(app) if len(case) > 1}
    commands -= {(g.name,) for g in app.registered_groups}
    for covered in ([args for args, _ in _cases(tmp_path)], ERROR_CASES):
        missing = [c for c in commands if not any(tuple(a[: len(c)]) == c for a in covered)]
        assert not missing, missing


def test_bench_cli_quick_times_help_and_errors_in_fresh_processes(tmp_path: Path):
    out = tmp_path / "bench-cli.json"
    proc = subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "bench", "cli", "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    cases = report["cases"]
    assert cases["skillplan --help"]["exit_code"] == 0
    errors = {k: c for k, c in cases.items() if not k.endswith("--help")}
    assert len(errors) >= 15 and all(c["exit_code"] == 2 and c["one_line"] for c in errors.values())
    assert report["error_max_s"] == max(c["median_s"] for c in errors.values())
    assert set(report["load_average"]) == {"before", "after"} and report["repeats"] == 1
    assert proc.stdout.startswith("| command | exit | s |")
