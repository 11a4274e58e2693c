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
import functools
import math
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
from skillplan.tasks.arm.chain import BatchLastFK
from skillplan.tasks.arm.config import SEEDINGS as SEEDINGS
from skillplan.tasks.arm.config import START_CONFIG as START_CONFIG
from skillplan.tasks.arm.config import SUGAR_BOX_DIMS as SUGAR_BOX_DIMS
from skillplan.tasks.arm.config import ArmPlannerConfig as ArmPlannerConfig
from skillplan.tasks.arm.config import Config as Config
from skillplan.tasks.arm.config import IKConfig as IKConfig
from skillplan.tasks.arm.config import Table as Table
from skillplan.tasks.arm.goal import grasp_mixture, random_object_poses
from skillplan.tasks.arm.kinematics import FK_BACKENDS, PALM_OFFSET, KukaIiwa
from skillplan.tasks.arm.planner import (
    component_distances,
    execute,
    plan_reach,
    reach_problem,
    seed_sequences,
)
from skillplan.tasks.arm.study import Reachability, reachability_study
from skillplan.timing import interleaved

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


def _plan_cost(
    robot: KukaIiwa, goal: Any, q0: torch.Tensor, config: Config, seed: int, fast: bool
) -> float:
    return plan_reach(robot, goal, q0, config.table, config.planner, seed, fast=fast)[0].cost


IMPLEMENTATIONS = {
    "fast": ("serial", True),
    "serial": ("serial", False),
    "pytorch_kinematics (old)": ("pytorch_kinematics", False),
}
"""The benchmark's plan implementations: FK backend and ``fast`` (:func:`plan_reach`).
``"serial"`` is the plain path before the fast one, ``"pytorch_kinematics (old)"``
the plain path before the serial-chain FK."""


def benchmark(quick: bool = False, repeats: int = 3) -> dict[str, Any]:
    """Plan time of the arm reach at the paper's settings (``skillplan bench plan``).

    Plans 3 random object poses (``quick``: 1 pose, reduced MPPI), multi-started from
    every component's mode (no study), the upper bound of ``seeding="reachable"``'s
    cost, with each of :data:`IMPLEMENTATIONS`, interleaved, ``repeats`` times per
    pose; reports the medians over all plans and every plan's cost (the same plans to
    rounding), the parts the fast path changes (one MPPI evaluation of the
    ``num_samples`` sequences and the IK seeding, fast against plain, medians of 5
    interleaved calls) and the FK rates over a planning-sized batch (500 x 15 sigma
    points; the fast path's is :class:`~skillplan.tasks.arm.chain.BatchLastFK`'s).
    """
    config = Config.reduced() if quick else Config()
    settings = config.planner
    robots = {fk: KukaIiwa(fk=fk) for fk in FK_BACKENDS}
    generator = torch.Generator().manual_seed(0)
    num = 1 if quick else 3
    repeats = 1 if quick else repeats
    positions, quats, _ = random_object_poses(num, config.table, generator, config.dims)
    base = grasp_mixture(config.dims, config.pregrasp_distance, config.position_std)
    q0 = torch.tensor(config.start_config, dtype=torch.float64)
    goals = [base.transformed(positions[i], quats[i]) for i in range(num)]
    times: dict[str, list[float]] = {name: [] for name in IMPLEMENTATIONS}
    costs: dict[str, list[float]] = {name: [] for name in IMPLEMENTATIONS}
    for i, goal in enumerate(goals):
        runs = interleaved(
            {
                name: functools.partial(_plan_cost, robots[fk], goal, q0, config, i, fast)
                for name, (fk, fast) in IMPLEMENTATIONS.items()
            },
            repeats,
        )
        for name, run in runs.items():
            times[name] += run["times_s"]
            costs[name].append(run["result"])
    per: dict[str, dict[str, Any]] = {
        name: {
            "plan_time_s_median": statistics.median(times[name]),
            "plan_times_s": times[name],
            "plan_costs": costs[name],
        }
        for name in IMPLEMENTATIONS
    }
    parts = _fast_parts(robots["serial"], goals[0], q0, config, generator)
    serial = robots["serial"]
    batch = serial.lower + (serial.upper - serial.lower) * torch.rand(
        (500 * 15, 7), generator=generator, dtype=torch.float64
    )
    fks = {name: functools.partial(r.palm_pose, batch) for name, r in robots.items()}
    with torch.no_grad():
        fk = interleaved({"batch_last": functools.partial(BatchLastFK(serial), batch), **fks}, 5)
    rate = {name: batch.shape[0] / run["median_s"] for name, run in fk.items()}
    per_fk = {
        name: {**per[name], "fk_configs_per_s": rate[fk_name]}
        for name, (fk_name, _) in IMPLEMENTATIONS.items()
        if name != "fast"
    }
    new, plain = per["fast"] | {"fk_configs_per_s": rate["batch_last"]}, per["serial"]
    return {
        "task": "arm",
        "plan_time_s_median": new["plan_time_s_median"],
        "fk_configs_per_s": new["fk_configs_per_s"],
        "fast": new,
        "per_fk": per_fk,
        "speedup": plain["plan_time_s_median"] / new["plan_time_s_median"],
        "max_plan_cost_difference": max(
            abs(a - b) for a, b in zip(new["plan_costs"], plain["plan_costs"], strict=True)
        ),
        "parts": parts,
        "repeats": repeats,
        "settings": dataclasses.asdict(settings),
        "quick": quick,
    }


def _fast_parts(
    robot: KukaIiwa, goal: Any, q0: torch.Tensor, config: Config, generator: torch.Generator
) -> dict[str, Any]:
    """One MPPI evaluation of ``num_samples`` sequences and the IK seeding, fast against
    plain (medians of 5 interleaved calls, milliseconds)."""
    p = config.planner
    problems = {
        fast: reach_problem(robot, goal, q0, config.table, p, fast) for fast in (True, False)
    }
    noise = torch.randn((p.num_samples, p.horizon, 7), generator=generator, dtype=torch.float64)
    actions = problems[True].clip(math.sqrt(p.init_variance) * noise)
    modes = torch.ones(goal.num_components, dtype=torch.bool)

    def seeds(fast: bool) -> torch.Tensor:
        return seed_sequences(robot, goal, q0, p, modes, seeded_generator(0), fast)

    with torch.no_grad():
        evaluation = interleaved(
            {f"{k}": functools.partial(problems[k].evaluate, actions) for k in (True, False)}, 5
        )
    seeding = interleaved({f"{k}": functools.partial(seeds, k) for k in (True, False)}, 5)
    return {
        name: {
            "fast_ms": 1e3 * runs["True"]["median_s"],
            "plain_ms": 1e3 * runs["False"]["median_s"],
        }
        for name, runs in (("mppi_evaluation", evaluation), ("ik_seeding", seeding))
    }
