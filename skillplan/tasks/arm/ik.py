"""Batched inverse kinematics for the palm frame: projected Levenberg-Marquardt (paper Sec. 8.4).

The paper checks reachability with Drake's IK, making up to 10 attempts per
target, each seeded uniformly within the joint limits. Here the same protocol
runs on a projected damped-least-squares / Levenberg-Marquardt iteration, batched
over targets in torch:

    dq = J^T (J J^T + lambda I)^-1 W e,     q <- clamp(q + dq, lower, upper),

with the 6-D error ``e = (p* - p, rho * log(R* R^T))`` (position in metres,
rotation vector in radians scaled by ``rho``), ``J`` the palm's geometric
Jacobian with its angular rows scaled by ``rho``, and a per-target damping
``lambda`` that shrinks after an accepted step and grows after a rejected one.
A solution counts when its FK is within ``position_tol`` metres and
``angle_tol`` radians of the target, with every joint inside its limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import roma
import torch
from torch import Tensor

from skillplan._validation import check_event_vector, check_positive_int, check_unit_quaternion
from skillplan.tasks.arm.chain import ChainFactors, palm_jacobian, rotation_log
from skillplan.tasks.arm.kinematics import NUM_JOINTS, KukaIiwa

ROTATION_WEIGHT = 0.2
"""``rho``: metres per radian of orientation error in the LM step."""
_MAX_DAMPING = 1e6
LOOKAHEAD_MAX = 64
"""Fast path: the most extra LM problems an attempt may carry to run the next one beside it."""
FAST_LM_MAX = 1024
"""Fast path: the most targets an attempt runs by :func:`levenberg_marquardt_fast` (above
it, as in the reachability study's batches, the plain iteration's larger operations win:
0.72 s against 0.67 s for 2048 targets, 0.29 s against 0.39 s for 512, 2026-12-18)."""


@dataclass
class IKResult:
    """Best joint angles found per target.

    Attributes:
        q: ``[S, 7]`` joint angles (within the limits).
        success: ``[S]`` whether FK(q) is within tolerance of the target.
        position_error: ``[S]`` metres.
        angle_error: ``[S]`` radians (geodesic).
        attempts: ``[S]`` attempts used (1 .. ``restarts``; the last one if none succeeded).
    """

    q: Tensor
    success: Tensor
    position_error: Tensor
    angle_error: Tensor
    attempts: Tensor


def pose_errors(robot: KukaIiwa, q: Tensor, target_pos: Tensor, target_rot: Tensor) -> Tensor:
    """Position and orientation errors of ``q [S, 7]`` to targets, ``[S, 2]`` (m, rad)."""
    T = robot.palm_transform(q)
    pos = (target_pos - T[:, :3, 3]).norm(dim=-1)
    ang = roma.rotmat_geodesic_distance(target_rot, T[:, :3, :3])
    return torch.stack((pos, ang), -1)


def _weighted_error(T: Tensor, target_pos: Tensor, target_rot: Tensor) -> Tensor:
    e_pos = target_pos - T[:, :3, 3]
    e_rot = roma.rotmat_to_rotvec(target_rot @ T[:, :3, :3].mT)
    return torch.cat((e_pos, ROTATION_WEIGHT * e_rot), -1)  # [S, 6]


def levenberg_marquardt(
    robot: KukaIiwa,
    q0: Tensor,
    target_pos: Tensor,
    target_rot: Tensor,
    iterations: int = 100,
    tol: float = 1e-7,
) -> Tensor:
    """Run projected LM from ``q0 [S, 7]`` towards palm targets; returns ``[S, 7]``.

    Args:
        target_pos: ``[S, 3]``.
        target_rot: rotation matrices ``[S, 3, 3]``.
        iterations: LM iterations (targets whose squared weighted error drops
            below ``tol`` stop early).
    """
    q = robot.clamp(q0)
    J, T = robot.palm_jacobian(q)
    err = _weighted_error(T, target_pos, target_rot)
    cost = err.square().sum(-1)
    damping = torch.full_like(cost, 1e-2)
    eye = torch.eye(6, dtype=q.dtype, device=q.device)
    scale = torch.tensor([1.0, 1.0, 1.0, *(3 * [ROTATION_WEIGHT])], dtype=q.dtype, device=q.device)
    idx = torch.arange(q.shape[0], device=q.device)  # targets still iterating
    for _ in range(iterations):
        # converged, or stalled (damping at its cap): drop from the batch
        keep = (cost[idx] > tol) & (damping[idx] < _MAX_DAMPING)
        idx = idx[keep]
        if idx.numel() == 0:
            break
        Ji, ei, ci, di = J[idx], err[idx], cost[idx], damping[idx]
        Jw = Ji * scale[:, None]  # [A, 6, 7]
        A = Jw @ Jw.mT + di[:, None, None] * eye
        step = (Jw.mT @ torch.linalg.solve(A, ei.unsqueeze(-1))).squeeze(-1)  # [A, 7]
        candidate = robot.clamp(q[idx] + step)
        J_new, T_new = robot.palm_jacobian(candidate)
        err_new = _weighted_error(T_new, target_pos[idx], target_rot[idx])
        cost_new = err_new.square().sum(-1)
        better = cost_new < ci
        q[idx] = torch.where(better[:, None], candidate, q[idx])
        J[idx] = torch.where(better[:, None, None], J_new, Ji)
        err[idx] = torch.where(better[:, None], err_new, ei)
        cost[idx] = torch.where(better, cost_new, ci)
        damping[idx] = torch.where(better, di / 3, di * 4).clamp(1e-9, _MAX_DAMPING)
    return q


def _weighted_error_fast(
    factors: ChainFactors, R: Tensor, p: Tensor, target_pos: Tensor, target_rot: Tensor
) -> Tensor:
    e_rot = rotation_log(factors, torch.bmm(target_rot, R.mT))
    return torch.cat((target_pos - p, ROTATION_WEIGHT * e_rot), -1)  # [S, 6]


def levenberg_marquardt_fast(
    robot: KukaIiwa,
    q0: Tensor,
    target_pos: Tensor,
    target_rot: Tensor,
    iterations: int = 100,
    tol: float = 1e-7,
) -> Tensor:
    """:func:`levenberg_marquardt` in fewer tensor operations per iteration, ``[S, 7]``.

    The same steps, acceptance and damping, the same values to rounding. IK batches
    are small (the planner seeds from 6 modes), so an iteration costs about its
    number of operations: FK, Jacobian and rotation error come from
    :mod:`~skillplan.tasks.arm.chain`, and the targets still iterating are compacted
    when one of them stops instead of gathered and scattered at every iteration.
    """
    factors = ChainFactors(robot)
    q_all = robot.clamp(q0)
    dtype, device = q_all.dtype, q_all.device
    eye = torch.eye(6, dtype=dtype, device=device)
    scale = torch.tensor([1.0, 1.0, 1.0, *(3 * [ROTATION_WEIGHT])], dtype=dtype, device=device)
    ids = torch.arange(q_all.shape[0], device=device)  # rows of q_all still iterating
    q, tp, tr = q_all, target_pos, target_rot
    J, R, p = palm_jacobian(factors, q)
    err = _weighted_error_fast(factors, R, p, tp, tr)
    cost = err.square().sum(-1)
    damping = torch.full_like(cost, 1e-2)
    for _ in range(iterations):
        # converged, or stalled (damping at its cap): drop from the batch
        keep = (cost > tol) & (damping < _MAX_DAMPING)
        if not bool(keep.all()):
            q_all[ids] = q
            ids, q, J, err, cost = ids[keep], q[keep], J[keep], err[keep], cost[keep]
            damping, tp, tr = damping[keep], tp[keep], tr[keep]
            if ids.numel() == 0:
                break
        Jw = J * scale[:, None]  # [A, 6, 7]
        A = torch.bmm(Jw, Jw.mT) + damping[:, None, None] * eye
        step = torch.bmm(Jw.mT, torch.linalg.solve(A, err.unsqueeze(-1))).squeeze(-1)  # [A, 7]
        candidate = torch.clamp(q + step, robot.lower, robot.upper)
        J_new, R_new, p_new = palm_jacobian(factors, candidate)
        err_new = _weighted_error_fast(factors, R_new, p_new, tp, tr)
        cost_new = err_new.square().sum(-1)
        better = cost_new < cost
        q = torch.where(better[:, None], candidate, q)
        J = torch.where(better[:, None, None], J_new, J)
        err = torch.where(better[:, None], err_new, err)
        cost = torch.where(better, cost_new, cost)
        damping = torch.where(better, damping / 3, damping * 4).clamp(1e-9, _MAX_DAMPING)
    q_all[ids] = q
    return q_all


def solve_ik(
    robot: KukaIiwa,
    targets: Tensor,
    generator: torch.Generator,
    restarts: int = 10,
    iterations: int = 100,
    position_tol: float = 1e-3,
    angle_tol: float = 1e-2,
    first_seed: Tensor | None = None,
    fast: bool = True,
) -> IKResult:
    """Up to ``restarts`` seeded LM attempts per palm target (paper Sec. 8.4).

    Attempt ``a`` starts from joint angles drawn uniformly within the limits
    (attempt 0 from ``first_seed`` if given); only targets still unsolved are
    retried, so a target's answer does not depend on how many others share the
    batch's random draws beyond their order.

    The fast path, for ``k`` unsolved targets with ``k (k + 1) / 2 <=``
    :data:`LOOKAHEAD_MAX` and a CPU generator (whose draws continue one another),
    runs the next attempt in the same LM batch: a target that fails will draw the
    seed at its rank among the failures, so each of the ``k (k + 1) / 2`` possible
    (target, rank) pairs runs, and the failures keep theirs. The draws, seeds and
    solutions are the attempt-by-attempt ones; small batches cost about as much as
    one target, so this halves the sequential LM runs of the planner's seeding.

    Args:
        targets: palm poses ``[S, 7]`` (position, quaternion xyzw).
        generator: seeds the restarts.
        first_seed: optional ``[7]`` or ``[S, 7]`` seed of the first attempt.
        fast: run :func:`levenberg_marquardt_fast` for up to :data:`FAST_LM_MAX`
            targets, looking ahead as above (``False``: the plain
            :func:`levenberg_marquardt` attempt by attempt; the same solutions to
            rounding).

    Returns:
        :class:`IKResult` over the ``S`` targets.
    """
    check_event_vector("IK targets", targets, 7)
    check_unit_quaternion("IK target quaternion", targets[..., 3:])
    check_positive_int("restarts", restarts)
    targets = targets.reshape(-1, 7).to(robot.dtype)
    num = targets.shape[0]
    target_pos = targets[:, :3]
    target_rot = roma.unitquat_to_rotmat(targets[:, 3:] / targets[:, 3:].norm(dim=-1, keepdim=True))
    span = robot.upper - robot.lower
    best_q = robot.lower.expand(num, NUM_JOINTS).clone()
    best_err = torch.full((num, 2), torch.inf, dtype=robot.dtype, device=targets.device)
    success = torch.zeros(num, dtype=torch.bool, device=targets.device)
    attempts = torch.zeros(num, dtype=torch.long, device=targets.device)

    def record(attempt: int, todo: Tensor, q: Tensor) -> None:
        err = pose_errors(robot, q, target_pos[todo], target_rot[todo])
        ok = (err[:, 0] <= position_tol) & (err[:, 1] <= angle_tol) & robot.within_limits(q)
        # keep the attempt with the smaller scaled error when none succeeds
        score_new = err[:, 0] + ROTATION_WEIGHT * err[:, 1]
        score_old = best_err[todo, 0] + ROTATION_WEIGHT * best_err[todo, 1]
        keep = ok | (score_new < score_old)
        idx = todo[keep]
        best_q[idx], best_err[idx] = q[keep], err[keep]
        success[todo] = ok
        attempts[todo] = attempt + 1

    attempt = 0
    while attempt < restarts:
        todo = (~success).nonzero().squeeze(-1)
        k = todo.numel()
        if k == 0:
            break
        ahead = (
            fast
            and attempt + 1 < restarts
            and generator.device.type == "cpu"
            and k * (k + 1) // 2 <= LOOKAHEAD_MAX
        )
        lm = levenberg_marquardt_fast if fast and k <= FAST_LM_MAX else levenberg_marquardt
        state = generator.get_state() if ahead else None
        rows = torch.rand(
            (2 * k if ahead else k, NUM_JOINTS), generator=generator, dtype=robot.dtype
        )
        seeds = robot.lower + span * rows
        now = seeds[:k]
        if attempt == 0 and first_seed is not None:
            now = first_seed.to(robot.dtype).expand(num, NUM_JOINTS)[todo]
        if state is None:
            record(attempt, todo, lm(robot, now, target_pos[todo], target_rot[todo], iterations))
            attempt += 1
            continue
        # the next attempt seeds todo[j] from row k + r, r <= j its rank among the failures:
        # every pair (j, r) runs in this batch, and the failures pick theirs
        j, r = torch.tril_indices(k, k, device=todo.device)
        both = torch.cat((todo, todo[j]))
        q = lm(
            robot, torch.cat((now, seeds[k + r])), target_pos[both], target_rot[both], iterations
        )
        record(attempt, todo, q[:k])
        failed = (~success).nonzero().squeeze(-1)
        generator.set_state(state)  # then draw exactly what attempt by attempt would
        torch.rand((k, NUM_JOINTS), generator=generator, dtype=robot.dtype)
        torch.rand((failed.numel(), NUM_JOINTS), generator=generator, dtype=robot.dtype)
        if failed.numel():
            j = torch.searchsorted(todo, failed)
            rank = torch.arange(failed.numel(), device=todo.device)
            record(attempt + 1, failed, q[k + j * (j + 1) // 2 + rank])
        attempt += 2
    return IKResult(best_q, success, best_err[:, 0], best_err[:, 1], attempts)
