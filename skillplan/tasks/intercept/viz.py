"""Rerun recording and a Fig. 5-style PNG of an intercept episode (paper Sec. 8.3).

Colours follow the paper's Fig. 5: the true target path in blue, the filtered
belief of the target (2-sigma ellipse) in blue, the belief projected to the end of
the horizon (the goal) in green, the agent's path in red, its current plan in
dotted grey, obstacles dark.
"""

from __future__ import annotations

from pathlib import Path

import torch

from skillplan import viz
from skillplan.io import atomic_write_bytes
from skillplan.tasks.intercept.loop import Episode

BLUE, GREEN, RED, GREY, DARK = (
    (31, 119, 180),
    (44, 160, 44),
    (214, 39, 40),
    (127, 127, 127),
    (60, 60, 60),
)


def record(episode: Episode, path: str | Path) -> None:
    """Write a Rerun recording of ``episode``; ``step`` ``k`` shows MPC step ``k``.

    Entities: ``world/obstacles`` and ``world/target/path`` (static), and per
    step ``world/target/position``, ``world/target/observation``,
    ``world/target/belief`` (2-sigma), ``world/target/projected`` (the goal, 1- and
    2-sigma), ``world/agent/path`` (executed so far), ``world/agent/position``,
    ``world/agent/plan`` (predicted means and 2-sigma ellipses of the current plan),
    and scalars ``world/metrics/distance``, ``world/metrics/horizon``.
    """
    c = episode.config
    agent = torch.stack(episode.agent)[:, :2]
    target = torch.stack(episode.target)[:, :2]
    distance = episode.distances()
    with viz.open_recording(path, application_id="skillplan-intercept") as rec:
        if c.obstacles:
            discs = torch.tensor(c.obstacles, dtype=torch.float64)
            viz.log_spheres(rec, "obstacles", discs[:, :2], discs[:, 2], color=DARK, static=True)
        viz.log_path(rec, "target/path", target, BLUE, static=True)
        for k, plan in enumerate(episode.plans):
            rec.set_step(k)
            viz.log_points(rec, "target/position", target[k : k + 1], BLUE, radii=0.05)
            viz.log_points(rec, "target/observation", episode.observations[k][None], GREY, 0.03)
            viz.log_gaussian(
                rec,
                "target/belief",
                episode.belief_means[k][:2],
                episode.belief_covs[k][:2, :2],
                2.0,
                color=BLUE,
            )
            viz.log_gaussian(
                rec,
                "target/projected",
                episode.goal_means[k],
                episode.goal_covs[k],
                (1.0, 2.0),
                color=GREEN,
            )
            viz.log_path(rec, "agent/path", agent[: k + 1], RED)
            viz.log_points(rec, "agent/position", agent[k : k + 1], RED, radii=0.05)
            traj = plan.trajectory
            viz.log_belief(
                rec, "agent/plan", traj.means[:, :2], traj.covariances[:, :2, :2], color=GREY
            )
            viz.log_scalar(rec, "metrics/distance", distance[k])
            viz.log_scalar(rec, "metrics/horizon", episode.horizons[k])


def frame_steps(steps: int) -> list[int]:
    """The paper's Fig. 5 frames ``t = 0, 15, 20, 30, 45, 65``, rescaled to ``steps``."""
    return sorted({min(steps - 1, round(t * steps / 70)) for t in (0, 15, 20, 30, 45, 65)})


def plot(episode: Episode, path: str | Path) -> None:
    """Write a PNG with a few frames of the closed loop, as the paper's Fig. 5."""
    import io

    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Ellipse

    c = episode.config
    agent = torch.stack(episode.agent)[:, :2]
    target = torch.stack(episode.target)[:, :2]
    frames = frame_steps(len(episode.plans))
    everything = torch.cat([agent, target])
    low, high = everything.amin(0) - 0.8, everything.amax(0) + 0.8

    def ellipse(mean: torch.Tensor, cov: torch.Tensor, color: str) -> Ellipse:
        evals, evecs = torch.linalg.eigh(cov)
        angle = float(torch.rad2deg(torch.atan2(evecs[1, 1], evecs[0, 1])))
        w, h = (4 * evals.clamp_min(0).sqrt()).tolist()  # 2-sigma: full axes 4 std
        centre = (float(mean[0]), float(mean[1]))
        return Ellipse(centre, h, w, angle=angle, fill=False, color=color, lw=1.2)

    fig = Figure(figsize=(3.2 * len(frames), 3.8))
    axes = fig.subplots(1, len(frames), squeeze=False)
    for ax, k in zip(axes[0], frames, strict=True):
        for x, y, r in c.obstacles:
            ax.add_patch(Circle((x, y), r, color="0.25"))
        ax.plot(*target.T.tolist(), color="tab:blue", lw=1.5)
        ax.plot(*target[k].tolist(), "o", color="tab:blue", ms=4)
        ax.add_patch(
            ellipse(episode.belief_means[k][:2], episode.belief_covs[k][:2, :2], "tab:blue")
        )
        ax.add_patch(ellipse(episode.goal_means[k], episode.goal_covs[k], "tab:green"))
        plan = episode.plans[k].trajectory.means[:, :2]
        ax.plot(*plan.T.tolist(), ":", color="0.4", lw=1.5)
        ax.plot(*agent[: k + 1].T.tolist(), color="tab:red", lw=1.5)
        ax.plot(*agent[k].tolist(), "o", color="tab:red", ms=4)
        ax.set_title(f"t = {k}  (H = {episode.horizons[k]})", fontsize=10)
        ax.set_xlim(float(low[0]), float(high[0]))
        ax.set_ylim(float(low[1]), float(high[1]))
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [
        Line2D([], [], color="tab:blue", label="target path"),
        Line2D([], [], color="tab:blue", marker="o", ls="none", mfc="none", label="belief (2 std)"),
        Line2D(
            [], [], color="tab:green", marker="o", ls="none", mfc="none", label="projected goal"
        ),
        Line2D([], [], color="tab:red", label="agent path"),
        Line2D([], [], color="0.4", ls=":", label="current plan"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    atomic_write_bytes(path, buffer.getvalue())
