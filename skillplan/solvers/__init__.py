"""Solvers: every one answers ``solve(problem, init=None, seed=0) -> Plan``."""

from skillplan.solvers.base import Plan, Solver
from skillplan.solvers.cem import CEM
from skillplan.solvers.coordinate import CoordinateSearch
from skillplan.solvers.gradient import GradientSolver
from skillplan.solvers.mpc import MPC, horizon_from_divergence, shift_plan
from skillplan.solvers.mppi import MPPI

__all__ = [
    "CEM",
    "MPC",
    "MPPI",
    "CoordinateSearch",
    "GradientSolver",
    "Plan",
    "Solver",
    "horizon_from_divergence",
    "shift_plan",
]
