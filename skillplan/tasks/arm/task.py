"""7-DOF arm reaching to a grasp pose mixture (paper Sec. 8.4, App. C, App. D.4).

A KUKA iiwa (``pybullet_data/kuka_iiwa/model.urdf``) reaches its palm to a
pre-grasp pose about a YCB-sugar-box-sized box resting at a random pose on a
table. The goal is a 6-component pose mixture (Gaussian position x Bingham
orientation, one component per box face, :mod:`~skillplan.tasks.arm.goal`).

:func:`run` does what the paper reports:

1. *Reachability study* (:mod:`~skillplan.tasks.arm.study`): per object pose,
   100 mixture samples and 100 samples per component, each checked by IK (up to
   10 seeded attempts, joint limits, FK within 1 mm / 0.01 rad); a component is
   unreachable when >= 50 of its samples are.
2. *Planning* (:mod:`~skillplan.tasks.arm.planner`): MPPI (I = 30, N = 500,
   variance 0.002 -> 0.0001, H = 10) on the sigma-point cross-entropy between the
   propagated joint-space belief's palm poses and the mixture, multi-started
   from IK seeds of the modes of the components the study found reachable
   (``planner.seeding``; ``"none"`` is the paper's single zero start);
   ``trials`` seeds per object pose.
3. *Scoring*: a trial reaches component ``k`` when the palm pose of the executed
   (noise-free) plan lies within the component's 99 % region: the squared 6-D
   Mahalanobis distance (position + Bingham orientation,
   :func:`~skillplan.tasks.arm.planner.component_distances`) is at most the
   chi^2_6 0.99 quantile, 16.81 (e.g. 4.1 sigma = 4.1 cm alone in position, or
   16.6 deg of tilt alone with the default spreads). It succeeds when that
   component is reachable per the study.

Report: ``unreachable_samples_mean/std`` and ``unreachable_components_mean/std``
over object poses, ``reached_reachable_component_pct_mean/std`` over trials (each
trial's percentage over the object poses with at least one reachable
component), ``plan_time_s_median``; standard deviations are population
(``ddof = 0``).
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any

import scipy.stats
import torch
from tqdm import tqdm

from skillplan.backend import check_backend, fan_out
from skillplan.devices import check_recording, on_device, seeded_generator
from skillplan.distributions import PoseMixture
from skillplan.report import Report
from skillplan.tasks.arm.config import (
    SEEDINGS,
    START_CONFIG,
    SUGAR_BOX_DIMS,
    ArmPlannerConfig,
    Config,
    IKConfig,
    Table,
)
from skillplan.tasks.arm.goal import grasp_mixture, random_object_poses
from skillplan.tasks.arm.kinematics import PALM_OFFSET, KukaIiwa
from skillplan.tasks.arm.planner import (
    component_distances,
    execute,
    plan_reach,
)
from skillplan.tasks.arm.study import Reachability, reachability_study

__all__ = [
    "PAPER",
    "SEEDINGS",
    "START_CONFIG",
    "SUGAR_BOX_DIMS",
    "ArmPlannerConfig",
    "Config",
    "IKConfig",
    "Table",
    "plan_trial",
    "run",
]

PAPER = {
    "unreachable_samples_mean": 39.53,
    "unreachable_samples_std": 16.97,
    "unreachable_components_mean": 2.38,
    "unreachable_components_std": 1.08,
    "reached_reachable_component_pct_mean": 96.4,
    "reached_reachable_component_pct_std": 2.059,
}


def _std(values: list[float]) -> float:
    return statistics.pstdev(values) if len(values) > 1 else 0.0


def run(
    config: Config | None = None,
    *,
    seed: int = 0,
    rerun: str | None = None,
    progress: bool = False,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    device: str | torch.device = "cpu",
) -> Report:
    """Reachability study + planning over ``object_poses x trials`` (see the module doc).

    The study runs here; the ``object_poses x trials`` plans are independent units
    (:func:`plan_trial`, each seeded by its pose and trial), run one after another
    or, with ``backend="ray"``, as Ray tasks, with the same results.

    Args:
        config: settings (default: the paper's).
        seed: seeds object poses, goal samples, IK restarts and every MPPI run.
        rerun: optional ``.rrd`` path (trial 0 of every object pose).
        progress: tqdm bars for the study and the plans.
        device: torch device of the study and the plans (``rerun``: CPU runs only;
            :func:`skillplan.devices.on_device`).

    Returns:
        The report (keys in the module docstring, ``seed``, ``config``, per-pose details).
    """
    check_backend(backend, address, workers, device)
    check_recording(device, rerun)
    with on_device(device) as dev:
        report = _run(config or Config(), seed, rerun, progress, backend, workers, address)
    return Report({**report, "device": str(dev)})


def _run(
    config: Config,
    seed: int,
    rerun: str | None,
    progress: bool,
    backend: str,
    workers: int | None,
    address: str | None,
) -> dict[str, Any]:
    start = time.perf_counter()
    robot = KukaIiwa(device=str(torch.get_default_device()))
    table = config.table
    generator = seeded_generator(seed)
    if config.object_pose is not None:
        pose = torch.tensor(config.object_pose, dtype=torch.float64)
        positions, quats = pose[None, :3], pose[None, 3:] / pose[3:].norm()
    else:
        positions, quats, _ = random_object_poses(
            config.object_poses, table, generator, config.dims
        )
    base = grasp_mixture(
        config.dims, config.pregrasp_distance, config.position_std, config.concentrations
    )
    goals = base.transformed(positions, quats)
    study = reachability_study(
        robot, goals, table, config.goal_samples, generator, config.ik, progress=progress
    )
    study_time = time.perf_counter() - start
    reachable = study.reachable_components  # [P, 6]
    q0 = torch.tensor(config.start_config, dtype=torch.float64)
    num_poses = positions.shape[0]
    units = [  # (trial, pose) in trial-major order; each plan is seeded by its own key
        (robot, base.transformed(positions[i], quats[i]), q0, config, plan_seed, reachable[i])
        for trial in range(config.trials)
        for i in range(num_poses)
        for plan_seed in [(seed * 1_000_003 + trial * 10_007 + i) % 2**62]
    ]
    bar = tqdm(total=len(units), desc="planning (MPPI)", disable=not progress)
    done = fan_out(plan_trial, units, backend, workers=workers, address=address, tick=bar.update)
    bar.close()
    trials: list[list[dict[str, Any]]] = [[] for _ in range(num_poses)]
    for j, (result, _) in enumerate(done):
        trials[j % num_poses].append(result)
    executed = [qs for _, qs in done[:num_poses]]  # trial 0 of every pose
    plan_times = [result["plan_time_s"] for result, _ in done]
    if rerun is not None:
        _record(rerun, config, robot, positions, quats, study, executed, trials)
    return _report(config, seed, positions, quats, study, trials, plan_times, study_time, start)


def plan_trial(
    robot: KukaIiwa,
    goal: PoseMixture,
    q0: torch.Tensor,
    config: Config,
    plan_seed: int,
    reachable: torch.Tensor,
) -> tuple[dict[str, Any], torch.Tensor]:
    """One MPPI reach to ``goal`` from ``q0`` and its outcome (one unit of the study).

    Args:
        reachable: ``[6]`` the goal's components the study found reachable.

    Returns:
        The trial's record and the executed joint path ``[T + 1, 7]``.
    """
    t0 = time.perf_counter()
    plan, start_component = plan_reach(
        robot, goal, q0, config.table, config.planner, plan_seed, reachable
    )
    plan_time = time.perf_counter() - t0
    qs = execute(robot, q0, plan.actions)
    d2 = component_distances(goal, robot.palm_pose(qs[-1]))
    k = int(d2.argmin())
    inside = d2 <= float(scipy.stats.chi2.ppf(config.reach_quantile, 6))
    record = {
        "component": k,
        "mahalanobis_sq": float(d2[k]),
        "reached_reachable": bool((inside & reachable).any()),
        "cost": plan.cost,
        "seed_component": start_component,
        "plan_time_s": plan_time,
    }
    return record, qs


def _report(
    config: Config,
    seed: int,
    positions: torch.Tensor,
    quats: torch.Tensor,
    study: Reachability,
    trials: list[list[dict[str, Any]]],
    plan_times: list[float],
    study_time: float,
    start: float,
) -> dict[str, Any]:
    reachable = study.reachable_components
    has_target = reachable.any(-1)
    unreachable_samples = study.unreachable_samples.double().tolist()
    unreachable_components = (~reachable).sum(-1).double().tolist()
    pct = []
    for t in range(config.trials):
        hits = [trials[i][t]["reached_reachable"] for i in range(len(trials)) if has_target[i]]
        pct.append(100.0 * sum(hits) / max(len(hits), 1))
    poses = [
        {
            "position": positions[i].tolist(),
            "quaternion": quats[i].tolist(),
            "unreachable_samples": int(study.unreachable_samples[i]),
            "component_unreachable_fraction": study.unreachable_fraction[i].tolist(),
            "reachable_components": reachable[i].tolist(),
            "trials": trials[i],
        }
        for i in range(len(trials))
    ]
    threshold = float(scipy.stats.chi2.ppf(config.reach_quantile, 6))
    return {
        "task": "arm",
        "unreachable_samples_mean": statistics.fmean(unreachable_samples),
        "unreachable_samples_std": _std(unreachable_samples),
        "unreachable_components_mean": statistics.fmean(unreachable_components),
        "unreachable_components_std": _std(unreachable_components),
        "reached_reachable_component_pct_mean": statistics.fmean(pct),
        "reached_reachable_component_pct_std": _std(pct),
        "reached_reachable_component_pct_per_trial": pct,
        "poses_without_reachable_component": int((~has_target).sum()),
        "plan_time_s_median": statistics.median(plan_times),
        "study_time_s": study_time,
        "reach_tolerance": {
            "mahalanobis_sq_max": threshold,
            "chi2_dof": 6,
            "quantile": config.reach_quantile,
        },
        "ik_tolerance": {"position_m": config.ik.position_tol, "angle_rad": config.ik.angle_tol},
        "palm_offset_m": PALM_OFFSET,
        "paper": PAPER,
        "poses": poses,
        "seed": seed,
        "config": dataclasses.asdict(config),
        "wall_time_s": time.perf_counter() - start,
    }


def _record(
    path: str,
    config: Config,
    robot: KukaIiwa,
    positions: torch.Tensor,
    quats: torch.Tensor,
    study: Reachability,
    executed: list[torch.Tensor],
    trials: list[list[dict[str, Any]]],
) -> None:
    from skillplan import viz
    from skillplan.tasks.arm.viz import log_reach, log_scene

    base = grasp_mixture(
        config.dims, config.pregrasp_distance, config.position_std, config.concentrations
    )
    with viz.open_recording(path, "skillplan-arm") as rec:
        log_scene(rec, config.table, config.dims)
        for i, qs in enumerate(executed):
            log_reach(
                rec,
                robot,
                i * qs.shape[0],
                torch.cat((positions[i], quats[i])),
                base.transformed(positions[i], quats[i]),
                study.mixture_samples[i],
                study.mixture_reachable[i],
                qs,
                trials[i][0]["component"],
            )
