"""The names the core accepts for its options, and the one rule that ties two of them.

Goal losses and projections (:mod:`skillplan.losses`), the scoring of a particle
belief's terminal (:mod:`skillplan.planning`) and the NLP backends and derivatives
of :class:`~skillplan.solvers.GradientSolver`; :func:`default_of`, through which the
command line takes its option defaults from the config classes. Nothing here imports
torch, so task and planner settings are checked before the command line loads it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from skillplan._checks import check_choice

__all__ = [
    "DERIVATIVES",
    "GRADIENT_BACKENDS",
    "LOSSES",
    "PROJECTIONS",
    "TERMINALS",
    "check_particle_scoring",
    "default_of",
]

PROJECTIONS = ("I", "M")
LOSSES = ("ce", "kl")
TERMINALS = ("particles", "fit")
GRADIENT_BACKENDS = ("SLSQP", "trust-constr", "snopt", "ipopt")
DERIVATIVES = ("central", "jacrev")


def check_particle_scoring(terminal: str, loss: str, projection: str) -> None:
    """Refuse a loss that raw particles cannot give: they have no density, so
    ``terminal="particles"`` scores the I-projection cross-entropy only."""
    check_choice("terminal", terminal, TERMINALS)
    check_choice("loss", loss, LOSSES)
    check_choice("projection", projection, PROJECTIONS)
    if terminal == "particles" and (loss != "ce" or projection != "I"):
        raise ValueError(
            f"terminal='particles' gives the I-projection cross-entropy only (particles "
            f"have no density for loss={loss!r}, projection={projection!r}); "
            "use terminal='fit'"
        )


def default_of(config: type, name: str) -> Any:
    """The default of field ``name`` of the dataclass ``config`` (a CLI option's default)."""
    field = {f.name: f for f in dataclasses.fields(config)}[name]
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    raise ValueError(f"{config.__name__}.{name} has no default")
