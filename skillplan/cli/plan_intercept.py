"""``skillplan plan intercept``: intercept a moving target with a Kalman goal belief (Sec. 8.3)."""

from __future__ import annotations

from typing import Annotated

import typer

from skillplan._options import default_of
from skillplan.backend import check_backend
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
    check_device,
    check_device_name,
    check_outputs,
    emit,
    plan_app,
    reduced_option,
    seed_everything,
)
from skillplan.tasks.intercept.config import Config as InterceptConfig


@plan_app.command("intercept")
def intercept(
    steps: Annotated[int, typer.Option(help="MPC steps (the paper's I).")] = default_of(
        InterceptConfig, "steps"
    ),
    num_samples: Annotated[int, typer.Option(help="MPPI samples per update (N).")] = default_of(
        InterceptConfig, "num_samples"
    ),
    iterations_per_step: Annotated[
        int, typer.Option(help="MPPI updates per MPC step.")
    ] = default_of(InterceptConfig, "iterations_per_step"),
    init_variance: Annotated[
        float, typer.Option(help="Initial MPPI sampling variance sigma_0^2.")
    ] = default_of(InterceptConfig, "init_variance"),
    final_variance: Annotated[
        float, typer.Option(help="Final MPPI sampling variance sigma_N^2.")
    ] = default_of(InterceptConfig, "final_variance"),
    anneal: Annotated[
        str, typer.Option(help="Variance schedule over the whole loop, or within each step.")
    ] = default_of(InterceptConfig, "anneal"),
    temperature: Annotated[float, typer.Option(help="MPPI temperature lambda.")] = default_of(
        InterceptConfig, "temperature"
    ),
    horizon_max: Annotated[int, typer.Option(help="Longest planning horizon H_max.")] = default_of(
        InterceptConfig, "horizon_max"
    ),
    horizon_min: Annotated[int, typer.Option(help="Shortest planning horizon H_min.")] = default_of(
        InterceptConfig, "horizon_min"
    ),
    kl_far: Annotated[
        float, typer.Option(help="KL divergence at which the horizon reaches H_max.")
    ] = default_of(InterceptConfig, "kl_far"),
    goal_space: Annotated[
        str, typer.Option(help="Goal over the target's position (paper) or position+velocity.")
    ] = default_of(InterceptConfig, "goal_space"),
    seeds: Annotated[
        int, typer.Option(help="Run seeds SEED .. SEED+N-1 and report intercept counts.")
    ] = 1,
    reduced: Annotated[
        bool, reduced_option("Fast test settings (overrides the solver options)")
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    backend: BackendOption = "local",
    workers: WorkersOption = None,
    address: AddressOption = None,
    seed: SeedOption = 0,
    device: DeviceOption = "cpu",
    json_path: JsonOption = None,
    rerun: RerunOption = None,
    figure: FigureOption = None,
) -> None:
    """Intercept a target moving left to right past obstacles, planning to its Kalman belief.

    MPPI in MPC plans, at every step, to the target belief projected to the end
    of an adaptive horizon (I-projection cross-entropy), then acts, observes the
    target (noise shrinks as the agent closes in) and updates the filter.
    Prints intercepted, intercept_step, final_distance and the tracking figures.

    Examples:

      skillplan plan intercept --json intercept.json --figure intercept.png

      skillplan plan intercept --rerun intercept.rrd

      skillplan plan intercept --seeds 10 --json intercept-seeds.json

      skillplan plan intercept --seeds 10 --backend ray --workers 2

      skillplan plan intercept --iterations-per-step 1 --steps 70 --num-samples 100

      skillplan plan intercept --reduced --no-progress
    """

    check_outputs({"--json": json_path, "--rerun": rerun, "--figure": figure})
    check_device_name(device)
    if seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds}")
    if reduced:
        config = InterceptConfig.reduced()
    else:
        config = InterceptConfig(
            steps=steps,
            num_samples=num_samples,
            iterations_per_step=iterations_per_step,
            init_variance=init_variance,
            final_variance=final_variance,
            anneal=anneal,
            temperature=temperature,
            horizon_max=horizon_max,
            horizon_min=horizon_min,
            kl_far=kl_far,
            goal_space=goal_space,
        )
    check_backend(backend, address, workers, device)
    from skillplan.devices import check_recording
    from skillplan.tasks import intercept as task

    dev = check_device(device)
    check_recording(dev, rerun, figure)
    seed_everything(seed)
    if seeds == 1:
        report = task.run(
            config, seed=seed, rerun=rerun, progress=progress, figure=figure, device=dev
        )
    else:
        report = task.study(
            config,
            range(seed, seed + seeds),
            progress=progress,
            rerun=rerun,
            figure=figure,
            backend=backend,
            workers=workers,
            address=address,
            device=dev,
        )
    emit(report, json_path, summaries.intercept(report))
