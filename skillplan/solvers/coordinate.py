"""Coordinate search on common random numbers: polishing a sampled plan."""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan._validation import check_nonnegative_int
from skillplan.planning import Evaluation, Problem
from skillplan.solvers.base import Progress, Solver, SolverResult, penalised


class CoordinateSearch(Solver):
    """Try each action coordinate one step up and down; keep every move that lowers the cost.

    The step starts at ``step_fraction`` of each coordinate's bound range and halves
    after a round without improvement. Every evaluation of a stochastic problem
    uses the same draws (the solver generator's state at the start: common random
    numbers), so two plans are compared on equal terms and a move is kept only for
    what the plan changes. A sampling solver's noisy ranking leaves its plans short
    of where the cost is lowest (e.g. a push a few centimetres shorter than the
    longest the data supports); this closes such gaps. With ``rounds=0`` it only
    scores ``init`` on those draws.

    Args:
        rounds: rounds over all ``T * m`` coordinates.
        step_fraction: first step, as a fraction of each coordinate's range.
        penalty: constraint-violation weight.
    """

    def __init__(self, rounds: int = 4, step_fraction: float = 0.1, penalty: float = 1e3) -> None:
        check_nonnegative_int("rounds", rounds)
        if not 0 < step_fraction <= 1:
            raise ValueError(f"step_fraction must lie in (0, 1], got {step_fraction}")
        self.rounds, self.step_fraction, self.penalty = rounds, step_fraction, penalty

    def _solve(
        self, problem: Problem, init: Tensor, generator: torch.Generator, progress: Progress
    ) -> SolverResult:
        if problem.action_bounds is None:
            raise ValueError("CoordinateSearch needs action bounds (its steps are fractions)")
        low, high = problem.action_bounds
        draws, device = generator.get_state(), generator.device

        def evaluate(actions: Tensor) -> tuple[float, Evaluation]:
            ev = problem.evaluate(actions.unsqueeze(0), torch.Generator(device).set_state(draws))
            return float(penalised(ev.cost, ev.constraints, self.penalty)[0]), ev

        with torch.no_grad():
            best = init
            best_score, best_eval = evaluate(best)
            step = self.step_fraction * (high - low)  # [m]
            history = [best_score]
            for _ in range(self.rounds):
                improved = False
                for t in range(best.shape[0]):
                    for k in range(best.shape[1]):
                        for sign in (1.0, -1.0):
                            trial = best.clone()
                            trial[t, k] += sign * step[k]
                            trial = problem.clip(trial)
                            if torch.equal(trial, best):
                                continue
                            score, ev = evaluate(trial)
                            if score < best_score:
                                best, best_score, best_eval, improved = trial, score, ev, True
                if not improved:
                    step = step / 2
                history.append(best_score)
                progress()
        return SolverResult(best, history, self.rounds, evaluation=best_eval)
