"""Arm reaching (paper Sec. 8.4): kinematics vs PyBullet, the goal density, IK, the task."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pybullet as p
import pytest
import scipy.stats
import torch
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from skillplan.tasks import arm
from skillplan.tasks.arm.goal import (
    FACE_NORMALS,
    SUGAR_BOX_DIMS,
    Table,
    check_object_pose,
    grasp_mixture,
    random_object_poses,
)
from skillplan.tasks.arm.ik import solve_ik
from skillplan.tasks.arm.kinematics import PALM_OFFSET, KukaIiwa, urdf_path
from skillplan.tasks.arm.planner import ArmDynamics, component_distances, execute, plan_reach
from tests.tasks.check import check_task

REQUIRED = (
    "unreachable_samples_mean",
    "unreachable_samples_std",
    "unreachable_components_mean",
    "unreachable_components_std",
    "reached_reachable_component_pct_mean",
    "reached_reachable_component_pct_std",
    "plan_time_s_median",
)


@pytest.fixture(scope="module")
def robot() -> KukaIiwa:
    return KukaIiwa()


@pytest.fixture(scope="module")
def bullet():
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(urdf_path(), useFixedBase=True, physicsClientId=cid)
    yield cid, body
    p.disconnect(cid)


def random_configs(robot: KukaIiwa, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return robot.lower + (robot.upper - robot.lower) * torch.rand(
        (n, 7), generator=g, dtype=torch.float64
    )


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Geodesic angle between xyzw quaternions (SciPy normalises them)."""
    return float((Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude())


def bullet_frames(cid: int, body: int, q: torch.Tensor) -> list[tuple[np.ndarray, np.ndarray]]:
    """PyBullet's own URDF link frames (base, links 1-7) and the palm, as (pos, xyzw)."""
    for j in range(7):
        p.resetJointState(body, j, float(q[j]), physicsClientId=cid)
    com_pos, com_orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
    local_pos, local_orn = p.getDynamicsInfo(body, -1, physicsClientId=cid)[3:5]
    inv_pos, inv_orn = p.invertTransform(local_pos, local_orn)
    frames = [p.multiplyTransforms(com_pos, com_orn, inv_pos, inv_orn)]
    for j in range(7):
        state = p.getLinkState(body, j, computeForwardKinematics=1, physicsClientId=cid)
        frames.append((state[4], state[5]))
    frames.append(p.multiplyTransforms(*frames[-1], [0, 0, PALM_OFFSET], [0, 0, 0, 1]))
    return [(np.asarray(a), np.asarray(b)) for a, b in frames]


def test_fk_matches_pybullet_on_every_link_and_the_palm(robot, bullet):
    q = random_configs(robot, 8, seed=1)
    poses = robot.link_poses(q)  # [8, 9, 7]
    assert poses.shape == (8, 9, 7)
    for b in range(q.shape[0]):
        for link, (pos, quat) in enumerate(bullet_frames(*bullet, q[b])):
            mine = poses[b, link].numpy()
            assert np.abs(mine[:3] - pos).max() < 1e-5  # metres: far below a millimetre
            assert quat_angle(mine[3:], quat) < 1e-5
    assert torch.allclose(robot.palm_pose(q), poses[:, -1], atol=1e-12)


def test_palm_jacobian_matches_pybullet(robot, bullet):
    cid, body = bullet
    q = random_configs(robot, 4, seed=2)
    J, _ = robot.palm_jacobian(q)
    for b in range(q.shape[0]):
        for j in range(7):
            p.resetJointState(body, j, float(q[b, j]), physicsClientId=cid)
        lin, ang = p.calculateJacobian(
            body,
            6,
            [0, 0, PALM_OFFSET],  # in link 7's URDF frame
            q[b].tolist(),
            [0.0] * 7,
            [0.0] * 7,
            physicsClientId=cid,
        )
        assert np.abs(J[b, :3].numpy() - np.asarray(lin)).max() < 1e-6
        assert np.abs(J[b, 3:].numpy() - np.asarray(ang)).max() < 1e-6


def test_serial_fk_matches_pytorch_kinematics(robot):
    """The planner's closed-form serial FK (checked against PyBullet above) gives the same
    frames, palm poses and Jacobians as pytorch-kinematics' own FK, the old path."""
    reference = KukaIiwa(fk="pytorch_kinematics")
    q = random_configs(robot, 64, seed=4).reshape(4, 16, 7)  # batched like sigma points
    assert robot.fk == "serial"
    assert torch.allclose(robot.link_transforms(q), reference.link_transforms(q), atol=1e-13)
    assert torch.allclose(robot.palm_pose(q), reference.palm_pose(q), atol=1e-13)
    for a, b in zip(robot.palm_jacobian(q), reference.palm_jacobian(q), strict=True):
        assert a.shape == b.shape and torch.allclose(a, b, atol=1e-13)
    with pytest.raises(ValueError, match="fk"):
        KukaIiwa(fk="mujoco")


def test_dynamics_respect_joint_limits(robot):
    dyn = ArmDynamics(robot, 1e-3)
    q = robot.upper.expand(3, 7) - 0.01
    nxt = dyn(q, torch.full((3, 7), 0.25, dtype=torch.float64))
    assert torch.equal(nxt, robot.upper.expand(3, 7))
    assert torch.allclose(dyn(q, -0.001 * torch.ones(3, 7, dtype=torch.float64)), q - 0.001)


def bingham_log_normalizer_by_quadrature(Z: np.ndarray) -> float:
    """log of int_{S^3} exp(sum_i Z_i y_i^2) dy over rotation vectors v (y = exp(v / 2)).

    Surface measure on S^3 in exponential coordinates: sin^2(|v|/2) / (2 |v|^2) d^3v
    per hemisphere; the integrand is negligible outside the grid box for |Z| >= 100.
    """
    h = 0.02
    ax = np.arange(-0.8, 0.8 + h / 2, h)
    az = np.arange(-1.6, 1.6 + h / 2, h)
    vx, vy, vz = np.meshgrid(ax, ax, az, indexing="ij")
    r = np.sqrt(vx**2 + vy**2 + vz**2)
    s = np.sinc(r / (2 * np.pi)) / 2  # sin(r/2) / r, so y_i = s v_i
    exponent = Z[0] * (s * vx) ** 2 + Z[1] * (s * vy) ** 2 + Z[2] * (s * vz) ** 2
    density = np.exp(exponent) * s**2 / 2
    return math.log(2 * density.sum() * h**3)


def test_pose_mixture_log_density_matches_direct_computation():
    mix = grasp_mixture()
    concentrations = np.array([400.0, 400.0, 100.0])
    log_f = bingham_log_normalizer_by_quadrature(-concentrations)
    g = torch.Generator().manual_seed(3)
    pos, quat, _ = random_object_poses(1, Table(), g)
    world = mix.transformed(pos[0], quat[0])
    samples = world.sample((6,))
    samples = torch.cat((samples, world.components.mode))  # at each mode too
    rot = Rotation.from_quat(quat[0].numpy())
    for x in samples.numpy():
        terms = []
        for normal in FACE_NORMALS:
            n = np.asarray(normal, float)
            mean_obj = n * (np.asarray(SUGAR_BOX_DIMS) / 2 + 0.08)
            mean = rot.apply(mean_obj) + pos[0].numpy()
            log_n = scipy.stats.multivariate_normal(mean, 0.01**2 * np.eye(3)).logpdf(x[:3])
            # palm frame of component k: z into the face, x along the longer edge
            z_axis = -n
            in_plane = [i for i in range(3) if n[i] == 0]
            x_axis = np.zeros(3)
            x_axis[max(in_plane, key=lambda i: SUGAR_BOX_DIMS[i])] = 1.0
            palm = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], -1)
            mode = rot * Rotation.from_matrix(palm)
            delta = (mode.inv() * Rotation.from_quat(x[3:])).as_quat()
            log_b = -(concentrations * delta[:3] ** 2).sum() - log_f
            terms.append(math.log(1 / 6) + log_n + log_b)
        direct = scipy.special.logsumexp(terms)
        mine = float(world.log_prob(torch.as_tensor(x)))
        assert mine == pytest.approx(direct, abs=1e-6)


def test_component_distances_are_chi2_with_six_dof():
    world = grasp_mixture()
    samples = world.components.sample((4000,), generator=torch.Generator().manual_seed(4))
    d2 = component_distances(world, samples[:, 2])[:, 2].numpy()  # component 2's own samples
    # small-angle chi^2_6: mean 6, 99 % quantile 16.8 (Monte Carlo, 4000 draws)
    assert d2.mean() == pytest.approx(6.0, rel=0.05)
    assert np.mean(d2 <= scipy.stats.chi2.ppf(0.99, 6)) == pytest.approx(0.99, abs=0.01)


def test_ik_on_known_reachable_and_unreachable_poses(robot, bullet):
    q = random_configs(robot, 40, seed=5)
    targets = robot.palm_pose(q)
    result = solve_ik(robot, targets, torch.Generator().manual_seed(0), restarts=10)
    assert result.success.double().mean() >= 0.95
    assert bool(robot.within_limits(result.q).all())
    for b in result.success.nonzero().squeeze(-1).tolist():  # verify with PyBullet's FK
        pos, quat = bullet_frames(*bullet, result.q[b])[-1]
        assert np.linalg.norm(pos - targets[b, :3].numpy()) <= 1e-3
        assert quat_angle(quat, targets[b, 3:].numpy()) <= 1e-2
    far = targets[:10].clone()
    far[:, :3] = far[:, :3] + torch.tensor([2.0, 0.0, 0.0], dtype=torch.float64)
    unreachable = solve_ik(robot, far, torch.Generator().manual_seed(0), restarts=10)
    assert not bool(unreachable.success.any())
    assert bool((unreachable.position_error > 0.5).all())


def test_seeding_picks_the_allowed_modes(robot):
    table = Table()
    pos, quat, _ = random_object_poses(1, table, torch.Generator().manual_seed(7))
    goal = grasp_mixture().transformed(pos[0], quat[0])
    normals_up = Rotation.from_quat(quat[0].numpy()).apply(np.asarray(FACE_NORMALS, float))[:, 2]
    top = int(np.argmax(normals_up))  # the face looking up: an easy top-down pre-grasp
    allowed = torch.zeros(6, dtype=torch.bool)
    allowed[top] = True
    q0 = torch.tensor(arm.START_CONFIG, dtype=torch.float64)
    small = arm.ArmPlannerConfig(iterations=2, num_samples=16)
    plan, seeded = plan_reach(robot, goal, q0, table, small, seed=0, components=allowed)
    assert seeded == top
    final = robot.palm_pose(execute(robot, q0, plan.actions)[-1])
    assert int(component_distances(goal, final).argmin()) == top
    none = dataclasses.replace(small, seeding="none")
    assert plan_reach(robot, goal, q0, table, none, seed=0, components=allowed)[1] == -1


def test_object_poses_rest_on_the_table():
    table = Table()
    pos, quat, face = random_object_poses(50, table, torch.Generator().manual_seed(6))
    for i in range(50):
        check_object_pose(pos[i], quat[i], table)
    assert set(face.tolist()) == set(range(6))


def test_reduced_run_satisfies_the_task_contract():
    config = arm.Config.reduced()
    report = check_task(arm, config, REQUIRED)
    assert 0 <= report["unreachable_samples_mean"] <= config.goal_samples
    assert 0 <= report["unreachable_components_mean"] <= 6
    assert 0 <= report["reached_reachable_component_pct_mean"] <= 100
    assert len(report["poses"]) == 2 and len(report["poses"][0]["trials"]) == 1
    for pose in report["poses"]:
        counts = pose["component_unreachable_fraction"]
        assert pose["reachable_components"] == [c < 0.5 for c in counts]


def test_rerun_recording_has_the_arm_links(tmp_path):
    from rerun.chunk import RrdReader

    config = arm.Config(
        object_poses=1,
        trials=1,
        goal_samples=10,
        planner=arm.ArmPlannerConfig(iterations=2, num_samples=16, seeding="none"),
        ik=arm.IKConfig(restarts=1),
    )
    out = tmp_path / "arm.rrd"
    arm.run(config, rerun=str(out))
    store = RrdReader(out).store()
    paths = {chunk.entity_path for chunk in store.stream().to_chunks()}
    for name in (*(f"/world/arm/link_{i}" for i in range(8)), "/world/arm/palm"):
        assert name in paths
    assert {"/world/object", "/world/goal/samples", "/world/goal/chosen"} <= paths


@pytest.mark.parametrize(
    "kwargs",
    [
        {"object_poses": 0},
        {"trials": -1},
        {"goal_samples": 0},
        {"object_pose": (2.0, 0.0, 0.019, 0.0, 0.0, 0.0, 1.0)},  # off the table
        {"object_pose": (0.6, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0)},  # floating above it
        {"object_pose": (0.6, 0.0, 0.0875, 0.0, 0.0, 0.0, 2.0)},  # non-unit quaternion
    ],
)
def test_bad_configs_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        arm.Config(**kwargs)


def test_user_object_pose_is_accepted():
    config = arm.Config(object_poses=1, object_pose=(0.6, 0.0, 0.0875, 0.0, 0.0, 0.0, 1.0))
    assert config.object_pose is not None


def test_cli_bad_input_is_a_value_error_and_exit_code_2():
    import skillplan.cli.plan_arm  # noqa: F401 - registers the command
    from skillplan.cli.common import plan_app

    result = CliRunner().invoke(plan_app, ["arm", "--object-poses", "0"])
    assert isinstance(result.exception, ValueError)
    code = (
        "import sys\n"
        "import skillplan.cli as cli, skillplan.cli.plan_arm\n"
        "from skillplan.cli.common import app, plan_app\n"
        "if not any(g.name == 'plan' for g in app.registered_groups):\n"
        "    app.add_typer(plan_app, name='plan')\n"
        "sys.argv = ['skillplan', 'plan', 'arm', '--object-poses', '1',\n"
        "            '--object-pose', '0.6,0,0.0875,0,0,0,2']\n"
        "cli.main()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "unit quaternion" in lines[0]


def test_cli_reduced_run_writes_json(tmp_path):
    import skillplan.cli.plan_arm  # noqa: F401
    from skillplan.cli.common import plan_app

    out = tmp_path / "arm.json"
    args = ["arm", "--object-poses", "1", "--trials", "1", "--goal-samples", "10"]
    args += ["--iterations", "2"]
    args += ["--num-samples", "16", "--ik-restarts", "1", "--seeding", "none", "--json", str(out)]
    result = CliRunner().invoke(plan_app, args)
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert report["config"]["planner"]["num_samples"] == 16
    assert set(REQUIRED) <= set(report)


@pytest.mark.slow
def test_bigger_run_reaches_reachable_components():
    config = arm.Config(object_poses=10, trials=2)
    report = arm.run(config, seed=1)
    assert report["reached_reachable_component_pct_mean"] >= 95.0
    assert report["poses_without_reachable_component"] == 0
