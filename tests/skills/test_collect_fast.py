"""The collector's fast no-op sampler against the plain one: the same rows, bit for bit."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from skillplan.skills.data.collect import CollectSpec, collect
from skillplan.skills.data.simulate import simulate_pushes
from skillplan.skills.objects.files import load_object
from skillplan.skills.sim.noop import sample_noops, sample_noops_fast
from skillplan.skills.sim.sampling import PushSampling, push_seed, sample_push
from skillplan.skills.sim.scene import PushScene, SceneConfig

SCENES = {
    "bottle": SceneConfig(),
    "carton, focused, wider pusher": SceneConfig(
        object=load_object("carton"),
        sampling=PushSampling(focus=0.5),
        pusher_radius=0.02,
    ),
}


@pytest.mark.parametrize("name", SCENES)
def test_fast_noops_are_the_plain_noops_bit_for_bit(name):
    config = SCENES[name]
    with PushScene(config) as scene:
        s, r = config.sampling, config.pusher_radius
        for i in range(400):
            sample = sample_push(push_seed(7, i), scene.geometry, s, r)
            for count in (1, 5, 8):
                plain = sample_noops(sample, count, scene.geometry, s, scene.swept, r)
                fast = sample_noops_fast(sample, count, scene.geometry, s, scene.swept, r)
                assert len(fast) == len(plain) == count
                for a, b in zip(plain, fast, strict=True):
                    assert a.start.tobytes() == b.start.tobytes()
                    assert a.end.tobytes() == b.end.tobytes()
                    assert a.quaternion.tobytes() == b.quaternion.tobytes()
                    assert a.height == b.height


def test_fast_noops_give_up_as_the_plain_ones():
    with PushScene(SceneConfig()) as scene:
        config = scene.config
        sample = sample_push(push_seed(0, 3), scene.geometry, config.sampling, 0.01)
        args = (sample, 5, scene.geometry, config.sampling, scene.swept, 0.01)
        for draw in (sample_noops, sample_noops_fast):
            with pytest.raises(RuntimeError, match="found only"):
                draw(*args, max_tries=2)


def test_fast_rows_and_datasets_are_the_plain_ones(tmp_path: Path):
    with PushScene(SceneConfig()) as scene:
        seeds = [push_seed(1, i) for i in range(12)]
        rows = [simulate_pushes(scene, range(12), seeds, 5, fast=f) for f in (True, False)]
    assert all(rows[0][k].tobytes() == rows[1][k].tobytes() for k in rows[0])
    spec = CollectSpec(pushes=12, seed=1, shard_size=5)
    digests = []
    for fast in (True, False):
        out = tmp_path / f"fast-{fast}"
        collect(out, spec, workers=1, fast=fast)
        digests.append({p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir()})
    assert digests[0] == digests[1]
