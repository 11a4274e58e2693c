"""Rerun recording and a Fig. 4-style PNG of a ball-rolling run (paper Sec. 8.2).

Colours follow the paper's Fig. 4: the amplifier as a dark gradient, the start
segment dark blue, launch points red, the Gaussian goal in blue (ellipses and, for
the point planners, its samples), rollouts purple, the fit of the terminal
positions grey.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch
from torch import Tensor

from skillplan import viz
from skillplan.io import atomic_write_bytes
from skillplan.tasks.ball.config import POINT_OBJECTIVES, Config
from skillplan.tasks.ball.plan import Outcome, Scene

NAVY, RED, BLUE, PURPLE, GREY = (
    (20, 40, 120),
    (214, 39, 40),
    (31, 119, 180),
    (128, 60, 160),
    (110, 110, 110),
)
SIGMAS = (1.0, 2.0, 3.0)
FIGURE_ROLLOUTS = 20  # rollout paths drawn in the PNG, as the paper's Fig. 4a


def amplifier_grid(config: Config, scene: Scene, n: int = 120) -> tuple[Tensor, Tensor, Tensor]:
    """The noise field on an ``n x n`` grid over the map: ``xs [n]``, ``ys [n]``,
    acceleration-noise variance ``[n, n]`` (rows are ``y``)."""
    xs = torch.linspace(config.map_low[0], config.map_high[0], n, dtype=torch.float64)
    ys = torch.linspace(config.map_low[1], config.map_high[1], n, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1)  # [n, n, 2]
    return xs, ys, scene.dynamics.amplifier.variance(grid)


def record(outcome: Outcome, config: Config, scene: Scene, path: str | Path) -> None:
    """Write a Rerun recording; ``step`` ``t`` shows the rollouts and beliefs at time ``t``.

    Entities (static): ``world/amplifier/field`` (grid points shaded by noise
    variance), ``world/amplifier/levels`` (1-3 width ellipses), ``world/start_segment``,
    ``world/launch`` (start points), ``world/goal`` (1-3 sigma), ``world/goal_samples``
    (point planners), ``world/plans`` (predicted mean paths), ``world/rollouts``
    (paths), ``world/terminal_fit`` (1-3 sigma of the MLE fit), ``world/metrics/kl_to_goal``;
    per step: ``world/rollouts/position`` and, for a single plan, ``world/plan/belief``
    (mean and 2-sigma ellipse, ``log_belief`` with ``per_step``).
    """
    xs, ys, var = amplifier_grid(config, scene, n=60)
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1).reshape(-1, 2)
    level = ((var.reshape(-1) - var.min()) / (var.max() - var.min()).clamp_min(1e-12)).float()
    shade = (235 * (1 - level)).to(torch.uint8).unsqueeze(-1).expand(-1, 3)
    amp = scene.dynamics.amplifier
    centre = torch.tensor(amp.center, dtype=torch.float64)
    positions = outcome.rollouts[..., 0:2].flatten(0, 1)  # [P * R, H + 1, 2]
    segment = torch.tensor(config.start_segment, dtype=torch.float64)
    with viz.open_recording(path, application_id="skillplan-ball") as rec:
        viz.log_points(rec, "amplifier/field", grid, shade, radii=0.04, static=True)
        viz.log_gaussian(
            rec,
            "amplifier/levels",
            centre,
            amp.std**2 * torch.eye(2, dtype=torch.float64),
            SIGMAS,
            color=(30, 30, 30),
            static=True,
        )
        viz.log_path(rec, "start_segment", segment, NAVY, radii=0.03, static=True)
        viz.log_points(
            rec, "launch", scene.segment.point(outcome.launches[:, 0]), RED, 0.08, static=True
        )
        viz.log_gaussian(
            rec,
            "goal",
            scene.goal.loc,
            scene.goal.covariance_matrix,
            SIGMAS,
            color=BLUE,
            static=True,
        )
        if config.objective in POINT_OBJECTIVES:
            viz.log_points(rec, "goal_samples", outcome.targets, BLUE, 0.04, static=True)
        viz.log_path(rec, "plans", outcome.mean_paths, NAVY, static=True)
        viz.log_path(rec, "rollouts", positions, (*PURPLE, 90), static=True)
        viz.log_gaussian(
            rec,
            "terminal_fit",
            outcome.fit.loc,
            outcome.fit.covariance_matrix,
            SIGMAS,
            color=GREY,
            static=True,
        )
        viz.log_scalar(rec, "metrics/kl_to_goal", outcome.kl_to_goal)
        if len(outcome.launches) == 1:
            viz.log_belief(
                rec,
                "plan/belief",
                outcome.mean_paths[0],
                outcome.predicted_covs[0],
                color=NAVY,
                per_step=True,
            )
        for t in range(positions.shape[1]):
            rec.set_step(t)
            viz.log_points(rec, "rollouts/position", positions[:, t], PURPLE, 0.03)


def plot(outcome: Outcome, config: Config, scene: Scene, path: str | Path) -> None:
    """Write a PNG in the style of the paper's Fig. 4 for one objective.

    Left: the scene (amplifier gradient, start segment, launch points, 20 rollouts
    or the point plans' mean paths, goal and fit ellipses at 1-3 sigma). Right: a
    zoom on the goal with every rollout's terminal position. Axes in metres; each
    panel has its legend.
    """
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse

    def ellipses(ax: Axes, mean: Tensor, cov: Tensor, color: str, lw: float, label: str) -> None:
        evals, evecs = torch.linalg.eigh(cov)
        angle = float(torch.rad2deg(torch.atan2(evecs[1, 1], evecs[0, 1])))
        for k in SIGMAS:
            w, h = (2 * k * evals.clamp_min(0).sqrt()).tolist()
            centre = (float(mean[0]), float(mean[1]))
            name = f"{label}, 1-3 sigma" if k == SIGMAS[0] else None
            ax.add_patch(
                Ellipse(centre, h, w, angle=angle, fill=False, color=color, lw=lw, label=name)
            )

    xs, ys, var = amplifier_grid(config, scene)
    fig = Figure(figsize=(10.5, 4.6))
    ax, zoom = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2.2, 1.0]})
    ax.imshow(
        var.numpy(),
        extent=(xs[0].item(), xs[-1].item(), ys[0].item(), ys[-1].item()),
        origin="lower",
        cmap="Greys",
        alpha=0.85,
    )
    seg = torch.tensor(config.start_segment)
    ax.plot(*seg.T.tolist(), color="navy", lw=4, solid_capstyle="butt", label="start segment")
    positions = outcome.rollouts[..., 0:2]  # [P, R, H + 1, 2]
    point = config.objective in POINT_OBJECTIVES
    if point:
        for i, path_xy in enumerate(outcome.mean_paths):
            label = "mean path of each plan" if i == 0 else None
            ax.plot(*path_xy.T.tolist(), color="tab:purple", lw=0.8, alpha=0.6, label=label)
    else:
        for i, path_xy in enumerate(positions[0, :FIGURE_ROLLOUTS]):
            label = f"{FIGURE_ROLLOUTS} stochastic rollouts" if i == 0 else None
            ax.plot(*path_xy.T.tolist(), color="tab:purple", lw=0.8, alpha=0.7, label=label)
    terminal = positions[:, :, -1].reshape(-1, 2)
    zoom.plot(
        *terminal.T.tolist(),
        ".",
        color="tab:purple",
        ms=2,
        alpha=0.5,
        label=f"terminal positions ({len(terminal)} rollouts)",
    )
    for axis in (ax, zoom):
        if point:
            axis.plot(*outcome.targets.T.tolist(), "o", color="tab:blue", ms=3, label="targets")
        ellipses(axis, scene.goal.loc, scene.goal.covariance_matrix, "tab:blue", 1.4, "goal")
        ellipses(axis, outcome.fit.loc, outcome.fit.covariance_matrix, "0.45", 1.2, "Gaussian fit")
        axis.set_aspect("equal")
        axis.set_xlabel("x (m)")
        axis.set_ylabel("y (m)")
    starts = scene.segment.point(outcome.launches[:, 0])
    ax.plot(*starts.T.tolist(), "o", color="tab:red", ms=5, label="launch point")
    ax.plot([], [], "s", color="0.3", ms=8, label="noise amplifier (darker: more noise)")
    ax.set_title(
        f"scene, objective {config.objective}: KL(fit || goal) = {outcome.kl_to_goal:.3f}",
        fontsize=11,
    )
    ax.legend(loc="lower right", fontsize=7, framealpha=0.85)
    zoom.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), fontsize=7, frameon=False)
    ax.set_xlim(config.map_low[0], config.map_high[0])
    ax.set_ylim(config.map_low[1], config.map_high[1])
    cov = torch.maximum(scene.goal.covariance_matrix, outcome.fit.covariance_matrix)
    half = 3.5 * float(cov.diagonal().max().sqrt())
    cx, cy = scene.goal.loc.tolist()
    zoom.set_xlim(cx - half, cx + half)
    zoom.set_ylim(cy - half, cy + half)
    zoom.set_title("at the goal: terminal positions", fontsize=11)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    atomic_write_bytes(path, buffer.getvalue())
