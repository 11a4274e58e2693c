"""Gradient-based constrained NLP over the actions (paper App. D.1 uses SNOPT via Drake).

The gradient of the objective and the Jacobian of every inequality constraint come
from batched central differences through the unscented rollout (or autograd,
``derivatives="jacrev"``); SciPy's SLSQP (default) or trust-constr solves the NLP
``min_U J(U) s.t. g(U) <= 0, u_min <= U <= u_max``. The ``snopt`` and ``ipopt``
backends solve the multiple-shooting form of the same problem through Drake
(:mod:`skillplan.solvers.drake`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from scipy import optimize
from threadpoolctl import threadpool_limits
from torch import Tensor

from skillplan._options import DERIVATIVES as DERIVATIVES
from skillplan._options import GRADIENT_BACKENDS as BACKENDS
from skillplan._validation import check_choice, check_positive_int
from skillplan.planning import Problem
from skillplan.solvers.base import Progress, Solver, SolverResult

# Step of the central differences relative to max(1, |x_i|). The fourth-order stencil
# allows a step large enough that the rounding of the unscented moments (relative 1e-14
# at beta = 0.2, where sigma points sit close together) stays below 1e-9 in the
# derivative, while its O(h^4) truncation error stays below that too.
_STEP = 1e-4


def central_jacobian(fn: Callable[[Tensor], Tensor], x: Tensor) -> tuple[Tensor, Tensor]:
    """Values ``[S, k]`` and Jacobians ``[S, k, n]`` of ``S`` independent blocks by
    fourth-order central differences.

    ``fn: [B, S, n] -> [B, S, k]`` maps each block ``s`` of its input to block ``s``
    of its output (``S = 1`` for a plain function); ``x [S, n]``. Input ``i`` of every
    block is displaced at once, so ``x`` and its ``4 n`` displaced copies go through
    ``fn`` as one batch (no autograd). ``f' = (4 D(h) - D(2 h)) / 3`` with
    ``D(h) = (f(x + h) - f(x - h)) / 2 h``, the truncation error ``O(h^4)``; the step
    ``h = 1e-4 max(1, |x|)`` is made exactly representable by dividing by the
    difference of the displaced points.
    """
    n = x.shape[-1]
    h = _STEP * x.abs().clamp_min(1.0)
    displaced = torch.stack([x + h, x - h, x + 2 * h, x - 2 * h])  # [4, S, n]
    points = x.expand(4 * n + 1, *x.shape).clone()  # [4 n + 1, S, n]
    index = torch.arange(n)
    for k in range(4):
        points[1 + k * n + index, :, index] = displaced[k].T
    with torch.no_grad():
        out = fn(points)  # [4 n + 1, S, k]
    moved = out[1:].unflatten(0, (4, n))  # [4, n, S, k]
    near = (moved[0] - moved[1]) / (displaced[0] - displaced[1]).T[..., None]
    far = (moved[2] - moved[3]) / (displaced[2] - displaced[3]).T[..., None]
    return out[0], ((4 * near - far) / 3).permute(1, 2, 0)


class Derivatives:
    """Objective and constraints at ``x`` (forward pass only), and their derivatives.

    Values and derivatives are cached per point: SciPy asks for the objective,
    constraints and their Jacobians separately at the same iterate, and line
    searches need values only. The Jacobian of the stacked vector ``[J(U), g(U)]``
    gives the gradient row and the constraint Jacobian together: by default from
    :func:`central_jacobian` (the point and its ``4 n`` displaced action sequences
    are one batched rollout), or by ``torch.func.jacrev``. On the Dubins problem at
    the paper's settings (``369 x 90``) central differences take about 16 ms against
    jacrev's 83 ms, within 4e-9 of it relative to the largest entry
    (``tests/tasks/test_dubins.py`` holds them to 1e-8). With central differences a
    value request computes the Jacobian too: SLSQP accepts nearly every point it
    evaluates and then asks for it. Returned arrays are
    copies: SciPy's backends may modify them in place.
    """

    def __init__(self, problem: Problem, method: str = "central") -> None:
        self.problem = problem
        self.method = check_choice("derivatives", method, DERIVATIVES)
        self.shape = (problem.horizon, problem.action_dim)
        self._value_x: np.ndarray | None = None
        self._jac_x: np.ndarray | None = None
        self._values = np.zeros(0)
        self._jac = np.zeros((0, 0))

    def _stacked(self, flat: Tensor) -> tuple[Tensor, Tensor]:
        out = self._batch(flat.reshape(1, -1))[0]
        return out, out.detach()

    def _batch(self, flat: Tensor) -> Tensor:
        """``[B, T m] -> [B, 1 + C]``: objective and constraints of each row."""
        ev = self.problem.evaluate(flat.reshape(-1, *self.shape))
        return torch.cat([ev.cost[:, None], ev.constraints], -1)

    def _tensor(self, x: np.ndarray) -> Tensor:
        return torch.as_tensor(x, dtype=self.problem.dtype)

    def values(self, x: np.ndarray) -> np.ndarray:
        if self.method == "central":
            self.derivatives(x)
        elif self._value_x is None or not np.array_equal(x, self._value_x):
            with torch.no_grad():
                values = self._stacked(self._tensor(x))[1]
            self._value_x, self._values = x.copy(), values.double().numpy()
        return self._values

    def derivatives(self, x: np.ndarray) -> np.ndarray:
        if self._jac_x is None or not np.array_equal(x, self._jac_x):
            if self.method == "jacrev":
                jac, values = torch.func.jacrev(self._stacked, has_aux=True)(self._tensor(x))
            else:
                values, jac = central_jacobian(
                    lambda p: self._batch(p[:, 0]).unsqueeze(1), self._tensor(x)[None]
                )
                values, jac = values[0], jac[0]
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
    """Constrained NLP with batched central-difference derivatives; honours every inequality.

    Args:
        backend: ``"SLSQP"`` (default), ``"trust-constr"`` (single shooting, SciPy),
            ``"snopt"`` or ``"ipopt"`` (multiple shooting, Drake; ``iterations`` then
            counts derivative evaluations).
        iterations: maximum NLP iterations (paper: 200).
        tolerance: optimality tolerance passed to the backend.
        derivatives: ``"central"`` (default) or ``"jacrev"`` (reverse-mode autograd,
            5x slower on the Dubins problem; ``skillplan bench plan``'s baseline).
    """

    def __init__(
        self,
        backend: str = "SLSQP",
        iterations: int = 200,
        tolerance: float = 1e-6,
        derivatives: str = "central",
    ) -> None:
        self.backend = check_choice("NLP backend", backend, BACKENDS)
        self.iterations = check_positive_int("iterations", iterations)
        self.tolerance = tolerance
        self.derivatives = check_choice("derivatives", derivatives, DERIVATIVES)

    def _solve(
        self, problem: Problem, init: Tensor, generator: torch.Generator, progress: Progress
    ) -> SolverResult:
        if problem.particles:
            raise ValueError(
                "GradientSolver needs a deterministic (unscented) problem; a particle belief "
                "is scored by sampling: use CEM or MPPI"
            )
        if self.backend in ("snopt", "ipopt"):
            from skillplan.solvers.drake import solve_multiple_shooting

            actions, costs, evaluations, status = solve_multiple_shooting(
                problem, init.detach(), self.backend, self.iterations, self.tolerance
            )
            return SolverResult(problem.clip(actions), costs, evaluations, status)
        d = Derivatives(problem, self.derivatives)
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
        # The QP's BLAS calls are small: a second BLAS thread on a busy core made the
        # Dubins plan 2.7x slower (8.3 s against 3.1 s at load 5), so one it is.
        with threadpool_limits(1, user_api="blas"):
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
