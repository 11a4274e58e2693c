"""Settings of the skill planner (:class:`~skillplan.skills.plan.planner.SkillPlanner`, Sec. 8.5).

Apart from the planner, so that ``skillplan solve`` checks them before it loads torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from skillplan._checks import check_choice, check_nonnegative_int, check_positive_int
from skillplan._options import check_particle_scoring

if TYPE_CHECKING:
    from skillplan.skills.plan.problem import PushWeights

__all__ = ["MAX_BATCH", "SOLVERS", "PlannerConfig"]

SOLVERS = ("cem", "mppi")


MAX_BATCH = 2**20
"""Most particles pushed through the model at once (candidates x particles): each
row carries 28 inputs, two hidden layers of 256 and the mixture outputs through
the network in float32 (about 2.7 kB), 2.7 GB at the bound; the default search is
256 x 64 = 16,384."""


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`SkillPlanner`.

    Attributes:
        particles: initial-belief particles per candidate during the search.
        eval_particles: fresh particles for the final check of each plan length.
        num_samples, num_elites, iterations: CEM's ``N``, ``K`` and ``I`` (App. D.2); MPPI
            uses ``num_samples`` and ``iterations``.
        max_steps: longest plan tried.
        accept: predicted success that stops the search at a shorter plan.
        tolerance: if no plan length reaches ``accept``, the shortest plan whose
            predicted success is within this of the best is kept.
        refine_rounds: rounds of coordinate search after the sampling solver.
        restarts: further searches for the longest plan if it falls short of ``accept``.
        init_variance, min_variance: the sampling solver's initial and smallest
            variance (``sigma_0^2``, as the solvers and App. D take it), as fractions of
            each push coordinate's squared range (0.25: a standard deviation of half
            the range).
        offset_weight, height_weight, face_weight, prepush_weight, path_weight,
            object_weight: the push cost weights (:class:`PushCosts`).
        loss, projection: the goal loss (``"ce"``/``"kl"``, ``"I"``/``"M"``).
        terminal: ``"particles"`` (score the terminal particles: I-projection
            cross-entropy only) or ``"fit"`` (a pose mixture fitted to them).
        fit_components: components of the terminal fit (default 2: a push either keeps
            the object's resting pose or changes it, the bifurcation the MDN models).
        solver: ``"cem"`` or ``"mppi"``.
    """

    particles: int = 64
    eval_particles: int = 512
    num_samples: int = 256
    num_elites: int = 24
    iterations: int = 10
    max_steps: int = 2
    accept: float = 0.9
    tolerance: float = 0.02
    refine_rounds: int = 4
    restarts: int = 2
    init_variance: float = 0.25
    min_variance: float = 1e-4
    offset_weight: float = 25.0
    height_weight: float = 4.0
    face_weight: float = 20.0
    prepush_weight: float = 1000.0
    path_weight: float = 1000.0
    object_weight: float = 1000.0
    loss: str = "ce"
    projection: str = "I"
    terminal: str = "particles"
    fit_components: int = 2
    solver: str = "cem"

    @classmethod
    def reduced(cls, max_steps: int = 2, accept: float = 0.9, **changes: Any) -> PlannerConfig:
        """Tiny search settings for tests, notebooks and ``reproduce --quick``."""
        return cls(
            **{
                "particles": 16,
                "eval_particles": 64,
                "num_samples": 32,
                "num_elites": 6,
                "iterations": 2,
                "max_steps": max_steps,
                "accept": accept,
                "restarts": 0,
                **changes,
            }
        )

    def __post_init__(self) -> None:
        for name in ("particles", "eval_particles", "num_samples", "num_elites", "iterations"):
            check_positive_int(name, getattr(self, name))
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {self.max_steps!r}")
        for name in ("refine_rounds", "restarts"):
            check_nonnegative_int(name, getattr(self, name))
        if self.num_elites > self.num_samples:
            raise ValueError("num_elites must not exceed num_samples")
        for what, rows in (
            ("num_samples x particles", self.num_samples * self.particles),
            ("eval_particles", self.eval_particles),
        ):
            if rows > MAX_BATCH:
                raise ValueError(
                    f"{what} = {rows} exceeds {MAX_BATCH} model evaluations per push step "
                    "(about 2.7 GB of network activations)"
                )
        if not 0.0 <= self.accept <= 1.0:
            raise ValueError(f"accept must lie in [0, 1], got {self.accept}")
        if not 0.0 <= self.tolerance <= 1.0:
            raise ValueError(f"tolerance must lie in [0, 1], got {self.tolerance}")
        if not 0 < self.min_variance <= self.init_variance:
            raise ValueError("need 0 < min_variance <= init_variance")
        check_particle_scoring(self.terminal, self.loss, self.projection)
        check_choice("solver", self.solver, SOLVERS)
        check_positive_int("fit_components", self.fit_components)

    @property
    def weights(self) -> PushWeights:
        """The push cost weights (:class:`~skillplan.skills.plan.problem.PushWeights`)."""
        from skillplan.skills.plan.problem import PushWeights

        return PushWeights(
            self.offset_weight,
            self.height_weight,
            self.face_weight,
            self.prepush_weight,
            self.path_weight,
            self.object_weight,
        )
