"""The checks of :func:`skillplan.skills.plan.solve.solve`'s arguments that need neither
the scene nor the model, apart from it so that ``skillplan solve`` runs them before
loading torch."""

from __future__ import annotations

from skillplan.backend import check_backend

__all__ = ["MAX_EXECUTIONS", "check_solve_options"]

MAX_EXECUTIONS = 10_000
"""Most PyBullet executions of a plan: the report and the recording keep every
executed trajectory, and each takes about 0.1-0.3 s of simulation (an hour at the
bound; the paper's success rates use 50)."""


def check_solve_options(
    execute: int, replan: bool, backend: str, address: str | None, workers: int | None
) -> None:
    """Refuse an execution count outside ``[0, MAX_EXECUTIONS]``, ``replan`` without
    executions or with Ray, and a bad backend (:func:`~skillplan.backend.check_backend`)."""
    if not isinstance(execute, int) or not 0 <= execute <= MAX_EXECUTIONS:
        raise ValueError(f"execute must be an integer in [0, {MAX_EXECUTIONS}], got {execute!r}")
    if replan and execute == 0:
        raise ValueError("replan re-plans during executions: it needs execute > 0")
    if replan and backend != "local":
        raise ValueError("closed-loop executions (--replan) run with --backend local only")
    check_backend(backend, address, workers)
