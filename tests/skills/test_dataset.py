"""Dataset format: round trip, split, corruption and foreign-shard detection."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from skillplan.skills.data.collect import CollectSpec, collect
from skillplan.skills.data.dataset import (
    COLUMNS,
    MANIFEST,
    DatasetError,
    manifest_digest,
    read_manifest,
    read_shard,
    shard_split,
    verify_dataset,
)
from skillplan.skills.data.loader import load_dataset

DATA = Path(__file__).resolve().parents[2] / "data"
SPEC = CollectSpec(pushes=24, seed=5, shard_size=4)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "push"
    collect(out, SPEC, workers=1)
    return out


@pytest.fixture
def copy(dataset: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(dataset, tmp_path / "copy"))


def raw_rows(root: Path) -> dict[str, np.ndarray]:
    manifest = read_manifest(root)
    shards = [read_shard(root, e, manifest["fingerprint"]) for e in manifest["shards"]]
    return {k: np.concatenate([s[k] for s in shards]) for k in COLUMNS}


def test_round_trip_to_torch(dataset: Path):
    data = load_dataset(dataset, dtype=torch.float64)
    rows = raw_rows(dataset)
    assert len(data) == SPEC.pushes * (1 + SPEC.noops) == len(rows["push_index"])
    np.testing.assert_array_equal(data.initial_pose.numpy(), rows["initial_pose"])
    np.testing.assert_array_equal(data.final_pose.numpy(), rows["final_pose"])
    np.testing.assert_array_equal(data.push_start.numpy(), rows["push_start"])
    np.testing.assert_array_equal(data.push_end.numpy(), rows["push_end"])
    assert data.push.shape == (len(data), 14) and data.initial_pose.dtype == torch.float64
    assert load_dataset(dataset).final_pose.dtype == torch.float32
    # every push index once as a simulated row and five times as a no-op
    assert torch.equal(torch.bincount(data.push_index), torch.full((SPEC.pushes,), 6))
    noop = data.noop
    assert int(noop.sum()) == SPEC.pushes * SPEC.noops
    assert torch.equal(data.final_pose[noop], data.initial_pose[noop])
    assert torch.equal(data.variant == 0, ~noop)
    q = data.initial_pose[:, 3:]
    torch.testing.assert_close(q.norm(dim=1), torch.ones(len(data), dtype=torch.float64))
    nominal = load_dataset(dataset, include_noops=False)
    assert len(nominal) == SPEC.pushes and not bool(nominal.noop.any())


def test_split_is_by_shard_and_disjoint(dataset: Path):
    train, val = load_dataset(dataset, "train"), load_dataset(dataset, "val")
    assert len(train) + len(val) == len(load_dataset(dataset))
    assert set(train.push_index.tolist()).isdisjoint(val.push_index.tolist())
    # 6 shards (< val_every): the last one is the validation shard
    assert sorted(set(val.push_index.tolist())) == list(range(20, 24))
    assert [shard_split(k, 50, 10) for k in (0, 9, 19, 49)] == ["train", "val", "val", "val"]
    with pytest.raises(ValueError, match="unknown split"):
        load_dataset(dataset, "test")


def test_manifest_records_identity_and_checksums(dataset: Path):
    manifest = read_manifest(dataset)
    assert manifest["schema_version"] == 1 and manifest["complete"]
    assert manifest["seed"] == 5 and manifest["rows"] == 144
    assert manifest["sim"]["time_step"] == pytest.approx(1 / 120)
    assert manifest["scene"]["pusher"] == "ee"
    assert len(manifest["shards"]) == manifest["num_shards"] == 6
    assert all(len(e["sha256"]) == 64 and e["rows"] == 24 for e in manifest["shards"])
    assert len(manifest_digest(dataset)) == 64
    assert verify_dataset(dataset) == {"rows": 144, "shards": 6, "pushes": 24}


def test_flipped_byte_is_reported_by_shard_name(copy: Path):
    shard = copy / "shard-00002.npz"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0x01
    shard.write_bytes(bytes(data))
    for check in (verify_dataset, load_dataset):
        with pytest.raises(DatasetError, match=r"shard-00002\.npz is corrupt"):
            check(copy)
    before = shard.read_bytes()
    with pytest.raises(DatasetError, match=r"shard-00002\.npz"):
        collect(copy, SPEC, workers=1, resume=True)
    assert shard.read_bytes() == before  # reported, not overwritten


def test_truncated_missing_and_foreign_shards(copy: Path, tmp_path: Path):
    (copy / "shard-00001.npz").write_bytes((copy / "shard-00001.npz").read_bytes()[:100])
    with pytest.raises(DatasetError, match=r"shard-00001\.npz"):
        load_dataset(copy, verify=False)
    (copy / "shard-00001.npz").unlink()
    with pytest.raises(DatasetError, match=r"shard shard-00001\.npz cannot be read"):
        load_dataset(copy)
    # a shard from another dataset, with its checksum check skipped, is still caught
    other = tmp_path / "other"
    collect(other, CollectSpec(pushes=4, seed=6, shard_size=4), workers=1)
    shutil.copy(other / "shard-00000.npz", copy / "shard-00000.npz")
    with pytest.raises(DatasetError, match=r"shard-00000\.npz belongs to a different dataset"):
        load_dataset(copy, verify=False)


def test_corrupt_or_foreign_manifest(copy: Path):
    (copy / MANIFEST).write_text("{not json")
    with pytest.raises(DatasetError, match=r"manifest\.json is corrupt"):
        load_dataset(copy)
    (copy / MANIFEST).write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(DatasetError, match="not a skillplan-push-dataset manifest"):
        load_dataset(copy)


def test_pickled_shard_is_refused(copy: Path):
    manifest = read_manifest(copy)
    entry = manifest["shards"][0]
    cols = read_shard(copy, entry, manifest["fingerprint"])
    cols["seed"] = np.array([object()] * len(cols["seed"]), dtype=object)
    np.savez(copy / entry["name"], _fingerprint=np.array(manifest["fingerprint"]), **cols)
    with pytest.raises(DatasetError, match=r"shard-00000\.npz is not a readable \.npz"):
        read_shard(copy, entry, manifest["fingerprint"], verify=False)


def test_shipped_sample_dataset_is_current_and_valid():
    sample = DATA / "push-sample"
    manifest = read_manifest(sample)
    spec = CollectSpec(
        pushes=manifest["pushes"],
        seed=manifest["seed"],
        noops=manifest["noops_per_push"],
        shard_size=manifest["shard_size"],
    )
    from skillplan.skills.data.collect import fingerprint

    assert manifest["fingerprint"] == fingerprint(spec), "regenerate data/push-sample"
    assert verify_dataset(sample)["rows"] == manifest["rows"]
    data = load_dataset(sample)
    assert len(load_dataset(sample, "val")) > 0
    assert set(data.initial_resting.tolist()) == {0, 1, 2}


def test_rerun_recording_of_pushes(dataset: Path, tmp_path: Path):
    from skillplan.skills.data.record import record_pushes
    from tests.test_viz import read_rrd

    out = record_pushes(tmp_path / "pushes.rrd", dataset, count=5)
    entities = read_rrd(out)["entities"]
    assert {"/world/counter", "/world/bottle/initial", "/world/push", "/world/noops"} <= set(
        entities
    )
    assert entities["/world/push"]["step"] == [0, 1, 2, 3, 4]
    rows = raw_rows(dataset)
    nominal = (rows["push_index"] == 3) & ~rows["noop"]
    logged = entities["/world/bottle/final"]["Transform3D:translation"][3][0]  # step 3
    np.testing.assert_allclose(logged, rows["final_pose"][nominal][0, :3], atol=1e-6)


def test_noop_rows_never_touch_the_bottle_in_pybullet(dataset: Path):
    from skillplan.skills.objects.geometry import ObjectGeometry
    from skillplan.skills.objects.poses import quat_to_matrix
    from skillplan.skills.sim.bullet import pb

    g = ObjectGeometry.load()
    rows = raw_rows(dataset)
    c = pb.connect(pb.DIRECT)
    hull = pb.createCollisionShape(
        pb.GEOM_MESH, vertices=(g.hull_vertices - g.center_mass).tolist(), physicsClientId=c
    )
    bottle = pb.createMultiBody(0.0, hull, physicsClientId=c)
    sphere = pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.01, physicsClientId=c)
    ball = pb.createMultiBody(0.0, sphere, physicsClientId=c)
    closest = []
    for r in np.flatnonzero(rows["noop"]):
        pose = rows["initial_pose"][r]
        rot = quat_to_matrix(pose[3:])
        com = pose[:3] + rot @ g.center_mass
        pb.resetBasePositionAndOrientation(bottle, com, pose[3:], physicsClientId=c)
        a, b = (pose[:3] + rot @ rows[k][r, :3] for k in ("push_start", "push_end"))
        gaps = []
        for t in np.linspace(0.0, 1.0, 50):
            p = a + t * (b - a)
            pb.resetBasePositionAndOrientation(ball, p, (0, 0, 0, 1), physicsClientId=c)
            pts = pb.getClosestPoints(bottle, ball, 0.05, physicsClientId=c)
            gaps.append(min((pt[8] for pt in pts), default=0.05))
        closest.append(min(gaps))
    pb.disconnect(physicsClientId=c)
    assert min(closest) > 0.0  # the swept pusher of every no-op misses the bottle
    assert np.mean(np.array(closest) < 0.03) > 0.3  # ... many of them narrowly
