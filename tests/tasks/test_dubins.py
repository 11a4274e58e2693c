"""Dubins task (paper Sec. 8.1): dynamics, SDF constraints, goal families, contract, bad input."""

from __future__ import annotations

import itertools
import json
import math
import sys

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from skillplan.propagation import GaussianBelief, UnscentedTransform, rollout
from skillplan.tasks import dubins
from skillplan.tasks.dubins.goals import ellipse_union_probability
from skillplan.tasks.dubins.map import DEFAULT_WORLD, REDUCED_WORLD, DubinsCar
from tests.tasks.check import check_task

D = torch.float64
REQUIRED = (
    "goal",
    "projection",
    "feasible",
    "min_clearance",
    "terminal_mean",
    "terminal_cov",
    "goal_probability",
    "homotopy",
)


# --- dynamics -----------------------------------------------------------------------------


def arc_endpoint(x: float, y: float, phi: float, v: float, r: float, dt: float) -> list[float]:
    """Closed form by the turning centre: a circle of radius v / r (a line when r = 0).

    The centre form cancels catastrophically as r -> 0 (radius 1e9 for r = 1e-9), so
    below |r| = 1e-6 the line is used: it differs from the arc by v dt^2 |r| / 2.
    """
    if abs(r) < 1e-6:
        return [x + v * dt * math.cos(phi), y + v * dt * math.sin(phi), phi + r * dt]
    radius = v / r
    cx, cy = x - radius * math.sin(phi), y + radius * math.cos(phi)
    end = phi + r * dt
    return [cx + radius * math.sin(end), cy - radius * math.cos(end), end]


CASES = [  # (x, y, phi, v, r)
    (0.0, 0.0, 0.0, 1.0, 0.0),
    (1.0, -2.0, 0.7, 1.0, 0.8),
    (0.3, 0.4, -2.5, 0.7, -1.0),
    (0.0, 1.0, 1.2, 0.5, 1e-9),
    (0.0, 1.0, 1.2, 0.5, 1e-3),
    (2.0, 0.0, 3.0, 1.0, 0.05),
    (0.0, 0.0, 0.4, 0.0, 0.6),
    (-1.0, 0.5, -0.3, 0.9, 2.5),
]


def test_dynamics_match_closed_form_arcs() -> None:
    car = DubinsCar(dt=0.3)
    x = torch.tensor([c[:3] for c in CASES], dtype=D)
    u = torch.tensor([c[3:] for c in CASES], dtype=D)
    got = car(x, u)  # one batched call
    expected = torch.tensor([arc_endpoint(*c, dt=0.3) for c in CASES], dtype=D)
    tiny = u[:, 1].abs() < 1e-6
    assert torch.allclose(got[~tiny], expected[~tiny], atol=1e-12, rtol=0)
    assert torch.allclose(got[tiny], expected[tiny], atol=1e-10, rtol=0)
    assert got[0, 1] == 0 and got[0, 2] == 0  # r = 0 is exactly straight


@pytest.mark.parametrize("case", [c for c in CASES if c[3] > 0 and abs(c[4]) >= 0.5])
def test_euler_integration_converges_to_the_arc(case: tuple[float, ...]) -> None:
    """Explicit Euler on p' = v (cos phi, sin phi), phi' = r: error O(1/N) to the exact step."""
    x0, y0, phi0, v, r = case
    step = DubinsCar(dt=0.3)(torch.tensor(case[:3], dtype=D), torch.tensor([v, r], dtype=D))
    exact = step.numpy()
    errors = []
    for n in (100, 1000, 10000):
        h = 0.3 / n
        x, y, phi = x0, y0, phi0
        for _ in range(n):
            x, y, phi = x + h * v * math.cos(phi), y + h * v * math.sin(phi), phi + h * r
        errors.append(float(np.abs(np.array([x, y, phi]) - exact).max()))
    assert errors[-1] < 1e-4
    for coarse, fine in itertools.pairwise(errors):
        assert 5 < coarse / fine < 20  # first order


@pytest.mark.parametrize("r", [0.0, 1e-12, 1e-4, 0.0666, 0.0667, 0.5])
def test_dynamics_gradients_are_finite_and_correct_near_straight(r: float) -> None:
    """Autograd against finite differences across the series/closed-form switch (r dt/2 = 1e-2)."""
    car = DubinsCar(dt=0.3)
    x = torch.tensor([0.2, -0.1, 0.9], dtype=D, requires_grad=True)
    u = torch.tensor([0.8, r], dtype=D, requires_grad=True)
    assert torch.autograd.gradcheck(car, (x, u), eps=1e-6, atol=1e-8)
    jac = torch.autograd.functional.jacobian(car, (x, u))[1]  # d f / d u, [3, 2]
    assert bool(torch.isfinite(jac).all())
    if r == 0.0:  # limit of d/dr [v dt sinc(r dt/2) (cos, sin)(phi + r dt/2)] at r = 0
        v, dt, phi = 0.8, 0.3, 0.9
        expected = torch.tensor([-v * dt**2 * math.sin(phi) / 2, v * dt**2 * math.cos(phi) / 2, dt])
        assert torch.allclose(jac[:, 1], expected.to(D), atol=1e-12)


def test_dynamics_without_autograd_give_the_autograd_values() -> None:
    """The no-grad path (torch.sinc) and the autograd path (series below 1e-2) agree."""
    car = DubinsCar(dt=0.3)
    x = torch.tensor([c[:3] for c in CASES], dtype=D)
    r = torch.cat([torch.tensor([c[4] for c in CASES]), torch.linspace(-0.1, 0.1, 41)]).to(D)
    u = torch.stack([torch.full_like(r, 0.8), r], -1)
    xs = x[torch.arange(len(r)) % len(x)]
    with torch.no_grad():
        fast = car(xs, u)
    slow = car(xs.requires_grad_(), u).detach()
    assert torch.allclose(fast, slow, atol=1e-15, rtol=0)


@pytest.mark.parametrize(("goal", "beta"), [("uniform", 2.0), ("dirac", 0.2), ("gmm", 2.0)])
def test_central_difference_jacobian_matches_jacrev(goal: str, beta: float) -> None:
    """The solver's batched central differences against reverse-mode autograd at the
    paper's settings (369 x 90), at a route seed and a random point inside the bounds."""
    from skillplan.solvers.gradient import Derivatives

    config = dubins.Config(goal=goal, beta=beta)
    setup = dubins.build(config)
    problem = setup.problem
    seed = dubins.route_seeds(config, setup)[0].actions
    low, high = problem.action_bounds
    gen = torch.Generator().manual_seed(3)
    noisy = problem.clip(
        seed + 0.2 * (high - low) * torch.randn(seed.shape, generator=gen, dtype=D)
    )
    for actions in (seed, noisy):
        x = actions.flatten().numpy()
        exact = Derivatives(problem, "jacrev").derivatives(x)
        fast = Derivatives(problem, "central").derivatives(x)
        assert exact.shape == fast.shape == (1 + 8 * (config.horizon + 1), 2 * config.horizon)
        assert np.abs(fast - exact).max() <= 1e-8 * np.abs(exact).max()
        assert np.abs(fast[0] - exact[0]).max() <= 1e-8 * np.abs(exact[0]).max()  # the gradient


def test_process_noise_is_isotropic() -> None:
    noise = DubinsCar(noise_variance=0.002).process_noise(
        torch.zeros(4, 7, 3), torch.zeros(4, 1, 2)
    )
    assert noise is not None and noise.shape == (4, 7, 3, 3)
    assert torch.equal(noise[2, 3], 0.002 * torch.eye(3))


# --- constraints and labels ---------------------------------------------------------------


def test_sdf_constraints_match_direct_distances() -> None:
    config = dubins.Config.reduced(goal="dirac")
    setup = dubins.build(config)
    gen = torch.Generator().manual_seed(3)
    low, high = setup.problem.action_bounds
    actions = low + (high - low) * torch.rand(4, config.horizon, 2, generator=gen, dtype=D)
    ev = setup.problem.evaluate(actions)
    points = ev.trajectory.sigma_points  # [4, T + 1, 7, 3]
    num_points = points.shape[1] * points.shape[2]
    assert ev.constraints.shape == (4, num_points + config.horizon + 1)
    direct = np.empty((4, num_points))
    for b in range(4):  # a plain loop over every point and disc: the independent reference
        for i, (px, py, _) in enumerate(points[b].reshape(-1, 3).tolist()):
            sdf = min(math.hypot(px - ox, py - oy) - r for ox, oy, r in REDUCED_WORLD.obstacles)
            direct[b, i] = config.clearance_margin - sdf
    assert np.allclose(ev.constraints[:, :num_points].numpy(), direct, atol=1e-12)
    (x0, x1), (y0, y1) = REDUCED_WORLD.bounds
    means = ev.trajectory.means.numpy()
    excursion = np.maximum.reduce(
        [x0 - means[..., 0], means[..., 0] - x1, y0 - means[..., 1], means[..., 1] - y1]
    )
    assert np.allclose(ev.constraints[:, num_points:].numpy(), excursion + 1e-3, atol=1e-12)
    for b in range(4):
        assert dubins.clearance(ev.trajectory.index(b), REDUCED_WORLD) == pytest.approx(
            config.clearance_margin - direct[b].max(), abs=1e-12
        )


@pytest.mark.parametrize(
    ("height", "label"),
    [(0.0, "gap"), (3.0, "above"), (-3.6, "below"), (1.0, "collision"), (-1.0, "collision")],
)
def test_homotopy_label_reads_the_gate_crossing(height: float, label: str) -> None:
    path = np.stack([np.linspace(0.0, 4.0, 9), np.full(9, height)], -1)
    assert DEFAULT_WORLD.homotopy(path) == label
    assert DEFAULT_WORLD.homotopy(path[:2]) == "none"


@pytest.mark.parametrize("num", [1, 2])
def test_ellipse_union_probability_matches_monte_carlo(num: int) -> None:
    """The quadrature behind goal_probability for Gaussian and GMM goals (overlapping pair)."""
    mean, cov = np.array([0.3, -0.2]), np.array([[0.5, 0.2], [0.2, 0.8]])
    centers = np.array([[-0.4, 0.0], [0.5, 0.3]])[:num]
    covs = np.array([[[0.2, 0.05], [0.05, 0.1]], [[0.15, -0.05], [-0.05, 0.3]]])[:num]
    x = np.random.default_rng(1).multivariate_normal(mean, cov, size=400_000)
    inside = np.zeros(len(x), dtype=bool)
    for c, k in zip(centers, covs, strict=True):
        d = x - c
        inside |= np.einsum("ni,ij,nj->n", d, np.linalg.inv(k), d) <= 4.0
    expected = ellipse_union_probability(mean, cov, centers, covs)
    assert expected == pytest.approx(inside.mean(), abs=4e-3)  # about 5 MC standard errors


# --- planning every goal family (reduced setting) -------------------------------------------


def replay(report: dict, config: dubins.Config) -> tuple[np.ndarray, np.ndarray, float]:
    """Roll the reported actions out again and measure the clearance with NumPy."""
    belief = GaussianBelief.from_covariance(
        torch.tensor(config.initial_state, dtype=D), config.initial_variance * torch.eye(3, dtype=D)
    )
    traj = rollout(
        belief,
        torch.tensor(report["actions"], dtype=D),
        DubinsCar(config.dt, config.noise_variance),
        UnscentedTransform(config.beta),
    )
    pts = traj.sigma_points[..., :2].reshape(-1, 1, 2).numpy()
    obs = np.array(config.world.obstacles)
    clear = float((np.linalg.norm(pts - obs[None, :, :2], axis=-1) - obs[None, :, 2]).min())
    return traj.means[-1, :2].numpy(), traj.covariances[-1, :2, :2].numpy(), clear


def mc_box_probability(mean: np.ndarray, cov: np.ndarray, low, high) -> float:
    rng = np.random.default_rng(7)
    x = rng.multivariate_normal(mean, cov, size=400_000)
    return float(((x >= low) & (x <= high)).all(-1).mean())


def mahalanobis(x, mean, cov) -> float:
    d = np.asarray(x) - np.asarray(mean)
    return float(np.sqrt(d @ np.linalg.solve(np.asarray(cov), d)))


FAMILIES = [
    ("uniform", None, 0),
    ("gaussian", None, 0),
    ("truncated", None, 0),
    ("classifier", None, 0),
    ("gmm", "I", 1),  # the upper mode; the lower one is reached at paper settings (slow test)
    ("gmm", "M", 0),
]


@pytest.mark.parametrize(("goal", "projection", "mode"), FAMILIES)
def test_goal_family_is_reached_feasibly(goal: str, projection: str | None, mode: int) -> None:
    config = dubins.Config.reduced(goal=goal, projection=projection, init_mode=mode)
    report = dubins.run(config)
    mean, cov, clear = replay(report, config)
    assert np.allclose(mean, report["terminal_mean"]) and np.allclose(cov, report["terminal_cov"])
    assert report["feasible"] and clear >= 0 and report["min_clearance"] == pytest.approx(clear)
    world = config.world
    center, half = np.array(world.goal_center), np.array(world.goal_half_widths)
    low, high = center - half, center + half
    in_box = bool(((mean >= low) & (mean <= high)).all())
    if goal == "uniform":
        assert in_box and report["goal_probability"] >= 0.9
        p_mc = mc_box_probability(mean, cov, low, high)
        assert report["goal_probability"] == pytest.approx(p_mc, abs=3e-3)  # 5 MC std errors
    elif goal == "gaussian":
        assert mahalanobis(mean, center, world.goal_covariance) <= 2.0
    elif goal == "truncated":
        assert in_box and report["goal_mahalanobis"] <= 2.0
    elif goal == "classifier":  # trained on samples of the box: the plan ends in the box
        assert in_box and report["goal_probability"] >= 0.5
    else:
        modes = center + np.array([[0.0, -0.5], [0.0, 0.5]]) * world.gmm_separation
        if projection == "I":  # mode seeking: the mode the seed drove to
            assert mahalanobis(mean, modes[mode], world.gmm_covariance) <= 1.0
        else:  # moment matching: between the modes
            assert np.linalg.norm(mean - center) < np.linalg.norm(modes - mean, axis=-1).min()
    assert report["goal_reached"]


def test_task_contract_and_dirac_goal() -> None:
    config = dubins.Config.reduced(goal="dirac")
    report = check_task(dubins, config, REQUIRED)
    mean, cov, _ = replay(report, config)
    assert report["feasible"] and report["goal_probability"] is None
    assert mahalanobis(config.world.goal_center, mean, cov) <= 1.0
    assert report["homotopy"] == "above"  # beta = 2: the gap is too narrow for the sigma points
    assert report["config"]["beta"] == 2.0 and report["config"]["horizon"] == 15


def test_figure_and_recording(tmp_path) -> None:
    png, rrd = tmp_path / "plan.png", tmp_path / "plan.rrd"
    report = dubins.run(
        dubins.Config.reduced(goal="classifier", iterations=5), rerun=rrd, figure=png
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert rrd.stat().st_size > 1000 and report["goal"] == "classifier"


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"start": (0.8, 0.475, 0.0)}, "infeasible start.*inside obstacle 0"),
        ({"start": (0.8, 0.0, 0.0)}, "infeasible start.*sigma points"),
        ({"goal_center": (9.0, 0.0)}, "goal outside the world"),
        ({"goal": "gmm", "goal_center": (2.2, 1.5)}, "goal outside the world"),
        (
            {"goal": "gaussian", "goal_covariance": ((0.1, 0.3), (0.3, 0.1))},
            "goal_covariance is not positive definite",
        ),
        ({"goal": "uniform", "projection": "I"}, "finite support"),
        ({"goal": "dirac", "projection": "I"}, "finite support"),
        ({"goal": "truncated", "projection": "I"}, "finite support"),
        ({"goal": "square"}, "goal"),
        ({"init_route": "tunnel"}, "init_route"),
        ({"beta": 0.0}, "beta"),
    ],
)
def test_bad_input_raises_value_error(settings: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        dubins.Config.reduced(**settings)


def _cli(args: list[str], monkeypatch: pytest.MonkeyPatch, capsys) -> tuple[int, str, str]:
    """Run ``skillplan <args>`` through :func:`skillplan.cli.main` (exit code, stdout, stderr)."""
    import skillplan.cli as cli
    import skillplan.cli.plan_dubins  # noqa: F401  (registers ``plan dubins``)

    if not any(g.typer_instance is cli.plan_app for g in cli.app.registered_groups):
        cli.app.add_typer(cli.plan_app, name="plan")
    monkeypatch.setattr(sys, "argv", ["skillplan", *args])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    out = capsys.readouterr()
    return int(exit_info.value.code or 0), out.out, out.err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--start", "0.8,0.475,0"], "inside obstacle"),
        (["--goal-center", "9,0"], "goal outside the world"),
        (["--goal", "gaussian", "--goal-cov", "0.1,0.3,0.3,0.1"], "not positive definite"),
        (["--goal", "uniform", "--projection", "I"], "finite support"),
        (["--goal-cov", "1,2,3"], "4 comma-separated numbers"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(args, message, monkeypatch, capsys) -> None:
    code, _, err = _cli(["plan", "dubins", "--reduced", *args], monkeypatch, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and message in err


def test_cli_plans_through_the_gap_at_small_beta(tmp_path, monkeypatch, capsys) -> None:
    """beta = 0.2 keeps the sigma points tight: the plan takes the narrow gap (paper Fig. 3f)."""
    out = tmp_path / "report.json"
    args = ["plan", "dubins", "--goal", "dirac", "--beta", "0.2", "--reduced", "--json", str(out)]
    code, stdout, _ = _cli(args, monkeypatch, capsys)
    assert code == 0
    report = json.loads(out.read_text())
    assert report["homotopy"] == "gap" and "route gap" in stdout  # the summary names it
    assert report["feasible"] and report["goal_reached"] and report["beta"] == 0.2


def test_cli_help_has_examples() -> None:
    import skillplan.cli.plan_dubins  # noqa: F401
    from skillplan.cli.common import plan_app

    result = CliRunner().invoke(plan_app, ["dubins", "--help"])
    assert result.exit_code == 0
    assert "skillplan plan dubins --goal" in result.output and "--init-mode" in result.output


# --- paper settings ----------------------------------------------------------------------


@pytest.mark.slow
def test_paper_settings() -> None:
    """T = 45, dt = 0.3, 200 iterations, beta = 2 (and 0.2) on the default map."""
    uniform = dubins.run(dubins.Config(goal="uniform"))
    assert uniform["feasible"] and uniform["goal_reached"] and uniform["goal_probability"] >= 0.9
    narrow = dubins.run(dubins.Config(goal="dirac", beta=0.2))
    wide = dubins.run(dubins.Config(goal="dirac", beta=2.0))
    assert (
        narrow["feasible"] and wide["feasible"] and narrow["goal_reached"] and wide["goal_reached"]
    )
    assert narrow["homotopy"] == "gap" and wide["homotopy"] == "above"
    forced = dubins.run(dubins.Config(goal="dirac", beta=2.0, init_route="gap"))
    assert not forced["feasible"]  # the gap seed cannot be repaired at beta = 2
    for mode in (0, 1):  # the I-projection plans to the GMM mode its seed drives to
        gmm = dubins.run(dubins.Config(goal="gmm", init_mode=mode))
        assert gmm["feasible"] and gmm["mode_mahalanobis"][mode] <= 1.0
