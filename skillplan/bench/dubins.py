"""``skillplan bench plan --task dubins``: Dubins plan times by solver backend and Jacobian.

The Dubins task (paper Sec. 8.1, :mod:`skillplan.tasks.dubins`) planned by
:func:`skillplan.tasks.dubins.task.run` with each variant, interleaved
(:func:`~skillplan.timing.interleaved`); medians.
"""

from __future__ import annotations

import functools
import importlib.util
from typing import Any

from skillplan.tasks.dubins.config import Config
from skillplan.tasks.dubins.task import run
from skillplan.timing import interleaved

__all__ = ["BENCH_GOALS", "bench_dubins"]

BENCH_GOALS = ("uniform", "dirac")


def bench_dubins(quick: bool = False, repeats: int = 3) -> dict[str, Any]:
    """Wall time per Dubins plan at the paper's settings (reduced if ``quick``).

    For the uniform and the Dirac goal (``auto`` seeds): SLSQP with the batched
    central-difference Jacobian against the same with ``torch.func.jacrev`` (the old
    implementation), ``repeats`` times each, interleaved; then, side by side, one
    plan each with trust-constr and, when Drake is installed, SNOPT and IPOPT
    (multiple shooting). Medians, with each variant's plan outcome.
    """
    compared = {"SLSQP": ("SLSQP", "central"), "SLSQP-jacrev (old)": ("SLSQP", "jacrev")}
    others = {"trust-constr": ("trust-constr", "central")}
    if importlib.util.find_spec("pydrake") is not None:
        others.update({"snopt": ("snopt", "central"), "ipopt": ("ipopt", "central")})
    make = Config.reduced if quick else Config
    repeats = 1 if quick else repeats
    results: dict[str, Any] = {}
    for goal in BENCH_GOALS:
        plans = {
            name: functools.partial(run, make(goal=goal, backend=b, derivatives=d))
            for name, (b, d) in (compared | others).items()
        }
        runs = interleaved({k: plans[k] for k in compared}, repeats)
        runs |= interleaved({k: plans[k] for k in others}, 1)
        per_variant: dict[str, Any] = {name: _plan_summary(r) for name, r in runs.items()}
        per_variant["speedup_over_jacrev"] = (
            runs["SLSQP-jacrev (old)"]["median_s"] / runs["SLSQP"]["median_s"]
        )
        results[goal] = per_variant
    return {
        "task": "dubins",
        "settings": "reduced" if quick else "paper",
        "repeats": repeats,
        "per_goal": results,
    }


def _plan_summary(runs: dict[str, Any]) -> dict[str, Any]:
    report = runs["result"]
    return {
        "plan_s_median": runs["median_s"],
        "plan_s": runs["times_s"],
        "iterations": sum(a["iterations"] for a in report["attempts"]),
        "solver_runs": len(report["attempts"]),
        "feasible": report["feasible"],
        "goal_reached": report["goal_reached"],
        "homotopy": report["homotopy"],
        "cost": report["cost"],
    }
