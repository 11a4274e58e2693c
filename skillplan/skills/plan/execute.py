"""Run a push plan in PyBullet, many times, and count how often the object ends in the goal.

Each execution draws the object's true initial pose from the initial belief (as
the planner's particles are drawn) and every push under the data collector's
domain randomisation (friction, height, lateral and direction noise, speed:
:func:`skillplan.skills.sim.sampling.randomized_push`). The first push is laid out
against the belief's mean pose, later pushes against the pose observed after the
previous one (:mod:`skillplan.skills.plan.problem`). An execution succeeds when the
object has come to rest in one of its resting poses with its whole hull inside
the goal volume.

Open loop, the plan's push coordinates are fixed and the pose is observed exactly.
Closed loop (``replan``), the robot observes the pose after each push with the
belief's noise (planar position and yaw, as the initial belief) and re-plans the
remaining pushes from a belief centred at the observation (MPC over skills, warm
started from the rest of the previous plan); the next push is laid out against
the observation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from skillplan.backend import fan_out
from skillplan.skills.objects.poses import to_object_frame
from skillplan.skills.plan.problem import perturb_poses
from skillplan.skills.plan.pushes import PushGeometry
from skillplan.skills.scenes.boxes import Obstacles
from skillplan.skills.sim.sampling import randomized_push
from skillplan.skills.sim.scene import PushScene, SceneConfig

__all__ = ["RUNS_PER_TASK", "Execution", "Replanner", "execute_plan", "execute_runs"]

Replanner = Callable[[Tensor, Tensor, int], Tensor]
"""``(observed pose [7], rest of the plan [R, 5], seed) -> new rest [R', 5]``, ``R' <= R``."""


@dataclass(frozen=True)
class Execution:
    """One run of a plan.

    Attributes:
        poses: ``[S + 1, 7]`` object poses: initial and after each push.
        starts, ends: ``[S, 3]`` executed (noisy) end-effector segments.
        settled: whether every push ended with the object at rest in a resting pose.
        success: settled and inside the goal volume at the end.
        theta: ``[S, 5]`` the pushes executed (the plan, or what re-planning made of it).
    """

    poses: NDArray[np.float64]
    starts: NDArray[np.float64]
    ends: NDArray[np.float64]
    settled: bool
    success: bool
    theta: NDArray[np.float64]


def execute_plan(
    theta: Tensor,
    pushes: PushGeometry,
    config: SceneConfig,
    obstacles: Obstacles,
    initial_mean: Tensor,
    position_std: float,
    yaw_std: float,
    contains: Callable[[Tensor], Tensor],
    runs: int,
    seed: int = 0,
    progress: Callable[[], None] | None = None,
    replan: Replanner | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
) -> list[Execution]:
    """Execute ``theta [S, 5]`` ``runs`` times (module docstring).

    Args:
        theta: the plan's push coordinates.
        pushes: the push layout used by the planner.
        config: the push scene (pusher, object, randomisation, simulator settings).
        obstacles: the furniture (the cabinet's boards, a mesh's triangles).
        initial_mean, position_std, yaw_std: the initial belief.
        contains: goal-volume test of poses ``[..., 7]`` -> bool ``[...]``.
        runs: executions.
        seed: seeds the initial poses, the observations and the randomisation of
            every push.
        progress: called after each execution.
        replan: closed loop (module docstring); ``None``: open loop.
        backend: ``ray`` runs open-loop executions in batches of
            :data:`RUNS_PER_TASK` as Ray tasks (each run is seeded by its index:
            the same executions); closed loop draws the observations of all runs
            from one stream and runs here only.
    """
    if replan is not None and backend != "local":
        raise ValueError("closed-loop executions (--replan) run with --backend local only")
    generator = torch.Generator().manual_seed(int(seed))
    mean = initial_mean.to(pushes.dtype)
    starts = perturb_poses(mean, pushes.com, runs, position_std, yaw_std, generator)
    belief = (mean, position_std, yaw_std)
    if backend == "local":
        return execute_runs(
            theta, pushes, config, obstacles, belief, contains, starts, range(runs), seed,
            progress, None if replan is None else (replan, generator),
        )  # fmt: skip
    batches = [range(a, min(runs, a + RUNS_PER_TASK)) for a in range(0, runs, RUNS_PER_TASK)]
    units = [
        (theta, pushes, config, obstacles, belief, contains, starts[r.start : r.stop], r, seed)
        for r in batches
    ]
    ticks = iter([len(r) for r in batches])

    def tick() -> None:
        for _ in range(next(ticks)):
            if progress is not None:
                progress()

    parts = fan_out(execute_runs, units, backend, workers=workers, address=address, tick=tick)
    return [execution for part in parts for execution in part]


RUNS_PER_TASK = 5
"""Executions per Ray task (each task builds one PyBullet scene for its runs)."""


def execute_runs(
    theta: Tensor,
    pushes: PushGeometry,
    config: SceneConfig,
    obstacles: Obstacles,
    belief: tuple[Tensor, float, float],
    contains: Callable[[Tensor], Tensor],
    starts: Tensor,
    run_ids: Sequence[int],
    seed: int,
    progress: Callable[[], None] | None = None,
    closed_loop: tuple[Replanner, torch.Generator] | None = None,
) -> list[Execution]:
    """Executions ``run_ids`` of the plan from true initial poses ``starts [R, 7]``.

    ``belief`` is ``(mean [7], position_std, yaw_std)``; ``closed_loop`` is the
    replanner and the generator of the observation noise (``None``: open loop).
    """
    mean, position_std, yaw_std = belief
    out = []
    with PushScene(config, obstacles.boxes, meshes=obstacles.meshes) as scene:
        for run, start_pose in zip(run_ids, starts, strict=True):
            pose = start_pose.numpy()
            poses, seg_starts, seg_ends, settled = [pose], [], [], True
            plan, step = theta.clone(), 0
            while step < plan.shape[0]:
                anchor = mean if step == 0 else torch.from_numpy(pose)
                if step > 0 and closed_loop is not None:
                    replan, generator = closed_loop
                    anchor = perturb_poses(anchor, pushes.com, 1, position_std, yaw_std, generator)[
                        0
                    ]
                    rest = replan(anchor, plan[step:], _seed(seed, run, step, 1))
                    plan = torch.cat([plan[:step], rest.to(plan.dtype)])
                start, end, quat = (t.numpy() for t in pushes.segment(anchor, plan[step]))
                push = randomized_push(
                    scene.geometry,
                    config.sampling,
                    pose,
                    to_object_frame(pose, start, quat),
                    to_object_frame(pose, end, quat),
                    config.pusher_radius,
                    seed=_seed(seed, run, step),
                )
                result = scene.execute(push)
                settled = settled and result.settled and result.final_resting >= 0
                pose = result.final_pose
                poses.append(pose)
                seg_starts.append(push.exec_start)
                seg_ends.append(push.exec_end)
                step += 1
            inside = bool(contains(torch.from_numpy(pose)))
            out.append(
                Execution(
                    np.stack(poses),
                    np.stack(seg_starts),
                    np.stack(seg_ends),
                    settled,
                    settled and inside,
                    plan.numpy(),
                )
            )
            if progress is not None:
                progress()
    return out


def _seed(*key: int) -> int:
    """A 32-bit seed for ``key`` (independent streams per run, step and purpose)."""
    return int(np.random.SeedSequence(list(key)).generate_state(1)[0])
