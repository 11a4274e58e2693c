"""The App. E.3 evaluation: fresh executions of a push, fresh middle pushes, both sides' counts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from skillplan.skills.model import se3
from skillplan.skills.model.e3 import fresh_middle, fresh_pushes
from skillplan.skills.model.networks import ModelSpec, build_model
from skillplan.skills.model.train import TrainConfig
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.sim.noop import SweptVolumeCheck
from skillplan.skills.sim.sampling import PushSampling, push_seed, sample_push
from skillplan.skills.sim.scene import SceneConfig

GEOMETRY = ObjectGeometry.load()
H_TIP = 0.055
CONFIG = TrainConfig(samples=50, sim_repeats=2, fresh_pushes=3)


def test_fresh_execution_keeps_the_nominal_push_and_redraws_the_randomisation():
    seed, s = push_seed(0, 7), PushSampling()
    own = sample_push(seed, GEOMETRY, s, 0.01)
    runs = [sample_push(seed, GEOMETRY, s, 0.01, execution=k) for k in range(3)]
    for run in runs:
        for name in ("initial_pose", "start", "end", "quaternion"):
            assert np.array_equal(getattr(run, name), getattr(own, name)), name
        assert run.height == own.height and run.resting == own.resting
    frictions = {(r.counter_friction, r.pusher_friction, r.speed) for r in [own, *runs]}
    assert len(frictions) == 4  # each execution its own randomisation
    assert all(not np.array_equal(r.exec_start, own.exec_start) for r in runs)
    again = sample_push(seed, GEOMETRY, s, 0.01, execution=1)
    assert np.array_equal(again.exec_end, runs[1].exec_end)  # and reproducible


def test_fresh_pushes_are_upright_middle_pushes_that_touch_the_bottle():
    config = TrainConfig(fresh_pushes=20)
    scene = SceneConfig()
    seeds, initial, push = fresh_pushes(scene, H_TIP, config, seed=3)
    assert len(seeds) == 20 == len(set(seeds)) and initial.shape == (20, 7)
    assert push.shape == (20, 14)
    check = SweptVolumeCheck(GEOMETRY, scene.pusher_radius + scene.miss_margin)
    dataset_seeds = {push_seed(3, i) for i in range(20_000)}
    for s in seeds:
        p = sample_push(s, GEOMETRY, scene.sampling, scene.pusher_radius)
        assert p.resting == 0 and H_TIP + 0.01 <= p.height < H_TIP + 0.04
        assert check.hits(p.initial_pose, p.start, p.end)
        assert s not in dataset_seeds
    assert fresh_pushes(scene, H_TIP, config, seed=3)[0] == seeds


def constant_model(moves: bool) -> torch.nn.Module:
    """An MDN that always predicts the bottle lying on its front (or never moving)."""
    model = build_model(ModelSpec(kind="mdn", components=2, hidden=(8,))).double()
    front = GEOMETRY.poses[1]
    rot = se3.pose_to_matrix(torch.tensor([0.0, 0, 0, *front.quaternion]))[1]
    with torch.no_grad():
        last = model.net[-1]
        last.weight.zero_()
        bias = last.bias[:-1].view(2, -1)
        bias[:, 0] = 0.0
        bias[:, 1:4] = torch.tensor([0.0, 0.0, front.height]) / model.delta_scale
        bias[:, 4:10] = se3.to_6d(rot) - torch.tensor([1.0, 0, 0, 1, 0, 0], dtype=rot.dtype)
        bias[:, 10:16] = -20.0  # scales at their floors
        bias[:, 16:] = 0.0
        last.bias[-1] = 30.0 if moves else -30.0
    return model.eval()


@pytest.mark.parametrize("moves", [True, False])
def test_fresh_middle_counts_the_same_event_for_model_and_simulator(moves: bool):
    row = fresh_middle(constant_model(moves), H_TIP, CONFIG, SceneConfig(), seed=0)
    assert row["pushes"] == 3 and row["sim_repeats"] == 2 and row["samples"] == 50
    assert row["topple_frac"] == (1.0 if moves else 0.0)
    assert row["upright_frac"] == (0.0 if moves else 1.0) and row["plausible_frac"] == 1.0
    assert row["mode_weights"]["lying"] == pytest.approx(1.0)
    assert row["move_prob"] == pytest.approx(1.0 if moves else 0.0, abs=1e-9)
    assert 0 <= row["sim_topple_freq"] <= 1 and row["sim_move_freq"] > 0
    assert row["sim_topple_freq"] + row["sim_upright_freq"] <= 1.0
    assert row["topple_gap"] == pytest.approx(row["topple_frac"] - row["sim_topple_freq"])
    assert np.isfinite(row["topple_gap_se"]) and row["topple_gap_se"] >= 0
    assert (
        fresh_middle(constant_model(moves), H_TIP, TrainConfig(fresh_pushes=0), SceneConfig()) == {}
    )
