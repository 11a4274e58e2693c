"""``skillplan bench ...``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from skillplan.cli import summaries
from skillplan.cli.common import (
    JsonOption,
    SeedOption,
    bench_app,
    check_outputs,
    emit,
    reduced_option,
    seed_everything,
)


@bench_app.command("core")
def core(
    quick: Annotated[bool, reduced_option("Tiny sizes (a smoke test)")] = False,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Batched UT rollout vs a Python loop; one MPPI iteration vs pytorch_mppi.

    Example: skillplan bench core --json bench-core.json
    """
    check_outputs({"--json": json_path})
    from skillplan.bench.core import bench_core

    seed_everything(seed)
    report = bench_core(quick=quick, seed=seed, phase=lambda label: typer.echo(label, err=True))
    emit(report, json_path, summaries.timings(report))


@bench_app.command("plan")
def plan(
    task: Annotated[
        list[str] | None,
        typer.Option(help="Task(s) to time (repeatable); default: every registered task."),
    ] = None,
    quick: Annotated[bool, reduced_option("Reduced settings (a smoke test)")] = False,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Plan times at the paper's settings for the analytic tasks, each next to the old
    implementation's figure from the same run (interleaved, medians).

    Example: skillplan bench plan --task dubins --task ball --json bench-plan.json
    """
    from skillplan.tasks import TASKS, check_task

    check_outputs({"--json": json_path})
    names = [check_task(name) for name in task or list(TASKS)]  # unknown names fail first
    from skillplan.bench.plan import bench_plan

    seed_everything(seed)
    report = bench_plan(names, quick=quick, seed=seed)
    emit(report, json_path, summaries.timings(report))


@bench_app.command("solve")
def solve(
    scene: Annotated[str, typer.Option(help="Scene name or TOML file.")] = "cabinet-tall",
    quick: Annotated[
        bool, reduced_option("Small sizes, no full solve; with --before, reduced solves")
    ] = False,
    before: Annotated[
        Path | None,
        typer.Option(
            help="Another source tree: full default solves of both trees, alternating.",
            metavar="DIR",
        ),
    ] = None,
    repeats: Annotated[int, typer.Option(min=1, help="Solves per side with --before.")] = 2,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Skill planner: time per CEM iteration vs particles and plan length, and per full solve.

    With --before, full default solves of this tree and of another source tree (for
    example the code before a change: git archive OLD | tar -x -C /tmp/old), each in
    a fresh process, alternating, medians of their plan times.

    Example: skillplan bench solve --json bench-solve.json

    Example: skillplan bench solve --scene cabinet-dense --before /tmp/old
    """
    from skillplan._paths import scene_file, source_tree
    from skillplan._schema import read_toml

    check_outputs({"--json": json_path})
    read_toml(scene_file(scene), "scene")  # a missing or unreadable scene, before torch loads
    if before is not None:
        source_tree(before)
    from skillplan.bench.solve import bench_solve, bench_solve_before

    seed_everything(seed)
    if before is not None:
        report = bench_solve_before(
            before, [scene], [seed], repeats, quick, phase=lambda s: typer.echo(s, err=True)
        )
        emit(report, json_path, [_before_line(row) for row in report["rows"]])
        return
    if quick:
        report = bench_solve(
            scene,
            particles=(8, 16),
            steps=(1, 2),
            num_samples=16,
            repeats=1,
            full_solve=False,
            seed=seed,
        )
    else:
        report = bench_solve(scene, seed=seed)
    emit(report, json_path, summaries.timings(report))


@bench_app.command("cli")
def cli(
    repeats: Annotated[int, typer.Option(help="Turns over all cases (medians).")] = 5,
    before: Annotated[
        Path | None,
        typer.Option(
            help="Another source tree (e.g. git archive OLD | tar -x -C DIR) timed in the "
            "same turns.",
            metavar="DIR",
        ),
    ] = None,
    quick: Annotated[
        bool, reduced_option("One turn, the root --help and the argument errors only")
    ] = False,
    json_path: JsonOption = None,
) -> None:
    """Start-up times: --help of every command and argument errors, each in a fresh process.

    Example: skillplan bench cli --before /tmp/cli-before --json bench-cli.json
    """
    from skillplan._checks import check_positive_int
    from skillplan._paths import source_tree
    from skillplan.cli import app
    from skillplan.cli.cases import ERROR_CASES, help_cases

    check_outputs({"--json": json_path})
    check_positive_int("repeats", repeats)
    if before is not None:
        source_tree(before)
    helps = [("--help",)] if quick else help_cases(app)
    from skillplan.bench.cli import bench_cli  # torch (the load), in this process only

    report = bench_cli([*helps, *ERROR_CASES], repeats=1 if quick else repeats, before=before)
    emit(report, json_path, summaries.startup(report))


def _before_line(row: dict[str, Any]) -> str:
    """``scene seed K: plan X s, before Y s (ratio); steps and predicted success of each``."""
    t, last = row["plan_time_s"], {side: runs[-1] for side, runs in row["runs"].items()}
    plans = ", ".join(
        f"{side} {r['num_steps']} push(es), predicted {r['predicted_success']:.2f}"
        for side, r in last.items()
    )
    return (
        f"{row['scene']} seed {row['seed']}: plan {t['now']:.1f} s, before {t['before']:.1f} s"
        f" ({row['ratio']:.2f}x); {plans}"
    )
