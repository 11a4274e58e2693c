"""Cross-entropy method over action sequences (Kobilarov 2012; paper App. D.2)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from skillplan._validation import check_positive_int
from skillplan.planning import Problem
from skillplan.solvers.base import Solver, SolverResult, penalised


class CEM(Solver):
    """Sample ``N`` sequences from a diagonal Gaussian, refit it to the ``K`` best.

    Constraints enter as a penalty ``penalty * sum(max(g, 0))``; samples are
    clipped to the action bounds. The best sequence seen is returned.

    Args:
        num_samples: ``N`` (paper: 500).
        num_elites: ``K`` (paper: 20).
        iterations: ``I`` (paper: 50).
        init_variance: ``sigma_0^2`` of the sampling distribution (paper: 0.8).
        min_variance: floor on the refit variance.
        smoothing: weight of the previous mean/variance in each refit (0 = none).
        penalty: constraint-violation weight.
    """

    def __init__(
        self,
        num_samples: int = 500,
        num_elites: int = 20,
        iterations: int = 50,
        init_variance: float = 0.8,
        min_variance: float = 1e-8,
        smoothing: float = 0.0,
        penalty: float = 1e3,
    ) -> None:
        self.num_samples = check_positive_int("num_samples", num_samples)
        self.num_elites = check_positive_int("num_elites", num_elites)
        if num_elites > num_samples:
            raise ValueError("num_elites must not exceed num_samples")
        self.iterations = check_positive_int("iterations", iterations)
        if not init_variance > 0:
            raise ValueError("init_variance must be positive")
        if not 0 <= smoothing < 1:
            raise ValueError("smoothing must be in [0, 1)")
        self.init_variance = init_variance
        self.min_variance = min_variance
        self.smoothing = smoothing
        self.penalty = penalty

    def _solve(self, problem: Problem, init: Tensor, generator: torch.Generator) -> SolverResult:
        mean = init.clone()
        std = torch.full_like(mean, math.sqrt(self.init_variance))
        best, best_score, best_eval = init, math.inf, None
        history: list[float] = []
        with torch.no_grad():
            for _ in range(self.iterations):
                noise = torch.randn(
                    (self.num_samples, *mean.shape), generator=generator, dtype=mean.dtype
                )
                samples = problem.clip(mean + std * noise)  # [N, T, m]
                samples[0] = problem.clip(mean)
                ev = problem.evaluate(samples)
                scores = penalised(ev.cost, ev.constraints, self.penalty)
                scores = torch.nan_to_num(scores, nan=math.inf, posinf=math.inf)
                elite_idx = scores.topk(self.num_elites, largest=False).indices
                top = int(elite_idx[0])
                if float(scores[top]) < best_score:
                    best_score, best, best_eval = float(scores[top]), samples[top], ev.select(top)
                elites = samples[elite_idx]  # [K, T, m]
                a = self.smoothing
                mean = a * mean + (1 - a) * elites.mean(0)
                var = a * std**2 + (1 - a) * elites.var(0, unbiased=False)
                std = var.clamp_min(self.min_variance).sqrt()
                history.append(best_score)
        return SolverResult(best, history, self.iterations, evaluation=best_eval)
