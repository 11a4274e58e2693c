"""Core benchmarks (``skillplan bench core``): batching and solver overhead.

Each figure is measured in one run on this machine; ratios compare the two
implementations on identical inputs, timed alternately (:func:`interleaved`) so that
load changes hit both alike, and reported as medians.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from skillplan.distributions import Gaussian
from skillplan.planning import Problem
from skillplan.propagation import (
    DragPointMass,
    GaussianBelief,
    LinearDynamics,
    MeanOnly,
    UnscentedTransform,
    rollout,
)
from skillplan.propagation.unscented import BATCH_LAST_MIN
from skillplan.solvers import MPPI
from skillplan.timing import interleaved, load_average, median_times


def bench_unscented_rollout(
    batch: int = 500,
    horizon: int = 100,
    loop_samples: int | None = None,
    seed: int = 0,
    repeats: int = 5,
) -> dict[str, Any]:
    """Batched UT rollout of ``[B, T, 2]`` actions vs a Python loop over the ``B`` sequences.

    The loop runs the very same ``rollout`` on one sequence at a time (same
    arithmetic, batch size 1); ``loop_samples`` limits how many it runs (the
    per-sequence time is then scaled to ``B``, and the report says so). Both sides
    run ``repeats`` times, alternately, and their medians are compared. From
    ``B = BATCH_LAST_MIN`` on, the batched call runs the batch-last kernel
    (``DragPointMass`` declares ``batch_last``) and each loop call the batch-1 LAPACK
    path, each the faster at its size (``batched_kernel`` in the report);
    ``max_abs_difference`` compares their final means.
    """
    gen = torch.Generator().manual_seed(seed)
    dyn = DragPointMass()
    dtype = torch.float64
    belief0 = GaussianBelief.from_covariance(
        torch.zeros(6, dtype=dtype), 0.01 * torch.eye(6, dtype=dtype)
    )
    actions = torch.randn(batch, horizon, 2, generator=gen, dtype=dtype)
    ut = UnscentedTransform(2.0)
    n_loop = batch if loop_samples is None else min(loop_samples, batch)
    with torch.no_grad():
        runs = interleaved(
            {
                "batched": lambda: rollout(belief0, actions, dyn, ut).means[:n_loop, -1],
                "loop": lambda: torch.stack(
                    [rollout(belief0, actions[b], dyn, ut).means[-1] for b in range(n_loop)]
                ),
            },
            repeats,
        )
    batched_s = runs["batched"]["median_s"]
    loop_s = runs["loop"]["median_s"] * batch / n_loop
    max_diff = float((runs["loop"]["result"] - runs["batched"]["result"]).abs().max())
    return {
        "batch": batch,
        "horizon": horizon,
        "state_dim": 6,
        "batched_s": batched_s,
        "loop_s": loop_s,
        "loop_sequences_timed": n_loop,
        "repeats": repeats,
        "batched_kernel": "batch-last" if batch >= BATCH_LAST_MIN else "lapack",
        "speedup": loop_s / batched_s,
        "max_abs_difference": max_diff,
    }


def _lq_system(dtype: torch.dtype) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    dt = 0.1
    A = torch.tensor([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=dtype)
    B = torch.tensor([[0, 0], [0, 0], [dt, 0], [0, dt]], dtype=dtype)
    Q = torch.diag(torch.tensor([1.0, 1.0, 0.1, 0.1], dtype=dtype))
    R = 0.01 * torch.eye(2, dtype=dtype)
    x0 = torch.tensor([1.0, -1.0, 0.0, 0.0], dtype=dtype)
    return A, B, Q, R, x0


def bench_mppi_iteration(
    num_samples: int = 500, horizon: int = 15, repeats: int = 20, seed: int = 0
) -> dict[str, Any]:
    """One MPPI iteration, ours vs ``pytorch_mppi``, on the same linear-quadratic problem.

    Running cost ``x^T Q x + u^T R u`` over ``T`` steps plus the terminal
    ``x_T^T Q x_T``; ours expresses the terminal term as the I-projection
    cross-entropy to a Gaussian goal at the origin with covariance ``Q^-1 / 2``
    (equal up to a constant) under mean-only propagation.
    """
    dtype = torch.float32
    A, B, Q, R, x0 = _lq_system(dtype)
    dyn = LinearDynamics(A, B)

    def running_cost(x: Tensor, u: Tensor) -> Tensor:
        return (x @ Q * x).sum(-1) + (u @ R * u).sum(-1)

    goal = Gaussian(torch.zeros(4, dtype=dtype), covariance_matrix=torch.linalg.inv(2 * Q))
    belief0 = GaussianBelief(x0, 1e-3 * torch.eye(4, dtype=dtype))
    problem = Problem(dyn, belief0, goal, horizon, running_cost=running_cost, propagator=MeanOnly())
    ours = MPPI(num_samples=num_samples, iterations=1, init_variance=0.25, final_variance=None)
    fns: dict[str, Callable[[], Any]] = {"ours": lambda: ours.solve(problem, seed=seed)}
    result: dict[str, Any] = {"num_samples": num_samples, "horizon": horizon}
    try:
        import pytorch_mppi
    except ImportError:
        result["pytorch_mppi"] = "not installed (pip install pytorch-mppi)"
    else:
        torch.manual_seed(seed)
        ctrl = pytorch_mppi.MPPI(
            lambda x, u: dyn(x, u),
            lambda x, u: running_cost(x, u),
            4,
            0.25 * torch.eye(2, dtype=dtype),
            num_samples=num_samples,
            horizon=horizon,
            lambda_=1.0,
            terminal_state_cost=lambda states, actions: (
                states[0, :, -1] @ Q * states[0, :, -1]
            ).sum(-1),
        )
        fns["theirs"] = lambda: ctrl.command(x0)
    times = median_times(fns, repeats)
    result["ours_s"] = times["ours"]
    if "theirs" in times:
        result["pytorch_mppi_s"] = times["theirs"]
        result["ratio_theirs_over_ours"] = times["theirs"] / times["ours"]
    return result


def bench_core(
    quick: bool = False, seed: int = 0, phase: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Both core benchmarks; ``quick`` shrinks them for smoke tests; ``phase(label)`` is
    called as each starts.

    The report carries the 1/5/15-minute load averages before and after: timings on a
    shared machine are only comparable within one run.
    """
    load_before = load_average()
    say = phase or (lambda label: None)
    say("unscented rollout: batched against a Python loop")
    if quick:
        ut = bench_unscented_rollout(batch=20, horizon=10, loop_samples=5, seed=seed, repeats=2)
    else:
        ut = bench_unscented_rollout(seed=seed)
    say("one MPPI iteration: ours against pytorch_mppi")
    if quick:
        mppi = bench_mppi_iteration(num_samples=50, horizon=5, repeats=2, seed=seed)
    else:
        mppi = bench_mppi_iteration(seed=seed)
    return {
        "unscented_rollout": ut,
        "mppi_iteration": mppi,
        "seed": seed,
        "threads": torch.get_num_threads(),
        "load_average": {"before": load_before, "after": load_average()},
    }
