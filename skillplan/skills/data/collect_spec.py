"""What a dataset holds (:class:`CollectSpec`) and the checks of a collection's workers.

Without NumPy or the simulator at import (the collector is
:mod:`skillplan.skills.data.collect`, which re-exports :class:`CollectSpec`), so that
``skillplan collect`` refuses a dataset too large to train on, or a bad backend,
before loading them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from skillplan._checks import check_nonnegative_int, check_positive_int
from skillplan.backend import check_backend
from skillplan.skills.sim.config import SceneConfig

if TYPE_CHECKING:
    from skillplan.skills.data.simulate import Job

__all__ = ["MAX_ROWS", "MAX_SHARD_ROWS", "CollectSpec", "check_collect_options", "row_bytes"]


def row_bytes() -> int:
    """Bytes of one dataset row (the columns of :data:`~skillplan.skills.data.dataset.COLUMNS`)."""
    import numpy as np

    from skillplan.skills.data.dataset import COLUMNS

    return sum(np.dtype(d).itemsize * int(np.prod(shape)) for d, shape, _ in COLUMNS.values())


MAX_ROWS = 10**8
"""Most rows in a dataset: ``train`` loads all of them (28 GB of columns at the bound,
the shipped model's data are 360,000 rows)."""
MAX_SHARD_ROWS = 10**6
"""Most rows in one shard, built in a worker's memory before it is written (280 MB)."""


@dataclass(frozen=True)
class CollectSpec:
    """The identity of a dataset: what to collect (not how: workers are free).

    Attributes:
        pushes: number of simulated push instances.
        seed: dataset seed; push ``i`` uses ``push_seed(seed, i)``.
        noops: no-op rows per push instance (App. E.4: N = 5).
        shard_size: pushes per shard.
        val_every: every ``val_every``-th shard is validation data.
        scene: the scene, push distribution and simulator settings.
    """

    pushes: int
    seed: int = 0
    noops: int = 5
    shard_size: int = 200
    val_every: int = 10
    scene: SceneConfig = field(default_factory=SceneConfig)

    def __post_init__(self) -> None:
        check_positive_int("pushes", self.pushes)
        check_positive_int("shard_size", self.shard_size)
        check_positive_int("val_every", self.val_every)
        check_nonnegative_int("noops", self.noops)
        check_nonnegative_int("seed", self.seed)
        rows = self.pushes * (1 + self.noops)
        if rows > MAX_ROWS:
            size = row_bytes()
            raise ValueError(
                f"pushes x (1 + noops) = {rows:.3g} rows exceed {MAX_ROWS:.0e}: train holds "
                f"every row in memory ({size} B each, {MAX_ROWS * size / 1e9:.0f} GB at the bound)"
            )
        shard_rows = min(self.shard_size, self.pushes) * (1 + self.noops)
        if shard_rows > MAX_SHARD_ROWS:
            raise ValueError(
                f"shard_size x (1 + noops) = {shard_rows:.3g} rows exceed {MAX_SHARD_ROWS:.0e} "
                "per shard: a worker builds its shard in memory; use a smaller --shard-size"
            )

    @property
    def num_shards(self) -> int:
        return -(-self.pushes // self.shard_size)

    def shard_range(self, index: int) -> range:
        """Push indices of shard ``index``."""
        first = index * self.shard_size
        return range(first, min(self.pushes, first + self.shard_size))

    def job(self, index: int) -> Job:
        """The simulation job of shard ``index``."""
        from skillplan.skills.data.simulate import Job
        from skillplan.skills.sim.sampling import push_seed

        indices = tuple(self.shard_range(index))
        seeds = tuple(push_seed(self.seed, i) for i in indices)
        return Job(index, indices, seeds, self.noops)

    def identity(self) -> dict[str, Any]:
        """Everything that fixes the dataset's content (hashed into the fingerprint).

        The object enters by its identity (:meth:`SceneConfig.identity`): mesh
        content and physical properties, not its file's path.
        """
        from skillplan.skills.data.dataset import SCHEMA_VERSION
        from skillplan.skills.data.simulate import GENERATOR

        scene = self.scene.identity()
        if scene["sampling"]["focus"] == 0:  # as before focusing existed: same fingerprints
            for key in _FOCUS_KEYS:
                del scene["sampling"][key]
        identity = {
            "schema_version": SCHEMA_VERSION,
            "generator": GENERATOR,
            "seed": self.seed,
            "pushes": self.pushes,
            "noops_per_push": self.noops,
            "shard_size": self.shard_size,
            "val_every": self.val_every,
            "scene": scene,
        }
        if "bottle" in scene:  # as before objects were files: same fingerprints
            from skillplan.skills.objects.geometry import ObjectGeometry

            identity["bottle_mesh_sha256"] = ObjectGeometry.load(self.scene.object).digest
        return identity

    def report(self) -> dict[str, Any]:
        """The spec as JSON data (the object by its identity)."""
        plain = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "scene"}
        return {**plain, "scene": self.identity()["scene"]}


_FOCUS_KEYS = ("focus", "focus_angle_deg", "focus_offset")


def check_collect_options(backend: str, address: str | None, workers: int | None) -> None:
    """Refuse a bad backend (:func:`~skillplan.backend.check_backend`) or worker count."""
    check_backend(backend, address, workers)
    if workers is not None:
        check_positive_int("workers", workers)
