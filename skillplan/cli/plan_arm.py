"""``skillplan plan arm``: the reachability study and MPPI reaching (paper Sec. 8.4)."""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated

import typer

from skillplan._options import default_of
from skillplan.backend import check_backend
from skillplan.cli import summaries
from skillplan.cli.common import (
    AddressOption,
    BackendOption,
    DeviceOption,
    JsonOption,
    ProgressOption,
    RerunOption,
    SeedOption,
    WorkersOption,
    check_device,
    check_device_name,
    check_outputs,
    emit,
    parse_numbers,
    plan_app,
    reduced_option,
    seed_everything,
)
from skillplan.tasks.arm.config import ArmPlannerConfig, IKConfig
from skillplan.tasks.arm.config import Config as ArmConfig


@plan_app.command("arm")
def arm(
    object_poses: Annotated[
        int, typer.Option(help="Random object poses on the table (paper: 100).")
    ] = default_of(ArmConfig, "object_poses"),
    trials: Annotated[
        int, typer.Option(help="Planner seeds per object pose (paper: 10).")
    ] = default_of(ArmConfig, "trials"),
    goal_samples: Annotated[
        int, typer.Option(help="Goal samples per pose and per component for IK (paper: 100).")
    ] = default_of(ArmConfig, "goal_samples"),
    object_pose: Annotated[
        str | None,
        typer.Option(
            help="One user object pose 'x,y,z,qx,qy,qz,qw' instead of random ones.",
            metavar="X,Y,Z,QX,QY,QZ,QW",
        ),
    ] = None,
    iterations: Annotated[int, typer.Option(help="MPPI iterations I.")] = default_of(
        ArmPlannerConfig, "iterations"
    ),
    num_samples: Annotated[int, typer.Option(help="MPPI samples N per iteration.")] = default_of(
        ArmPlannerConfig, "num_samples"
    ),
    horizon: Annotated[int, typer.Option(help="Planning horizon H.")] = default_of(
        ArmPlannerConfig, "horizon"
    ),
    init_variance: Annotated[float, typer.Option(help="MPPI initial variance.")] = default_of(
        ArmPlannerConfig, "init_variance"
    ),
    final_variance: Annotated[float, typer.Option(help="MPPI final variance.")] = default_of(
        ArmPlannerConfig, "final_variance"
    ),
    seeding: Annotated[
        str,
        typer.Option(
            help="MPPI starts: IK seeds of the 'reachable' components' modes, of all 'modes', "
            "or 'none' (the paper's zero start)."
        ),
    ] = default_of(ArmPlannerConfig, "seeding"),
    ik_restarts: Annotated[int, typer.Option(help="IK attempts per goal sample.")] = default_of(
        IKConfig, "restarts"
    ),
    reduced: Annotated[
        bool,
        reduced_option(
            "2 object poses x 1 trial, 20 goal samples, 8 MPPI iterations of 64 samples, 3 IK "
            "restarts (overrides those options)"
        ),
    ] = False,
    progress: ProgressOption = True,
    seed: SeedOption = 0,
    device: DeviceOption = "cpu",
    backend: BackendOption = "local",
    workers: WorkersOption = None,
    address: AddressOption = None,
    json_path: JsonOption = None,
    rerun: RerunOption = None,
) -> None:
    """Reachability of the grasp pose mixture and MPPI reaching over object poses x trials.

    Examples:
        skillplan plan arm --object-poses 100 --trials 10 --json arm.json
        skillplan plan arm --object-poses 100 --trials 10 --backend ray --address auto
        skillplan plan arm --object-poses 2 --trials 1 --seeding none --rerun arm.rrd
        skillplan plan arm --reduced --no-progress
        skillplan plan arm --object-poses 1 --object-pose 0.6,0,0.019,0,0.7071068,0,0.7071068
    """

    check_outputs({"--json": json_path, "--rerun": rerun})
    check_device_name(device)
    check_backend(backend, address, workers, device)
    planner = replace(  # Config's defaults: ArmPlannerConfig() and IKConfig()
        ArmPlannerConfig(),
        iterations=iterations,
        num_samples=num_samples,
        horizon=horizon,
        init_variance=init_variance,
        final_variance=final_variance,
        seeding=seeding,
    )
    config = ArmConfig(  # the plain values first, then the robot and the goal (torch)
        object_poses=object_poses,
        trials=trials,
        goal_samples=goal_samples,
        object_pose=parse_numbers("--object-pose", object_pose, 7),
        planner=planner,
        ik=replace(IKConfig(), restarts=ik_restarts),
    )
    if reduced:
        pose = config.object_pose
        config = replace(ArmConfig.reduced(), object_pose=pose, object_poses=1 if pose else 2)
    from skillplan.devices import check_recording
    from skillplan.tasks import arm as task

    dev = check_device(device)
    check_recording(dev, rerun)
    seed_everything(seed)
    report = task.run(
        config,
        seed=seed,
        rerun=None if rerun is None else str(rerun),
        progress=progress,
        backend=backend,
        workers=workers,
        address=address,
        device=dev,
    )
    emit(report, json_path, summaries.arm(report))
