"""Rerun recording and figure of a ``skillplan solve`` run.

Recording (``step`` timeline: 0 = initial belief, ``s`` = after push ``s``):

- static ``world/scene/cabinet`` (the furniture's mesh: the cabinet's boards or the
  mesh or URDF; the name is historical), ``world/scene/boxes`` (the planner's boxes
  of its solid), ``world/scene/compartment`` (the goal compartment), ``world/scene/counter``,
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

from skillplan.skills.plan.solve import SolveResult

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
        scene = result.scene
        cab = scene.meshes()
        viz.log_mesh(
            rec, "scene/cabinet", cab.vertices, cab.faces, color=(170, 140, 110), static=True
        )
        boxes = scene.boxes()
        low = np.stack([b.lower for b in boxes])
        high = np.stack([b.upper for b in boxes])
        viz.log_box(rec, "scene/boxes", low, high, color=(120, 90, 60), static=True)
        room = scene.compartment()
        viz.log_box(
            rec, "scene/compartment", room.lower, room.upper, color=(60, 180, 75), static=True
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
    """Top (x-y) and side (x-z) views: the furniture's boxes, goal samples, the object's
    predicted centre of mass before the pushes (step 0, the initial belief) and after each
    push (step s), the planned pushes as arrows (the first shared by all particles, later ones on
    :data:`_ARROWS` particles), the executions' pushes and where they left the object."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    from skillplan.io import atomic_write_bytes

    fig = Figure(figsize=(12, 5))
    axes = fig.subplots(1, 2)
    goal, plan = result.goal, result.plan
    gcom = _com(result, goal.samples)
    plan_starts, plan_ends = (t.numpy() for t in plan.segments)
    views = ((0, 1), (0, 2))
    names = ("y (m)", "z (m)")
    titles = ("top view (from above)", "side view (from the side, along y)")
    for ax, (i, j), label, title in zip(axes, views, names, titles, strict=True):
        seen_along = 3 - i - j  # the axis the view looks along: z from above, y from the side
        for box in result.scene.boxes():
            lo, hi = box.lower, box.upper
            # a box that covers the view (a plate thinnest along the line of sight: top
            # and shelves from above, walls from the side) is drawn as an outline, so
            # the inside stays visible
            covers = int(np.argmin(box.half_extents)) == seen_along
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
            name = "step 0: belief before the pushes" if s == 0 else f"predicted after push {s}"
            ax.scatter(c[:, i], c[:, j], s=4, alpha=0.5, color=f"C{s}", label=name)
        for s in range(1, len(plan.poses)):
            pick = slice(0, 1) if s == 1 else slice(0, _ARROWS)
            for a, b in zip(plan_starts[s - 1][pick], plan_ends[s - 1][pick], strict=True):
                ax.annotate(
                    "",
                    xy=(b[i], b[j]),
                    xytext=(a[i], a[j]),
                    arrowprops={"arrowstyle": "->", "color": f"C{s}", "lw": 1.6},
                )
            ax.add_line(Line2D([], [], color=f"C{s}", lw=1.6, label=f"push {s} (pusher path)"))
        if result.executions:
            for e in result.executions:
                for a, b in zip(e.starts, e.ends, strict=True):
                    ax.plot([a[i], b[i]], [a[j], b[j]], color="tab:purple", lw=0.5, alpha=0.4)
            ax.add_line(Line2D([], [], color="tab:purple", lw=0.5, label="executed pushes"))
            final = _com(result, np.stack([e.poses[-1] for e in result.executions]))
            ok = np.array([e.success for e in result.executions])
            for hit, color, name in ((ok, "g", "executed: in"), (~ok, "r", "executed: out")):
                if hit.any():
                    ax.scatter(final[hit, i], final[hit, j], marker="x", c=color, label=name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel(label)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.subplots_adjust(bottom=0.2, top=0.83)
    rep = result
    fig.suptitle(
        f"{rep['scene']}: {rep['num_steps']} push(es), predicted success "
        f"{rep['predicted_success']:.2f}"
        + (
            f", executed {rep['executed_success_rate']:.2f} over {rep['executions']} runs"
            if "executed_success_rate" in rep
            else ""
        )
        + "\nthe object's centre of mass: predicted particles and goal samples"
    )
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return atomic_write_bytes(path, buf.getvalue())
