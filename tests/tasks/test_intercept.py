"""Moving-target intercept (paper Sec. 8.3, App. D.3): filter, loop, report, CLI."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
import typer
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from skillplan.distributions import Gaussian
from skillplan.losses import kl_divergence
from skillplan.solvers import horizon_from_divergence
from skillplan.tasks import intercept
from skillplan.tasks.intercept.config import Config, obstacle_violation
from skillplan.tasks.intercept.kalman import (
    double_integrator,
    kalman_predict,
    kalman_project,
    kalman_update,
    white_noise_acceleration,
)
from skillplan.tasks.intercept.loop import adaptive_horizon
from tests.tasks.check import check_cli_errors, check_task

D = torch.float64
REQUIRED = (
    "intercepted",
    "intercept_step",
    "final_distance",
    "wall_time_s",
    "tracking_mean_distance",
    "tracking_within_capture_fraction",
    "mpc_steps_per_s",
)


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    """The loop runs many tiny linear-algebra calls, which OpenMP threads only slow
    down on a busy machine; results do not depend on the thread count."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def t(x: object) -> torch.Tensor:
    return torch.tensor(x, dtype=D)


# --------------------------------------------------------------------- Kalman filter


def test_kalman_predict_update_by_hand() -> None:
    """1-D constant velocity, one predict and one position update, worked by hand.

    x = [1, 2], P = diag(1, 4), F = [[1, .5], [0, 1]], Q = diag(.01, .02):
      x- = F x = [2, 2];  F P F^T = [[2, 2], [2, 4]], P- = [[2.01, 2], [2, 4.02]].
    H = [1, 0], R = .99, z = 3.5:  S = 2.01 + .99 = 3,  K = [2.01, 2] / 3,
      x+ = x- + K (3.5 - 2) = [2 + 1.005, 2 + 1] = [3.005, 3],
      P+ = P- - K S K^T = [[2.01 - 2.01^2/3, 2 - 4.02/3], [2 - 4.02/3, 4.02 - 4/3]].
    """
    F, Q = t([[1.0, 0.5], [0.0, 1.0]]), t([[0.01, 0.0], [0.0, 0.02]])
    mean, cov = kalman_predict(t([1.0, 2.0]), t([[1.0, 0.0], [0.0, 4.0]]), F, Q)
    torch.testing.assert_close(mean, t([2.0, 2.0]))
    torch.testing.assert_close(cov, t([[2.01, 2.0], [2.0, 4.02]]))
    mean, cov = kalman_update(mean, cov, t([3.5]), t([[1.0, 0.0]]), t([[0.99]]))
    torch.testing.assert_close(mean, t([3.005, 3.0]))
    off = 2.0 - 4.02 / 3
    torch.testing.assert_close(cov, t([[2.01 - 2.01**2 / 3, off], [off, 4.02 - 4.0 / 3]]))


def test_kalman_matches_filterpy_on_the_task_model() -> None:
    """Planar constant-velocity model, 2-D position observations, 5 predict+update steps."""
    dt, q = 0.1, 0.3
    F, _ = double_integrator(dt)
    Q = white_noise_acceleration(dt, q)
    H = torch.cat([torch.eye(2, dtype=D), torch.zeros(2, 2, dtype=D)], 1)
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.Q, kf.H = F.numpy(), Q.numpy(), H.numpy()
    mean, cov = t([0.1, -0.2, 0.5, 0.0]), torch.diag(t([0.3, 0.2, 1.0, 0.5]))
    kf.x, kf.P = mean.numpy().copy(), cov.numpy().copy()
    gen = torch.Generator().manual_seed(3)
    for step in range(5):
        z = torch.randn(2, generator=gen, dtype=D)
        R = (0.05 + 0.1 * step) * torch.eye(2, dtype=D)
        mean, cov = kalman_predict(mean, cov, F, Q)
        mean, cov = kalman_update(mean, cov, z, H, R)
        kf.predict()
        kf.update(z.numpy(), R=R.numpy())
        np.testing.assert_allclose(mean.numpy(), kf.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(cov.numpy(), kf.P, rtol=1e-10, atol=1e-12)


def test_white_noise_acceleration_matches_filterpy() -> None:
    Q = white_noise_acceleration(0.1, 0.7)
    ref = Q_continuous_white_noise(2, 0.1, 0.7, block_size=2, order_by_dim=False)
    np.testing.assert_allclose(Q.numpy(), ref, rtol=1e-12)


def test_double_integrator_is_semi_implicit_euler() -> None:
    """v' = v + dt a, then p' = p + dt v', integrated by hand."""
    A, B = double_integrator(0.2)
    x, a = t([1.0, -1.0, 0.5, 2.0]), t([3.0, -4.0])
    v = x[2:] + 0.2 * a
    torch.testing.assert_close(A @ x + B @ a, torch.cat([x[:2] + 0.2 * v, v]))


def test_projection_is_predicts_without_updates() -> None:
    """With Q = 0, h steps ahead is F^h x, F^h P F^hT and F^h = [[I, h dt I], [0, I]]."""
    dt, h = 0.1, 7
    F, _ = double_integrator(dt)
    mean, cov = t([0.0, 1.0, 0.3, -0.1]), torch.diag(t([0.1, 0.2, 0.05, 0.04]))
    means, covs = kalman_project(mean, cov, F, torch.zeros(4, 4, dtype=D), h)
    assert means.shape == (h + 1, 4) and covs.shape == (h + 1, 4, 4)
    Fh = torch.eye(4, dtype=D)
    Fh[:2, 2:] = h * dt * torch.eye(2, dtype=D)
    torch.testing.assert_close(means[-1], Fh @ mean)
    torch.testing.assert_close(covs[-1], Fh @ cov @ Fh.T)
    torch.testing.assert_close(means[0], mean)


def test_horizon_choice_equals_the_plain_loop_of_checked_predicts() -> None:
    """The projection checks its arguments once and then predicts unchecked: the same
    beliefs as calling kalman_predict step by step, and so the same adaptive horizon as
    the plain loop over h of the KL to each projected belief."""
    c = Config()
    F, Q = double_integrator(c.dt)[0], white_noise_acceleration(c.dt, c.target_model_noise)
    gen = torch.Generator().manual_seed(5)
    agent = Gaussian(t([0.0, 0.0]), 0.01 * torch.eye(2, dtype=D))
    for _ in range(5):
        mean = torch.randn(4, generator=gen, dtype=D)
        root = torch.randn(4, 4, generator=gen, dtype=D)
        cov = 0.1 * root @ root.T + 0.01 * torch.eye(4, dtype=D)
        means, covs = kalman_project(mean, cov, F, Q, c.horizon_max)
        m, P, kl = mean, cov, []
        for h in range(c.horizon_max + 1):
            assert torch.equal(means[h], m) and torch.equal(covs[h], P)
            kl.append(float(kl_divergence(agent, Gaussian(m[:2], P[:2, :2]))))
            m, P = kalman_predict(m, P, F, Q)
        plain = next(
            h
            for h in range(c.horizon_min, c.horizon_max + 1)
            if horizon_from_divergence(kl[h], c.kl_far, c.horizon_min, c.horizon_max) <= h
        )
        batched = kl_divergence(agent, Gaussian(means[:, :2], covs[:, :2, :2])).tolist()
        assert adaptive_horizon(batched, c) == plain
    with pytest.raises(ValueError, match="not positive definite"):
        kalman_project(mean, -cov, F, Q, 3)


def test_agent_belief_is_propagated_exactly() -> None:
    """The plan's unscented belief of the (linear) agent is A S A^T + Q_agent, step by step."""
    c = Config(steps=1, num_samples=4, iterations_per_step=1)
    A, B = double_integrator(c.dt)
    Q = white_noise_acceleration(c.dt, c.agent_noise)
    episode = intercept.simulate(c)
    plan = episode.plans[0]
    mean, cov = episode.agent[0], c.agent_std**2 * torch.eye(4, dtype=D)
    for k, u in enumerate(plan.actions):
        torch.testing.assert_close(plan.trajectory.means[k], mean)
        torch.testing.assert_close(plan.trajectory.covariances[k], cov)
        mean, cov = A @ mean + B @ u, A @ cov @ A.T + Q
    torch.testing.assert_close(plan.trajectory.covariances[-1], cov)


# --------------------------------------------------------------------- scene pieces


def test_observation_noise_shrinks_with_distance() -> None:
    c = Config()
    std = c.observation_std(t([0.0, 1.0, 2.0]))
    torch.testing.assert_close(
        std,
        t([c.obs_std_min, c.obs_std_min + c.obs_std_per_m, c.obs_std_min + 2 * c.obs_std_per_m]),
    )


def test_obstacle_violation_is_minus_the_clearance() -> None:
    c = Config(obstacles=((1.0, 0.0, 0.5),), agent_radius=0.1)
    x = t([[0.0, 0.0, 9.0, 9.0], [1.0, 2.0, 0.0, 0.0], [1.2, 0.0, 0.0, 0.0]])
    torch.testing.assert_close(obstacle_violation(c)(x), t([[0.6 - 1.0], [0.6 - 2.0], [0.6 - 0.2]]))


def test_variance_schedule_runs_evenly_over_the_loop() -> None:
    c = Config(steps=10, iterations_per_step=3)
    pairs = [c.variances(k) for k in range(10)]
    flat = [v for k in range(10) for v in np.linspace(*pairs[k], 3)]
    np.testing.assert_allclose(flat, np.linspace(0.02, 0.002, 30), rtol=1e-12)
    assert Config(anneal="step").variances(5) == (0.02, 0.002)
    assert Config(steps=1, iterations_per_step=1).variances(0) == (0.02, 0.02)


def test_adaptive_horizon_is_the_shortest_self_consistent_one() -> None:
    c = Config(horizon_min=3, horizon_max=25, kl_far=220.0)  # g(kl) = 3 + kl / 10
    far = [1e6] * 26
    assert adaptive_horizon(far, c) == 25
    assert adaptive_horizon([0.0] * 26, c) == 3
    # g(KL_h) <= h first at h = 8: KL_8 = 40 -> g = 7; KL_7 = 45 -> g = 7.5 -> 8 > 7
    kl = [1e6] * 7 + [45.0, 40.0] + [0.0] * 17
    assert adaptive_horizon(kl, c) == 8
    with pytest.raises(ValueError, match="26 divergences"):
        adaptive_horizon([0.0] * 5, c)


# --------------------------------------------------------------------- closed loop


def test_reduced_run_meets_the_task_contract_and_intercepts() -> None:
    config = Config.reduced()
    report = check_task(intercept, config, REQUIRED, seed=1)
    assert report["config"]["steps"] == config.steps == report["mpc_steps"]
    assert report["intercepted"] and report["intercept_step"] < config.steps
    assert report["collision_free"] and report["min_clearance"] > 0
    assert len(report["distances"]) == config.steps + 1
    assert report["distances"][report["intercept_step"]] <= config.capture_radius
    assert all(config.horizon_min <= h <= config.horizon_max for h in report["horizons"])


def test_seed_changes_the_world() -> None:
    config = Config(steps=5, num_samples=10, iterations_per_step=1)
    a, b = intercept.run(config, seed=0), intercept.run(config, seed=1)
    assert a["distances"] != b["distances"]


def test_default_scene_intercepts_well_before_the_end_and_tracks() -> None:
    """The issue's must-show on the default scene (paper settings, seed 0)."""
    report = intercept.run(Config(), seed=0)
    assert report["intercepted"] and report["intercept_step"] <= 50
    assert report["tracking_within_capture_fraction"] >= 0.9
    assert report["final_distance"] <= Config().capture_radius
    assert report["collision_free"]
    # observations sharpen as the agent closes in: the belief ends far tighter
    assert report["final_target_belief_std"] < 0.5 * report["initial_target_belief_std"]


@pytest.mark.slow
def test_ten_seeds_at_full_settings_intercept() -> None:
    """>= 9 of 10 seeds intercept (measured: 10 of 10, median step 28) and then track."""
    result = intercept.study(Config(), range(10))
    assert result["intercepted_count"] >= 9, result["runs"]
    assert result["intercept_step_max"] <= 55
    assert result["tracking_within_capture_fraction_mean"] >= 0.9
    assert result["collision_free_count"] == 10


def test_rerun_and_figure(tmp_path: Path) -> None:
    rrd, png = tmp_path / "intercept.rrd", tmp_path / "intercept.png"
    config = Config(steps=6, num_samples=10, iterations_per_step=1)
    intercept.run(config, seed=0, rerun=rrd, figure=png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    store = RrdReader(rrd).store()
    assert "step" in {col.name for col in store.schema().index_columns()}
    rows: dict[str, int] = {}
    for chunk in store.stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.to_record_batch().num_rows
    for entity in ("target/belief", "target/projected", "agent/path", "agent/plan/mean"):
        assert rows[f"/world/{entity}"] == config.steps, entity
    assert rows["/world/target/path"] == 1 and rows["/world/obstacles"] == 1


# --------------------------------------------------------------------- bad input

BAD_CONFIGS = [
    ({"steps": 0}, "steps must be a positive integer"),
    ({"num_samples": -3}, "num_samples must be a positive integer"),
    ({"iterations_per_step": 0}, "iterations_per_step"),
    ({"horizon_min": 30}, "exceeds horizon_max"),
    ({"init_variance": -0.02}, "init_variance must be a positive"),
    ({"agent_noise": 0.0}, "agent_noise must be a positive"),
    ({"target_velocity": (-0.25, 0.0)}, "left to right"),
    ({"agent_start": (-0.45, 0.0)}, "inside obstacle"),
    ({"obstacles": ((0.0, 0.0, -1.0),)}, "obstacle radius"),
    ({"goal_space": "orientation"}, "unknown goal space"),
    ({"anneal": "never"}, "unknown anneal"),
]


@pytest.mark.parametrize(("changes", "message"), BAD_CONFIGS)
def test_bad_config_raises(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Config(**changes)


def test_non_positive_definite_covariances_raise() -> None:
    F, Q = double_integrator(0.1)[0], white_noise_acceleration(0.1, 0.1)
    mean, good = torch.zeros(4, dtype=D), torch.eye(4, dtype=D)
    bad = torch.diag(t([1.0, -1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="not positive definite"):
        kalman_predict(mean, bad, F, Q)
    with pytest.raises(ValueError, match="Q is not positive semi-definite"):
        kalman_predict(mean, good, F, -Q)
    with pytest.raises(ValueError, match="Q is not symmetric"):
        kalman_predict(mean, good, F, Q + torch.triu(torch.ones(4, 4, dtype=D), 1))
    H = torch.eye(2, 4, dtype=D)
    with pytest.raises(ValueError, match="R is not positive definite"):
        kalman_update(mean, good, torch.zeros(2, dtype=D), H, t([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="H must be"):
        kalman_update(mean, good, torch.zeros(2, dtype=D), torch.eye(2, dtype=D), good[:2, :2])
    with pytest.raises(ValueError, match="steps must be a non-negative integer"):
        kalman_project(mean, good, F, Q, -1)


def test_cli_bad_input_exits_2_with_one_line() -> None:
    """Through ``skillplan.cli.main``: each bad input gives exit code 2 and one stderr line."""
    cases = [
        ["--steps", "0"],
        ["--num-samples", "-5"],
        ["--iterations-per-step", "0"],
        ["--horizon-min", "30"],
        ["--init-variance", "-1"],
        ["--seeds", "0"],
        ["--anneal", "never"],
    ]
    check_cli_errors(["plan", "intercept", "--no-progress"], cases)


def _cli() -> typer.Typer:
    """The root app with ``plan intercept`` registered (as ``skillplan.cli`` will do)."""
    import skillplan.cli.plan_intercept  # noqa: F401  (registers the command)
    from skillplan.cli import app
    from skillplan.cli.common import plan_app

    if not any(g.typer_instance is plan_app for g in app.registered_groups):
        app.add_typer(plan_app, name="plan")
    return app


def test_cli_writes_report_figure_and_recording(tmp_path: Path) -> None:
    app = _cli()
    out, png, rrd = tmp_path / "i.json", tmp_path / "i.png", tmp_path / "i.rrd"
    args = ["plan", "intercept", "--steps", "4", "--num-samples", "8", "--iterations-per-step", "1"]
    args += ["--no-progress", "--json", str(out), "--figure", str(png), "--rerun", str(rrd)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert report["mpc_steps"] == 4 and report["config"]["num_samples"] == 8
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and rrd.stat().st_size > 1000
    seeds = CliRunner().invoke(app, [*args[:9], "--seeds", "2", "--json", str(out)])
    assert seeds.exit_code == 0, seeds.output
    assert json.loads(out.read_text())["seeds"] == [0, 1]
    help_text = CliRunner().invoke(app, ["plan", "intercept", "--help"]).output
    assert "skillplan plan intercept --seeds 10" in help_text
