"""Ball rolling past a noise amplifier to a Gaussian goal (paper Sec. 8.2, App. D.2).

The agent picks only the launch (a point on the start segment and the initial
velocity); friction then brings the ball to rest. Near the amplifier the
acceleration noise grows, so a plan can *choose* how spread out its terminal
distribution is. Four objectives (``Config.objective``):

- ``kl``: one plan minimising ``KL(q(x_T) || p_g)`` (I-projection, unscented belief);
  it passes near the amplifier to widen its terminal spread to the goal's.
- ``ce``: one plan minimising ``H(q(x_T), p_g)``; the entropy term makes it avoid the
  amplifier and end tightly about the goal mean.
- ``logpdf``: one plan per goal sample ``g_i`` minimising ``-log q(g_i)`` (the
  M-projection to a Dirac goal, Sec. 6.4), ``rollouts / goal_samples`` rollouts each.
- ``deterministic``: one noise-free plan per goal sample (mean-only propagation),
  blind to the amplifier.

Every objective is scored the paper's way: stochastic rollouts, a maximum-
likelihood Gaussian fit of the terminal positions, and ``kl_to_goal = KL(fit || goal)``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import torch

from skillplan.devices import check_recording, on_device
from skillplan.fitting import fit_gaussian
from skillplan.losses import kl_divergence
from skillplan.report import Report
from skillplan.tasks.ball.config import (
    OBJECTIVES,
    PAPER_KL_TO_GOAL,
    POINT_OBJECTIVES,
    VELOCITY_FRAMES,
    Config,
)
from skillplan.tasks.ball.dynamics import position
from skillplan.tasks.ball.plan import Outcome, Scene, plan_and_evaluate

__all__ = [
    "OBJECTIVES",
    "PAPER_KL_TO_GOAL",
    "POINT_OBJECTIVES",
    "VELOCITY_FRAMES",
    "Config",
    "Outcome",
    "Scene",
    "plan_and_evaluate",
    "run",
    "summarize",
]


def summarize(outcome: Outcome, config: Config, seed: int, wall_time_s: float) -> dict[str, Any]:
    """The JSON report: the keys ``tests/tasks/test_ball.py`` asks for, amplifiers, plans."""
    scene = Scene.from_config(config)
    amp = scene.dynamics.amplifier
    path_dist = amp.distance(outcome.mean_paths).amin(-1)  # [P]
    roll_dist = amp.distance(position(outcome.rollouts)).amin(-1).flatten()  # [P * R]
    starts = scene.segment.point(outcome.launches[:, 0])
    samples_kl = None  # the point goals' own fit: the floor a point planner can reach
    if config.objective in POINT_OBJECTIVES and len(outcome.targets) > 2:
        samples_kl = float(kl_divergence(fit_gaussian(outcome.targets), scene.goal, "I"))
    return {
        "objective": config.objective,
        "kl_to_goal": outcome.kl_to_goal,
        "paper_kl_to_goal": PAPER_KL_TO_GOAL[config.objective],
        "goal_samples_kl_to_goal": samples_kl,
        "terminal_mean": outcome.fit.loc.tolist(),
        "terminal_cov": outcome.fit.covariance_matrix.tolist(),
        "goal_mean": list(config.goal_mean),
        "goal_cov": [list(r) for r in config.goal_covariance],
        "predicted_terminal_mean": outcome.mean_paths[:, -1].tolist(),
        "predicted_terminal_cov": outcome.predicted_covs[:, -1].tolist(),
        "mean_path_amplifier_distance": float(path_dist.mean()),
        "mean_path_amplifier_distance_min": float(path_dist.min()),
        "rollout_amplifier_distance": float(roll_dist.mean()),
        "rollout_amplifier_distance_min": float(roll_dist.min()),
        "plans": len(outcome.launches),
        "rollouts": int(outcome.rollouts.shape[0] * outcome.rollouts.shape[1]),
        "start_positions": starts.tolist(),
        "launch_velocities": outcome.velocities.tolist(),
        "segment_parameters": outcome.launches[:, 0].tolist(),
        "launch_parameters": outcome.launches.tolist(),
        "plan_costs": outcome.costs.tolist(),
        "cem_history": outcome.histories,
        "plan_targets": outcome.targets.tolist(),
        "plan_time_s": outcome.plan_time_s,
        "wall_time_s": wall_time_s,
        "seed": seed,
        "config": dataclasses.asdict(config),
    }


def run(
    config: Config | None = None,
    *,
    seed: int = 0,
    rerun: str | Path | None = None,
    progress: bool = False,
    figure: str | Path | None = None,
    device: str | torch.device = "cpu",
) -> Report:
    """Plan and evaluate the ball task (Sec. 8.2); optionally record Rerun / a PNG.

    Args:
        config: settings (paper defaults).
        seed: seeds the goal samples, the CEM runs and the rollouts.
        rerun: write a Rerun recording (``.rrd``) here.
        progress: show a progress bar over the plans.
        figure: write a Fig. 4-style PNG here (CPU runs only, as ``rerun``).
        device: torch device of the planning and the rollouts
            (:func:`skillplan.devices.on_device`).

    Returns:
        JSON-serialisable report, see :func:`summarize`.
    """
    config = config or Config()
    check_recording(device, rerun, figure)
    start = time.perf_counter()
    with on_device(device) as dev:
        outcome = plan_and_evaluate(config, seed=seed, progress=progress)
        wall = time.perf_counter() - start
        report = Report({**summarize(outcome, config, seed, wall), "device": str(dev)})
    if rerun is not None or figure is not None:
        from skillplan.tasks.ball import viz as ball_viz

        scene = Scene.from_config(config)
        if rerun is not None:
            ball_viz.record(outcome, config, scene, rerun)
        if figure is not None:
            ball_viz.plot(outcome, config, scene, figure)
    return report
