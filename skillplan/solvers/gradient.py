"""Gradient-based constrained NLP over the actions (paper App. D.1 uses SNOPT via Drake).

Gradients of the objective and Jacobians of every inequality constraint come
from autograd through the unscented rollout; SciPy's SLSQP (default) or
trust-constr solves the NLP ``min_U J(U) s.t. g(U) <= 0, u_min <= U <= u_max``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from scipy import optimize
from torch import Tensor

from skillplan._validation import check_choice, check_positive_int
from skillplan.planning import Problem
from skillplan.solvers.base import Progress, Solver, SolverResult

BACKENDS = ("SLSQP", "trust-constr")


class _Derivatives:
    """Objective and constraints at ``x`` (forward pass only), and their derivatives.

    Values and derivatives are cached per point: SciPy asks for the objective,
    constraints and their Jacobians separately at the same iterate, and line
    searches need values only. One vectorised reverse-mode Jacobian
    (``torch.func.jacrev``) of the stacked vector ``[J(U), g(U)]`` gives the
    gradient row and the constraint Jacobian together (measured 2-4x faster than
    forward mode on the Dubins problem, although constraints outnumber variables
    there). Returned arrays are copies: SciPy's backends may modify them in place.
    """

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.shape = (problem.horizon, problem.action_dim)
        self._value_x: np.ndarray | None = None
        self._jac_x: np.ndarray | None = None
        self._values = np.zeros(0)
        self._jac = np.zeros((0, 0))

    def _stacked(self, flat: Tensor) -> tuple[Tensor, Tensor]:
        ev = self.problem.evaluate(flat.reshape(1, *self.shape))
        out = torch.cat([ev.cost, ev.constraints[0]])
        return out, out.detach()

    def _tensor(self, x: np.ndarray) -> Tensor:
        return torch.as_tensor(x, dtype=self.problem.dtype)

    def values(self, x: np.ndarray) -> np.ndarray:
        if self._value_x is None or not np.array_equal(x, self._value_x):
            with torch.no_grad():
                values = self._stacked(self._tensor(x))[1]
            self._value_x, self._values = x.copy(), values.double().numpy()
        return self._values

    def derivatives(self, x: np.ndarray) -> np.ndarray:
        if self._jac_x is None or not np.array_equal(x, self._jac_x):
            jac, values = torch.func.jacrev(self._stacked, has_aux=True)(self._tensor(x))
            self._jac_x, self._jac = x.copy(), jac.double().numpy()
            self._value_x, self._values = x.copy(), values.double().numpy()
        return self._jac

    def cost(self, x: np.ndarray) -> float:
        return float(self.values(x)[0])

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return self.derivatives(x)[0].copy()

    def constraints(self, x: np.ndarray) -> np.ndarray:
        return self.values(x)[1:].copy()

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.derivatives(x)[1:].copy()

    def neg_constraints(self, x: np.ndarray) -> np.ndarray:
        return -self.values(x)[1:]

    def neg_jacobian(self, x: np.ndarray) -> np.ndarray:
        return -self.derivatives(x)[1:]


class GradientSolver(Solver):
    """Constrained NLP with autograd derivatives; honours every inequality.

    Args:
        backend: ``"SLSQP"`` (default) or ``"trust-constr"``.
        iterations: maximum NLP iterations (paper: 200).
        tolerance: optimality tolerance passed to the backend.
    """

    def __init__(
        self, backend: str = "SLSQP", iterations: int = 200, tolerance: float = 1e-6
    ) -> None:
        self.backend = check_choice("NLP backend", backend, BACKENDS)
        self.iterations = check_positive_int("iterations", iterations)
        self.tolerance = tolerance

    def _solve(
        self, problem: Problem, init: Tensor, generator: torch.Generator, progress: Progress
    ) -> SolverResult:
        if problem.particles:
            raise ValueError(
                "GradientSolver needs a deterministic (unscented) problem; a particle belief "
                "is scored by sampling: use CEM or MPPI"
            )
        d = _Derivatives(problem)
        x0 = init.detach().double().flatten().numpy()
        bounds = None
        if problem.action_bounds is not None:
            low, high = (
                b.expand(d.shape).double().flatten().numpy() for b in problem.action_bounds
            )
            bounds = optimize.Bounds(low, high)
        num_constraints = len(d.constraints(x0))
        history: list[float] = []

        def record(xk: np.ndarray, *args: Any) -> None:
            history.append(d.cost(xk))
            progress()

        options: dict[str, Any] = {"maxiter": self.iterations}
        constraints: Any
        if self.backend == "SLSQP":
            options["ftol"] = self.tolerance
            constraints = (
                [{"type": "ineq", "fun": d.neg_constraints, "jac": d.neg_jacobian}]
                if num_constraints
                else []
            )
        else:
            options["gtol"] = self.tolerance
            constraints = (
                [optimize.NonlinearConstraint(d.constraints, -np.inf, 0.0, jac=d.jacobian)]
                if num_constraints
                else []
            )
        result = optimize.minimize(
            d.cost,
            x0,
            jac=d.gradient,
            method=self.backend,
            bounds=bounds,
            constraints=constraints,
            options=options,
            callback=record,
        )
        actions = torch.as_tensor(result.x, dtype=problem.dtype).reshape(d.shape)
        info = {
            "status": int(result.status),
            "message": str(result.message),
            "success": bool(result.success),
        }
        iterations = int(getattr(result, "nit", len(history)))
        if not history:
            history.append(float(result.fun))
        return SolverResult(problem.clip(actions), history, iterations, info)
