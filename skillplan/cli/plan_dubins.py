"""``skillplan plan dubins``: the planar navigation task of the paper's Sec. 8.1."""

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
    ProgressOption,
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
from skillplan.tasks.dubins.config import Config as DubinsConfig


@plan_app.command("dubins")
def dubins(
    goal: Annotated[
        str,
        typer.Option(
            help="Goal family: uniform, dirac, gaussian, truncated, classifier, gmm.",
            metavar="uniform|dirac|gaussian|truncated|classifier|gmm",
        ),
    ] = default_of(DubinsConfig, "goal"),
    projection: Annotated[
        str | None,
        typer.Option(
            help="I or M (default: M for uniform/dirac/truncated, I for gaussian/classifier/gmm).",
            metavar="I|M",
        ),
    ] = None,
    beta: Annotated[
        float, typer.Option(help="Unscented sigma-point spread (paper: 2).")
    ] = default_of(DubinsConfig, "beta"),
    iterations: Annotated[
        int | None, typer.Option(help="NLP iterations (default: 200, the paper's; 60 reduced).")
    ] = None,
    backend: Annotated[
        str,
        typer.Option(
            help="NLP backend: SLSQP or trust-constr (SciPy), snopt or ipopt (Drake, "
            "multiple shooting; pip install 'skillplan[drake]')."
        ),
    ] = default_of(DubinsConfig, "backend"),
    init_route: Annotated[
        str,
        typer.Option(
            help="Seed route: auto (multi-start, keep the cheapest feasible plan), gap or above."
        ),
    ] = default_of(DubinsConfig, "init_route"),
    init_mode: Annotated[
        int, typer.Option(help="GMM mode (0 or 1) the seed drives to (I-projection picks it).")
    ] = default_of(DubinsConfig, "init_mode"),
    start: Annotated[
        str | None,
        typer.Option(help="Start mean 'x,y,phi' (default: the map's).", metavar="X,Y,PHI"),
    ] = None,
    goal_center: GoalCenterOption = None,
    goal_cov: GoalCovOption = None,
    reduced: Annotated[
        bool, reduced_option("Fast setting: T = 15, 60 iterations, a half-scale map, psi_max 1.2")
    ] = False,
    progress: ProgressOption = True,
    seed: SeedOption = 0,
    device: DeviceOption = "cpu",
    json_path: JsonOption = None,
    rerun: RerunOption = None,
    figure: FigureOption = None,
) -> None:
    """Plan the Dubins car to a goal distribution among circular obstacles (paper Sec. 8.1).

    Examples:

      skillplan plan dubins --goal uniform --figure uniform.png

      skillplan plan dubins --goal dirac --beta 0.2 --json narrow.json

      skillplan plan dubins --goal gmm --projection M --rerun gmm.rrd

      skillplan plan dubins --goal gmm --init-mode 1 --backend trust-constr

      skillplan plan dubins --goal uniform --backend snopt
    """

    check_outputs({"--json": json_path, "--rerun": rerun, "--figure": figure})
    check_device_name(device)
    cov = parse_numbers("--goal-cov", goal_cov, 4)
    settings: dict[str, Any] = {
        "goal": goal,
        "projection": projection,
        "beta": beta,
        "backend": backend,
        "init_route": init_route,
        "init_mode": init_mode,
        "start": parse_numbers("--start", start, 3),
        "goal_center": parse_numbers("--goal-center", goal_center, 2),
        "goal_covariance": None if cov is None else ((cov[0], cov[1]), (cov[2], cov[3])),
    }
    if iterations is not None:
        settings["iterations"] = iterations
    config = DubinsConfig.reduced(**settings) if reduced else DubinsConfig(**settings)
    if check_device(device).type != "cpu":
        raise ValueError(
            "the dubins task runs on the CPU (its NLP backends are SciPy's and Drake's)"
        )
    from skillplan.tasks.dubins.task import run

    seed_everything(seed)
    report = run(config, seed=seed, rerun=rerun, progress=progress, figure=figure)
    emit(report, json_path, summaries.dubins(report))
