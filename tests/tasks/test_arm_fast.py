"""The arm's fast paths against the plain ones they replace (same numbers to rounding)."""

from __future__ import annotations

import pytest
import roma
import torch

from skillplan.distributions.pose import quaternion_outer
from skillplan.propagation import GaussianBelief, UnscentedTransform, rollout
from skillplan.tasks import arm
from skillplan.tasks.arm.chain import BatchLastFK, ChainFactors, palm_jacobian, rotation_log
from skillplan.tasks.arm.density import PalmGoalDensity
from skillplan.tasks.arm.dynamics import ArmDynamics, ClampedUnscented
from skillplan.tasks.arm.goal import Table, grasp_mixture, random_object_poses
from skillplan.tasks.arm.ik import levenberg_marquardt, levenberg_marquardt_fast, solve_ik
from skillplan.tasks.arm.kinematics import KukaIiwa
from skillplan.tasks.arm.planner import plan_reach, reach_problem

ROBOT = KukaIiwa()
Q0 = torch.tensor(arm.START_CONFIG, dtype=torch.float64)


def _configs(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    span = ROBOT.upper - ROBOT.lower
    return ROBOT.lower + span * torch.rand((n, 7), generator=g, dtype=torch.float64)


def _goal(seed: int):
    pos, quat, _ = random_object_poses(1, Table(), torch.Generator().manual_seed(seed))
    return grasp_mixture().transformed(pos[0], quat[0])


def test_quaternion_outer_is_four_q_q_transpose():
    q = roma.random_unitquat(64, dtype=torch.float64)
    expected = 4 * q.unsqueeze(-1) * q.unsqueeze(-2)
    assert torch.allclose(quaternion_outer(roma.unitquat_to_rotmat(q)), expected, atol=1e-14)


def test_palm_goal_density_matches_the_mixture_log_prob():
    goal = _goal(3)
    # near the goal (IK of goal samples, then jittered) and anywhere in the joint box
    targets = goal.sample((40,))
    near = solve_ik(ROBOT, targets, torch.Generator().manual_seed(0), restarts=3).q
    near = near + 0.01 * torch.randn(near.shape, generator=torch.Generator().manual_seed(1))
    q = torch.cat((near, _configs(200, seed=2))).reshape(4, 60, 7)  # batched like sigma points
    plain = goal.log_prob(ROBOT.palm_pose(q).movedim(-2, 0)).movedim(0, -1)
    fast = PalmGoalDensity(ROBOT, goal)(q)
    assert fast.shape == plain.shape == (4, 60)
    assert bool((plain[:, :10] > -50).any())  # some points score well: not only far tails
    assert torch.allclose(fast, plain, rtol=1e-12, atol=1e-10)


def test_chain_jacobian_and_rotation_log_match_the_plain_ones():
    q = _configs(32, seed=4)
    J, R, p = palm_jacobian(ChainFactors(ROBOT), q)
    J_ref, T_ref = ROBOT.palm_jacobian(q)
    assert torch.allclose(J, J_ref, atol=1e-14)
    assert torch.allclose(R, T_ref[:, :3, :3], atol=1e-14)
    assert torch.allclose(p, T_ref[:, :3, 3], atol=1e-14)
    # every branch of the quaternion (largest of x, y, z, w), tiny angles and half turns
    vecs = torch.cat(
        (
            roma.random_rotvec(256, dtype=torch.float64),
            torch.tensor([[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [3.14159, 0.0, 0.0]]).double(),
            torch.tensor([[0.0, -3.1415, 0.0], [0.0, 0.0, 3.14159265]]).double(),
        )
    )
    rot = roma.rotvec_to_rotmat(vecs)
    assert torch.allclose(
        rotation_log(ChainFactors(ROBOT), rot), roma.rotmat_to_rotvec(rot), atol=1e-12
    )


def test_fast_levenberg_marquardt_follows_the_plain_iteration():
    target = ROBOT.palm_transform(_configs(12, seed=5))
    pos, rot = target[:, :3, 3].clone(), target[:, :3, :3]
    pos[8:] += torch.tensor([2.0, 0.0, 0.0], dtype=torch.float64)  # out of reach
    seeds = Q0.expand(12, 7).clone()
    plain = levenberg_marquardt(ROBOT, seeds.clone(), pos, rot)
    fast = levenberg_marquardt_fast(ROBOT, seeds.clone(), pos, rot)
    assert torch.allclose(fast, plain, atol=1e-6)
    targets = torch.cat((pos, roma.rotmat_to_unitquat(rot)), -1)
    # 12 targets, then 4 (the next attempt runs beside: 10 extra problems); and the
    # planner's seeding: 6 targets from a first seed, looking ahead from attempt 0
    for rows, first in ((slice(None), None), (slice(3, 9), Q0)):
        generators = [torch.Generator().manual_seed(6) for _ in range(2)]
        results = [
            solve_ik(ROBOT, targets[rows], g, restarts=3, first_seed=first, fast=fast)
            for g, fast in zip(generators, (True, False), strict=True)
        ]
        assert torch.equal(results[0].success, results[1].success)
        assert torch.equal(results[0].attempts, results[1].attempts)
        assert torch.allclose(results[0].q, results[1].q, atol=1e-6)
        assert torch.equal(generators[0].get_state(), generators[1].get_state())  # same draws
        assert bool((results[0].attempts == 3).any())  # some needed every attempt
    assert not bool(results[0].success[-1])  # target 8: out of reach


def test_fast_reach_problem_scores_as_the_plain_one():
    goal = _goal(7)
    settings = arm.ArmPlannerConfig()
    fast, plain = (
        reach_problem(ROBOT, goal, Q0, Table(), settings, fast=flag) for flag in (True, False)
    )
    g = torch.Generator().manual_seed(8)
    actions = fast.clip(0.1 * torch.randn((64, settings.horizon, 7), generator=g).double())
    with torch.no_grad():
        a, b = fast.evaluate(actions), plain.evaluate(actions)
    assert torch.allclose(a.cost, b.cost, rtol=1e-12, atol=1e-10)
    assert torch.allclose(a.constraints, b.constraints, atol=1e-14)


def test_fast_plan_is_the_plain_plan():
    goal = _goal(9)
    settings = arm.ArmPlannerConfig(iterations=6, num_samples=128)
    (plan, k), (ref, k_ref) = (
        plan_reach(ROBOT, goal, Q0, Table(), settings, seed=3, fast=flag) for flag in (True, False)
    )
    assert k == k_ref
    assert plan.cost == pytest.approx(ref.cost, rel=1e-10)
    assert torch.allclose(plan.actions, ref.actions, atol=1e-9)


def test_batch_last_fk_is_the_serial_fk():
    fk = BatchLastFK(ROBOT)
    for n in (1, 300, 7):
        q = _configs(n, seed=n)
        R, p = fk(q)
        R_ref, p_ref = ROBOT.palm_frame(q)
        assert torch.allclose(R.permute(2, 0, 1), R_ref, atol=1e-14)
        assert torch.allclose(p.mT, p_ref, atol=1e-14)


def test_clamped_unscented_is_the_unscented_rollout():
    dyn = ArmDynamics(ROBOT, 1e-3)
    belief = GaussianBelief.from_covariance(Q0, 0.002**2 * torch.eye(7, dtype=torch.float64))
    g = torch.Generator().manual_seed(10)
    small = 0.02 * torch.randn((40, 10, 7), generator=g).double()  # never near a limit
    large = (0.2 * torch.randn((40, 10, 7), generator=g).double()).clamp(-0.25, 0.25)
    large[:, :, 3] = -0.25  # joint 4 starts at -1.6 rad, 0.49 from its limit: reaches it
    for actions in (small, large, torch.cat((small, large))):
        with torch.no_grad():
            fast = rollout(belief, actions, dyn, ClampedUnscented(3.0))
            plain = rollout(belief, actions, dyn, UnscentedTransform(3.0))
        assert torch.allclose(fast.means, plain.means, atol=1e-13)
        assert torch.allclose(fast.scale_trils, plain.scale_trils, atol=1e-13)
    clamped = (plain.means[40:] == ROBOT.lower).any()
    assert bool(clamped)  # the large actions did meet a limit
    with torch.no_grad():  # per-sequence initial factors: no shortcut, the same rollout
        wide = GaussianBelief.from_covariance(
            Q0, torch.diag(torch.linspace(1e-6, 1e-5, 7, dtype=torch.float64))
        )
        a = rollout(wide, small, dyn, ClampedUnscented(3.0))
        b = rollout(wide, small, dyn, UnscentedTransform(3.0))
    assert torch.allclose(a.scale_trils, b.scale_trils, atol=1e-13)
