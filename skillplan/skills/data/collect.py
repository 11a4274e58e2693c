"""The parallel push collector behind ``skillplan collect`` (App. E.2 and E.4).

Work is split into shards of ``shard_size`` pushes; shard ``k`` always holds
pushes ``[k S, (k + 1) S)`` and push ``i`` is drawn from ``push_seed(seed, i)``,
so the content of every shard is fixed by the dataset's identity alone. Worker
processes (:func:`~skillplan.skills.data.simulate.run_jobs`: one PyBullet ``DIRECT``
client each, reused for all their pushes; local processes or Ray tasks) simulate
whole shards and return their rows; the parent writes each finished shard
atomically and then rewrites the manifest atomically. A collection killed at any
moment (even ``SIGKILL``) therefore leaves finished shards that are either
listed in the manifest or, if the kill fell between the two renames, recognised
on ``--resume`` by the fingerprint and index stored inside them; ``--resume``
recomputes only the missing shards, so nothing finished is lost and nothing is
duplicated.

A directory that holds a different dataset (another seed, scene, sim setting,
size...), or anything that is not a dataset, is refused before anything is
written to it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import platform
import statistics
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skillplan import __version__
from skillplan._checks import check_positive_int
from skillplan.backend import ray_runtime
from skillplan.io import atomic_write_json
from skillplan.skills.data.collect_spec import CollectSpec, check_collect_options
from skillplan.skills.data.dataset import (
    COLUMNS,
    FORMAT,
    MANIFEST,
    OBJECT_FILE,
    OBJECT_MESH,
    SCHEMA_VERSION,
    DatasetError,
    load_columns,
    read_manifest,
    read_shard,
    shard_name,
    shard_split,
    stale_temp_files,
    verify_dataset,
    write_shard,
)
from skillplan.skills.data.simulate import run_bare, run_jobs
from skillplan.skills.objects.files import load_mesh, write_exact_obj, write_object_toml
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.sim.sampling import push_seed
from skillplan.skills.sim.scene import SceneConfig

__all__ = ["CollectSpec", "benchmark", "benchmark_backends", "collect", "fingerprint"]


def fingerprint(spec: CollectSpec) -> str:
    """sha256 of the spec's canonical-JSON identity: equal iff the datasets are equal."""
    return hashlib.sha256(json.dumps(spec.identity(), sort_keys=True).encode()).hexdigest()


# -- the output directory --------------------------------------------------------------
def _differences(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    """Human-readable differences between two identities (``a`` here, ``b`` on disk)."""
    a, b = json.loads(json.dumps(a)), json.loads(json.dumps(b))
    out = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += _differences(x, y, f"{prefix}{key}.")
        elif x != y:
            out.append(f"{prefix}{key} {y!r} there, {x!r} here")
    return out


def _existing_shards(root: Path, spec: CollectSpec, fp: str, resume: bool) -> dict[int, dict]:
    """Validated finished shards already in ``root`` (refusing foreign or corrupt content).

    Reads only; nothing in ``root`` is modified here.
    """
    if root.exists() and not root.is_dir():
        raise DatasetError(f"--out {root} exists and is not a directory")
    if not root.exists():
        return {}
    if not (root / MANIFEST).exists():
        stale = set(stale_temp_files(root))
        other = sorted(p.name for p in root.iterdir() if p not in stale)
        if other:
            raise DatasetError(
                f"{root} is not empty and holds no {MANIFEST} (found {', '.join(other[:3])}); "
                "refusing to write into it"
            )
        return {}
    manifest = read_manifest(root)
    if manifest.get("fingerprint") != fp:
        diff = _differences(spec.identity(), manifest.get("identity", {}))
        raise DatasetError(
            f"{root} holds a different dataset ({'; '.join(diff[:3]) or 'fingerprint differs'}); "
            "choose another --out"
        )
    done = {e["index"]: e for e in manifest["shards"]}
    if not resume:
        raise DatasetError(
            f"{root} already holds this dataset ({len(done)} of {spec.num_shards} shards); "
            "pass --resume to continue or verify it"
        )
    for index, entry in list(done.items()):
        if not (root / entry["name"]).exists():
            del done[index]  # deleted by the user: recompute it
            continue
        try:
            read_shard(root, entry, fp, verify=False)  # fingerprint, index, rows, zip CRCs
        except DatasetError as err:
            raise DatasetError(f"{err}; delete it and rerun with --resume to recompute it") from err
        # intact: a sha256 that differs is the manifest entry's fault, not the shard's
        entry["sha256"] = hashlib.sha256((root / entry["name"]).read_bytes()).hexdigest()
    for index in range(spec.num_shards):
        path = root / shard_name(index)
        if index not in done and path.exists():  # written, manifest not yet updated
            entry = {
                "name": path.name,
                "index": index,
                "rows": len(spec.shard_range(index)) * (1 + spec.noops),
            }
            read_shard(root, entry, fp, verify=False)
            entry["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
            done[index] = entry
    return done


def _manifest(spec: CollectSpec, fp: str, done: dict[int, dict]) -> dict[str, Any]:
    from skillplan.skills.sim.bullet import pb

    identity = spec.identity()
    shards = [
        {
            **done[k],
            "pushes": len(spec.shard_range(k)),
            "split": shard_split(k, spec.num_shards, spec.val_every),
        }
        for k in sorted(done)
    ]
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "fingerprint": fp,
        "identity": identity,
        "seed": spec.seed,
        "pushes": spec.pushes,
        "noops_per_push": spec.noops,
        "rows": spec.pushes * (1 + spec.noops),
        "shard_size": spec.shard_size,
        "num_shards": spec.num_shards,
        "scene": identity["scene"],
        "sim": identity["scene"]["sim"],
        "object": {
            **ObjectGeometry.load(spec.scene.object).identity(),
            "file": None if "bottle" in identity["scene"] else OBJECT_FILE,
        },
        **{k: identity[k] for k in ("bottle_mesh_sha256",) if k in identity},
        "columns": {
            n: {"dtype": d, "shape": list(s), "doc": doc} for n, (d, s, doc) in COLUMNS.items()
        },
        "split": {
            "val_every": spec.val_every,
            "rule": "shard k is val if k % val_every == val_every - 1 "
            "(the last shard if there are fewer than val_every shards, at least two)",
        },
        "environment": {
            "skillplan": __version__,
            "pybullet_api": pb.getAPIVersion(),
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
        "shards": shards,
        "complete": len(shards) == spec.num_shards,
    }


def _default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def collect(
    out: str | Path,
    spec: CollectSpec,
    *,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = False,
    backend: str = "local",
    address: str | None = None,
    fast: bool = True,
) -> dict[str, Any]:
    """Collect (or resume) a push dataset into ``out``; returns the JSON report.

    The backend changes where shards are simulated, never what they hold: the
    same spec gives byte-identical shards and manifest with either, and either
    resumes a dataset the other began. With ``ray`` the workers return each
    shard's rows and this process writes it (see :mod:`skillplan.backend`).

    Args:
        out: dataset directory (created if missing).
        spec: what to collect.
        workers: worker processes (default: the available cores; 1 runs in-process
            locally); with ``ray``, the CPUs of the local runtime started when
            ``address`` is ``None``.
        resume: continue a dataset already in ``out`` (or verify a complete one).
        progress: show a tqdm bar.
        backend: ``local`` (processes of this machine) or ``ray``.
        address: a running Ray cluster to join (``backend="ray"`` only).
        fast: the fast no-op sampler (``False``: the plain one, the same rows bit for
            bit; :func:`~skillplan.skills.data.simulate.simulate_pushes`).

    Returns:
        Report with ``pushes``, ``pushes_per_s`` (pushes simulated by this run per
        second of its wall time, after ``backend_start_s`` starting or joining Ray),
        ``workers`` (with Ray: the cluster's CPUs), ``backend``, ``shards``, ``seed``, ``rows``,
        ``computed_pushes``, ``resumed_shards``, outcome counts and the spec.

    Raises:
        DatasetError: ``out`` holds something else, or a corrupt shard (named).
        ValueError: bad arguments, or a Ray cluster that cannot be reached.
        WorkerLostError: a shard's worker died more than ``MAX_RETRIES`` times.
    """
    check_collect_options(backend, address, workers)
    root = Path(out)
    fp = fingerprint(spec)
    done = _existing_shards(root, spec, fp, resume)
    resumed = len(done)
    root.mkdir(parents=True, exist_ok=True)
    for stale in stale_temp_files(root):
        stale.unlink()
    if "bottle" not in spec.identity()["scene"]:  # the dataset keeps a copy of its object
        obj = spec.scene.object
        mesh = load_mesh(obj.mesh, watertight=False)
        write_exact_obj(mesh, root / OBJECT_MESH, f"the mesh of object {obj.name}")
        write_object_toml(obj, root / OBJECT_FILE, OBJECT_MESH)
    atomic_write_json(root / MANIFEST, _manifest(spec, fp, done))
    todo = [k for k in range(spec.num_shards) if k not in done]
    computed = sum(len(spec.shard_range(k)) for k in todo)
    start = time.perf_counter()
    with _workers(backend, workers, address, bool(todo)) as workers:
        started = time.perf_counter()
        _simulate_into(root, spec, fp, done, todo, workers, backend, progress, fast)
    elapsed = time.perf_counter() - started
    summary = verify_dataset(root)
    return {
        "pushes": spec.pushes,
        "pushes_per_s": computed / elapsed if computed else 0.0,
        "backend_start_s": started - start,
        "workers": workers,
        "backend": backend,
        "shards": summary["shards"],
        "rows": summary["rows"],
        "seed": spec.seed,
        "computed_pushes": computed,
        "resumed_shards": resumed,
        "collect_time_s": elapsed,
        "out": str(root),
        "pusher": spec.scene.pusher,
        "fingerprint": fp,
        **_outcomes(root, ObjectGeometry.load(spec.scene.object)),
        "config": spec.report(),
    }


@contextmanager
def _workers(backend: str, workers: int | None, address: str | None, needed: bool) -> Iterator[int]:
    """The number of workers, with a Ray runtime connected for the block if needed."""
    if backend == "ray" and needed:
        with ray_runtime(workers, address) as cpus:
            yield cpus
    else:
        yield _default_workers() if workers is None else workers


def _simulate_into(
    root: Path,
    spec: CollectSpec,
    fp: str,
    done: dict[int, dict],
    todo: list[int],
    workers: int,
    backend: str,
    progress: bool,
    fast: bool,
) -> None:
    """Simulate shards ``todo``, writing each (then the manifest) as it arrives."""
    from tqdm import tqdm

    computed = sum(len(spec.shard_range(k)) for k in todo)
    with tqdm(
        total=spec.pushes, initial=spec.pushes - computed, unit="push", disable=not progress
    ) as bar:
        jobs = [dataclasses.replace(spec.job(k), fast=fast) for k in todo]
        for k, cols in run_jobs(spec.scene, jobs, min(workers, max(len(todo), 1)), backend):
            done[k] = write_shard(root, k, cols, fp)
            atomic_write_json(root / MANIFEST, _manifest(spec, fp, done))
            bar.update(len(spec.shard_range(k)))


def _outcomes(root: Path, geometry: ObjectGeometry) -> dict[str, Any]:
    """Outcome counts over the nominal (not no-op) rows: resting pose before x after, etc."""
    cols, _ = load_columns(root, verify=False)

    def col(name: str) -> NDArray:
        return cols[name][~cols["noop"]]

    names = [p.name for p in geometry.poses]
    init, final = col("initial_resting").astype(int), col("final_resting").astype(int)
    table = np.zeros((len(names), len(names) + 1), dtype=int)
    np.add.at(table, (init, final + 1), 1)
    return {
        "outcomes": {  # counts[initial][final] over the simulated pushes' rows
            "initial": names,
            "final": ["none", *names],
            "counts": table.tolist(),
        },
        "simulated_fraction": float((col("sim_steps") > 0).mean()),
        "unsettled": int((~col("settled")).sum()),
        "tracking_error_p99": float(np.quantile(col("tracking_error"), 0.99)),
    }


def _cpu_seconds() -> float | None:
    """CPU time of this process plus its finished children (POSIX), else ``None``."""
    try:
        import resource
    except ImportError:
        return None
    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


COLLECTORS = {"collector": True, "collector, plain no-ops (old)": False}
"""The benchmark's collector runs and their ``fast`` setting (:func:`collect`)."""


def benchmark(
    pushes: int = 2000, workers: int = 2, pusher: str = "ee", seed: int = 0, repeats: int = 3
) -> dict[str, Any]:
    """Collector throughput against a raw simulation of the same pushes, interleaved.

    Each of ``repeats`` rounds runs, one after another, the raw simulation
    (:func:`~skillplan.skills.data.simulate.run_bare`: the same pushes in the same shards
    over the same ``workers`` processes as the collector, each building its scene
    once; no no-ops, rows or files) and every :data:`COLLECTORS` run (writing the full
    dataset to a fresh temporary directory; its rate counts the simulation, from
    starting the workers to the last shard written); the order rotates between
    rounds. Rates are medians over the rounds, ``ratio`` the collector's median over
    the raw median (``ratios``: also per round, against that round's raw run, and of
    the CPU-time rates). Wall-clock rates depend on other load (``load_average``);
    the CPU-time rates ``*_per_cpu_core_s`` (pushes per CPU second, times
    ``workers``: the rate on ``workers`` otherwise idle cores) less so.

    Returns:
        ``raw_pushes_per_s``, ``pushes_per_s`` (collector), ``ratio``, per-run
        ``runs`` (rates and CPU rates per round), the setting and ``seed``.
    """
    import tempfile

    check_positive_int("repeats", repeats)
    workers = check_positive_int("workers", workers)
    spec = CollectSpec(pushes=pushes, seed=seed, scene=SceneConfig(pusher=pusher))
    fingerprint(spec)  # loads the object's geometry here, so every run's workers inherit it

    def raw() -> float:
        return _raw_rate(spec, workers)

    def collector(fast: bool) -> float:
        with tempfile.TemporaryDirectory() as tmp:
            report = collect(Path(tmp) / "dataset", spec, workers=workers, fast=fast)
        return report["pushes_per_s"]

    runs = {"raw": raw} | {
        name: functools.partial(collector, fast) for name, fast in COLLECTORS.items()
    }
    rates: dict[str, list[float]] = {name: [] for name in runs}
    cpu_rates: dict[str, list[float]] = {name: [] for name in runs}
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None
    names = list(runs)
    for round_ in range(repeats):
        for name in names[round_ % len(names) :] + names[: round_ % len(names)]:
            cpu0 = _cpu_seconds()
            rates[name].append(runs[name]())
            cpu1 = _cpu_seconds()
            if cpu0 is not None and cpu1 is not None:
                cpu_rates[name].append(pushes * workers / (cpu1 - cpu0))
    median = {name: statistics.median(v) for name, v in rates.items()}
    cpu_median = {name: statistics.median(v) for name, v in cpu_rates.items() if v}
    raw_rate, rate = median["raw"], median["collector"]
    return {
        "pushes": pushes,
        "workers": workers,
        "pusher": pusher,
        "repeats": repeats,
        "raw_pushes_per_s": raw_rate,
        "pushes_per_s": rate,
        "ratio": rate / raw_rate,
        "ratios": {
            name: {
                "of_medians": median[name] / raw_rate,
                "per_round": [c / r for c, r in zip(rates[name], rates["raw"], strict=True)],
                **({"cpu_of_medians": cpu_median[name] / cpu_median["raw"]} if cpu_median else {}),
            }
            for name in COLLECTORS
        },
        "runs": {
            name: {
                "pushes_per_s": median[name],
                "all": rates[name],
                **(
                    {
                        "pushes_per_cpu_core_s": statistics.median(cpu_rates[name]),
                        "cpu_all": cpu_rates[name],
                    }
                    if cpu_rates[name]
                    else {}
                ),
            }
            for name in runs
        },
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "load_average": {
            "before": load_before,
            "after": os.getloadavg() if hasattr(os, "getloadavg") else None,
        },
        "seed": seed,
    }


def _raw_rate(spec: CollectSpec, workers: int) -> float:
    """Pushes per second of :func:`run_bare` over the spec's shards with ``workers``."""
    groups = [
        [push_seed(spec.seed, i) for i in spec.shard_range(k)] for k in range(spec.num_shards)
    ]
    start = time.perf_counter()
    done = run_bare(spec.scene, groups, min(workers, spec.num_shards))
    return done / (time.perf_counter() - start)


def benchmark_backends(
    pushes: int = 400, workers: int = 2, repeats: int = 3, pusher: str = "ee", seed: int = 0
) -> dict[str, Any]:
    """Collector pushes/s, local processes against Ray tasks, with 1 .. ``workers`` workers.

    One run interleaves the settings (``repeats`` rounds of local-1, ray-1, local-2,
    ray-2, ...), each collecting the same dataset into a fresh temporary directory;
    the rates are medians over the rounds. Ray's rate excludes starting its local
    runtime (``ray_start_s``, reported apart) but, like the local pool's, includes
    starting the worker processes. Wall-clock figures: ``load_average`` says how
    busy the machine was.

    Returns:
        ``{"runs": {"local-1": {"pushes_per_s": median, "all": [...]}, ...},
        "ray_start_s", "load_average", the setting and ``seed``}``.
    """
    import tempfile

    check_positive_int("repeats", repeats)
    check_positive_int("workers", workers)
    spec = CollectSpec(pushes=pushes, seed=seed, scene=SceneConfig(pusher=pusher))
    settings = [(b, w) for w in range(1, workers + 1) for b in ("local", "ray")]
    rates: dict[str, list[float]] = {f"{b}-{w}": [] for b, w in settings}
    ray_start: list[float] = []
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None
    for _ in range(repeats):
        for backend, w in settings:
            with tempfile.TemporaryDirectory() as tmp:
                report = collect(Path(tmp) / "dataset", spec, workers=w, backend=backend)
            rates[f"{backend}-{w}"].append(report["pushes_per_s"])
            if backend == "ray":
                ray_start.append(report["backend_start_s"])
    return {
        "runs": {k: {"pushes_per_s": float(np.median(v)), "all": v} for k, v in rates.items()},
        "ray_start_s": float(np.median(ray_start)),
        "pushes": pushes,
        "repeats": repeats,
        "pusher": pusher,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "load_average": {
            "before": load_before,
            "after": os.getloadavg() if hasattr(os, "getloadavg") else None,
        },
        "seed": seed,
    }
