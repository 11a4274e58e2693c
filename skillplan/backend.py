"""Where independent work units run: this machine's processes, or a Ray cluster.

``--backend ray`` fans units (a dataset shard, a reproduction run, a study's
seed) out as Ray tasks. Nothing here schedules: Ray places the tasks, and
re-runs a task whose worker process died (``max_retries``); each unit is a pure
function of its arguments, so a re-run returns exactly what the lost run would
have. Results travel back to the caller, which alone writes files: a cluster
needs no shared storage.

Without an address a private local Ray runtime is started (``num_cpus`` =
workers, its session files in a temporary directory that is removed
afterwards, no dashboard, no usage statistics) and stopped at the end; with
one (``host:port`` of a running head node, or ``auto``) the run joins that
cluster, whose nodes must have skillplan installed.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = [
    "BACKENDS",
    "MAX_RETRIES",
    "WorkerLostError",
    "check_backend",
    "fan_out",
    "ray_map",
    "ray_runtime",
]

BACKENDS = ("local", "ray")
MAX_RETRIES = 3
"""Times a unit is re-run after the process running it died (killed, out of memory)."""

T = TypeVar("T")


class WorkerLostError(RuntimeError):
    """A unit's worker process died more than :data:`MAX_RETRIES` times."""


def check_backend(
    backend: str, address: str | None = None, workers: int | None = None, device: Any = "cpu"
) -> str:
    """Validate ``--backend``, ``--address`` (with ``ray`` only, reachable), ``--workers``
    (not with ``--address``) and ``--device`` (Ray tasks run on the CPU) before
    anything runs or is written."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    if backend == "ray" and str(device) != "cpu":
        raise ValueError("Ray tasks run on the CPU: --device needs --backend local")
    if address is not None and backend != "ray":
        raise ValueError("--address names a Ray cluster: use it with --backend ray")
    if address is not None and workers is not None:
        raise ValueError("--workers sizes a local Ray runtime; a cluster at --address has its own")
    if backend == "ray":
        _import_ray()
        if address is not None:
            _check_reachable(address)
    return backend


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as err:
        raise ValueError("--backend ray needs Ray: pip install 'skillplan[ray]'") from err
    return ray


@contextmanager
def ray_runtime(workers: int | None = None, address: str | None = None) -> Iterator[int]:
    """Connect to Ray for the duration of the block; yields the cluster's CPU count.

    Args:
        workers: CPUs of the local runtime started when ``address`` is ``None``
            (default: the available cores); with ``address``, the cluster's size is
            its own and ``workers`` must be ``None``.
        address: a running cluster (``host:port`` or ``auto``), or ``None``.

    An already-connected Ray (``ray.init`` called by the caller) is used as it is.
    """
    ray = _import_ray()
    if ray.is_initialized():
        yield int(ray.cluster_resources().get("CPU", 1))
        return
    check_backend("ray", address, workers)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    quiet = {"log_to_driver": False, "configure_logging": False}
    temp = None
    try:
        if address is None:
            temp = tempfile.mkdtemp(prefix="skillplan-ray-")
            ray.init(num_cpus=workers, include_dashboard=False, _temp_dir=temp, **quiet)
        else:
            ray.init(address=address, **quiet)
    except (ConnectionError, RuntimeError) as err:
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)
        where = "a local Ray runtime" if address is None else f"the Ray cluster at {address}"
        raise ValueError(f"cannot start or reach {where}: {str(err).splitlines()[0]}") from err
    try:
        yield int(ray.cluster_resources().get("CPU", 1))
    finally:
        ray.shutdown()
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a ``host:port`` nothing listens on (Ray itself retries it for minutes)."""
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address {address!r}: expected host:port or auto")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise ValueError(f"--address {address}: no Ray head node answers there ({err})") from err


def ray_map(fn: Callable[..., T], args: Sequence[tuple[Any, ...]]) -> Iterator[T]:
    """``fn(*a)`` for every ``a`` in ``args`` as Ray tasks, yielded as they finish.

    Needs a connected Ray (:func:`ray_runtime`). ``fn`` must be a module-level
    function (workers import it). A task whose worker dies is re-run up to
    :data:`MAX_RETRIES` times, then :class:`WorkerLostError`; an exception raised
    by ``fn`` itself is re-raised here as its own type.
    """
    ray = _import_ray()
    lost = (
        ray.exceptions.WorkerCrashedError,
        ray.exceptions.NodeDiedError,
        ray.exceptions.OutOfMemoryError,
    )
    task = ray.remote(fn).options(max_retries=MAX_RETRIES, retry_exceptions=False)
    pending = [task.remote(*a) for a in args]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayTaskError as err:  # fn raised: its own exception
                raise (err.cause if isinstance(err.cause, Exception) else err) from None
            except lost as err:
                raise WorkerLostError(
                    f"a Ray worker died {MAX_RETRIES + 1} times running one task "
                    f"(killed, or out of memory?): {type(err).__name__}"
                ) from None
            yield result
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def _indexed(fn: Callable[..., T], index: int, args: tuple[Any, ...]) -> tuple[int, T]:
    return index, fn(*args)


def fan_out(
    fn: Callable[..., T],
    args: Sequence[tuple[Any, ...]],
    backend: str = "local",
    *,
    workers: int | None = None,
    address: str | None = None,
    tick: Callable[[], None] | None = None,
) -> list[T]:
    """``[fn(*a) for a in args]``: here one after another, or as Ray tasks.

    The units must be independent (each a pure function of its arguments, seeds
    included), so both backends return the same list in the same order. ``tick``
    is called once per finished unit; ``fn`` must be a module-level function.
    """
    check_backend(backend, address, workers)
    out: list[T] = []
    if backend == "local":
        for a in args:
            out.append(fn(*a))
            if tick is not None:
                tick()
        return out
    found: dict[int, T] = {}
    with ray_runtime(workers, address):
        for index, value in ray_map(_indexed, [(fn, i, a) for i, a in enumerate(args)]):
            found[index] = value
            if tick is not None:
                tick()
    return [found[i] for i in range(len(args))]
