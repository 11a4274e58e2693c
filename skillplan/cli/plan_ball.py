"""``skillplan plan ball``: ball rolling past a noise amplifier (paper Sec. 8.2)."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from skillplan._options import default_of
from skillplan.cli import summaries
from skillplan.cli.common import (
    DeviceOption,
    FigureOption,
    GoalCenterOption,
    GoalCovOption,
    JsonOption,
    RerunOption,
    SeedOption,
    check_device,
    check_device_name,
    check_outputs,
    emit,
    parse_numbers,
    plan_app,
    reduced_option,
    seed_everything,
)
from skillplan.tasks.ball.config import Config as BallConfig


@plan_app.command("ball")
def ball(
    objective: Annotated[
        str,
        typer.Option(
            help="kl, ce (I-projection), logpdf or deterministic (point planners).",
            metavar="kl|ce|logpdf|deterministic",
        ),
    ] = default_of(BallConfig, "objective"),
    rollouts: Annotated[
        int, typer.Option(help="Stochastic rollouts for the evaluation (split over point plans).")
    ] = default_of(BallConfig, "rollouts"),
    goal_samples: Annotated[
        int, typer.Option(help="Goal samples (one plan each) for logpdf / deterministic.")
    ] = default_of(BallConfig, "goal_samples"),
    horizon: Annotated[int, typer.Option(help="Passive steps after the launch.")] = default_of(
        BallConfig, "horizon"
    ),
    goal_center: GoalCenterOption = None,
    goal_cov: GoalCovOption = None,
    iterations: Annotated[int, typer.Option(help="CEM iterations I.")] = default_of(
        BallConfig, "iterations"
    ),
    num_samples: Annotated[int, typer.Option(help="CEM samples per iteration N.")] = default_of(
        BallConfig, "num_samples"
    ),
    num_elites: Annotated[int, typer.Option(help="CEM elites K.")] = default_of(
        BallConfig, "num_elites"
    ),
    init_variance: Annotated[
        float, typer.Option(help="Initial CEM sampling variance sigma_0^2.")
    ] = default_of(BallConfig, "init_variance"),
    velocity_frame: Annotated[
        str, typer.Option(help="Launch-velocity coordinates CEM searches: aim or world.")
    ] = default_of(BallConfig, "velocity_frame"),
    reduced: Annotated[
        bool, reduced_option("Fast test settings (overrides the CEM / sample options)")
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar over the plans.")] = True,
    seed: SeedOption = 0,
    device: DeviceOption = "cpu",
    json_path: JsonOption = None,
    rerun: RerunOption = None,
    figure: FigureOption = None,
) -> None:
    """Plan the launch of a ball to a Gaussian goal past a noise amplifier.

    Prints kl_to_goal = KL(fit || goal) of a Gaussian fitted to the terminal
    positions of the stochastic rollouts, next to the paper's value.

    Examples:

      skillplan plan ball --objective kl --json ball-kl.json --figure ball-kl.png

      skillplan plan ball --objective ce --rerun ball-ce.rrd

      skillplan plan ball --objective logpdf --goal-samples 50 --rollouts 500

      skillplan plan ball --objective deterministic --reduced

      skillplan plan ball --goal-center 10,0.5 --goal-cov 0.04,0,0,0.01
    """

    check_outputs({"--json": json_path, "--rerun": rerun, "--figure": figure})
    check_device_name(device)
    settings: dict[str, Any] = {
        "objective": objective,
        "rollouts": rollouts,
        "velocity_frame": velocity_frame,
    }
    center = parse_numbers("--goal-center", goal_center, 2)
    cov = parse_numbers("--goal-cov", goal_cov, 4)
    if center is not None:
        settings["goal_mean"] = center
    if cov is not None:
        settings["goal_covariance"] = (cov[:2], cov[2:])
    if reduced:
        config = BallConfig.reduced(**settings)
    else:
        config = BallConfig(
            **settings,
            goal_samples=goal_samples,
            horizon=horizon,
            iterations=iterations,
            num_samples=num_samples,
            num_elites=num_elites,
            init_variance=init_variance,
        )
    from skillplan.devices import check_recording
    from skillplan.tasks import ball as task

    dev = check_device(device)
    check_recording(dev, rerun, figure)
    seed_everything(seed)
    report = task.run(config, seed=seed, rerun=rerun, progress=progress, figure=figure, device=dev)
    emit(report, json_path, summaries.ball(report))
