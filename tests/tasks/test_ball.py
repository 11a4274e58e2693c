"""Ball rolling past a noise amplifier (paper Sec. 8.2): dynamics, noise, objectives, CLI."""

from __future__ import annotations

import json
import math

import pytest
import torch
import typer
from typer.testing import CliRunner

from skillplan.fitting import fit_gaussian
from skillplan.propagation import GaussianBelief, UnscentedTransform, chain_samples, rollout
from skillplan.tasks import ball
from skillplan.tasks.ball.dynamics import (
    BallDynamics,
    NoiseAmplifier,
    euler_stopping_distance,
    position,
)
from tests.tasks.check import check_cli_errors, check_task

MU, G = 0.04, 9.8
F64 = torch.float64


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """The ball's batches are small: intra-op threads only add contention on shared cores
    (measured 5-10x slower with 2 threads on a loaded 2-core machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _dynamics(dt: float = 0.3, mass: float = 0.045, peak: float = 0.008) -> BallDynamics:
    amp = NoiseAmplifier(center=(4.5, 1.5), std=1.0, peak=peak, nominal=1e-4)
    return BallDynamics(dt, MU, G, mass, amp)


def _roll_noise_free(dyn: BallDynamics, x0: torch.Tensor, steps: int) -> torch.Tensor:
    """States ``[steps + 1, ..., 6]`` of the noise-free dynamics, by repeated steps."""
    xs = [x0]
    empty = x0.new_zeros(*x0.shape[:-1], 0)
    for _ in range(steps):
        xs.append(dyn(xs[-1], empty))
    return torch.stack(xs)


# --- dynamics ----------------------------------------------------------------


@pytest.mark.parametrize("speed", [0.05, 1.0, 2.5, 3.7])
def test_stopping_distance_matches_the_euler_sum(speed: float) -> None:
    """Noise-free rollout rests at dt * sum_k max(v0 - k mu g dt, 0), the Euler sum by hand."""
    dt = 0.3
    dyn = _dynamics(dt)
    direction = torch.tensor([0.6, -0.8], dtype=F64)
    p0 = torch.tensor([1.0, 2.0], dtype=F64)
    x0 = dyn.launch_state(p0, speed * direction)
    xs = _roll_noise_free(dyn, x0, 100)
    c = MU * G * dt
    by_hand = dt * sum(max(speed - k * c, 0.0) for k in range(200))
    travelled = xs[-1, :2] - p0
    assert float(travelled.norm()) == pytest.approx(by_hand, rel=1e-12, abs=1e-12)
    assert euler_stopping_distance(speed, dt, MU, G) == pytest.approx(by_hand, rel=1e-12)
    # straight line: friction never turns the ball
    assert torch.allclose(travelled / travelled.norm(), direction, atol=1e-12)


def test_stopping_distance_tends_to_the_continuous_limit() -> None:
    """Euler overshoots v0^2 / (2 mu g) by about dt v0 / 2, vanishing as dt -> 0."""
    speed = 2.0
    exact = speed**2 / (2 * MU * G)
    errors = []
    for dt in (0.3, 0.03, 0.003):
        dyn = _dynamics(dt)
        steps = math.ceil(speed / (MU * G * dt)) + 5
        x0 = dyn.launch_state(torch.zeros(2, dtype=F64), torch.tensor([speed, 0.0], dtype=F64))
        rest = float(_roll_noise_free(dyn, x0, steps)[-1, 0])
        errors.append(rest - exact)
        assert 0 <= rest - exact <= dt * speed
    assert errors[2] < errors[1] < errors[0]
    assert abs(errors[2]) < 5e-3 * exact


def test_ball_stops_cleanly_without_oscillating() -> None:
    """Speed never increases, velocity never reverses, and once stopped the ball stays put."""
    dyn = _dynamics()
    v0 = torch.tensor([[2.0, 1.0], [-0.3, 0.05], [0.0, 0.0]], dtype=F64)
    x0 = dyn.launch_state(torch.zeros(3, 2, dtype=F64), v0)
    xs = _roll_noise_free(dyn, x0, 100)  # [101, 3, 6]
    v = xs[..., 2:4]
    speed = v.norm(dim=-1)
    assert bool((speed[1:] <= speed[:-1] + 1e-15).all())
    assert bool(((v * v0).sum(-1) >= -1e-15).all())  # never points backwards (to rounding)
    stop = math.ceil(float(v0[0].norm()) / dyn.speed_loss)
    assert float(v[stop:].abs().max()) < 1e-15 and float(xs[stop:, :, 4:6].abs().max()) < 1e-14
    assert float((xs[stop:, :, :2] - xs[-1, :, :2]).abs().max()) < 1e-14


def test_mass_cancels_and_dynamics_are_batched() -> None:
    x = torch.randn(4, 5, 6, dtype=F64)
    empty = x.new_zeros(4, 5, 0)
    a, b = _dynamics(mass=0.045)(x, empty), _dynamics(mass=3.0)(x, empty)
    assert torch.allclose(a, b, atol=1e-14)
    one = torch.stack([_dynamics()(x[i, j], empty[i, j]) for i in range(4) for j in range(5)])
    assert torch.allclose(a.reshape(20, 6), one)


def test_dynamics_are_differentiable_in_the_launch() -> None:
    """d(rest position)/d(v0) by autograd equals central finite differences."""
    dyn = _dynamics()
    empty = torch.zeros(0, dtype=F64)

    def rest(v0: torch.Tensor) -> torch.Tensor:
        x = dyn.launch_state(torch.zeros(2, dtype=F64), v0)
        for _ in range(40):
            x = dyn(x, empty)
        return x[:2]

    v0 = torch.tensor([2.03, 0.71], dtype=F64)
    jac = torch.autograd.functional.jacobian(rest, v0)
    h = 1e-6
    fd = torch.stack(
        [(rest(v0 + h * e) - rest(v0 - h * e)) / (2 * h) for e in torch.eye(2, dtype=F64)], -1
    )
    assert torch.isfinite(jac).all()
    assert torch.allclose(jac, fd, rtol=1e-5, atol=1e-6)


# --- noise -------------------------------------------------------------------


def test_amplifier_field_values() -> None:
    amp = NoiseAmplifier(center=(4.5, 1.5), std=1.0, peak=0.008, nominal=1e-4)
    p = torch.tensor([[4.5, 1.5], [5.5, 1.5], [4.5, -0.5], [30.0, 30.0]], dtype=F64)
    d2 = torch.tensor([0.0, 1.0, 4.0, 25.5**2 + 28.5**2], dtype=F64)
    expected = 1e-4 + 0.008 * torch.exp(-d2 / 2)
    assert torch.allclose(amp.variance(p), expected, rtol=1e-12)
    assert float(amp.variance(p[:1])) == pytest.approx(0.0081)
    assert float(amp.variance(p[3:])) == pytest.approx(1e-4)
    dyn = _dynamics()
    x = torch.cat([p, torch.zeros(4, 4, dtype=F64)], -1)
    noise = dyn.process_noise(x, x.new_zeros(4, 0))
    assert noise.shape == (4, 6, 6)
    assert bool((noise[:, :4, :] == 0).all()) and bool((noise[:, :, :4] == 0).all())
    assert torch.allclose(noise[:, 4, 4], expected) and torch.allclose(noise[:, 5, 5], expected)


def test_sampled_noise_has_the_field_variance() -> None:
    """20 000 stochastic steps at the centre and far away: acceleration variance within 3 %."""
    dyn = _dynamics()
    gen = torch.Generator().manual_seed(3)
    for p, var in (((4.5, 1.5), 0.0081), ((20.0, 20.0), 1e-4)):
        x = torch.tensor([*p, 0.0, 0.0, 0.0, 0.0], dtype=F64).expand(20_000, 6)
        nxt = dyn.sample_step(x, x.new_zeros(20_000, 0), gen)
        assert bool((nxt[:, :4] == dyn(x, x.new_zeros(20_000, 0))[:, :4]).all())
        assert nxt[:, 4:].var(0).tolist() == pytest.approx([var, var], rel=0.03)


def test_unscented_prediction_matches_rollouts_through_the_amplifier() -> None:
    """The UT terminal belief agrees with 4000 stochastic rollouts (mean 2 cm, std 15 %)."""
    dyn = _dynamics()
    x0 = dyn.launch_state(
        torch.tensor([0.0, 1.0], dtype=F64), torch.tensor([2.7, -0.27], dtype=F64)
    )
    cov0 = 1e-6 * torch.eye(6, dtype=F64)
    belief0 = GaussianBelief.from_covariance(x0, cov0)
    traj = rollout(belief0, x0.new_zeros(40, 0), dyn, UnscentedTransform(2.0))
    gen = torch.Generator().manual_seed(0)
    starts = x0 + 1e-3 * torch.randn(4000, 6, generator=gen, dtype=F64)
    xs = chain_samples(starts, x0.new_zeros(40, 0), dyn, gen)  # [41, 4000, 6]
    fit = fit_gaussian(position(xs[-1]))
    assert torch.allclose(position(traj.means[-1]), fit.loc, atol=0.02)
    predicted_std = traj.covariances[-1, :2, :2].diagonal().sqrt()
    assert predicted_std.tolist() == pytest.approx(
        fit.covariance_matrix.diagonal().sqrt().tolist(), rel=0.15
    )
    # the amplifier widens the spread well beyond the nominal noise
    quiet = rollout(belief0, x0.new_zeros(40, 0), _dynamics(peak=0.0), UnscentedTransform(2.0))
    assert float(predicted_std[0]) > 2 * float(quiet.covariances[-1, 0, 0].sqrt())


# --- launch problem ----------------------------------------------------------


def test_launch_sets_the_state_on_the_segment() -> None:
    config = ball.Config()
    scene = ball.Scene.from_config(config)
    world = ball.Scene.from_config(config).problem(ball.Config(velocity_frame="world"), scene.goal)
    aim = scene.problem(config, scene.goal)
    u = torch.tensor([[-1.0, 2.0, 0.5], [1.0, 2.0, 0.5], [0.3, 2.0, -0.1]], dtype=F64)
    x = world.launch(u)
    assert x[0, :2].tolist() == pytest.approx(list(config.start_segment[0]))
    assert x[1, :2].tolist() == pytest.approx(list(config.start_segment[1]))
    assert torch.equal(x[:, 2:4], u[:, 1:])
    # launch frame: v_1 along the line to the goal mean, v_2 to its left; same speed
    xa = aim.launch(u)
    to_goal = scene.goal.loc - xa[:, :2]
    cos = (xa[:, 2:4] * to_goal).sum(-1) / (xa[:, 2:4].norm(dim=-1) * to_goal.norm(dim=-1))
    expected = u[:, 1] / u[:, 1:].norm(dim=-1)
    assert cos.tolist() == pytest.approx(expected.tolist())
    assert xa[:, 2:4].norm(dim=-1).tolist() == pytest.approx(u[:, 1:].norm(dim=-1).tolist())
    # the same velocity scores the same in either frame
    u_world = torch.cat([u[:, :1], xa[:, 2:4]], -1).unsqueeze(1)
    with torch.no_grad():
        assert torch.allclose(world.cost(u_world), aim.cost(u.unsqueeze(1)), atol=1e-9)


# --- objectives on the reduced setting ---------------------------------------


@pytest.fixture(scope="module")
def reduced_reports() -> dict[str, dict]:
    return {obj: ball.run(ball.Config.reduced(objective=obj), seed=0) for obj in ball.OBJECTIVES}


def test_check_task_contract() -> None:
    report = check_task(
        ball,
        ball.Config.reduced(objective="kl"),
        ("objective", "kl_to_goal", "terminal_mean", "terminal_cov", "wall_time_s"),
        seed=1,
    )
    assert report["config"]["objective"] == "kl"
    assert report["paper_kl_to_goal"] == 0.796
    assert len(report["terminal_cov"]) == 2


def test_kl_plan_matches_the_goal_by_passing_the_amplifier(reduced_reports) -> None:
    kl, ce = reduced_reports["kl"], reduced_reports["ce"]
    assert kl["kl_to_goal"] < 0.3
    goal = torch.tensor(kl["goal_mean"])
    assert torch.allclose(torch.tensor(kl["terminal_mean"]), goal, atol=0.1)
    assert kl["kl_to_goal"] < ce["kl_to_goal"]
    assert kl["rollout_amplifier_distance"] < ce["rollout_amplifier_distance"] - 0.5
    assert kl["mean_path_amplifier_distance"] < ce["mean_path_amplifier_distance"] - 0.5


def test_ce_plan_is_tighter_than_the_goal(reduced_reports) -> None:
    ce = reduced_reports["ce"]
    fit = torch.tensor(ce["terminal_cov"])
    assert float(torch.det(fit)) < 0.25 * float(torch.det(torch.tensor(ce["goal_cov"])))
    assert torch.allclose(
        torch.tensor(ce["terminal_mean"]), torch.tensor(ce["goal_mean"]), atol=0.1
    )


def test_point_planners_reach_their_goal_samples(reduced_reports) -> None:
    for obj in ("logpdf", "deterministic"):
        r = reduced_reports[obj]
        assert r["plans"] == 4 and r["rollouts"] == 200
        predicted = torch.tensor(r["predicted_terminal_mean"])
        targets = torch.tensor(r["plan_targets"])
        assert torch.allclose(predicted, targets, atol=0.05), obj
        assert math.isfinite(r["kl_to_goal"])
    # logpdf also minimises the predicted spread: its plans stay farther from the amplifier
    logpdf, det = reduced_reports["logpdf"], reduced_reports["deterministic"]
    assert logpdf["mean_path_amplifier_distance"] > det["mean_path_amplifier_distance"]


def test_different_seeds_draw_different_goal_samples() -> None:
    a = ball.run(ball.Config.reduced(objective="deterministic"), seed=0)
    b = ball.run(ball.Config.reduced(objective="deterministic"), seed=5)
    assert a["plan_targets"] != b["plan_targets"]


# --- bad input ---------------------------------------------------------------

BAD_CONFIGS = [
    ({"goal_covariance": ((0.01, 0.02), (0.02, 0.01))}, "not positive definite"),
    ({"objective": "entropy"}, "unknown objective"),
    ({"rollouts": 0}, "rollouts must be a positive integer"),
    ({"goal_mean": (40.0, 0.0)}, "outside the map"),
    ({"objective": "logpdf", "rollouts": 7}, "multiple of goal_samples"),
    ({"velocity_frame": "polar"}, "unknown velocity frame"),
]


@pytest.mark.parametrize(("changes", "message"), BAD_CONFIGS)
def test_bad_config_raises(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ball.Config(**changes)


def test_cli_bad_input_exits_2_with_one_line() -> None:
    """Through ``skillplan.cli.main``: each bad input gives exit code 2 and one stderr line."""
    cases = [
        ["--objective", "entropy"],
        ["--rollouts", "0"],
        ["--goal-cov", "0.01,0.02,0.02,0.01"],  # not positive definite
        ["--goal-center", "40,0"],  # outside the map
        ["--goal-cov", "0.01 0 0 0.01"],  # one spelling: comma-separated
        ["--goal-center", "10", "0"],
    ]
    check_cli_errors(["plan", "ball", "--reduced"], cases)


def test_cli_writes_report_figure_and_recording(tmp_path) -> None:
    import skillplan.cli.plan_ball  # noqa: F401  (registers the command)
    from skillplan.cli.common import plan_app

    root = typer.Typer()
    root.add_typer(plan_app, name="plan")
    out = tmp_path / "ball.json"
    png, rrd = tmp_path / "ball.png", tmp_path / "ball.rrd"
    args = ["plan", "ball", "--objective", "ce", "--reduced", "--rollouts", "100", "--no-progress"]
    args += ["--json", str(out), "--figure", str(png), "--rerun", str(rrd)]
    result = CliRunner().invoke(root, args)
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert report["objective"] == "ce" and report["rollouts"] == 100
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert rrd.stat().st_size > 1000
    help_text = CliRunner().invoke(root, ["plan", "ball", "--help"]).output
    assert "skillplan plan ball --objective" in help_text


# --- full settings -----------------------------------------------------------


@pytest.mark.slow
def test_full_settings_reproduce_the_paper_ordering() -> None:
    """Paper Sec. 8.2: KL below CE and the deterministic baseline, logpdf close to KL,
    and the KL plan's rollouts nearer the amplifier than the CE plan's."""
    r = {obj: ball.run(ball.Config(objective=obj), seed=0) for obj in ball.OBJECTIVES}
    kl = r["kl"]["kl_to_goal"]
    assert kl < r["ce"]["kl_to_goal"]
    assert kl < r["deterministic"]["kl_to_goal"]
    assert abs(r["logpdf"]["kl_to_goal"] - kl) < 0.25
    # logpdf reproduces its own 50 goal samples (their fit's KL is the point planners' floor)
    logpdf = r["logpdf"]
    assert logpdf["kl_to_goal"] - logpdf["goal_samples_kl_to_goal"] < 0.1
    assert logpdf["kl_to_goal"] < r["deterministic"]["kl_to_goal"]
    assert r["kl"]["rollout_amplifier_distance"] < r["ce"]["rollout_amplifier_distance"]
