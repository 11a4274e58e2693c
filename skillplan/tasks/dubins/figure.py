"""Pictures of a Dubins plan: a PNG in the style of the paper's Fig. 3 and a Rerun recording.

Fig. 3's conventions: black discs are obstacles, the red dot is the start, the
mean path is dotted with 2-sigma ellipses of the predicted position belief along
it, orange for M-projection plans and purple for I-projection plans; the goal is
drawn by family (blue hatched box, blue dot, yellow mean with blue sigma ellipses,
green truncation box, blue goal samples).
"""

from __future__ import annotations

import io
import os
from typing import TYPE_CHECKING, Any

import numpy as np

from skillplan import viz
from skillplan.distributions import GMM, Dirac, Gaussian, TruncatedGaussian, Uniform
from skillplan.io import atomic_write_bytes
from skillplan.propagation import BeliefTrajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from skillplan.tasks.dubins.config import Config
    from skillplan.tasks.dubins.problem import Setup

PURPLE, ORANGE, BLUE = (0.55, 0.25, 0.7), (1.0, 0.55, 0.0), (0.15, 0.35, 0.85)


def _ellipse_xy(mean: np.ndarray, cov: np.ndarray, sigma: float, n: int = 64) -> np.ndarray:
    """Outline ``[n, 2]`` of the ``sigma`` ellipse of ``N(mean, cov)``."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    angle = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(angle), np.sin(angle)], -1)
    return mean + sigma * (circle * np.sqrt(vals.clip(min=0))) @ vecs.T


def _draw_goal(ax: Axes, setup: Setup) -> None:
    """Draw the goal by family; each artist carries its legend label."""
    from matplotlib.patches import Rectangle

    goal = setup.goal
    if isinstance(goal, Uniform | TruncatedGaussian):
        low, high = goal.low.numpy(), goal.high.numpy()
        uniform = isinstance(goal, Uniform)
        ax.add_patch(
            Rectangle(
                tuple(low),
                *(high - low),
                fill=False,
                hatch="//" if uniform else None,
                edgecolor=BLUE if uniform else "green",
                linewidth=1.5,
                label="goal region (uniform)" if uniform else "goal truncation box",
            )
        )
    if isinstance(goal, TruncatedGaussian | Gaussian):
        mean = goal.loc.numpy()
        cov = (
            goal.base_covariance_matrix
            if isinstance(goal, TruncatedGaussian)
            else goal.covariance_matrix
        ).numpy()
        for s in (1.0, 2.0):
            label = "goal 1- and 2-sigma" if s == 1.0 else None
            ax.plot(*_ellipse_xy(mean, cov, s).T, color=BLUE, linewidth=1, label=label)
        ax.plot(*mean, "o", color="gold", markeredgecolor="k", markersize=7, label="goal mean")
    if isinstance(goal, Dirac):
        ax.plot(*goal.loc.numpy(), "o", color=BLUE, markersize=8, label="goal point")
    if isinstance(goal, GMM):
        for k, (m, c) in enumerate(
            zip(goal.locs.numpy(), goal.covariance_matrices.numpy(), strict=True)
        ):
            for s in (1.0, 2.0):
                label = "goal components, 1- and 2-sigma" if k == 0 and s == 1.0 else None
                ax.plot(*_ellipse_xy(m, c, s).T, color=BLUE, linewidth=1, label=label)
            label = "component means" if k == 0 else None
            ax.plot(*m, "o", color="gold", markeredgecolor="k", markersize=7, label=label)
    if setup.positives is not None:
        ax.plot(*setup.positives.numpy().T, ".", color=BLUE, markersize=3, label="goal samples")


def plot_plan(
    path: str | os.PathLike[str],
    config: Config,
    setup: Setup,
    trajectory: BeliefTrajectory,
    report: dict[str, Any],
) -> None:
    """Write the plan as a PNG (matplotlib, Agg) to ``path``, atomically."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    world = config.world
    fig = Figure(figsize=(6.0, 6.0 * np.ptp(world.bounds[1]) / np.ptp(world.bounds[0])))
    ax = fig.subplots()
    for i, (x, y, r) in enumerate(world.obstacles):
        ax.add_patch(Circle((x, y), r, color="black", label="obstacles" if i == 0 else None))
    _draw_goal(ax, setup)
    color = PURPLE if config.projection == "I" else ORANGE
    means = trajectory.means[:, :2].numpy()
    covs = trajectory.covariances[:, :2, :2].numpy()
    for i, (m, c) in enumerate(zip(means, covs, strict=True)):
        label = "2-sigma position belief per step" if i == 0 else None
        ax.plot(*_ellipse_xy(m, c, 2.0).T, color=color, linewidth=0.6, alpha=0.6, label=label)
    ax.plot(
        *_ellipse_xy(means[-1], covs[-1], 2.0).T,
        color=color,
        linewidth=2.0,
        label="terminal belief (2-sigma)",
    )
    points = trajectory.sigma_points[..., :2].reshape(-1, 2).numpy()
    ax.plot(*points.T, ".", color=color, markersize=1.5, alpha=0.5, label="sigma points")
    ax.plot(*means.T, ":", color=color, linewidth=2.0, label="mean path")
    ax.plot(*means[0], "o", color="red", markersize=8, label="start")
    (x0, x1), (y0, y1) = world.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=7, frameon=False)
    ax.set_title(
        f"{config.goal} goal, {config.projection}-projection, beta = {config.beta:g}, "
        f"route {report['homotopy']}",
        fontsize=9,
    )
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    atomic_write_bytes(path, buffer.getvalue())


def log_plan(
    path: str | os.PathLike[str], config: Config, setup: Setup, trajectory: BeliefTrajectory
) -> None:
    """Write a Rerun recording of the plan to ``path``.

    Entities: ``world/obstacles`` (discs), ``world/start``, ``world/goal/...`` (box,
    point, ellipses, classifier samples), ``world/plan/mean`` and
    ``world/plan/ellipses`` (2-sigma), per step on the ``step`` timeline
    ``world/plan/per_step/...``, and ``world/plan/sigma_points``.
    """
    world = config.world
    centers, radii = world.obstacle_tensors()
    goal = setup.goal
    with viz.open_recording(path, application_id="skillplan-dubins") as rec:
        viz.log_spheres(rec, "obstacles", centers, radii, color=(0, 0, 0), static=True)
        viz.log_points(rec, "start", trajectory.means[:1, :2], colors=(255, 0, 0), static=True)
        if isinstance(goal, Uniform | TruncatedGaussian):
            viz.log_box(rec, "goal/box", goal.low, goal.high, color=(40, 90, 220), static=True)
        if isinstance(goal, TruncatedGaussian):
            viz.log_gaussian(
                rec, "goal/gaussian", goal.loc, goal.base_covariance_matrix, static=True
            )
        if isinstance(goal, Gaussian):
            viz.log_gaussian(rec, "goal/gaussian", goal.loc, goal.covariance_matrix, static=True)
        if isinstance(goal, GMM):
            viz.log_gaussian(rec, "goal/gmm", goal.locs, goal.covariance_matrices, static=True)
        if isinstance(goal, Dirac):
            viz.log_points(rec, "goal/point", goal.loc[None], colors=(40, 90, 220), static=True)
        if setup.positives is not None and setup.negatives is not None:
            viz.log_points(rec, "goal/samples", setup.positives, colors=(40, 90, 220), static=True)
            viz.log_points(
                rec, "goal/negatives", setup.negatives, colors=(180, 180, 180), static=True
            )
        color = (140, 64, 180) if config.projection == "I" else (255, 140, 0)
        means = trajectory.means[:, :2]
        covs = trajectory.covariances[:, :2, :2]
        viz.log_belief(
            rec, "plan", means, 0.5 * (covs + covs.mT), sigma=2.0, color=color, per_step=True
        )
        viz.log_sigma_points(
            rec, "plan/sigma_points", trajectory.sigma_points[..., :2], color=color, per_step=True
        )
