"""Rerun recording and figure of a ``skillplan solve`` run.

Recording (``step`` timeline: 0 = initial belief, ``s`` = after push ``s``):

- static ``world/scene/cabinet`` (board meshes), ``world/scene/counter``,
  ``world/goal/samples`` (kept goal samples' centres of mass, coloured by
  resting pose) and ``world/goal/components/k`` (the object at each component's mode);
- ``world/object/initial`` (the object at the belief's mean pose);
- per step: ``world/plan/particles`` (predicted centres of mass) and
  ``world/plan/push`` (end-effector push arrows, the first push shared, later
  ones per particle);
- ``world/executed/final`` (final centres of mass of the executions, green for
  success, red for failure) and ``world/executed/pushes`` at the last step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from skillplan.skills.solve import SolveResult

__all__ = ["plot_solve", "record_solve"]

_POSE_COLORS = {"upright": (60, 180, 75), "front": (245, 130, 48), "back": (0, 130, 200)}
_ARROWS = 32  # per-particle push arrows drawn per step


def _com(result: SolveResult, poses: Tensor | NDArray) -> NDArray[np.float64]:
    """Centres of mass ``[..., 3]`` of poses ``[..., 7]``."""
    import roma

    p = torch.as_tensor(np.asarray(poses), dtype=torch.float64)
    rot = roma.unitquat_to_rotmat(p[..., 3:])
    return (p[..., :3] + rot @ result.pushes.com).numpy()


def record_solve(result: SolveResult, path: str | Path) -> Path:
    """Write the Rerun recording of ``result`` to ``path`` (atomically)."""
    from skillplan import viz

    g, plan, goal = result.geometry, result.plan, result.goal
    verts, faces = np.asarray(g.mesh.vertices), np.asarray(g.mesh.faces)
    with viz.open_recording(path, "skillplan-solve") as rec:
        cab = result.scene.meshes()
        viz.log_mesh(
            rec, "scene/cabinet", cab.vertices, cab.faces, color=(170, 140, 110), static=True
        )
        viz.log_box(rec, "scene/counter", [0.2, -0.8, -0.01], [1.8, 0.8, 0.0], static=True)
        colors = np.array(
            [_POSE_COLORS.get(goal.pose_names[int(k)], (128, 128, 128)) for k in goal.components]
        )
        viz.log_points(rec, "goal/samples", _com(result, goal.samples), colors, 0.003, static=True)
        modes = goal.mixture.components.mode
        for k in range(goal.mixture.num_components):
            viz.log_mesh(
                rec,
                f"goal/components/{k}",
                verts,
                faces,
                (modes[k, :3], modes[k, 3:]),
                color=(*_POSE_COLORS.get(goal.pose_names[k], (128, 128, 128)), 90),
                static=True,
            )
        mean = result.scene.initial_pose(g)
        viz.log_mesh(
            rec, "object/initial", verts, faces, (mean[:3], mean[3:]), color=(200, 200, 200)
        )
        plan_starts, plan_ends = plan.segments
        for s, poses in enumerate(plan.poses):
            rec.set_step(s)
            viz.log_points(rec, "plan/particles", _com(result, poses), (230, 25, 75), 0.004)
            if s == 0:
                continue
            start, end = plan_starts[s - 1], plan_ends[s - 1]
            pick = slice(0, 1) if s == 1 else slice(0, _ARROWS)
            viz.log_arrows(rec, "plan/push", start[pick], (end - start)[pick], color=(255, 225, 25))
        if result.executions:
            rec.set_step(plan.num_steps)
            final = np.stack([e.poses[-1] for e in result.executions])
            ok = np.array([e.success for e in result.executions])
            col = np.where(ok[:, None], [[60, 180, 75]], [[230, 25, 75]])
            viz.log_points(rec, "executed/final", _com(result, final), col, 0.006)
            starts = np.concatenate([e.starts for e in result.executions])
            ends = np.concatenate([e.ends for e in result.executions])
            viz.log_arrows(rec, "executed/pushes", starts, ends - starts, color=(145, 30, 180))
    return Path(path)


def plot_solve(result: SolveResult, path: str | Path) -> Path:
    """Top (x-y) and side (x-z) views: cabinet, goal samples, predicted particles, outcomes."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    from skillplan.io import atomic_write_bytes

    fig = Figure(figsize=(12, 5))
    axes = fig.subplots(1, 2)
    goal, plan = result.goal, result.plan
    gcom = _com(result, goal.samples)
    for ax, (i, j), label in zip(axes, ((0, 1), (0, 2)), ("y (m)", "z (m)"), strict=True):
        for box in result.scene.boards():
            lo, hi = box.lower, box.upper
            # a board that covers the view (top and shelves from above, walls from the
            # side) is drawn as an outline, so the inside stays visible
            covers = (
                box.name.startswith(("top", "shelf")) if j == 1 else box.name.startswith("wall")
            )
            ax.add_patch(
                Rectangle(
                    (lo[i], lo[j]),
                    hi[i] - lo[i],
                    hi[j] - lo[j],
                    facecolor="none" if covers else "tan",
                    edgecolor="sienna",
                    alpha=0.3 if covers else 0.6,
                )
            )
        ax.scatter(gcom[:, i], gcom[:, j], s=2, c="tab:gray", alpha=0.2, label="goal samples")
        for s, poses in enumerate(plan.poses):
            c = _com(result, poses)
            ax.scatter(c[:, i], c[:, j], s=4, alpha=0.5, label=f"predicted, step {s}")
        if result.executions:
            final = _com(result, np.stack([e.poses[-1] for e in result.executions]))
            ok = np.array([e.success for e in result.executions])
            ax.scatter(final[ok, i], final[ok, j], marker="x", c="g", label="executed: in")
            ax.scatter(final[~ok, i], final[~ok, j], marker="x", c="r", label="executed: out")
        ax.set_xlabel("x (m)")
        ax.set_ylabel(label)
        ax.set_aspect("equal")
    axes[0].legend(fontsize=7, loc="upper left")
    rep = result.report
    fig.suptitle(
        f"{rep['scene']}: {rep['num_steps']} push(es), predicted success "
        f"{rep['predicted_success']:.2f}"
        + (
            f", executed {rep['executed_success_rate']:.2f}"
            if "executed_success_rate" in rep
            else ""
        )
    )
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return atomic_write_bytes(path, buf.getvalue())
