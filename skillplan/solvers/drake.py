"""Multiple-shooting NLP of an unscented problem, solved by SNOPT or IPOPT through Drake.

Decision variables are the actions ``U [T, m]`` and the beliefs ``X_t = (mean_t,
vech L_t)`` of steps ``1..T`` (``L_t`` the Cholesky factor, ``d = n + n (n + 1) / 2``
numbers). The defects ``X_{t+1} - UT(X_t, U_t) = 0`` tie them to the unscented
rollout (``X_0`` is the initial belief); the problem's state constraints hold at
each step's beliefs, and the objective is the goal loss of ``X_T``. Every step
depends on its own variables only, so the derivatives of all steps come from one
batched call per piece (:func:`~skillplan.solvers.gradient.central_jacobian` over
the ``T`` blocks), and the sparse Jacobian is declared to the solver. This is the
formulation SNOPT (the paper's solver) and IPOPT are built for; started from the
rolled-out seed, the defects start at zero.

Needs Drake (``pip install skillplan[drake]``; its wheel ships SNOPT and IPOPT).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from skillplan.distributions import Gaussian
from skillplan.planning import Problem, StateConstraint
from skillplan.propagation import BeliefTrajectory, UnscentedTransform
from skillplan.propagation.beliefs import GaussianBelief
from skillplan.solvers.gradient import central_jacobian

DRAKE_BACKENDS = ("snopt", "ipopt")


def _import_drake() -> Any:
    try:
        import pydrake.solvers as solvers
    except ImportError:
        raise ValueError(
            "the snopt and ipopt backends need Drake: pip install 'skillplan[drake]'"
        ) from None
    return solvers


class MultipleShooting:
    """The pieces of the multiple-shooting NLP of ``problem`` (see the module doc).

    Args:
        problem: an unscented :class:`~skillplan.planning.Problem` whose constraints
            are :class:`~skillplan.planning.StateConstraint` s and whose objective is
            the goal loss alone (no running or state cost).
    """

    def __init__(self, problem: Problem) -> None:
        if problem.particles or not isinstance(problem.propagator, UnscentedTransform):
            raise ValueError("multiple shooting needs an unscented (Gaussian) problem")
        if problem.running_cost is not None or problem.state_cost is not None:
            raise ValueError("multiple shooting supports the goal loss as the only cost")
        if not all(isinstance(c, StateConstraint) for c in problem.constraints):
            raise ValueError("multiple shooting supports StateConstraint constraints only")
        self.problem = problem
        self.ut = problem.propagator
        self.T, self.m, self.n = problem.horizon, problem.action_dim, problem.state_dim
        self.rows, self.cols = torch.tril_indices(self.n, self.n)
        self.d = self.n + len(self.rows)
        belief = problem.initial_belief
        assert isinstance(belief, Gaussian)  # not particles, checked above
        self.x0 = self.pack(belief.mean, belief.factor)  # [d]
        self.num_vars = self.T * (self.m + self.d)

    def pack(self, mean: Tensor, tril: Tensor) -> Tensor:
        """``(mean [..., n], L [..., n, n]) -> X [..., d]``."""
        return torch.cat([mean, tril[..., self.rows, self.cols]], -1)

    def unpack(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """``X [..., d] -> (mean [..., n], L [..., n, n])``."""
        tril = X.new_zeros(*X.shape[:-1], self.n, self.n)
        tril[..., self.rows, self.cols] = X[..., self.n :]
        return X[..., : self.n], tril

    def split(self, z: Tensor) -> tuple[Tensor, Tensor]:
        """Decision vector ``[T (m + d)]`` -> actions ``[T, m]``, beliefs ``[T, d]``."""
        return z[: self.T * self.m].reshape(self.T, self.m), z[self.T * self.m :].reshape(
            self.T, self.d
        )

    def initial_guess(self, actions: Tensor) -> np.ndarray:
        """The seed ``actions [T, m]`` and their rolled-out beliefs: zero defects."""
        with torch.no_grad():
            traj = self.problem.rollout(actions[None].to(self.problem.dtype))
        assert isinstance(traj, BeliefTrajectory)
        X = self.pack(traj.means[0, 1:], traj.scale_trils[0, 1:])
        return torch.cat([actions.flatten(), X.flatten()]).double().numpy()

    def step(self, inputs: Tensor) -> Tensor:
        """``[B, T, d + m]`` (belief, action per step) -> next beliefs ``[B, T, d]``."""
        mean, tril = self.unpack(inputs[..., : self.d])
        new_mean, new_tril = self.ut.propagate(
            mean, tril, inputs[..., self.d :], self.problem.dynamics
        )
        return self.pack(new_mean, new_tril)

    def state_values(self, X: Tensor) -> Tensor:
        """Constraint values of beliefs ``X [B, S, d]``, ``[B, S, r]`` (``r`` per step)."""
        mean, tril = self.unpack(X)
        points = self.ut.points(mean, tril)[0]  # [B, S, P, n]
        values = []
        for c in self.problem.constraints:
            assert isinstance(c, StateConstraint)
            v = c.fn(points if c.on == "sigma_points" else mean.unsqueeze(-2))  # [B, S, P, k]
            if c.steps == "terminal":  # zero everywhere but the last step
                v = torch.cat([torch.zeros_like(v[:, :-1]), v[:, -1:]], 1)
            values.append(v.flatten(-2))
        return torch.cat(values, -1)

    def goal_loss(self, X: Tensor) -> Tensor:
        """Goal loss of terminal beliefs ``X [B, 1, d]``, ``[B, 1, 1]``."""
        mean, tril = self.unpack(X[:, 0])
        loss = self.problem.goal_weight * self.problem.goal_loss(GaussianBelief(mean, tril, False))
        return loss[:, None, None]

    def evaluate(self, z: Tensor) -> tuple[float, Tensor, Tensor, Tensor, Tensor]:
        """Cost, its gradient ``[N]``, constraint values ``[C]`` (defects first, then
        inequalities) and their Jacobian ``[C, N]`` at ``z [N]``."""
        U, X = self.split(z)
        before = torch.cat([self.x0[None], X[:-1]])  # X_0 .. X_{T-1}
        f, df = central_jacobian(self.step, torch.cat([before, U], -1))  # [T, d], [T, d, d + m]
        g, dg = central_jacobian(self.state_values, X)  # [T, r], [T, r, d]
        cost, dcost = central_jacobian(self.goal_loss, X[-1:])  # [1, 1], [1, 1, d]
        T, m, d, r = self.T, self.m, self.d, g.shape[-1]
        N, offset = self.num_vars, T * m
        jac = z.new_zeros(T * d + T * r, N)
        eye = torch.eye(d, dtype=z.dtype)
        for t in range(T):
            rows = slice(t * d, (t + 1) * d)
            jac[rows, offset + t * d : offset + (t + 1) * d] = eye
            jac[rows, t * m : (t + 1) * m] = -df[t, :, d:]
            if t > 0:
                jac[rows, offset + (t - 1) * d : offset + t * d] = -df[t, :, :d]
            jac[T * d + t * r : T * d + (t + 1) * r, offset + t * d : offset + (t + 1) * d] = dg[t]
        grad = z.new_zeros(N)
        grad[offset + (T - 1) * d :] = dcost[0, 0]
        values = torch.cat([(X - f).flatten(), g.flatten()])
        return float(cost[0, 0]), grad, values, jac, torch.tensor(r)

    def sparsity(self, r: int) -> list[tuple[int, int]]:
        """Nonzero ``(row, column)`` entries of the constraint Jacobian (``r`` per step)."""
        T, m, d, offset = self.T, self.m, self.d, self.T * self.m
        pattern = []
        for t in range(T):
            cols = list(range(t * m, (t + 1) * m))
            cols += list(range(offset + max(t - 1, 0) * d, offset + (t + 1) * d))
            pattern += [(t * d + i, j) for i in range(d) for j in cols]
            state = range(offset + t * d, offset + (t + 1) * d)
            pattern += [(T * d + t * r + i, j) for i in range(r) for j in state]
        return pattern


def solve_multiple_shooting(
    problem: Problem, init: Tensor, backend: str, iterations: int, tolerance: float
) -> tuple[Tensor, list[float], int, dict[str, Any]]:
    """Solve ``problem`` from ``init [T, m]`` by multiple shooting with SNOPT or IPOPT.

    Returns:
        Actions ``[T, m]``, the cost at each derivative evaluation, the number of
        derivative evaluations, and the solver's status.
    """
    solvers = _import_drake()
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

    autodiff: Any = InitializeAutoDiff  # its stubs want float64 arrays by a numpy type

    nlp = MultipleShooting(problem)
    prog = solvers.MathematicalProgram()
    z = prog.NewContinuousVariables(nlp.num_vars, "z")
    cache: dict[bytes, tuple[float, np.ndarray, np.ndarray, np.ndarray]] = {}
    history: list[float] = []

    def evaluate(values: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        key = values.tobytes()
        if key not in cache:
            cache.clear()
            cost, grad, g, jac, _ = nlp.evaluate(torch.as_tensor(values, dtype=problem.dtype))
            cache[key] = (cost, grad.numpy(), g.numpy(), jac.numpy())
            history.append(cost)
        return cache[key]

    def constraints(x: np.ndarray) -> np.ndarray:
        if x.dtype == float:
            return evaluate(x)[2]
        _, _, g, jac = evaluate(ExtractValue(x).ravel())
        return autodiff(g, jac @ ExtractGradient(x)).ravel()

    def cost(x: np.ndarray) -> Any:
        if x.dtype == float:
            return evaluate(x)[0]
        value, grad, _, _ = evaluate(ExtractValue(x).ravel())
        return autodiff(np.array([value]), grad[None] @ ExtractGradient(x)).ravel()[0]

    guess = nlp.initial_guess(init)
    _, _, g0, _, r = nlp.evaluate(torch.as_tensor(guess, dtype=problem.dtype))
    defects = nlp.T * nlp.d
    low = np.concatenate([np.zeros(defects), np.full(len(g0) - defects, -np.inf)])
    binding = prog.AddConstraint(constraints, low, np.zeros(len(g0)), z)
    binding.evaluator().SetGradientSparsityPattern(nlp.sparsity(int(r)))
    prog.AddCost(cost, z)
    if problem.action_bounds is not None:
        lo, hi = (b.expand(nlp.T, nlp.m).double().flatten().numpy() for b in problem.action_bounds)
        prog.AddBoundingBoxConstraint(lo, hi, z[: nlp.T * nlp.m])
    options = solvers.SolverOptions()
    if backend == "snopt":
        solver = solvers.SnoptSolver()
        options.SetOption(solver.id(), "Major iterations limit", iterations)
        options.SetOption(solver.id(), "Major optimality tolerance", tolerance)
        options.SetOption(solver.id(), "Major feasibility tolerance", 1e-8)
    else:
        solver = solvers.IpoptSolver()
        options.SetOption(solver.id(), "max_iter", iterations)
        options.SetOption(solver.id(), "tol", tolerance)
        options.SetOption(solver.id(), "print_level", 0)
    result = solver.Solve(prog, guess, options)
    U, _ = nlp.split(torch.as_tensor(result.GetSolution(z), dtype=problem.dtype))
    info = {
        "status": str(result.get_solution_result()).rsplit(".", 1)[-1],
        "message": f"{backend}: {result.get_solution_result()}",
        "success": bool(result.is_success()),
    }
    return U, history, len(history), info
