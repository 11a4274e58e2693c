"""``skillplan bench collect``: the push collector's throughput (App. E.2 and E.4).

:func:`bench_collect` sets the collector (:func:`skillplan.skills.data.collect.collect`)
against a raw simulation of the same pushes; :func:`bench_collect_backends` its local
processes against Ray tasks. Each collection writes a fresh temporary dataset.
"""

from __future__ import annotations

import functools
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from skillplan._checks import check_positive_int
from skillplan.skills.data.collect import collect, fingerprint
from skillplan.skills.data.collect_spec import CollectSpec
from skillplan.skills.data.simulate import run_bare
from skillplan.skills.sim.sampling import push_seed
from skillplan.skills.sim.scene import SceneConfig

__all__ = ["COLLECTORS", "bench_collect", "bench_collect_backends"]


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
"""The benchmark's collector runs and their ``fast`` setting
(:func:`~skillplan.skills.data.collect.collect`)."""


def bench_collect(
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


def bench_collect_backends(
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
