"""The Ray backend on a local 2-CPU cluster: shards bit-identical to the local backend's,
resume across backends, a worker SIGKILLed mid-shard costs nothing, sweeps fan out."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'skillplan[ray]')")

import skillplan.cli.reproduce  # noqa: E402, F401 - registers the command on the app
from skillplan.backend import check_backend, ray_runtime  # noqa: E402
from skillplan.cli import app  # noqa: E402
from skillplan.skills.data.collect import CollectSpec, collect  # noqa: E402
from skillplan.skills.data.dataset import MANIFEST, read_manifest  # noqa: E402


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    """One local Ray runtime with 2 CPUs for the module (its HOME files in a temp dir)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("HOME", str(tmp_path_factory.mktemp("ray-home")))
        with ray_runtime(workers=2) as cpus:
            yield cpus


def digests(root: Path) -> dict[str, str]:
    """sha256 of every file of a dataset directory."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.iterdir())}


def _parent(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat.rsplit(")", 1)[1].split()[1])


def descendants_titled(title: bytes) -> list[int]:
    """PIDs of this process's descendants whose process title starts with ``title``."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if not (proc / "cmdline").read_bytes().startswith(title):
                continue
            pid = int(proc.name)
            while pid > 1 and pid != os.getpid():
                pid = _parent(pid)
        except (OSError, ValueError):
            continue
        if pid == os.getpid():
            found.append(int(proc.name))
    return found


def test_same_seed_gives_identical_shards_and_resume_crosses_backends(cluster: int, tmp_path: Path):
    spec = CollectSpec(pushes=40, seed=7, shard_size=10)
    local, distributed = tmp_path / "local", tmp_path / "ray"
    collect(local, spec, workers=2)
    report = collect(distributed, spec, backend="ray")
    assert report["backend"] == "ray" and report["workers"] == cluster == 2
    assert digests(distributed) == digests(local)  # every shard and the manifest
    assert len(digests(local)) == 1 + spec.num_shards
    # begun on one backend, finished on the other: the same bytes
    for first, then in (("ray", "local"), ("local", "ray")):
        out = tmp_path / f"partial-{first}"
        collect(out, spec, backend=first, **({"workers": 1} if first == "local" else {}))
        for name in ("shard-00001.npz", "shard-00003.npz"):
            (out / name).unlink()
        resumed = collect(out, spec, backend=then, resume=True)
        assert resumed["resumed_shards"] == 2 and resumed["computed_pushes"] == 20
        assert digests(out) == digests(local)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_worker_killed_mid_shard_still_gives_the_identical_dataset(cluster: int, tmp_path: Path):
    spec = CollectSpec(pushes=60, seed=8, shard_size=10)
    reference = tmp_path / "reference"
    collect(reference, spec, workers=1)
    killed: list[int] = []
    stop = threading.Event()

    def kill_first_busy_worker() -> None:  # a worker process while it runs a shard
        while not stop.is_set() and not killed:
            for pid in descendants_titled(b"ray::simulate_job"):
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                break
            time.sleep(0.005)

    killer = threading.Thread(target=kill_first_busy_worker)
    killer.start()
    try:
        report = collect(tmp_path / "ray", spec, backend="ray")
    finally:
        stop.set()
        killer.join()
    assert len(killed) == 1, "no worker was seen running a shard"
    assert report["shards"] == spec.num_shards and report["rows"] == 60 * 6
    assert digests(tmp_path / "ray") == digests(reference)
    assert read_manifest(tmp_path / "ray")["complete"]


def test_bad_backend_arguments_are_refused_before_anything_is_written(tmp_path: Path):
    out = tmp_path / "ds"
    spec = CollectSpec(pushes=2, shard_size=2)
    cases = {
        "unknown backend 'dask'": {"backend": "dask"},
        "use it with --backend ray": {"address": "localhost:6379"},
        "no Ray head node answers": {"backend": "ray", "address": "127.0.0.1:1"},
        "expected host:port or auto": {"backend": "ray", "address": "nowhere"},
        "a cluster at --address has its own": {
            "backend": "ray",
            "address": "127.0.0.1:1",
            "workers": 2,
        },
    }
    for message, kwargs in cases.items():
        with pytest.raises(ValueError, match=message):
            collect(out, spec, **kwargs)  # type: ignore[arg-type]
    assert not out.exists() and not (tmp_path / MANIFEST).exists()
    assert check_backend("ray") == "ray"
    from skillplan.skills.plan.solve import solve

    with pytest.raises(ValueError, match=r"--replan\) run with --backend local only"):
        solve(execute=2, replan=True, backend="ray")
    for args in (["plan", "intercept", "--seeds", "2", "--backend", "dask"],
                 ["reproduce", "--quick", "--address", "localhost:1"],
                 ["solve", "--execute", "2", "--replan", "--backend", "ray"]):  # fmt: skip
        done = subprocess.run(
            [sys.executable, "-m", "skillplan.cli", *args], capture_output=True, text=True
        )
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr


def reproduce_table(*args: str) -> str:
    """The table ``skillplan reproduce ARGS`` prints (without its wall-time footer)."""
    result = CliRunner().invoke(app, ["reproduce", "--no-progress", *args])
    table, _, footer = result.stdout.rpartition("\n\n")
    assert result.exit_code == 0 and "runs, seed" in footer, result.output
    return table


def test_reproduce_on_ray_prints_the_local_table(cluster: int):
    subset = ["--quick", "--only", "dubins/uniform", "--only", "ball/kl", "--only", "e3"]
    local = reproduce_table(*subset, "--seed", "3")
    assert reproduce_table(*subset, "--seed", "3", "--backend", "ray") == local
    assert "| dubins |" in local and "| ball |" in local and local.count("| e3 |") == 4


@pytest.mark.slow
def test_quick_reproduction_on_ray_prints_the_local_table(tmp_path: Path):
    """The whole ``reproduce --quick``, as two CLI processes (the second starts Ray)."""

    def table(*args: str) -> str:
        cmd = [sys.executable, "-m", "skillplan.cli", "reproduce", "--quick", "--no-progress"]
        done = subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=1800)
        assert done.returncode == 0, done.stderr
        return done.stdout.rpartition("\n\n")[0]

    assert table("--backend", "ray", "--workers", "2") == table()


def without_timings(value: object) -> object:
    """A report without its wall-clock figures (``*time*``, ``*per_s``), which vary."""
    if isinstance(value, dict):
        return {
            k: without_timings(v)
            for k, v in value.items()
            if "time" not in k and not k.endswith("per_s")
        }
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def test_studies_on_ray_give_the_local_results(cluster: int):
    """Seeds of the intercept study, poses x trials of the arm study, solve executions."""
    from skillplan.skills.plan.planner import PlannerConfig
    from skillplan.skills.plan.solve import DEFAULT_MODEL, solve
    from skillplan.tasks import arm, intercept

    config = intercept.Config.reduced()
    local = intercept.study(config, range(4, 7))
    assert local["seeds"] == [4, 5, 6] and len(local["runs"]) == 3
    assert without_timings(intercept.study(config, range(4, 7), backend="ray")) == (
        without_timings(local)
    )
    tiny = arm.Config.reduced()
    tiny = arm.Config(object_poses=2, trials=2, goal_samples=20, planner=tiny.planner, ik=tiny.ik)
    local = arm.run(tiny, seed=3)
    assert len(local["poses"]) == 2
    assert without_timings(arm.run(tiny, seed=3, backend="ray")) == without_timings(local)
    planner = PlannerConfig.reduced(1)
    local = solve("cabinet-tall", DEFAULT_MODEL, planner, execute=7, seed=2)
    distributed = solve("cabinet-tall", DEFAULT_MODEL, planner, execute=7, seed=2, backend="ray")
    assert local["executions"] == 7 and without_timings(distributed) == without_timings(local)


def test_cli_collect_on_ray_then_resume_locally(tmp_path: Path):
    """The command end to end: its own local Ray runtime, then the local backend verifies."""
    local, distributed = tmp_path / "local", tmp_path / "ray"
    args = ["collect", "--pushes", "10", "--shard-size", "5", "--seed", "3", "--no-progress"]
    for out, extra in ((local, ["--workers", "1"]), (distributed, ["--backend", "ray"])):
        done = subprocess.run(
            [sys.executable, "-m", "skillplan.cli", *args, "--out", str(out), *extra],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr
    assert digests(distributed) == digests(local)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "skillplan.cli",
            *args,
            "--out",
            str(distributed),
            *("--resume", "--json", "-"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert '"computed_pushes": 0' in done.stdout and digests(distributed) == digests(local)
