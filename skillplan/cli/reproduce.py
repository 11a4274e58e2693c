"""``skillplan reproduce``: the paper's experiments, one table (:mod:`skillplan.reproduce`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillplan.cli.common import (
    AddressOption,
    BackendOption,
    JsonOption,
    SeedOption,
    WorkersOption,
    app,
    check_outputs,
    emit,
    reduced_option,
)


@app.command("reproduce")
def reproduce(
    quick: Annotated[
        bool, reduced_option("Reduced settings (a few minutes on 2 cores) instead of the paper's")
    ] = False,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="Run only this experiment (dubins, ball, intercept, arm, e3, solve) or run "
            "(e.g. ball/kl); repeatable."
        ),
    ] = None,
    model: Annotated[
        Path | None,
        typer.Option(help="Push model for the E.3 rows and the solves (default: the shipped one)."),
    ] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar over the runs.")] = True,
    backend: BackendOption = "local",
    workers: WorkersOption = None,
    address: AddressOption = None,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Run every experiment of the paper that skillplan implements; print one table.

    Columns: experiment, metric, the paper's figure or stated outcome, where the
    paper says it, ours. Each row's run equals one CLI command with the same seed,
    recorded in the --json report with every row's numbers. Exits 1 if a run fails
    (its rows say why; the others still run). The full settings take hours (the arm
    study alone is 100 poses x 10 trials).

    Examples:

      skillplan reproduce --quick --json reproduce.json

      skillplan reproduce --quick --only ball --only intercept

      skillplan reproduce --only dubins/gmm-M --only e3 --seed 1

      skillplan reproduce --json reproduce-paper.json

      skillplan reproduce --backend ray --address auto --json reproduce-paper.json
    """
    from skillplan.reproduce.experiments import (
        markdown_table,  # the runs import their tasks when they run
    )
    from skillplan.reproduce.experiments import reproduce as run_reproduce

    check_outputs({"--json": json_path})
    report = run_reproduce(
        quick=quick,
        only=only or (),
        model=model,
        seed=seed,
        progress=progress,
        backend=backend,
        workers=workers,
        address=address,
    )
    footer = (
        f"{len(report['runs'])} runs, seed {seed}, "
        f"{'quick' if quick else 'paper'} settings, {report['wall_time_s']:.0f} s"
    )
    if quick:
        footer += (
            "\nquick settings search with a handful of samples and fewer runs: rows that "
            "miss the paper's figure (NOT reached, lower rates) are expected; run without "
            "--quick for the paper's settings"
        )
    emit(report, json_path, [markdown_table(report["rows"]), "", footer])
    if report["failed"]:
        typer.echo(f"failed: {', '.join(report['failed'])}", err=True)
        raise typer.Exit(1)
