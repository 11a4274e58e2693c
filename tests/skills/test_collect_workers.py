"""Local backend: a worker process killed mid-shard (SIGKILL, as the OOM killer does) is
replaced and its shard redone; workers that keep dying end collect with one line."""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import os
import signal
import sys
from pathlib import Path

import pytest

import skillplan.skills.data.simulate as simulate
from skillplan.backend import MAX_RETRIES, WorkerLostError
from skillplan.skills.data.collect import CollectSpec, collect
from skillplan.skills.data.dataset import read_manifest, read_shard

pytestmark = pytest.mark.skipif(
    "fork" not in mp.get_all_start_methods(), reason="the dying workers are set up by fork"
)


def digests(root: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.iterdir())}


def dying_simulation(marker_dir: Path, deaths: int):
    """``simulate_pushes`` whose worker SIGKILLs itself mid-shard, ``deaths`` times in all
    (a marker file per death, created atomically: each death happens exactly once)."""
    real = simulate.simulate_pushes

    def simulate_pushes(scene, indices, seeds, noops, *rest):
        rows = real(scene, indices[:1], seeds[:1], noops, *rest)  # part of the shard done
        for death in range(deaths):
            try:
                os.close(os.open(marker_dir / f"death-{death}", os.O_CREAT | os.O_EXCL))
            except FileExistsError:
                continue
            os.kill(os.getpid(), signal.SIGKILL)
        del rows
        return real(scene, indices, seeds, noops, *rest)

    return simulate_pushes


def test_killed_worker_shard_is_redone_on_a_new_worker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    spec = CollectSpec(pushes=24, seed=9, shard_size=4)
    collect(tmp_path / "reference", spec, workers=1)
    monkeypatch.setattr(simulate, "simulate_pushes", dying_simulation(tmp_path, MAX_RETRIES))
    report = collect(tmp_path / "ds", spec, workers=2)
    assert sorted(p.name for p in tmp_path.glob("death-*")) == [
        f"death-{d}" for d in range(MAX_RETRIES)
    ]
    assert report["rows"] == 24 * 6 and report["shards"] == spec.num_shards
    assert digests(tmp_path / "ds") == digests(tmp_path / "reference")


def test_workers_that_keep_dying_end_collect_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
):
    import skillplan.cli.collect  # noqa: F401  (registers the command)
    from skillplan.cli import main

    deaths = 100  # more than the retries allow
    monkeypatch.setattr(simulate, "simulate_pushes", dying_simulation(tmp_path, deaths))
    spec = CollectSpec(pushes=8, shard_size=4)
    with pytest.raises(WorkerLostError, match=r"died 4 times .* rerun with --resume"):
        collect(tmp_path / "api", spec, workers=2)
    out = tmp_path / "cli"
    args = ["collect", "--out", str(out), "--pushes", "8", "--shard-size", "4", "--workers", "2"]
    monkeypatch.setattr(sys, "argv", ["skillplan", *args, "--no-progress"])
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main()
    assert exit_info.value.code == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "workers died" in lines[0] and "Traceback" not in captured.err
    manifest = read_manifest(out)  # what was left is a consistent, resumable dataset
    for entry in manifest["shards"]:
        read_shard(out, entry, manifest["fingerprint"])
    assert not manifest["complete"]
