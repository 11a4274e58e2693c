"""Intercepting a moving target with a Kalman-filter goal belief (paper Sec. 8.3, App. D.3).

Scene
    A planar double-integrator agent (state ``[p, v]``, action = acceleration,
    stochastic: white-noise acceleration of density ``agent_noise``) must reach a
    target that moves deterministically in a straight line at constant velocity,
    left to right, while keeping every sigma point of its predicted belief clear of
    spherical (disc) obstacles (a constraint, penalised by MPPI). The agent knows
    its own state up to a small self-localisation covariance ``agent_std^2 I``,
    the initial belief of every plan; the belief is propagated with the unscented
    transform, exact for these linear dynamics. World and agent noise are sampled
    from a seeded generator.

Belief of the target
    The agent never sees the target's state. It runs a Kalman filter over a
    constant-velocity model (:mod:`skillplan.tasks.intercept.kalman`) fed with noisy position
    observations ``z = p_target + e``, ``e ~ N(0, sigma(d)^2 I)``, whose standard
    deviation grows linearly with the distance ``d`` between agent and target::

        sigma(d) = obs_std_min + obs_std_per_m * d

    so observations sharpen as the agent closes in. The simulator samples ``e``
    with the true distance; the filter evaluates ``sigma`` at the distance from
    the agent to its predicted target mean (all it knows). The filter starts from
    the first observation (position covariance ``sigma(d_0)^2 I``) with zero
    velocity of standard deviation ``target_velocity_std``.

Goal and objective
    At every MPC step the filtered belief is projected ``H`` steps ahead (Kalman
    predicts without updates) to the end of the planning horizon; the projected
    position marginal is the goal, and the plan minimises the I-projection
    cross-entropy ``E_q[-log p_goal]`` of the agent's predicted terminal position
    belief ``q`` (``goal_map`` = position, closed form for Gaussians).

Solver (App. D.3)
    MPPI inside receding-horizon MPC (:class:`~skillplan.solvers.MPC`), ``N``
    samples, warm-started from the previous MPPI mean shifted by one step; the
    first action of the best sequence is executed. The paper's table gives
    ``I = 70`` as the number of MPC iterations and anneals the sampling variance
    from ``sigma_0^2 = 0.02`` to ``sigma_N^2 = 0.002`` "in even steps over the
    number of MPPI iterations I". We read the two ``I`` as the same: with
    ``anneal="loop"`` (default) the variance falls linearly over the whole closed
    loop, over all ``steps * K`` MPPI updates when each MPC step runs
    ``K = iterations_per_step`` of them; ``anneal="step"`` instead anneals from
    ``sigma_0^2`` to ``sigma_N^2`` within every MPC step. The paper runs ``K = 1``;
    we default to ``K = 3``: with ``K = 1`` the agent of this scene reaches the
    target but arrives too fast and loses it again (the position-only goal says
    nothing about the terminal velocity, and one 100-sample update per step cannot
    brake in time).

Adaptive horizon (App. D.3)
    The paper shortens the horizon from ``H_max = 25`` to ``H_min = 3`` with the KL
    divergence between the agent's belief and the projected goal belief, which
    itself depends on the horizon. We take the shortest self-consistent horizon::

        H = min { h in [H_min, H_max] : g(KL(q_agent || p_h)) <= h },
        g(kl) = H_min + (H_max - H_min) min(kl / kl_far, 1)

    (:func:`~skillplan.solvers.horizon_from_divergence`), where ``q_agent`` is the
    agent's current position belief and ``p_h`` the target's position belief
    projected ``h`` steps. ``g(KL) <= H_max`` always holds at ``h = H_max``, so
    ``H`` exists; it is a function of the current beliefs alone. (Feeding the
    previous step's horizon back instead makes the horizon oscillate: a long
    horizon widens the goal, lowers the KL and shortens the next one. Projecting
    a fixed ``H_min`` steps keeps the horizon long while the agent leads the
    target on its path, so the agent keeps chasing a goal ahead of it.) While
    the target belief is still broad the KL is small even far away, so the
    horizon starts short (about 7 steps in the default scene), grows as the belief
    sharpens, and falls to 3-5 steps once the agent is on the target.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from skillplan.backend import check_backend, fan_out
from skillplan.devices import check_recording, on_device
from skillplan.report import Report
from skillplan.tasks.intercept.config import Config, obstacle_violation
from skillplan.tasks.intercept.loop import Episode, simulate

__all__ = ["Config", "Episode", "run", "simulate", "study", "summarize"]

_BULKY = ("config", "distances", "horizons")


def _largest_std(cov: torch.Tensor) -> float:
    """Largest standard deviation of the position block of a ``[4, 4]`` covariance."""
    return float(torch.linalg.eigvalsh(cov[:2, :2]).max().sqrt())


def summarize(episode: Episode, seed: int) -> dict[str, Any]:
    """The report: the keys ``tests/tasks/test_intercept.py`` asks for, tracking, obstacles.

    ``intercept_step`` is the first ``k`` (actions executed) with the true
    agent-target distance ``<= capture_radius``; the ``tracking_*`` figures cover
    the distances from then on. ``min_clearance`` is the smallest gap between the
    agent's disc (``agent_radius``) and an obstacle along the executed path.
    """
    c = episode.config
    dist = episode.distances()  # [S + 1]
    within = (dist <= c.capture_radius).nonzero().flatten()
    step = int(within[0]) if len(within) else None
    after = dist[step:] if step is not None else None
    clearance = -obstacle_violation(c)(torch.stack(episode.agent))  # [S + 1, obstacles]
    min_clearance = float(clearance.min()) if clearance.numel() else None
    return {
        "intercepted": step is not None,
        "intercept_step": step,
        "final_distance": float(dist[-1]),
        "capture_radius": c.capture_radius,
        "tracking_mean_distance": None if after is None else float(after.mean()),
        "tracking_max_distance": None if after is None else float(after.max()),
        "tracking_within_capture_fraction": (
            None if after is None else float((after <= c.capture_radius).double().mean())
        ),
        "min_clearance": min_clearance,
        "collision_free": min_clearance is None or min_clearance > 0,
        "initial_target_belief_std": _largest_std(episode.belief_covs[0]),
        "final_target_belief_std": _largest_std(episode.belief_covs[-1]),
        "horizons": episode.horizons,
        "distances": [round(float(d), 4) for d in dist],
        "mpc_steps": len(episode.plans),
        "wall_time_s": episode.wall_time_s,
        "mpc_steps_per_s": len(episode.plans) / episode.wall_time_s,
        "seed": seed,
        "config": dataclasses.asdict(c),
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
    """Simulate the intercept (Sec. 8.3) and report; optionally record Rerun / a PNG.

    Args:
        config: settings (default: the paper's).
        seed: seeds the world noise and MPPI.
        rerun: write a Rerun ``.rrd`` recording here.
        progress: show a progress bar over the MPC steps.
        figure: write a Fig. 5-style PNG (frames of the closed loop) here (CPU runs
            only, as ``rerun``).
        device: torch device of the loop (:func:`skillplan.devices.on_device`).

    Returns:
        JSON-serialisable report, see :func:`summarize`.
    """
    config = Config() if config is None else config
    if not isinstance(config, Config):
        raise ValueError(f"config must be an intercept Config, got {type(config).__name__}")
    check_recording(device, rerun, figure)
    with on_device(device) as dev:
        episode = simulate(config, seed=seed, progress=progress)
        report = Report({**summarize(episode, seed), "device": str(dev)})
    if rerun is not None or figure is not None:
        from skillplan.tasks.intercept import viz as intercept_viz

        if rerun is not None:
            intercept_viz.record(episode, rerun)
        if figure is not None:
            intercept_viz.plot(episode, figure)
    return report


def seed_report(
    config: Config,
    seed: int,
    rerun: str | Path | None,
    figure: str | Path | None,
    device: str | torch.device = "cpu",
) -> dict[str, Any]:
    """One seed's run of a study, without the bulky per-step series."""
    report = run(config, seed=seed, rerun=rerun, figure=figure, device=device)
    return {k: v for k, v in report.items() if k not in _BULKY}


def study(
    config: Config | None = None,
    seeds: Sequence[int] = range(10),
    *,
    progress: bool = False,
    rerun: str | Path | None = None,
    figure: str | Path | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    device: str | torch.device = "cpu",
) -> Report:
    """Run the closed loop once per seed; count intercepts (the issue's 9-of-10 check).

    ``rerun`` and ``figure`` record the first seed (run in this process). The
    seeds are independent runs: ``backend="ray"`` runs them as Ray tasks (see
    :func:`skillplan.backend.fan_out`) with the same results. Returns the counts,
    the per-seed reports (without ``config``, ``distances``, ``horizons``) and
    the config.
    """
    config = Config() if config is None else config
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("study needs at least one seed")
    check_backend(backend, address, workers, device)
    bar = tqdm(total=len(seeds), desc="intercept seeds", disable=not progress)
    reports = []
    if rerun is not None or figure is not None:  # the recorded seed runs here, where its files go
        reports.append(seed_report(config, seeds[0], rerun, figure, device))
        bar.update()
    rest = [(config, s, None, None, device) for s in seeds[len(reports) :]]
    reports += fan_out(
        seed_report, rest, backend, workers=workers, address=address, tick=bar.update
    )
    bar.close()
    hits = [r for r in reports if r["intercepted"]]
    return Report(
        {
            "seeds": seeds,
            "intercepted_count": len(hits),
            "intercept_rate": len(hits) / len(seeds),
            "intercept_step_median": float(np.median([r["intercept_step"] for r in hits]))
            if hits
            else None,
            "intercept_step_max": max(r["intercept_step"] for r in hits) if hits else None,
            "tracking_within_capture_fraction_mean": (
                float(np.mean([r["tracking_within_capture_fraction"] for r in hits]))
                if hits
                else None
            ),
            "tracking_mean_distance_mean": (
                float(np.mean([r["tracking_mean_distance"] for r in hits])) if hits else None
            ),
            "collision_free_count": sum(r["collision_free"] for r in reports),
            "wall_time_s": sum(r["wall_time_s"] for r in reports),
            "runs": reports,
            "seed": seeds[0],
            "config": dataclasses.asdict(config),
        }
    )
