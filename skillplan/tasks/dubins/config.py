"""Settings of the Dubins task: the paper's App. D.1 values and input validation."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from skillplan._checks import check_choice, check_covariance_rows
from skillplan._options import DERIVATIVES, LOSSES
from skillplan._options import GRADIENT_BACKENDS as BACKENDS
from skillplan.tasks.dubins.world import (
    DEFAULT_PROJECTION,
    DEFAULT_WORLD,
    FINITE_SUPPORT,
    GOALS,
    REDUCED_WORLD,
    DubinsWorld,
    gmm_means,
    goal_box,
)

if TYPE_CHECKING:
    from torch import Tensor


def _finite_tuple(name: str, value: Any, size: int) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {size} numbers, got {value!r}") from None
    if len(out) != size or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
    return out


@dataclass(frozen=True)
class Config:
    """Dubins planning settings; defaults are the paper's (App. D.1 table).

    Attributes:
        goal: goal family, one of ``uniform, dirac, gaussian, truncated, classifier, gmm``.
        projection: ``"I"`` or ``"M"``; ``None`` picks the family's default (M for the
            finite-support uniform, Dirac and truncated goals, I otherwise).
        loss: ``"ce"`` (cross-entropy, as in the paper) or ``"kl"``.
        beta: sigma-point spread of the unscented transform (paper: 2).
        horizon: ``T`` (paper: 45).
        dt: step duration (paper: 0.3).
        noise_variance: isotropic process noise (paper: 0.002).
        initial_variance: isotropic initial covariance (paper: 0.02).
        iterations: NLP iterations ``I`` (paper: 200).
        backend: ``"SLSQP"`` or ``"trust-constr"`` (SciPy), ``"snopt"`` or ``"ipopt"``
            (Drake, multiple shooting: :mod:`skillplan.solvers.drake`).
        derivatives: ``"central"`` (batched central differences) or ``"jacrev"``
            (reverse-mode autograd, 5x slower: the benchmark's baseline).
        v_max: top speed, ``v in [0, v_max]`` (not given in the paper; ours).
        psi_max: steering limit, ``r in [-tan psi_max, tan psi_max]`` (ours: pi / 4).
        world: obstacles, bounds, start, goal geometry, routes.
        start: initial mean ``(p_x, p_y, phi)`` (default: the world's).
        goal_center: goal centre (default: the world's).
        goal_covariance: Gaussian goal covariance (default: the world's).
        init_route: ``"auto"`` (try every route, see the module doc) or a route name.
        init_mode: GMM component (0 or 1) the seed drives to; the I-projection plans
            to the mode its seed starts near (paper Sec. 8.1.3).
        clearance_margin: the constraints ask for ``sdf >= margin`` so that solver
            tolerance never leaves a sigma point touching an obstacle.
        classifier_positives, classifier_negatives, classifier_epochs: classifier
            training data sizes and Adam epochs (MLP 2 x 32, ReLU, BCE).
    """

    goal: str = "uniform"
    projection: str | None = None
    loss: str = "ce"
    beta: float = 2.0
    horizon: int = 45
    dt: float = 0.3
    noise_variance: float = 0.002
    initial_variance: float = 0.02
    iterations: int = 200
    backend: str = "SLSQP"
    derivatives: str = "central"
    v_max: float = 1.0
    psi_max: float = math.pi / 4
    world: DubinsWorld = DEFAULT_WORLD
    start: tuple[float, float, float] | None = None
    goal_center: tuple[float, float] | None = None
    goal_covariance: tuple[tuple[float, float], tuple[float, float]] | None = None
    init_route: str = "auto"
    init_mode: int = 0
    clearance_margin: float = 1e-3
    classifier_positives: int = 300
    classifier_negatives: int = 1200
    classifier_epochs: int = 300

    def __post_init__(self) -> None:
        check_choice("goal", self.goal, GOALS)
        projection = DEFAULT_PROJECTION[self.goal] if self.projection is None else self.projection
        object.__setattr__(self, "projection", check_choice("projection", projection, ("I", "M")))
        if projection == "I" and self.goal in FINITE_SUPPORT:
            raise ValueError(
                f"the {self.goal} goal has finite support: its I-projection is infinite "
                "off the support; use projection M (paper Sec. 5.2.4)"
            )
        check_choice("loss", self.loss, LOSSES)
        if self.loss == "kl" and self.goal == "dirac":
            raise ValueError("the KL divergence to a Dirac goal is infinite; use loss ce")
        check_choice("backend", self.backend, BACKENDS)
        check_choice("derivatives", self.derivatives, DERIVATIVES)
        if not isinstance(self.world, DubinsWorld):
            raise ValueError(f"world must be a DubinsWorld, got {type(self.world).__name__}")
        for name in ("beta", "dt", "initial_variance", "v_max"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.noise_variance) and self.noise_variance >= 0):
            raise ValueError(f"noise_variance must be non-negative, got {self.noise_variance}")
        if not 0 < self.psi_max < math.pi / 2:
            raise ValueError(f"psi_max must lie in (0, pi/2), got {self.psi_max}")
        if not self.clearance_margin >= 0:
            raise ValueError(f"clearance_margin must be non-negative, got {self.clearance_margin}")
        for name in (
            "horizon",
            "iterations",
            "classifier_positives",
            "classifier_negatives",
            "classifier_epochs",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.init_route != "auto" and self.init_route not in self.world.route_names:
            names = ", ".join(("auto", *self.world.route_names))
            raise ValueError(f"unknown init_route {self.init_route!r}; expected one of {names}")
        if self.init_mode not in (0, 1):
            raise ValueError(f"init_mode must be 0 or 1 (the GMM component), got {self.init_mode}")
        if self.start is not None:
            object.__setattr__(self, "start", _finite_tuple("start", self.start, 3))
        if self.goal_center is not None:
            center = _finite_tuple("goal_center", self.goal_center, 2)
            object.__setattr__(self, "goal_center", center)
        if self.goal_covariance is not None:
            try:
                rows = tuple(tuple(float(v) for v in row) for row in self.goal_covariance)
            except (TypeError, ValueError):
                raise ValueError(
                    f"goal_covariance must be a 2x2 nested sequence, got {self.goal_covariance!r}"
                ) from None
            object.__setattr__(self, "goal_covariance", rows)
        self._check_start()
        self._check_goal()

    @classmethod
    def reduced(cls, **overrides: Any) -> Config:
        """Fast setting for tests: ``T = 15``, 60 iterations, the half-scale world, and a
        sharper steering limit (``psi_max = 1.2``) so the car turns within the small world."""
        settings: dict[str, Any] = {
            "horizon": 15,
            "iterations": 60,
            "world": REDUCED_WORLD,
            "psi_max": 1.2,
        }
        settings.update(overrides)
        return cls(**settings)

    @property
    def initial_state(self) -> tuple[float, float, float]:
        return self.world.start if self.start is None else self.start

    @property
    def center(self) -> tuple[float, float]:
        return self.world.goal_center if self.goal_center is None else self.goal_center

    @property
    def covariance(self) -> Tensor:
        import torch

        return torch.tensor(self.covariance_rows, dtype=torch.float64)

    @property
    def covariance_rows(self) -> tuple[tuple[float, ...], ...]:
        """The Gaussian goal's covariance as numbers (the given one, else the world's)."""
        cov = self.world.goal_covariance if self.goal_covariance is None else self.goal_covariance
        return tuple(tuple(row) for row in cov)

    def _check_start(self) -> None:
        x, y, _ = self.initial_state
        if not self.world.contains((x, y)):
            raise ValueError(f"start ({x}, {y}) lies outside the world bounds {self.world.bounds}")
        # Sigma points of N(start, v I) sit at +/- beta sqrt(v) along each axis.
        reach = self.beta * math.sqrt(self.initial_variance)
        for k, (ox, oy, r) in enumerate(self.world.obstacles):
            dist = math.hypot(x - ox, y - oy)
            if dist <= r:
                raise ValueError(
                    f"infeasible start: ({x}, {y}) lies inside obstacle {k} at ({ox}, {oy}) "
                    f"of radius {r}"
                )
            corners = ((reach, 0), (-reach, 0), (0, reach), (0, -reach))
            nearest = min(math.hypot(x + dx - ox, y + dy - oy) for dx, dy in corners) - r
            if nearest < self.clearance_margin:
                raise ValueError(
                    f"infeasible start: the initial sigma points (beta = {self.beta}) reach "
                    f"into obstacle {k} at ({ox}, {oy}) of radius {r}"
                )

    def _check_goal(self) -> None:
        center = self.center
        world = self.world
        points = [center]
        if self.goal in ("uniform", "truncated", "classifier"):
            points += goal_box(world, center)
        if self.goal == "gmm":
            points += gmm_means(world, center)
        for p in points:
            if not world.contains(p):
                raise ValueError(
                    f"goal outside the world: point ({p[0]:.3g}, {p[1]:.3g}) of the "
                    f"{self.goal} goal lies outside the bounds {world.bounds}"
                )
        if self.goal in ("gaussian", "truncated"):
            check_covariance_rows("goal_covariance", self.covariance_rows, 2)
