"""Model predictive path integral optimisation (Williams et al. 2017; paper App. D.3-D.4)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from skillplan._validation import check_positive_int
from skillplan.planning import Problem
from skillplan.solvers.base import Progress, Solver, SolverResult, penalised


class MPPI(Solver):
    """Path-integral update ``U <- U + sum_k w_k eps_k``, ``w = softmax(-S / lambda)``.

    The sampling variance is annealed from ``sigma_0^2`` to ``sigma_N^2`` in even
    steps over the iterations (paper App. D.3). Perturbed sequences are clipped to
    the action bounds; the best sequence evaluated is returned.

    Args:
        num_samples: ``K`` (intercept: 100, arm: 500).
        iterations: ``I`` (arm: 30; 1 per MPC step for intercept).
        init_variance: ``sigma_0^2``: a number, or a tensor broadcasting to ``[T, m]``
            (per action coordinate).
        final_variance: ``sigma_N^2`` (``None``: no annealing), likewise.
        temperature: ``lambda``.
        penalty: constraint-violation weight.
    """

    def __init__(
        self,
        num_samples: int = 500,
        iterations: int = 30,
        init_variance: float | Tensor = 0.002,
        final_variance: float | Tensor | None = 0.0001,
        temperature: float = 1.0,
        penalty: float = 1e3,
    ) -> None:
        self.num_samples = check_positive_int("num_samples", num_samples)
        self.iterations = check_positive_int("iterations", iterations)
        for v in (init_variance, final_variance):
            if v is not None and not bool(torch.all(torch.as_tensor(v) > 0)):
                raise ValueError("MPPI variances must be positive")
        if not temperature > 0:
            raise ValueError("temperature must be positive")
        self.init_variance = init_variance
        self.final_variance = init_variance if final_variance is None else final_variance
        self.temperature = temperature
        self.penalty = penalty

    def variance(self, iteration: int) -> float | Tensor:
        """Sampling variance at ``iteration`` (linear from sigma_0^2 to sigma_N^2)."""
        if self.iterations == 1:
            return self.init_variance
        frac = iteration / (self.iterations - 1)
        return self.init_variance + frac * (self.final_variance - self.init_variance)

    def update(self, mean: Tensor, noise: Tensor, scores: Tensor) -> Tensor:
        """One path-integral step: ``mean [T, m]``, ``noise [K, T, m]``, ``scores [K]``."""
        weights = torch.softmax(-(scores - scores.min()) / self.temperature, 0)
        return mean + (weights @ noise.flatten(1)).view(mean.shape)

    def _solve(
        self, problem: Problem, init: Tensor, generator: torch.Generator, progress: Progress
    ) -> SolverResult:
        mean = init.clone()
        best, best_score, best_eval = init, math.inf, None
        history: list[float] = []
        with torch.no_grad():
            for i in range(self.iterations):
                std = torch.as_tensor(self.variance(i), dtype=mean.dtype).sqrt()
                noise = std * torch.randn(
                    (self.num_samples, *mean.shape), generator=generator, dtype=mean.dtype
                )
                noise[0] = 0
                samples = problem.clip(mean + noise)
                noise = samples - mean
                ev = problem.evaluate(samples, generator)
                # NaN/inf costs (diverged rollouts) get a finite but hopeless score
                scores = torch.nan_to_num(
                    penalised(ev.cost, ev.constraints, self.penalty), nan=1e30, posinf=1e30
                )
                k = int(scores.argmin())
                if float(scores[k]) < best_score:
                    best_score, best, best_eval = float(scores[k]), samples[k], ev.select(k)
                mean = problem.clip(self.update(mean, noise, scores))
                history.append(best_score)
                progress()
        return SolverResult(best, history, self.iterations, {"mean": mean}, best_eval)
