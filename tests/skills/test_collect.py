"""The collector: SIGKILL + resume reliability, bit-for-bit replay, refusals, the CLI."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from skillplan.skills.data.collect import CollectSpec, collect
from skillplan.skills.data.dataset import (
    COLUMNS,
    MANIFEST,
    DatasetError,
    read_manifest,
    read_shard,
    verify_dataset,
)
from skillplan.skills.data.loader import load_dataset
from skillplan.skills.data.simulate import replay
from skillplan.skills.sim.scene import SceneConfig

# The collect command through the real entry point (ValueError -> exit code 2).
CLI = [
    sys.executable,
    "-c",
    "import skillplan.cli.collect; from skillplan.cli import main; main()",
    "collect",
]


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def snapshot(root: Path) -> dict[str, tuple[bytes, int]]:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(root.iterdir())}


def processes_naming(path: Path) -> list[int]:
    """PIDs whose command line mentions ``path``: the collector and its forked workers."""
    key = str(path).encode()
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if key in (proc / "cmdline").read_bytes():
                    found.append(int(proc.name))
            except OSError:
                continue
    return found


def stored_rows(root: Path, indices: list[int]) -> dict[str, np.ndarray]:
    manifest = read_manifest(root)
    shards = [read_shard(root, e, manifest["fingerprint"]) for e in manifest["shards"]]
    rows = {k: np.concatenate([s[k] for s in shards]) for k in COLUMNS}
    keep = np.isin(rows["push_index"], indices)
    return {k: v[keep] for k, v in rows.items()}


def finished_shards(out: Path) -> int:
    try:
        return len(json.loads((out / MANIFEST).read_text())["shards"])
    except (FileNotFoundError, json.JSONDecodeError):  # not written yet
        return 0


def kill_and_resume(out: Path, spec: CollectSpec, kills: int, seed: int):
    """Start the CLI collector, SIGKILL it ``kills`` times, then let it finish.

    Kill ``j`` waits until a random number of shards (increasing from kill to
    kill, at most three quarters of all) has been finished, then a random 0-20 ms
    more, so the kills fall at random points of the write cycle while the
    collection is under way.
    """
    rng = random.Random(seed)
    targets = sorted(rng.sample(range(1, 3 * spec.num_shards // 4), kills))
    args = ["--out", str(out), "--pushes", str(spec.pushes), "--shard-size", str(spec.shard_size)]
    args += ["--seed", str(spec.seed), "--workers", "2", "--no-progress"]
    interrupted, finished = 0, []
    for attempt, target in enumerate(targets):
        proc = subprocess.Popen(
            [*CLI, *args, *(["--resume"] if attempt else [])],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        while finished_shards(out) < target and proc.poll() is None:
            time.sleep(0.005)
        time.sleep(rng.uniform(0.0, 0.02))
        proc.send_signal(signal.SIGKILL)
        interrupted += proc.wait() == -signal.SIGKILL
        deadline = time.monotonic() + 10
        while processes_naming(out) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not processes_naming(out), "workers outlived their killed parent"
        manifest = read_manifest(out)  # whatever was left is consistent
        for entry in manifest["shards"]:
            read_shard(out, entry, manifest["fingerprint"])
        finished.append(len(manifest["shards"]))
    assert finished == sorted(finished)  # a resumed run never loses finished shards
    partial = sum(0 < n < spec.num_shards for n in finished)
    report_path = out.parent / f"{out.name}-report.json"
    done = cli(*args, "--resume", "--json", str(report_path))
    assert done.returncode == 0, done.stderr
    return interrupted, partial, json.loads(report_path.read_text())


def check_against_reference(out: Path, reference: Path, spec: CollectSpec, replayed: list[int]):
    assert verify_dataset(out) == {
        "rows": spec.pushes * (1 + spec.noops),
        "shards": spec.num_shards,
        "pushes": spec.pushes,
    }
    # nothing lost, nothing duplicated: the manifest (shard list, row counts, sha256)
    # is byte-identical to that of an uninterrupted run
    assert (out / MANIFEST).read_bytes() == (reference / MANIFEST).read_bytes()
    # replaying the recorded seeds reproduces the stored rows bit for bit
    again, stored = replay(out, replayed), stored_rows(out, replayed)
    for key in COLUMNS:
        assert np.array_equal(again[key], stored[key]), key


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")
def test_sigkill_at_random_moments_then_resume_loses_and_duplicates_nothing(tmp_path: Path):
    spec = CollectSpec(pushes=240, seed=11, shard_size=8)
    reference = tmp_path / "reference"
    collect(reference, spec, workers=1)
    out = tmp_path / "killed"
    interrupted, partial, report = kill_and_resume(out, spec, kills=3, seed=0)
    assert interrupted == partial == 3  # every kill landed mid-collection
    assert 0 < report["computed_pushes"] < spec.pushes  # the last run resumed a partial dataset
    assert report["rows"] == 240 * 6 and report["shards"] == 30
    check_against_reference(out, reference, spec, replayed=[0, 17, 100, 239])


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")
def test_sigkill_many_times_at_scale(tmp_path: Path):
    spec = CollectSpec(pushes=3000, seed=12)
    reference = tmp_path / "reference"
    ref_report = collect(reference, spec, workers=2)
    out = tmp_path / "killed"
    interrupted, partial, report = kill_and_resume(out, spec, kills=8, seed=1)
    print(
        f"\n{interrupted} kills, {partial} left a partial dataset; "
        f"reference {ref_report['pushes_per_s']:.0f} pushes/s"
    )
    assert interrupted == partial == 8
    assert report["rows"] == 3000 * 6
    replayed = sorted(random.Random(2).sample(range(3000), 40))
    check_against_reference(out, reference, spec, replayed)


def test_shard_written_but_not_in_manifest_is_adopted(tmp_path: Path):
    spec = CollectSpec(pushes=12, seed=3, shard_size=4)
    out = tmp_path / "ds"
    collect(out, spec, workers=1)
    complete = (out / MANIFEST).read_bytes()
    # as if killed between a shard's rename and the manifest's: drop its entry
    manifest = json.loads(complete)
    manifest["shards"] = [e for e in manifest["shards"] if e["index"] != 1]
    manifest["complete"] = False
    (out / MANIFEST).write_text(json.dumps(manifest))
    (out / ".shard-00002.npz.x1y2.tmp").write_bytes(b"half a shard")  # an interrupted write
    report = collect(out, spec, workers=1, resume=True)
    assert report["computed_pushes"] == 0 and report["resumed_shards"] == 3
    assert (out / MANIFEST).read_bytes() == complete
    assert not (out / ".shard-00002.npz.x1y2.tmp").exists()


def test_deleted_shard_is_recomputed_identically(tmp_path: Path):
    spec = CollectSpec(pushes=12, seed=3, shard_size=4)
    out = tmp_path / "ds"
    collect(out, spec, workers=1)
    before = (out / "shard-00001.npz").read_bytes()
    (out / "shard-00001.npz").unlink()
    report = collect(out, spec, workers=2, resume=True)
    assert report["computed_pushes"] == 4
    assert (out / "shard-00001.npz").read_bytes() == before


def test_foreign_directories_are_refused_untouched(tmp_path: Path):
    out = tmp_path / "ds"
    collect(out, CollectSpec(pushes=4, seed=1, shard_size=4), workers=1)
    before = snapshot(out)
    with pytest.raises(DatasetError, match=r"holds a different dataset .*seed 1 there, 2 here"):
        collect(out, CollectSpec(pushes=4, seed=2, shard_size=4), workers=1, resume=True)
    kuka = CollectSpec(pushes=4, seed=1, shard_size=4, scene=SceneConfig(pusher="kuka"))
    with pytest.raises(DatasetError, match=r"scene\.pusher 'ee' there, 'kuka' here"):
        collect(out, kuka, workers=1, resume=True)
    with pytest.raises(DatasetError, match="already holds this dataset"):
        collect(out, CollectSpec(pushes=4, seed=1, shard_size=4), workers=1)
    assert snapshot(out) == before
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("not a dataset")
    with pytest.raises(DatasetError, match=r"holds no manifest\.json"):
        collect(notes, CollectSpec(pushes=4), workers=1)
    assert sorted(p.name for p in notes.iterdir()) == ["todo.txt"]


def test_bad_input_raises_value_error():
    with pytest.raises(ValueError, match="pushes must be a positive integer"):
        CollectSpec(pushes=0)
    with pytest.raises(ValueError, match="noops"):
        CollectSpec(pushes=3, noops=-1)
    with pytest.raises(ValueError, match="unknown pusher"):
        CollectSpec(pushes=3, scene=SceneConfig(pusher="gripper"))
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        collect("unused", CollectSpec(pushes=3), workers=0)


def run_main(monkeypatch: pytest.MonkeyPatch, *args: str) -> int:
    """``skillplan collect ARGS`` in this process, through the entry point's error handling."""
    import skillplan.cli.collect  # noqa: F401  (registers the command)
    from skillplan.cli import main

    monkeypatch.setattr(sys, "argv", ["skillplan", "collect", *args])
    with pytest.raises(SystemExit) as exit_info:
        main()
    return int(exit_info.value.code or 0)


def test_cli_bad_input_exit_code_2_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
):
    existing = tmp_path / "existing"
    collect(existing, CollectSpec(pushes=3, shard_size=3), workers=1)
    corrupt = tmp_path / "corrupt"
    shutil.copytree(existing, corrupt)
    (corrupt / "shard-00000.npz").write_bytes(b"garbage")
    cases = {
        "unknown pusher": ["--out", str(tmp_path / "a"), "--pushes", "3", "--pusher", "ur5"],
        "pushes must be a positive integer": ["--out", str(tmp_path / "b"), "--pushes", "0"],
        "focus must lie in [0, 1]": [
            "--out", str(tmp_path / "c"), "--pushes", "3", "--focus", "1.5",
        ],
        "holds a different dataset": [
            "--out", str(existing), "--pushes", "3", "--shard-size", "3", "--seed", "9",
        ],
        "shard-00000.npz is not a readable .npz file": [
            "--out", str(corrupt), "--pushes", "3", "--shard-size", "3", "--resume",
        ],
    }  # fmt: skip
    untouched = snapshot(existing), snapshot(corrupt)
    for message, args in cases.items():
        capsys.readouterr()
        assert run_main(monkeypatch, *args) == 2, message
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], lines
    assert (snapshot(existing), snapshot(corrupt)) == untouched
    assert not any((tmp_path / name).exists() for name in "abc")
    # the real entry point in a fresh interpreter: one line, exit code 2
    result = cli(*cases["unknown pusher"])
    assert result.returncode == 2 and result.stderr.strip().count("\n") == 0, result.stderr


def test_cli_end_to_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
):
    out, report = tmp_path / "ds", tmp_path / "report.json"
    args = ["--out", str(out), "--pushes", "6", "--shard-size", "3", "--workers", "2"]
    result = cli(*args, "--seed", "4", "--json", str(report), "--no-progress")
    assert result.returncode == 0, result.stderr
    data = json.loads(report.read_text())
    assert result.stdout.splitlines() == [  # the summary; the full report went to --json
        f"collect: 6 pushes (36 rows, 2 shard(s)) in {out}",
        f"6 simulated at {data['pushes_per_s']:.1f} pushes/s on 2 worker(s) (local), "
        "pusher ee, seed 4",
    ]
    assert {"pushes", "pushes_per_s", "workers", "shards", "seed"} <= set(data)
    assert data["pushes"] == 6 and data["workers"] == 2 and data["shards"] == 2
    assert data["seed"] == 4 and data["pushes_per_s"] > 0
    assert len(load_dataset(out)) == 36
    capsys.readouterr()
    resume = ["--seed", "4", "--resume", "--no-progress", "--json", "-"]  # -: report on stdout
    assert run_main(monkeypatch, *args, *resume) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["computed_pushes"] == 0  # complete: verified
    assert again["rows"] == data["rows"] and again["fingerprint"] == data["fingerprint"]
    assert run_main(monkeypatch, "--help") == 0
    help_text = capsys.readouterr().out
    assert "--resume" in help_text and "skillplan collect --out" in help_text


def test_kuka_collection_runs(tmp_path: Path):
    spec = CollectSpec(pushes=6, seed=2, shard_size=3, scene=SceneConfig(pusher="kuka"))
    report = collect(tmp_path / "kuka", spec, workers=2)
    assert report["rows"] == 36 and report["pusher"] == "kuka"
    assert report["tracking_error_p99"] < 0.05
    assert os.path.exists(tmp_path / "kuka" / MANIFEST)
