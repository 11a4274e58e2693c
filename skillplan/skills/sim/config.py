"""What determines a push's outcome besides its seed: :class:`SceneConfig` (the pusher,
the object, the push distribution, :class:`SimConfig`), recorded in every dataset.

Without the simulator, NumPy or trimesh at import (the PyBullet scene is
:mod:`skillplan.skills.sim.scene`, which re-exports these), so that ``skillplan collect``
checks its settings before loading them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from skillplan._checks import check_choice
from skillplan.skills.objects.bottle import BottleSpec
from skillplan.skills.objects.spec import ObjectSpec, load_object
from skillplan.skills.sim.push_sampling import PushSampling

__all__ = ["PUSHERS", "SceneConfig", "SimConfig"]


PUSHERS = ("ee", "kuka")


@dataclass(frozen=True)
class SimConfig:
    """Simulator settings (recorded in every dataset manifest).

    The defaults were chosen by measurement: with ``time_step = 1/120`` and 10
    solver iterations the slide/topple threshold heights match those of
    ``1/480`` s and 20 iterations to within 1 cm over the friction range.

    Attributes:
        time_step: fixed step (s).
        solver_iterations: PyBullet ``numSolverIterations``.
        gravity: magnitude of gravity (m/s^2).
        settle_linear, settle_angular: the bottle is at rest below these speeds
            (m/s, rad/s) ...
        settle_steps: ... for this many consecutive steps, in a resting pose.
        max_settle_time: settling gives up after this long (s); the row is then
            flagged ``settled = False``.
        tracking_steps: the pusher corrects its position error over this many steps.
        pusher_mass: mass of the end-effector sphere (kg), ten times the bottle's.
    """

    time_step: float = 1.0 / 120.0
    solver_iterations: int = 10
    gravity: float = 9.81
    settle_linear: float = 5e-3
    settle_angular: float = 5e-2
    settle_steps: int = 3
    max_settle_time: float = 2.0
    tracking_steps: float = 2.0
    pusher_mass: float = 5.0

    def __post_init__(self) -> None:
        if not 0 < self.time_step <= 0.02:
            raise ValueError(f"time_step must lie in (0, 0.02] s, got {self.time_step}")
        if self.solver_iterations < 1 or self.settle_steps < 1:
            raise ValueError("solver_iterations and settle_steps must be at least 1")
        if min(self.settle_linear, self.settle_angular, self.max_settle_time) <= 0:
            raise ValueError("settle thresholds and max_settle_time must be positive")


@dataclass(frozen=True)
class SceneConfig:
    """Everything that determines a push's outcome besides its seed.

    Attributes:
        pusher: ``"ee"`` (kinematic end effector) or ``"kuka"`` (KUKA iiwa by IK).
        object: the pushed object (default: the shipped bottle).
        sampling: the push distribution and domain randomisation.
        sim: simulator settings.
        pusher_radius: radius of the fingertip sphere (m).
        rolling_friction, spinning_friction: the bottle's rolling and torsional
            friction; without them a nudged upright bottle can wobble around its
            bottom rim for seconds (measured: unsettled after 2 s in 3 % of pushes
            without, under 1 % with these values).
        miss_margin: the FCL swept-volume checks (skipping missed pushes, no-op
            augmentation) inflate the pusher by this much, covering the 1 mm
            collision margin PyBullet puts around convex hulls.
    """

    pusher: str = "ee"
    object: ObjectSpec = field(default_factory=lambda: load_object("bottle"))
    sampling: PushSampling = field(default_factory=PushSampling)
    sim: SimConfig = field(default_factory=SimConfig)
    pusher_radius: float = 0.01
    rolling_friction: float = 0.001
    spinning_friction: float = 0.003
    miss_margin: float = 0.002

    def __post_init__(self) -> None:
        check_choice("pusher", self.pusher, PUSHERS)
        if not 0 < self.pusher_radius < 0.05:
            raise ValueError(f"pusher_radius must lie in (0, 0.05) m, got {self.pusher_radius}")
        if min(self.rolling_friction, self.spinning_friction, self.miss_margin) < 0:
            raise ValueError("rolling_friction, spinning_friction, miss_margin must be >= 0")

    def identity(self) -> dict[str, Any]:
        """The config as JSON data, the object by its identity (a dataset manifest's ``scene``).

        The shipped bottle is written as its dimensions under ``bottle``, as before
        objects were files, so that those datasets keep their fingerprints; any other
        object as ``object``: :meth:`ObjectGeometry.identity`, its named poses and
        pose threshold.
        """
        data = asdict(self)
        del data["object"]
        shipped = load_object("bottle")
        if self.object.mass is not None and replace(self.object, mass=shipped.mass) == shipped:
            data["bottle"] = asdict(BottleSpec(mass=self.object.mass))
        else:
            from skillplan.skills.objects.geometry import recorded_identity

            data["object"] = recorded_identity(self.object)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any], obj: ObjectSpec | None = None) -> SceneConfig:
        """Rebuild a config from :meth:`identity` (e.g. a dataset manifest's ``scene``).

        ``obj`` is the object of an ``object`` entry (a dataset keeps a copy of its
        object, :func:`dataset_scene`); its identity must be the recorded one.
        """
        try:
            sampling: dict[str, Any] = {
                k: tuple(v) if isinstance(v, list) else v for k, v in data["sampling"].items()
            }
            rest: dict[str, Any] = {
                k: v for k, v in data.items() if k not in ("bottle", "object", "sampling", "sim")
            }
            return cls(
                object=_recorded_object(data, obj),
                sampling=PushSampling(**sampling),
                sim=SimConfig(**data["sim"]),
                **rest,
            )
        except (KeyError, TypeError, AttributeError) as err:
            raise ValueError(f"scene description is not a SceneConfig: {err}") from err


def _recorded_object(data: dict[str, Any], obj: ObjectSpec | None) -> ObjectSpec:
    """The object of a :meth:`SceneConfig.identity`: the bottle's dimensions or ``obj``."""
    if "bottle" in data:
        bottle = BottleSpec(**data["bottle"])
        if replace(bottle, mass=BottleSpec.mass) != BottleSpec():
            raise ValueError(
                "the bottle's dimensions differ from the shipped bottle mesh's; write a mesh "
                "for them with python -m skillplan.skills.objects.bottle_mesh OUT.obj"
            )
        return replace(load_object("bottle"), mass=bottle.mass)
    recorded = data["object"]
    if obj is None:
        raise ValueError(f"object {recorded['name']}: its object file is needed to rebuild it")
    from skillplan.skills.objects.geometry import recorded_identity

    have = recorded_identity(obj)
    differ = sorted(k for k, v in have.items() if k != "name" and recorded.get(k) != v)
    if differ:
        raise ValueError(f"object {obj.mesh} is not the recorded object (differs in {differ})")
    return obj
