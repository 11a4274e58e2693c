"""Solvers on problems with known optima (closed-form LQ, KKT point of an active constraint)."""

from __future__ import annotations

import pytest
import torch

from skillplan.distributions import Gaussian
from skillplan.planning import Problem, StateConstraint
from skillplan.propagation import GaussianBelief, LinearDynamics, MeanOnly
from skillplan.solvers import CEM, MPC, MPPI, GradientSolver, horizon_from_divergence, shift_plan

D = torch.float64
T, S_GOAL, LAM = 4, 0.5, 0.1
X0 = torch.tensor([0.0, 1.0], dtype=D)
GOAL = torch.tensor([2.0, -1.0], dtype=D)


def quadratic_problem(**kwargs) -> Problem:
    """x_{t+1} = x_t + u_t; cost = 0.5 |x_T - g|^2 / s + lam sum |u_t|^2 (+ const).

    The goal term is the I-projection cross-entropy to N(g, s I) under mean-only
    propagation (fixed covariance), which is that quadratic up to a constant.
    """
    dyn = LinearDynamics(torch.eye(2, dtype=D), torch.eye(2, dtype=D))
    belief = GaussianBelief(X0, 0.1 * torch.eye(2, dtype=D))
    goal = Gaussian(GOAL, S_GOAL * torch.eye(2, dtype=D))
    return Problem(
        dyn,
        belief,
        goal,
        T,
        running_cost=lambda x, u: LAM * u.pow(2).sum(-1),
        propagator=MeanOnly(),
        **kwargs,
    )


def optimal_actions() -> torch.Tensor:
    """Stationarity: every u_t = (g - x0) / (T + 2 lam s)."""
    return ((GOAL - X0) / (T + 2 * LAM * S_GOAL)).expand(T, 2)


@pytest.mark.parametrize(
    "solver",
    [
        CEM(num_samples=300, num_elites=20, iterations=60, init_variance=1.0),
        MPPI(
            num_samples=400, iterations=80, init_variance=0.1, final_variance=1e-4, temperature=0.01
        ),
        GradientSolver(),
    ],
    ids=["cem", "mppi", "gradient"],
)
def test_solvers_reach_the_known_optimum_of_a_quadratic(solver):
    problem = quadratic_problem()
    plan = solver.solve(problem, seed=0)
    best = float(problem.cost(optimal_actions().unsqueeze(0))[0])
    assert plan.cost >= best - 1e-9  # nothing beats the optimum
    assert plan.cost - best < 1e-3
    torch.testing.assert_close(plan.actions, optimal_actions(), atol=0.05, rtol=0)
    assert plan.history == sorted(plan.history, reverse=True) or isinstance(solver, GradientSolver)


def test_gradient_solver_finds_the_kkt_point_of_an_active_inequality():
    """Add x_T[0] <= c with c below the unconstrained optimum: the constraint is active.

    KKT: coordinate 0 satisfies sum_t u_t = c - x0 with equal steps; coordinate 1 is
    unconstrained; the multiplier mu = (g0 - c)/s - 2 lam u0 must be positive.
    """
    c = 1.0
    constraint = StateConstraint(lambda x: x[..., 0:1] - c, on="mean", steps="terminal")
    problem = quadratic_problem(constraints=[constraint])
    plan = GradientSolver(tolerance=1e-10).solve(problem, seed=0)
    u0 = (c - X0[0]) / T
    u1 = (GOAL[1] - X0[1]) / (T + 2 * LAM * S_GOAL)
    expected = torch.stack([u0.expand(T), u1.expand(T)], -1)
    torch.testing.assert_close(plan.actions, expected, atol=1e-6, rtol=0)
    assert plan.feasible()
    mu = (GOAL[0] - c) / S_GOAL - 2 * LAM * u0
    assert float(mu) > 0


@pytest.mark.parametrize("backend", ["SLSQP", "trust-constr"])
def test_gradient_solver_honours_bounds_and_constraints(backend):
    bounds = (torch.tensor([-0.2, -0.2], dtype=D), torch.tensor([0.2, 0.2], dtype=D))
    constraint = StateConstraint(lambda x: 0.5 - x[..., 1:2], on="mean")  # y >= 0.5 at all steps
    problem = quadratic_problem(constraints=[constraint], action_bounds=bounds)
    plan = GradientSolver(backend=backend).solve(problem)
    assert float(plan.actions.abs().max()) <= 0.2 + 1e-9
    assert plan.max_violation <= 1e-6
    torch.testing.assert_close(
        plan.trajectory.means[-1, 1], torch.tensor(0.5, dtype=D), atol=1e-5, rtol=0
    )


@pytest.mark.parametrize(
    "solver", [CEM(iterations=5), MPPI(iterations=5, init_variance=0.1)], ids=["cem", "mppi"]
)
def test_same_seed_same_plan(solver):
    problem = quadratic_problem()
    a = solver.solve(problem, seed=3)
    b = solver.solve(problem, seed=3)
    c = solver.solve(problem, seed=4)
    assert torch.equal(a.actions, b.actions)
    assert a.history == b.history
    assert not torch.equal(a.actions, c.actions)


def test_sampling_solvers_respect_action_bounds():
    bounds = (torch.tensor([-0.1, -0.1], dtype=D), torch.tensor([0.1, 0.1], dtype=D))
    problem = quadratic_problem(action_bounds=bounds)
    for solver in (CEM(iterations=5), MPPI(iterations=5, init_variance=1.0)):
        plan = solver.solve(problem)
        assert float(plan.actions.abs().max()) <= 0.1 + 1e-12


def test_mppi_variance_anneals_linearly():
    mppi = MPPI(iterations=5, init_variance=0.02, final_variance=0.002)
    assert [round(mppi.variance(i), 6) for i in range(5)] == [0.02, 0.0155, 0.011, 0.0065, 0.002]


def test_mppi_update_is_softmin_weighted():
    mppi = MPPI(temperature=1.0)
    mean = torch.zeros(1, 1, dtype=D)
    noise = torch.tensor([[[1.0]], [[-1.0]]], dtype=D)
    scores = torch.tensor([0.0, 1.0], dtype=D)
    w0 = 1 / (1 + torch.exp(torch.tensor(-1.0, dtype=D)))
    torch.testing.assert_close(mppi.update(mean, noise, scores), (2 * w0 - 1).reshape(1, 1))


def test_mpc_drives_a_linear_system_to_the_goal():
    dyn = LinearDynamics(torch.eye(2, dtype=D), torch.eye(2, dtype=D))
    state = {"x": X0.clone()}

    def make_problem(step: int, horizon: int) -> Problem:
        belief = GaussianBelief(state["x"], 0.05 * torch.eye(2, dtype=D))
        goal = Gaussian(GOAL, 0.1 * torch.eye(2, dtype=D))
        bounds = (torch.tensor([-0.3, -0.3]), torch.tensor([0.3, 0.3]))
        return Problem(dyn, belief, goal, horizon, propagator=MeanOnly(), action_bounds=bounds)

    def execute(step: int, action: torch.Tensor, plan) -> bool:
        state["x"] = dyn(state["x"], action)
        return bool((state["x"] - GOAL).norm() < 0.05)

    mpc = MPC(MPPI(num_samples=200, iterations=3, init_variance=0.05, temperature=0.05), horizon=8)
    plans = mpc.run(make_problem, execute, steps=40, horizon_fn=lambda k: max(3, 8 - k // 4))
    assert float((state["x"] - GOAL).norm()) < 0.05
    assert len(plans) < 40
    assert plans[-1].actions.shape[0] == 3 or len(plans) < 20


def test_shift_plan_and_adaptive_horizon():
    actions = torch.arange(8.0).reshape(4, 2)
    torch.testing.assert_close(
        shift_plan(actions, 5), torch.tensor([[2, 3], [4, 5], [6, 7], [0, 0], [0, 0.0]])
    )
    torch.testing.assert_close(shift_plan(actions, 2), torch.tensor([[2, 3], [4, 5.0]]))
    assert horizon_from_divergence(0.0, 10.0, 3, 25) == 3
    assert horizon_from_divergence(5.0, 10.0, 3, 25) == 14
    assert horizon_from_divergence(50.0, 10.0, 3, 25) == 25


def test_bad_solver_input_raises():
    problem = quadratic_problem()
    with pytest.raises(ValueError, match="actions must be"):
        CEM().solve(problem, init=torch.zeros(T + 1, 2))
    with pytest.raises(ValueError, match="num_elites"):
        CEM(num_samples=5, num_elites=10)
    with pytest.raises(ValueError, match="backend"):
        GradientSolver(backend="snopt-typo")
    with pytest.raises(ValueError, match="horizon"):
        Problem(problem.dynamics, problem.initial_belief, problem.goal, 0)


def test_drake_backends_without_drake_name_the_extra(monkeypatch):
    """Without Drake installed, snopt and ipopt fail with a ValueError naming the extra."""
    import sys

    monkeypatch.setitem(sys.modules, "pydrake", None)
    monkeypatch.setitem(sys.modules, "pydrake.solvers", None)
    for backend in ("snopt", "ipopt"):
        with pytest.raises(ValueError, match=r"need Drake: pip install 'skillplan\[drake\]'"):
            GradientSolver(backend=backend).solve(quadratic_problem())


def test_sigma_point_loss_refuses_a_negative_centre_weight():
    """w_0 = 1 - n / beta^2 < 0 would reward low goal density at the mean."""
    from skillplan.propagation import UnscentedTransform

    base = quadratic_problem()
    with pytest.raises(ValueError, match="sqrt"):
        Problem(
            base.dynamics,
            base.initial_belief,
            base.goal,
            T,
            loss_method="sigma_points",
            propagator=UnscentedTransform(1.0),
        )
