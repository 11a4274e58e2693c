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
import hashlib
import json
import os
import platform
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skillplan import __version__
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
from skillplan.skills.data.simulate import run_jobs
from skillplan.skills.objects.files import load_mesh, write_exact_obj, write_object_toml
from skillplan.skills.objects.geometry import ObjectGeometry

__all__ = ["CollectSpec", "collect", "fingerprint"]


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
