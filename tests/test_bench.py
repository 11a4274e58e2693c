"""The benchmarks of ``skillplan bench`` (skillplan/bench/): they run at reduced sizes and
report what they compare; their timings are not asserted (no wall-clock tests)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from skillplan.bench.arm import bench_arm
from skillplan.bench.ball import bench_ball
from skillplan.bench.collect import COLLECTORS, bench_collect
from skillplan.bench.dubins import bench_dubins
from skillplan.bench.intercept import bench_intercept
from skillplan.bench.plan import task_benchmark
from skillplan.tasks import TASKS
from skillplan.tasks.intercept.config import Config as InterceptConfig


def test_every_task_has_a_plan_benchmark_and_unknown_names_are_refused() -> None:
    assert [task_benchmark(name).__name__ for name in TASKS] == [f"bench_{n}" for n in TASKS]
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        task_benchmark("nope")


@pytest.mark.slow
def test_dubins_reports_every_variant_with_the_same_outcome() -> None:
    result = bench_dubins(quick=True)
    for per_goal in result["per_goal"].values():
        plans = {k: v for k, v in per_goal.items() if isinstance(v, dict)}
        assert {"SLSQP", "SLSQP-jacrev (old)", "trust-constr"} <= set(plans)
        assert all(r["plan_s_median"] > 0 and r["feasible"] for r in plans.values())
        new, old = plans["SLSQP"], plans["SLSQP-jacrev (old)"]
        assert new["iterations"] == old["iterations"] and new["homotopy"] == old["homotopy"]
        assert new["cost"] == pytest.approx(old["cost"], rel=1e-6)


def test_ball_quick_reports_plan_times() -> None:
    result = bench_ball(quick=True)
    for name in ("kl", "deterministic"):
        assert set(result[name]) >= {"plan_s_median", "iterations", "num_samples", "horizon"}


def test_intercept_quick_reports_the_step_rate() -> None:
    result = bench_intercept(quick=True)
    assert result["steps"] == InterceptConfig.reduced().steps
    assert result["mpc_steps_per_s"] > 0 and result["plan_time_s_median"] > 0
    assert result["mpc_steps_per_s_old"] > 0 and torch.get_num_threads() == 1
    assert result["same_horizons"]  # the old projection chooses the same horizons


def test_arm_quick_reports_plan_time() -> None:
    result = bench_arm(quick=True)
    assert result["plan_time_s_median"] > 0 and result["fk_configs_per_s"] > 0
    new, old = result["per_fk"]["serial"], result["per_fk"]["pytorch_kinematics (old)"]
    assert new["plan_costs"] == pytest.approx(old["plan_costs"], rel=1e-9)  # same plans


def test_collect_interleaves_raw_and_collector_runs() -> None:
    report = bench_collect(pushes=8, workers=1, repeats=2)
    assert set(report["runs"]) == {"raw", *COLLECTORS}
    assert all(len(run["all"]) == 2 for run in report["runs"].values())
    assert report["ratio"] == pytest.approx(report["pushes_per_s"] / report["raw_pushes_per_s"])
    assert all(np.isfinite(r["of_medians"]) for r in report["ratios"].values())
