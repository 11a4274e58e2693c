"""Dataset rows from push seeds: the simulation behind the collector and replay.

:func:`simulate_pushes` turns push seeds into dataset rows (each simulated push
followed by its no-op rows, App. E.4). :func:`run_jobs` runs many such batches in
worker processes, one PyBullet ``DIRECT`` client each, built once and reused for
all its pushes; workers exit on their own when their parent disappears (e.g.
killed with ``SIGKILL``), so a killed collection leaves no stray processes.
:func:`replay` re-simulates stored pushes from their recorded seeds.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skillplan.backend import MAX_RETRIES, WorkerLostError, ray_map
from skillplan.skills.data.dataset import (
    COLUMNS,
    OBJECT_FILE,
    DatasetError,
    read_manifest,
    read_shard,
)
from skillplan.skills.objects.files import load_object
from skillplan.skills.objects.poses import to_object_frame_batch
from skillplan.skills.sim.noop import sample_noops, sample_noops_fast
from skillplan.skills.sim.sampling import sample_push
from skillplan.skills.sim.scene import PushScene, SceneConfig

__all__ = [
    "GENERATOR",
    "Job",
    "dataset_scene",
    "replay",
    "run_bare",
    "run_jobs",
    "simulate_job",
    "simulate_pushes",
]

GENERATOR = "skillplan-push/1"
"""Version of the row generator (sampling, simulation, no-ops), part of every dataset's
identity: bump it whenever a change alters the rows a seed produces, so that a dataset
begun with older code is refused rather than resumed with different rows."""


def dataset_scene(root: str | Path, manifest: dict[str, Any]) -> SceneConfig:
    """The scene a dataset was collected in, its object from the dataset's own copy.

    Raises:
        ValueError: if the manifest's scene is malformed or the copy is not its object.
    """
    scene = manifest["scene"]
    obj = None if "bottle" in scene else load_object(Path(root) / OBJECT_FILE)
    return SceneConfig.from_dict(scene, obj)


def simulate_pushes(
    scene: PushScene,
    indices: Sequence[int],
    seeds: Sequence[int],
    noops: int,
    fast: bool = True,
) -> dict[str, NDArray]:
    """Dataset rows for the given pushes: each simulated push, then its no-op rows.

    Args:
        scene: the simulator (its config gives the push distribution).
        indices: push indices (recorded in the rows).
        seeds: the pushes' seeds (``push_seed(dataset_seed, index)`` in a dataset).
        noops: no-op rows per push.
        fast: no-ops by :func:`~skillplan.skills.sim.noop.sample_noops_fast` (``False``:
            the plain :func:`~skillplan.skills.sim.noop.sample_noops`; the same rows).

    Returns:
        Columns of :data:`~skillplan.skills.data.dataset.COLUMNS`, ``len(indices) * (1 + noops)``
        rows.
    """
    if len(indices) != len(seeds):
        raise ValueError("indices and seeds must have the same length")
    k = 1 + noops
    n = len(seeds) * k
    cols = {name: np.zeros((n, *shape), dtype) for name, (dtype, shape, _) in COLUMNS.items()}
    start, end, quat = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 4))  # world frame
    cfg, geometry = scene.config, scene.geometry
    for j, (i, seed) in enumerate(zip(indices, seeds, strict=True)):
        sample = sample_push(seed, geometry, cfg.sampling, cfg.pusher_radius)
        result = scene.execute(sample)
        r = j * k
        rows = slice(r, r + k)
        cols["push_index"][rows] = i
        cols["variant"][rows] = np.arange(k)
        cols["seed"][rows] = sample.seed
        cols["initial_pose"][rows] = sample.initial_pose
        cols["initial_resting"][rows] = sample.resting
        cols["counter_friction"][rows] = sample.counter_friction
        cols["pusher_friction"][rows] = sample.pusher_friction
        start[r], end[r], quat[r] = sample.start, sample.end, sample.quaternion
        cols["push_height"][r] = sample.height
        cols["final_pose"][r] = result.final_pose
        cols["final_resting"][r] = result.final_resting
        cols["settled"][r] = result.settled
        cols["sim_steps"][r] = result.steps
        cols["tracking_error"][r] = result.tracking_error
        draw = sample_noops_fast if fast else sample_noops
        pushes = draw(sample, noops, geometry, cfg.sampling, scene.swept, cfg.pusher_radius)
        for v, push in enumerate(pushes, 1):
            start[r + v], end[r + v], quat[r + v] = push.start, push.end, push.quaternion
            cols["push_height"][r + v] = push.height
        cols["noop"][r + 1 : r + k] = True
        cols["final_pose"][r + 1 : r + k] = sample.initial_pose
        cols["final_resting"][r + 1 : r + k] = sample.resting
        cols["settled"][r + 1 : r + k] = True
    cols["push_start"] = to_object_frame_batch(cols["initial_pose"], start, quat)
    cols["push_end"] = to_object_frame_batch(cols["initial_pose"], end, quat)
    return cols


@dataclass(frozen=True)
class Job:
    """A batch of pushes for one worker call: a shard of a dataset (``fast``: see
    :func:`simulate_pushes`)."""

    key: int
    indices: tuple[int, ...]
    seeds: tuple[int, ...]
    noops: int
    fast: bool = True


_WORKER: dict[str, Any] = {}


def _orphan_watchdog(parent: int) -> None:
    """Exit the worker as soon as its parent is gone (e.g. killed with SIGKILL)."""
    while os.getppid() == parent:
        time.sleep(0.25)
    os._exit(1)


def _init_worker(config: SceneConfig, parent: int) -> None:
    # Ctrl-C reaches the whole process group: the parent alone handles it (it stops
    # the workers), and SIGTERM kills a worker outright (the parent's handler is forked).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_orphan_watchdog, args=(parent,), daemon=True).start()
    _WORKER["scene"] = PushScene(config)


def _run_job(job: Job) -> tuple[int, dict[str, NDArray]]:
    return job.key, simulate_pushes(_WORKER["scene"], job.indices, job.seeds, job.noops, job.fast)


def simulate_job(config: SceneConfig, job: Job) -> tuple[int, dict[str, NDArray]]:
    """One job in a long-lived worker process (a Ray task): the scene is built on the
    process's first job of ``config`` and reused for its later ones."""
    if _WORKER.get("config") != config:
        if "scene" in _WORKER:
            _WORKER["scene"].close()
        _WORKER["scene"], _WORKER["config"] = PushScene(config), config
    return _run_job(job)


def _bare(scene: PushScene, seeds: Sequence[int]) -> int:
    cfg = scene.config
    for seed in seeds:
        scene.execute(sample_push(seed, scene.geometry, cfg.sampling, cfg.pusher_radius))
    return len(seeds)


def _run_bare(seeds: Sequence[int]) -> int:
    return _bare(_WORKER["scene"], seeds)


def run_bare(config: SceneConfig, groups: Sequence[Sequence[int]], workers: int) -> int:
    """Simulate pushes and nothing else (no no-ops, rows or files): the raw simulation.

    The groups of push seeds (a dataset's shards) are spread as :func:`run_jobs`
    spreads jobs: in this process for ``workers == 1``, else one task per group in a
    pool of ``workers`` processes, each building its scene once. Returns the number
    of pushes simulated; ``skillplan bench collect`` times it.
    """
    if workers == 1:
        with PushScene(config) as scene:
            return sum(_bare(scene, seeds) for seeds in groups)
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context(method),
        initializer=_init_worker,
        initargs=(config, os.getpid()),
    ) as pool:
        futures = [pool.submit(_run_bare, tuple(seeds)) for seeds in groups]
        return sum(future.result() for future in as_completed(futures))


def run_jobs(
    config: SceneConfig, jobs: Sequence[Job], workers: int, backend: str = "local"
) -> Iterator[tuple[int, dict[str, NDArray]]]:
    """Simulate ``jobs``, yielding ``(job.key, rows)`` as they finish (in any order).

    ``backend="ray"`` runs them as Ray tasks on the connected cluster
    (:func:`skillplan.backend.ray_map`). Locally, ``workers == 1`` runs them in
    this process; otherwise in a pool of ``workers`` processes (forked where the
    platform allows, else spawned). A worker process that dies (killed, out of
    memory) breaks its pool: a new pool redoes the unfinished jobs, at most
    :data:`~skillplan.backend.MAX_RETRIES` times, then :class:`WorkerLostError`.
    """
    if backend == "ray":
        yield from ray_map(simulate_job, [(config, job) for job in jobs])
        return
    if workers == 1:
        with PushScene(config) as scene:
            for job in jobs:
                yield job.key, simulate_pushes(scene, job.indices, job.seeds, job.noops, job.fast)
        return
    todo = {job.key: job for job in jobs}
    for _ in range(MAX_RETRIES + 1):
        try:
            for key, rows in _run_pool(config, list(todo.values()), workers):
                del todo[key]
                yield key, rows
            return
        except BrokenProcessPool:
            continue  # a worker died: a new pool redoes what is left
    raise WorkerLostError(
        f"collection workers died {MAX_RETRIES + 1} times (killed, or out of memory?); "
        "the finished shards are kept: rerun with --resume to continue"
    )


def _run_pool(
    config: SceneConfig, jobs: Sequence[Job], workers: int
) -> Iterator[tuple[int, dict[str, NDArray]]]:
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context(method),
        initializer=_init_worker,
        initargs=(config, os.getpid()),
    )
    try:
        futures = [pool.submit(_run_job, job) for job in jobs]
        for future in as_completed(futures):
            yield future.result()
    except BaseException:  # interrupted, or the caller failed: stop the shards in flight now
        # SIGKILL: a worker holds nothing to clean up (this process writes every file), and
        # one forked a moment ago may still run the parent's SIGTERM handler
        for process in list((pool._processes or {}).values()):
            process.kill()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def replay(directory: str | Path, push_indices: Iterable[int]) -> dict[str, NDArray]:
    """Re-simulate stored pushes from their recorded seeds and the manifest's settings.

    Args:
        directory: a dataset (complete or not; the pushes' shards must be finished).
        push_indices: which pushes.

    Returns:
        Their rows, recomputed; equal bit for bit to the stored rows when the
        simulation is reproducible (same machine and PyBullet build).
    """
    root = Path(directory)
    manifest = read_manifest(root)
    ident = manifest["identity"]
    if ident.get("generator") != GENERATOR:
        raise DatasetError(
            f"{root} was made by generator {ident.get('generator')!r}; "
            f"this skillplan replays {GENERATOR!r}"
        )
    entries = {e["index"]: e for e in manifest["shards"]}
    indices = [int(i) for i in push_indices]
    shards: dict[int, dict[str, NDArray]] = {}
    seeds = []
    for i in indices:
        k = i // ident["shard_size"]
        if k not in entries:
            raise DatasetError(f"push {i} is not in a finished shard of {root}")
        if k not in shards:
            shards[k] = read_shard(root, entries[k], manifest["fingerprint"])
        cols = shards[k]
        seeds.append(int(cols["seed"][(cols["push_index"] == i) & (cols["variant"] == 0)][0]))
    with PushScene(dataset_scene(root, manifest)) as scene:
        return simulate_pushes(scene, indices, seeds, ident["noops_per_push"])
