"""``skillplan reproduce``: every experiment of the paper that skillplan implements, one table.

An experiment is a list of :class:`Run` s. A run calls a library entry point
(``skillplan.tasks.<task>.run``/``study``, ``skillplan.skills.plan.solve.solve``, or
reads a model card) with exactly the settings of one CLI command, recorded next
to its rows, so each number of the table can be re-derived by running that
command alone (``tests/test_reproduce.py`` does). Global RNGs are seeded before
every run as the CLI seeds them.

The "paper" column quotes the paper (``planning-to-goal-distributions.tex``):
its numbers where it gives some (ball, arm), its stated outcome otherwise.
Figures are numbered in the order of the source (Fig. 2 = ``fig:examples``,
Fig. 3 = ``fig:gmm_projections``, Fig. 4 = ``fig:amplifier``, Fig. 5 =
``fig:moving_target``, Fig. 7 = ``fig:skill_planning``, Fig. 10 =
``fig:push_model_compare``).

Settings: ``quick`` uses each task's reduced settings (``Config.reduced()``,
``solve --reduced``; the ball scored on the paper's 500 rollouts) and small study
sizes (under a minute on 2 cores); otherwise the
paper's (App. D tables; the arm study alone, 100 poses x 10 trials, takes over an
hour). The E.3 rows are read from the push model's card in both modes: the card
holds the comparison ``skillplan train`` computed when the model was made.
"""

from __future__ import annotations

import random
import shlex
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from skillplan._paths import DEFAULT_MODEL
from skillplan.backend import check_backend, ray_map, ray_runtime
from skillplan.report import Report, ReportKeys
from skillplan.reproduce.rows import (
    arm_rows,
    ball_rows,
    ball_summary,
    dubins_rows,
    e3_rows,
    intercept_rows,
    solve_rows,
)
from skillplan.reproduce.table import Row, markdown_table

__all__ = ["EXPERIMENTS", "SUMMARIES", "Row", "Run", "markdown_table", "plan_runs", "reproduce"]

EXPERIMENTS = ("dubins", "ball", "intercept", "arm", "e3", "solve")
SUMMARIES: dict[tuple[str, ...], Callable[[dict[str, ReportKeys]], list[Row]]] = {
    ("ball/kl", "ball/ce", "ball/deterministic"): ball_summary,
}
"""Rows across runs, added when all their runs ran and succeeded."""


@dataclass(frozen=True)
class Run:
    """One library call and the CLI command (``skillplan`` + ``args`` + ``--seed``) it equals.

    Attributes:
        experiment: one of :data:`EXPERIMENTS`.
        name: ``experiment/case``, e.g. ``ball/kl``.
        args: CLI arguments after ``skillplan`` (without ``--seed``); empty when the
            run only reads a file.
        execute: ``seed -> report`` (the command's ``--json`` report).
        rows: ``report -> rows`` of the table.
    """

    experiment: str
    name: str
    args: tuple[str, ...]
    execute: Callable[[int], ReportKeys] = field(repr=False, compare=False)
    rows: Callable[[ReportKeys], list[Row]] = field(repr=False, compare=False)

    def command(self, seed: int) -> str | None:
        """The equivalent shell command, or ``None`` for a run that reads a file."""
        return shlex.join(("skillplan", *self.args, "--seed", str(seed))) if self.args else None


def _seed_all(seed: int) -> None:
    """Seed Python, NumPy and torch global generators, as ``skillplan.cli`` does per command."""
    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - trimesh samples from the global RNG
    torch.manual_seed(seed)


def _dubins(quick: bool) -> list[Run]:
    from skillplan.tasks.dubins.config import Config

    cases: list[tuple[str, dict[str, Any]]] = [
        ("uniform", {"goal": "uniform"}),
        ("dirac", {"goal": "dirac"}),
        ("gaussian", {"goal": "gaussian"}),
        ("truncated", {"goal": "truncated"}),
        ("classifier", {"goal": "classifier"}),
        ("gmm-I-mode0", {"goal": "gmm", "init_mode": 0}),
        ("gmm-I-mode1", {"goal": "gmm", "init_mode": 1}),
        ("gmm-M", {"goal": "gmm", "projection": "M"}),
        ("dirac-beta0.2", {"goal": "dirac", "beta": 0.2}),
    ]
    runs = []
    for case, settings in cases:
        config = (Config.reduced if quick else Config)(**settings)
        args = ["plan", "dubins", *_flags(settings)] + (["--reduced"] if quick else [])

        def execute(seed: int, config: Config = config) -> ReportKeys:
            from skillplan.tasks import dubins

            return dubins.run(config, seed=seed)

        runs.append(Run("dubins", f"dubins/{case}", tuple(args), execute, dubins_rows(case)))
    return runs


def _ball(quick: bool) -> list[Run]:
    from skillplan.tasks.ball.config import OBJECTIVES, Config

    runs = []
    for objective in OBJECTIVES:
        config = (Config.reduced if quick else Config)(objective=objective, rollouts=500)
        args = ["plan", "ball", "--objective", objective, "--rollouts", "500", "--no-progress"]
        args += ["--reduced"] if quick else []

        def execute(seed: int, config: Config = config) -> ReportKeys:
            from skillplan.tasks import ball

            return ball.run(config, seed=seed)

        runs.append(Run("ball", f"ball/{objective}", tuple(args), execute, ball_rows(objective)))
    return runs


def _intercept(quick: bool) -> list[Run]:
    from skillplan.tasks.intercept.config import Config

    config = Config.reduced() if quick else Config()
    seeds = 3 if quick else 10
    args = ["plan", "intercept", "--seeds", str(seeds), "--no-progress"]
    args += ["--reduced"] if quick else []

    def execute(seed: int) -> ReportKeys:
        from skillplan.tasks import intercept

        return intercept.study(config, range(seed, seed + seeds))

    return [Run("intercept", "intercept/seeds", tuple(args), execute, intercept_rows)]


def _arm(quick: bool) -> list[Run]:
    from skillplan.tasks.arm.config import ArmPlannerConfig, Config, IKConfig

    planner, ik = ArmPlannerConfig(), IKConfig()  # Config's defaults
    if quick:  # Config.reduced()'s planner and IK budgets, more poses and samples
        poses, trials, samples, iterations, num_samples, restarts = 10, 2, 50, 8, 64, 3
    else:
        poses, trials, samples = Config.object_poses, Config.trials, Config.goal_samples
        iterations, num_samples, restarts = planner.iterations, planner.num_samples, ik.restarts

    def execute(seed: int) -> ReportKeys:
        from skillplan.tasks import arm

        config = Config(  # built here: checking it loads the robot (torch)
            object_poses=poses,
            trials=trials,
            goal_samples=samples,
            planner=replace(planner, iterations=iterations, num_samples=num_samples),
            ik=replace(ik, restarts=restarts),
        )
        return arm.run(config, seed=seed)

    options = {"object_poses": poses, "trials": trials, "goal_samples": samples}
    options |= {"iterations": iterations, "num_samples": num_samples, "ik_restarts": restarts}
    return [Run("arm", "arm/study", ("plan", "arm", *_flags(options)), execute, arm_rows)]


def _e3(model: Path) -> list[Run]:
    from skillplan.skills.model.card import read_card

    def execute(seed: int) -> ReportKeys:
        return read_card(model)

    return [Run("e3", "e3/card", (), execute, e3_rows)]


def _solve(quick: bool, model: Path) -> list[Run]:
    from skillplan.skills.plan.config import PlannerConfig

    if quick:  # the settings of ``skillplan solve --reduced``
        config = PlannerConfig.reduced()
    else:
        config = PlannerConfig()
    executions = 20 if quick else 50
    runs = []
    for scene in ("cabinet-tall", "cabinet-dense"):
        args = ["solve", "--scene", scene, "--execute", str(executions), "--no-progress"]
        args += ["--reduced"] if quick else []
        args += [] if model == DEFAULT_MODEL else ["--model", str(model)]

        def execute(seed: int, scene: str = scene) -> ReportKeys:
            from skillplan.skills.plan.solve import solve

            return solve(scene, model, config, execute=executions, seed=seed)

        runs.append(Run("solve", f"solve/{scene}", tuple(args), execute, solve_rows(scene)))
    return runs


def _flags(settings: dict[str, Any]) -> list[str]:
    """``{"init_mode": 1}`` -> ``["--init-mode", "1"]``."""
    return [a for k, v in settings.items() for a in (f"--{k.replace('_', '-')}", str(v))]


def plan_runs(quick: bool, model: Path | None = None) -> list[Run]:
    """Every run of every experiment, in table order; ``model`` defaults to the shipped one."""
    model = DEFAULT_MODEL if model is None else Path(model)
    return [
        *_dubins(quick),
        *_ball(quick),
        *_intercept(quick),
        *_arm(quick),
        *_e3(model),
        *_solve(quick, model),
    ]


def _select(runs: list[Run], only: Sequence[str]) -> list[Run]:
    if not only:
        return runs
    names = {r.experiment for r in runs} | {r.name for r in runs}
    unknown = [o for o in only if o not in names]
    if unknown:
        raise ValueError(
            f"unknown experiment or run {', '.join(map(repr, unknown))}; "
            f"expected one of {', '.join(sorted(names))}"
        )
    return [r for r in runs if r.experiment in only or r.name in only]


_RUN_ERRORS = (ValueError, RuntimeError, OSError, KeyError)
Outcome = tuple[ReportKeys, str | None, float]
"""A run's report (empty if it failed), its error (``"Type: message"``) and wall time."""


def _attempt(run: Run, seed: int) -> Outcome:
    """Seed the global RNGs as the CLI does, then execute the run."""
    _seed_all(seed)
    t0 = time.perf_counter()
    try:
        report, error = run.execute(seed), None
    except _RUN_ERRORS as err:
        report, error = {}, f"{type(err).__name__}: {err}"
    return report, error, time.perf_counter() - t0


def attempt_by_name(quick: bool, model: Path | None, name: str, seed: int) -> tuple[str, Outcome]:
    """:func:`_attempt` of the run called ``name``, rebuilt here: a Ray task's body."""
    (run,) = [r for r in plan_runs(quick, model) if r.name == name]
    return name, _attempt(run, seed)


def _outcomes(
    runs: list[Run],
    quick: bool,
    model: Path | None,
    seed: int,
    backend: str,
    workers: int | None,
    address: str | None,
    progress: bool,
) -> dict[str, Outcome]:
    """Every run's outcome, in this process one after another or as Ray tasks."""
    from tqdm import tqdm

    bar = tqdm(total=len(runs), desc="reproduce", unit="run", disable=not progress)
    outcomes: dict[str, Outcome] = {}
    if backend == "ray":
        with ray_runtime(workers, address):
            args = [(quick, model, run.name, seed) for run in runs]
            for name, outcome in ray_map(attempt_by_name, args):
                outcomes[name] = outcome
                bar.set_postfix_str(name)
                bar.update()
    else:
        for run in runs:
            bar.set_postfix_str(run.name)
            outcomes[run.name] = _attempt(run, seed)
            bar.update()
    bar.close()
    return outcomes


def reproduce(
    *,
    quick: bool = False,
    only: Sequence[str] = (),
    model: Path | None = None,
    seed: int = 0,
    progress: bool = False,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
) -> Report:
    """Run the experiments (all, or those named in ``only``) and collect the table.

    A run that raises is recorded (its rows say ``error: ...``) and the others go on;
    bad arguments (an unknown name in ``only``) raise ``ValueError`` before anything runs.
    ``backend="ray"`` runs the runs as Ray tasks (a local runtime of ``workers`` CPUs,
    or the cluster at ``address``); each run is seeded as here, so the table is the same.

    Returns:
        ``{"rows": [Row as dict], "runs": [{name, command, seed, wall_time_s, error}],
        "failed", "quick", "seed", "only", "model", "wall_time_s"}``.
    """
    check_backend(backend, address, workers)
    start = time.perf_counter()
    runs = _select(plan_runs(quick, model), only)
    rows: list[Row] = []
    records: list[dict[str, Any]] = []
    reports: dict[str, ReportKeys] = {}
    outcomes = _outcomes(runs, quick, model, seed, backend, workers, address, progress)
    for run in runs:
        report, error, wall_time = outcomes[run.name]
        if error is None:
            try:
                new = run.rows(report)
                reports[run.name] = report
            except _RUN_ERRORS as err:
                error = f"{type(err).__name__}: {err}"
        if error is not None:
            message = error.split(": ", 1)[-1]
            new = [Row(run.experiment, run.name, "(run failed)", "", "", f"error: {message}", {})]
        for row in new:
            row.run, row.command, row.seed = run.name, run.command(seed), seed
        rows += new
        records.append(
            {
                "name": run.name,
                "command": run.command(seed),
                "seed": seed,
                "wall_time_s": wall_time,
                "error": error,
            }
        )
    for needed, summary in SUMMARIES.items():
        if set(needed) <= reports.keys():
            extra = summary(reports)
            if not extra:
                continue
            for row in extra:
                row.seed = seed
            last = max(i for i, r in enumerate(rows) if r.experiment == extra[0].experiment)
            rows[last + 1 : last + 1] = extra  # after the experiment's own rows
    return Report(
        {
            "rows": [asdict(r) for r in rows],
            "runs": records,
            "failed": [r["name"] for r in records if r["error"]],
            "quick": quick,
            "backend": backend,
            "seed": seed,
            "only": list(only),
            "model": None if model is None else str(model),
            "wall_time_s": time.perf_counter() - start,
        }
    )
