"""``skillplan solve`` end to end: scene -> goal mixture -> plan -> PyBullet executions.

:func:`solve` loads a scene (the cabinet, or mesh or URDF furniture) and a push
model (refusing a model trained on another object), generates the goal mixture
(App. E.1), plans with :class:`~skillplan.skills.plan.planner.SkillPlanner` and
optionally executes the plan ``execute`` times
(:func:`~skillplan.skills.plan.execute.execute_plan`). It returns a
:class:`~skillplan.report.Report` (the keys of ``skillplan solve --json``) that also
holds the pieces a recording or a figure needs (:class:`SolveResult`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from skillplan._paths import DEFAULT_MODEL, MODELS_DIR
from skillplan._schema import read_json
from skillplan.report import Report
from skillplan.skills.model.checkpoint import card_path, load_model, read_card
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.plan.execute import Execution, Replanner, execute_plan
from skillplan.skills.plan.planner import PlannerConfig, SkillPlan, SkillPlanner
from skillplan.skills.plan.pushes import PushGeometry
from skillplan.skills.plan.solve_options import check_solve_options
from skillplan.skills.scenes.base import SceneBase
from skillplan.skills.scenes.cabinet import load_scene
from skillplan.skills.scenes.goals import GoalSet, generate_goal
from skillplan.skills.sim.scene import SceneConfig

__all__ = [
    "DEFAULT_MODEL",
    "Setup",
    "SolveResult",
    "check_model_object",
    "prepare",
    "shipped_model",
    "solve",
]


class SolveResult(Report):
    """:func:`solve`'s report (JSON keys) and, as attributes, what it planned with: the
    loaded scene, the object's geometry, the goal, the plan, the executions and the
    push geometry (not JSON: what :mod:`~skillplan.skills.plan.solve_record` draws)."""

    scene: SceneBase
    geometry: ObjectGeometry
    goal: GoalSet
    plan: SkillPlan
    executions: list[Execution]
    pushes: PushGeometry

    def __init__(
        self,
        report: dict[str, Any],
        *,
        scene: SceneBase,
        geometry: ObjectGeometry,
        goal: GoalSet,
        plan: SkillPlan,
        executions: list[Execution],
        pushes: PushGeometry,
    ) -> None:
        super().__init__(report)
        self.scene, self.geometry, self.goal = scene, geometry, goal
        self.plan, self.executions, self.pushes = plan, executions, pushes


def check_model_object(checkpoint: Path, geometry: ObjectGeometry) -> dict[str, Any]:
    """Read the model card beside ``checkpoint`` and check it was trained on ``geometry``.

    Raises:
        ValueError: if the card is missing, unreadable, has no ``object`` entry, or
            its object's identity differs from that of the scene's mesh file.
    """
    path = card_path(checkpoint)
    card = read_card(checkpoint)
    obj = card.get("object")
    if not isinstance(obj, dict) or not isinstance(obj.get("mesh_sha256"), str):
        raise ValueError(f"model card {path} does not say which object the model was trained on")
    same_mesh = obj["mesh_sha256"] == geometry.digest
    if same_mesh and obj.get("scale", 1.0) != geometry.spec.scale:
        raise ValueError(
            f"model card {path} is for object {obj.get('name')} at scale {obj.get('scale', 1.0)}, "
            f"the scene's is at scale {geometry.spec.scale}: use a model trained at that scale"
        )
    if not same_mesh:
        commands = card.get("commands")
        retrain = commands.get("train") if isinstance(commands, dict) else None
        raise ValueError(
            f"model card {path} is for another object (mesh {obj['mesh_sha256'][:12]}) than "
            f"{geometry.mesh_path} ({geometry.digest[:12]}): use the model made for that mesh, "
            + (f"or retrain with the card's command: {retrain}" if retrain else "or retrain one")
        )
    return card


def shipped_model(geometry: ObjectGeometry) -> Path:
    """The shipped model (``data/models/*.safetensors``) whose card names ``geometry``'s object.

    Raises:
        ValueError: if no shipped model is for that object.
    """
    for card in sorted(MODELS_DIR.glob("*.json")):
        obj = read_json(card, "model card").get("object", {})
        if obj.get("mesh_sha256") == geometry.digest and obj.get("scale", 1.0) == (
            geometry.spec.scale
        ):
            return card.with_suffix(".safetensors")
    raise ValueError(
        f"no shipped model is for object {geometry.name}: collect and train one "
        "(skillplan collect --object ..., skillplan train --data DIR --out M.safetensors) "
        "and pass --model M.safetensors"
    )


def _box_tensors(scene: SceneBase) -> tuple[Tensor, Tensor]:
    """``(centers [B, 3], half_extents [B, 3])`` of the furniture's boxes (the planner's costs)."""
    boxes = scene.boxes()
    centers = torch.tensor(np.stack([b.center for b in boxes]), dtype=torch.float64)
    halves = torch.tensor(np.stack([b.half_extents for b in boxes]), dtype=torch.float64)
    return centers, halves


FLOOR_TOLERANCE = 0.01
"""How far (m) below the compartment floor a hull vertex may be and still count as
inside: the model's predicted poses carry millimetres of height noise (its scale
floor is 2 mm), and half of the predicted resting poses would otherwise poke
through the floor. A simulated bottle never does, so executions are unaffected."""


def _containment(scene: SceneBase, pushes: PushGeometry) -> Callable[[Tensor], Tensor]:
    room = scene.compartment()
    lower = torch.as_tensor(room.lower, dtype=pushes.dtype).clone()
    lower[2] -= FLOOR_TOLERANCE
    upper = torch.as_tensor(room.upper, dtype=pushes.dtype)

    def contains(poses: Tensor) -> Tensor:
        hull = pushes.world_hull(poses.to(pushes.dtype))  # [..., V, 3]
        return ((hull >= lower - 1e-9) & (hull <= upper + 1e-9)).all(-1).all(-1)

    return contains


@dataclass
class Setup:
    """A scene, its goal and a push model, ready to plan (:func:`prepare`)."""

    scene: SceneBase
    geometry: ObjectGeometry
    model: Any
    card: dict[str, Any]
    model_path: Path
    push_config: SceneConfig
    pushes: PushGeometry
    goal: GoalSet
    contains: Callable[[Tensor], Tensor]
    initial_mean: Tensor

    def planner(self, config: PlannerConfig, initial_mean: Tensor | None = None) -> SkillPlanner:
        """A :class:`SkillPlanner` for this setup (from ``initial_mean [7]`` if given)."""
        return SkillPlanner(
            self.model,
            self.pushes,
            self.goal.mixture,
            self.contains,
            _box_tensors(self.scene),
            self.initial_mean if initial_mean is None else initial_mean,
            self.scene.position_std,
            self.scene.yaw_std,
            config,
        )

    def replanner(self, config: PlannerConfig) -> Replanner:
        """Closed-loop re-planning of the rest of a plan from an observed pose."""

        def replan(observed: Tensor, rest: Tensor, seed: int) -> Tensor:
            settings = replace(config, max_steps=int(rest.shape[0]))
            with torch.inference_mode():
                return self.planner(settings, observed).solve(seed, warm=rest).theta

        return replan


def prepare(
    scene: str | Path, model_path: str | Path | None = None, device: str | torch.device = "cpu"
) -> Setup:
    """Load the scene and the model (checking they share the object) and build the goal.

    ``model_path`` defaults to the shipped model for the scene's object (:func:`shipped_model`).
    The model is moved to ``device`` (where its samples are drawn); everything
    else (particles, costs, goal, simulator) stays on the CPU.

    Raises:
        ValueError: unknown or invalid scene, unreadable or mismatched model.
    """
    loaded = load_scene(scene)
    geometry = ObjectGeometry.load(loaded.object)
    model_path = shipped_model(geometry) if model_path is None else Path(model_path)
    model = load_model(model_path, kind="mdn").to(device)
    card = check_model_object(model_path, geometry)
    push_config = SceneConfig(object=loaded.object)
    pushes = PushGeometry(geometry, push_config.sampling, push_config.pusher_radius)
    return Setup(
        scene=loaded,
        geometry=geometry,
        model=model,
        card=card,
        model_path=model_path,
        push_config=push_config,
        pushes=pushes,
        goal=generate_goal(loaded, geometry),
        contains=_containment(loaded, pushes),
        initial_mean=torch.from_numpy(loaded.initial_pose(geometry)),
    )


def solve(
    scene: str | Path = "cabinet-tall",
    model_path: str | Path | None = None,
    config: PlannerConfig | None = None,
    *,
    execute: int = 0,
    seed: int = 0,
    progress: bool = False,
    replan: bool = False,
    device: str | torch.device = "cpu",
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
) -> SolveResult:
    """Plan pushes that put the scene's object in its furniture; optionally execute them.

    Args:
        scene: a scene name under ``data/scenes`` or a TOML path.
        model_path: a push model checkpoint with its card (default: the shipped model
            for the scene's object).
        config: planner settings.
        execute: PyBullet executions of the plan (0: none).
        seed: seeds the planner (and, offset, the executions).
        progress: tqdm bars on stderr over the solver iterations, then the executions.
        replan: execute closed loop, re-planning after each push
            (:func:`~skillplan.skills.plan.execute.execute_plan`).
        device: where the push model draws its samples (``cpu`` or ``cuda``); the
            same seed gives the same plan on the same device.
        backend, workers, address: ``ray`` runs the open-loop executions as Ray
            tasks (same executions: each is seeded by its index).

    Raises:
        ValueError: unknown or invalid scene, unreadable or mismatched model, bad settings.
    """
    start = time.perf_counter()
    config = config or PlannerConfig()
    check_solve_options(execute, replan, backend, address, workers)
    setup = prepare(scene, model_path, device)
    loaded, goal = setup.scene, setup.goal
    searches = config.max_steps + config.restarts  # at most
    with _bar("plan", config.iterations * searches, progress) as tick:
        with torch.inference_mode():
            plan = setup.planner(config).solve(seed, tick)
    plan_time = time.perf_counter() - start
    if not math.isfinite(plan.cost):
        raise RuntimeError(f"the planner found no finite-cost plan for {loaded.name}")
    executions: list[Execution] = []
    if execute > 0:
        with _bar("execute", execute, progress) as tick:
            executions = execute_plan(
                plan.theta,
                setup.pushes,
                setup.push_config,
                loaded.obstacles(),
                setup.initial_mean,
                loaded.position_std,
                loaded.yaw_std,
                setup.contains,
                execute,
                seed=seed + 1,
                progress=tick,
                replan=setup.replanner(config) if replan else None,
                backend=backend,
                workers=workers,
                address=address,
            )
    report: dict[str, Any] = {
        "scene": loaded.name,
        "scene_file": None if loaded.source is None else str(loaded.source),
        "furniture": loaded.furniture_report(),
        "model": str(setup.model_path),
        "model_val_nll": setup.card.get("val_nll"),
        "device": str(torch.device(device)),
        "seed": seed,
        "steps": plan.steps(),
        "num_steps": plan.num_steps,
        "predicted_cross_entropy": plan.cross_entropy,
        "goal_loss": {
            "loss": config.loss,
            "projection": config.projection,
            "terminal": config.terminal,
            "value": plan.goal_loss,
        },
        "predicted_success": plan.predicted_success,
        "accepted": plan.predicted_success >= config.accept,
        "reachable": plan.reachable,
        "cost": plan.cost,
        "tried": plan.tried,
        "goal": {
            "components": goal.mixture.num_components,
            "poses": list(goal.pose_names),
            "samples": len(goal.samples),
        },
        "planner": asdict(config),
        "plan_time_s": plan_time,
    }
    if execute > 0:
        report["executions"] = execute
        report["replan"] = replan
        report["replanned_executions"] = sum(
            not np.array_equal(e.theta, plan.theta.numpy()) for e in executions
        )
        report["executed_success_rate"] = float(np.mean([e.success for e in executions]))
        report["executed_settled_rate"] = float(np.mean([e.settled for e in executions]))
    report["wall_time_s"] = time.perf_counter() - start
    return SolveResult(
        report,
        scene=loaded,
        geometry=setup.geometry,
        goal=goal,
        plan=plan,
        executions=executions,
        pushes=setup.pushes,
    )


@contextmanager
def _bar(label: str, total: int, enabled: bool) -> Iterator[Callable[[], None] | None]:
    """A tqdm bar on stderr ticked by the callback yielded (``None`` when disabled)."""
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    with tqdm(total=total, desc=label, leave=False) as bar:
        yield lambda: bar.update()
