"""``skillplan solve``: push the scene's object into the cabinet (Sec. 8.5, App. E.1 and E.4)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillplan._options import default_of
from skillplan.cli import summaries
from skillplan.cli.common import (
    AddressOption,
    BackendOption,
    DeviceOption,
    FigureOption,
    JsonOption,
    RerunOption,
    SeedOption,
    WorkersOption,
    app,
    check_device,
    check_device_name,
    check_outputs,
    emit,
    reduced_option,
    seed_everything,
)
from skillplan.skills.plan.config import PlannerConfig


@app.command("solve")
def solve(
    scene: Annotated[
        str, typer.Option(help="Scene name under data/scenes, or a scene TOML file.")
    ] = "cabinet-tall",
    model: Annotated[
        Path | None,
        typer.Option(
            help="Push model checkpoint (default: the shipped model for the scene's object)."
        ),
    ] = None,
    max_steps: Annotated[int, typer.Option(help="Longest plan tried (pushes).")] = default_of(
        PlannerConfig, "max_steps"
    ),
    execute: Annotated[
        int, typer.Option(help="Run the plan this many times in PyBullet (0: plan only).")
    ] = 0,
    particles: Annotated[int, typer.Option(help="Belief particles per candidate.")] = default_of(
        PlannerConfig, "particles"
    ),
    num_samples: Annotated[
        int, typer.Option(help="CEM candidates per iteration (N).")
    ] = default_of(PlannerConfig, "num_samples"),
    num_elites: Annotated[int, typer.Option(help="CEM elites (K).")] = default_of(
        PlannerConfig, "num_elites"
    ),
    iterations: Annotated[
        int, typer.Option(help="CEM iterations per plan length (I).")
    ] = default_of(PlannerConfig, "iterations"),
    accept: Annotated[
        float, typer.Option(help="Predicted success at which a shorter plan is kept.")
    ] = default_of(PlannerConfig, "accept"),
    reduced: Annotated[
        bool, reduced_option("Tiny search settings for tests and smoke runs")
    ] = False,
    loss: Annotated[
        str, typer.Option(help="Goal loss: ce (cross-entropy) or kl.", metavar="ce|kl")
    ] = default_of(PlannerConfig, "loss"),
    projection: Annotated[
        str, typer.Option(help="I (E_belief[-log goal]) or M (E_goal[-log belief]).", metavar="I|M")
    ] = default_of(PlannerConfig, "projection"),
    terminal: Annotated[
        str,
        typer.Option(
            help="Score the predicted particles (particles) or a pose mixture fitted to them "
            "(fit; needed for kl and M).",
            metavar="particles|fit",
        ),
    ] = default_of(PlannerConfig, "terminal"),
    replan: Annotated[
        bool,
        typer.Option(
            "--replan",
            help="Closed loop with --execute: observe the object after each push and "
            "re-plan the rest.",
        ),
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show progress bars.")] = True,
    seed: SeedOption = 0,
    device: DeviceOption = "cpu",
    backend: BackendOption = "local",
    workers: WorkersOption = None,
    address: AddressOption = None,
    json_path: JsonOption = None,
    rerun: RerunOption = None,
    figure: FigureOption = None,
) -> None:
    """Plan pushes that put the scene's object in its cabinet, and optionally execute them.

    Generates the goal mixture over resting poses inside the cabinet (App. E.1),
    searches 1- then 2-push plans with CEM scored by Monte Carlo chaining through
    the learned push model (cross-entropy of the goal under the predicted
    particles plus collision costs), keeps the shortest plan predicted to succeed,
    and with --execute N runs it N times in PyBullet under the data's domain
    randomisation (--replan: closed loop, re-planning after each push). Prints
    scene, steps, predicted_success, accepted (false, with a warning, below
    --accept), executed_success_rate and wall_time_s.

    Examples:

      skillplan solve --execute 50 --rerun solve.rrd

      skillplan solve --scene cabinet-dense --execute 50 --json dense.json

      skillplan solve --scene my-cabinet.toml --max-steps 3 --figure plan.png

      skillplan solve --reduced --execute 2 --no-progress

      skillplan solve --scene cabinet-dense --execute 50 --replan

      skillplan solve --loss kl --projection M --terminal fit --execute 50

      skillplan solve --scene cabinet-dense --execute 500 --backend ray --workers 2

      skillplan solve --device cuda --execute 50
    """
    from skillplan._paths import scene_file
    from skillplan._schema import read_toml
    from skillplan.skills.model.card import checkpoint_file, read_card
    from skillplan.skills.plan.solve_options import check_solve_options

    check_outputs({"--json": json_path, "--rerun": rerun, "--figure": figure})
    check_device_name(device)
    if max_steps < 1:
        raise ValueError(f"--max-steps must be at least 1, got {max_steps}")
    if execute < 0:
        raise ValueError(f"--execute must be >= 0, got {execute}")
    if replan and execute == 0:
        raise ValueError("--replan re-plans during executions: give --execute N too")
    config = PlannerConfig(  # checked even with --reduced, which replaces the search sizes
        particles=particles,
        num_samples=num_samples,
        num_elites=num_elites,
        iterations=iterations,
        max_steps=max_steps,
        accept=accept,
        loss=loss,
        projection=projection,
        terminal=terminal,
    )
    if reduced:
        config = PlannerConfig.reduced(
            max_steps, accept, loss=loss, projection=projection, terminal=terminal
        )
    check_solve_options(execute, replan, backend, address, workers)
    read_toml(scene_file(scene), "scene")  # a missing or unreadable scene, before torch loads
    if model is not None:  # the file and its card; the weights are checked when loaded
        read_card(checkpoint_file(model))
    from skillplan.skills.plan.solve import solve as run_solve

    dev = check_device(device)
    seed_everything(seed)
    report = run_solve(
        scene,
        model,
        config,
        execute=execute,
        seed=seed,
        progress=progress,
        replan=replan,
        device=dev,
        backend=backend,
        workers=workers,
        address=address,
    )
    if not report["reachable"]:
        typer.echo(
            f"skillplan: warning: no plan of up to {max_steps} pushes puts any predicted pose "
            "in the goal: the model predicts it out of reach",
            err=True,
        )
    elif not report["accepted"]:
        typer.echo(
            f"skillplan: warning: plan not accepted: predicted success "
            f"{report['predicted_success']:.2f} < --accept {accept}",
            err=True,
        )
    if rerun is not None:
        from skillplan.skills.plan.solve_record import record_solve

        record_solve(report, rerun)
        report["rerun"] = str(rerun)
    if figure is not None:
        from skillplan.skills.plan.solve_record import plot_solve

        plot_solve(report, figure)
        report["figure"] = str(figure)
    emit(report, json_path, summaries.solve(report))
