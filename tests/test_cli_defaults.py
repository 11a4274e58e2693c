"""Every command-line option that sets a config field defaults to that field's default."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable

import pytest

from skillplan._options import default_of
from skillplan.cli import collect, plan_arm, plan_ball, plan_dubins, plan_intercept, solve
from skillplan.skills.data.collect_spec import CollectSpec
from skillplan.skills.plan.config import PlannerConfig
from skillplan.skills.sim.config import SceneConfig
from skillplan.skills.sim.push_sampling import PushSampling
from skillplan.tasks.arm.config import ArmPlannerConfig, IKConfig
from skillplan.tasks.arm.config import Config as ArmConfig
from skillplan.tasks.ball.config import Config as BallConfig
from skillplan.tasks.dubins.config import Config as DubinsConfig
from skillplan.tasks.intercept.config import Config as InterceptConfig

CASES: list[tuple[Callable[..., None], type, dict[str, str], set[str]]] = [
    # (command, config class, option -> field where the names differ, options left out)
    (plan_ball.ball, BallConfig, {}, set()),
    (plan_intercept.intercept, InterceptConfig, {}, set()),
    (plan_arm.arm, ArmConfig, {}, set()),
    (plan_arm.arm, ArmPlannerConfig, {}, set()),
    (plan_arm.arm, IKConfig, {"ik_restarts": "restarts"}, {"iterations"}),  # MPPI's, not IK's
    (plan_dubins.dubins, DubinsConfig, {}, {"iterations"}),  # None: 200, or 60 with --reduced
    (solve.solve, PlannerConfig, {}, set()),
    (collect.collect, CollectSpec, {}, set()),
    (collect.collect, PushSampling, {}, set()),
    (collect.collect, SceneConfig, {}, set()),
]


def _pairs(command: Callable[..., None], config: type, renamed: dict[str, str], left: set[str]):
    fields = {f.name for f in dataclasses.fields(config)}
    params = inspect.signature(command).parameters
    pairs = {p: p for p in params if p in fields and p not in left} | renamed
    return {
        option: field
        for option, field in pairs.items()
        if params[option].default is not inspect.Parameter.empty  # required options
    }


@pytest.mark.parametrize(
    ("command", "config", "renamed", "left"),
    CASES,
    ids=[f"{c[0].__name__}-{c[1].__name__}" for c in CASES],
)
def test_cli_option_defaults_are_the_config_defaults(command, config, renamed, left):
    pairs = _pairs(command, config, renamed, left)
    assert pairs, f"{command.__name__} has no option for a {config.__name__} field"
    params = inspect.signature(command).parameters
    differ = {
        option: (params[option].default, default_of(config, field))
        for option, field in pairs.items()
        if params[option].default != default_of(config, field)
    }
    assert not differ, f"CLI default != {config.__name__} default: {differ}"


def test_the_options_that_mirror_fields_are_found():
    """The pairing above covers the options the configs name (a rename would drop one)."""
    assert set(_pairs(plan_ball.ball, BallConfig, {}, set())) >= {
        "rollouts", "num_samples", "num_elites", "iterations", "init_variance",
    }  # fmt: skip
    assert set(_pairs(solve.solve, PlannerConfig, {}, set())) >= {
        "particles", "num_samples", "num_elites", "iterations", "accept", "max_steps",
    }  # fmt: skip
    assert set(_pairs(plan_intercept.intercept, InterceptConfig, {}, set())) >= {
        "steps", "num_samples", "iterations_per_step", "init_variance", "final_variance",
    }  # fmt: skip
    assert {"goal_samples", "object_poses", "trials"} <= set(
        _pairs(plan_arm.arm, ArmConfig, {}, set())
    )


def test_default_of_reads_factories_and_refuses_a_field_without_default():
    @dataclasses.dataclass
    class Example:
        needed: int
        listed: list[int] = dataclasses.field(default_factory=lambda: [1, 2])

    assert default_of(Example, "listed") == [1, 2]
    with pytest.raises(ValueError, match="no default"):
        default_of(Example, "needed")
