"""Cross-entropy method over action sequences (Kobilarov 2012; paper App. D.2)."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

from skillplan._validation import check_positive_int
from skillplan.planning import Problem
from skillplan.solvers.base import Progress, Solver, SolverResult, penalised


class CEM(Solver):
    """Sample ``N`` sequences from a diagonal Gaussian, refit it to the ``K`` best.

    Constraints enter as a penalty ``penalty * sum(max(g, 0))``; samples are
    clipped to the action bounds. The best sequence seen is returned, and the final
    sampling mean (clipped) as ``info["mean"]``: the best sample's cost is the lowest
    of many noisy estimates when the problem is stochastic, the mean averages the elites.

    Args:
        num_samples: ``N`` (paper: 500).
        num_elites: ``K`` (paper: 20).
        iterations: ``I`` (paper: 50).
        init_variance: ``sigma_0^2`` of the sampling distribution (paper: 0.8): a
            number, or a tensor broadcasting to ``[T, m]`` (e.g. ``[m]``, per action
            coordinate).
        min_variance: floor on the refit variance (a number or such a tensor).
        smoothing: weight of the previous mean/variance in each refit (0 = none).
        penalty: constraint-violation weight.
    """

    def __init__(
        self,
        num_samples: int = 500,
        num_elites: int = 20,
        iterations: int = 50,
        init_variance: float | Tensor = 0.8,
        min_variance: float | Tensor = 1e-8,
        smoothing: float = 0.0,
        penalty: float = 1e3,
    ) -> None:
        self.num_samples = check_positive_int("num_samples", num_samples)
        self.num_elites = check_positive_int("num_elites", num_elites)
        if num_elites > num_samples:
            raise ValueError("num_elites must not exceed num_samples")
        self.iterations = check_positive_int("iterations", iterations)
        if not bool(torch.all(torch.as_tensor(init_variance) > 0)):
            raise ValueError("init_variance must be positive")
        if not bool(torch.all(torch.as_tensor(min_variance) >= 0)):
            raise ValueError("min_variance must be non-negative")
        if not 0 <= smoothing < 1:
            raise ValueError("smoothing must be in [0, 1)")
        self.init_variance = init_variance
        self.min_variance = min_variance
        self.smoothing = smoothing
        self.penalty = penalty

    def _solve(
        self, problem: Problem, init: Tensor, generator: torch.Generator, progress: Progress
    ) -> SolverResult:
        mean = init.clone()
        std = torch.as_tensor(self.init_variance, dtype=mean.dtype).sqrt().expand_as(mean)
        min_variance = torch.as_tensor(self.min_variance, dtype=mean.dtype)
        best, best_score, best_eval = init, math.inf, None
        history: list[float] = []
        with torch.no_grad():
            for _ in range(self.iterations):
                samples = cem_sample(mean, std, self.num_samples, generator, problem.clip)
                ev = problem.evaluate(samples, generator)
                scores = penalised(ev.cost, ev.constraints, self.penalty)
                mean, std, elite_idx = cem_refit(
                    mean, std, samples, scores, self.num_elites, self.smoothing, min_variance
                )
                top = int(elite_idx[0])
                if float(scores[top]) < best_score:
                    best_score, best, best_eval = float(scores[top]), samples[top], ev.select(top)
                history.append(best_score)
                progress()
        info = {"mean": problem.clip(mean)}
        return SolverResult(best, history, self.iterations, info, best_eval)


def cem_sample(
    mean: Tensor,
    std: Tensor,
    num_samples: int,
    generator: torch.Generator,
    clip: Callable[[Tensor], Tensor],
) -> Tensor:
    """``num_samples`` draws ``[N, *mean.shape]`` of ``N(mean, diag(std^2))``, clipped.

    The first sample is the (clipped) mean itself, so the incumbent is always scored.
    """
    noise = torch.randn((num_samples, *mean.shape), generator=generator, dtype=mean.dtype)
    samples = clip(mean + std * noise)
    samples[0] = clip(mean)
    return samples


def cem_refit(
    mean: Tensor,
    std: Tensor,
    samples: Tensor,
    scores: Tensor,
    num_elites: int,
    smoothing: float = 0.0,
    min_variance: float | Tensor = 1e-8,
) -> tuple[Tensor, Tensor, Tensor]:
    """Refit the sampling Gaussian to the ``num_elites`` lowest scores ``[N]``.

    NaN and +inf scores rank last. Returns the new ``mean``, ``std`` and the elite
    indices ``[K]``, best first.
    """
    scores = torch.nan_to_num(scores, nan=math.inf, posinf=math.inf)
    elite_idx = scores.topk(num_elites, largest=False).indices
    elites = samples[elite_idx]
    a = smoothing
    mean = a * mean + (1 - a) * elites.mean(0)
    var = a * std**2 + (1 - a) * elites.var(0, unbiased=False)
    return mean, var.clamp_min(min_variance).sqrt(), elite_idx
