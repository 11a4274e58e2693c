"""``skillplan collect``: simulate push data into a sharded dataset (Sec. 8.5, App. E.2-E.4)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillplan._options import default_of
from skillplan.cli import summaries
from skillplan.cli.common import (
    AddressOption,
    BackendOption,
    JsonOption,
    RerunOption,
    SeedOption,
    app,
    bench_app,
    check_outputs,
    emit,
    reduced_option,
    seed_everything,
)
from skillplan.skills.data.collect_spec import CollectSpec
from skillplan.skills.sim.config import SceneConfig
from skillplan.skills.sim.push_sampling import PushSampling


@app.command("collect")
def collect(
    out: Annotated[Path, typer.Option("--out", help="Dataset directory (created if missing).")],
    pushes: Annotated[int, typer.Option("--pushes", help="Number of simulated pushes.")],
    workers: Annotated[
        int | None,
        typer.Option(help="Worker processes, or a local Ray runtime's CPUs (default: all cores)."),
    ] = None,
    backend: BackendOption = "local",
    address: AddressOption = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue (or verify) the dataset already in --out.")
    ] = False,
    pusher: Annotated[
        str,
        typer.Option(
            help="ee: kinematic end effector; kuka: the KUKA iiwa driven by IK.", metavar="ee|kuka"
        ),
    ] = default_of(SceneConfig, "pusher"),
    noops: Annotated[int, typer.Option(help="No-op rows per push (App. E.4).")] = default_of(
        CollectSpec, "noops"
    ),
    shard_size: Annotated[int, typer.Option(help="Pushes per shard.")] = default_of(
        CollectSpec, "shard_size"
    ),
    focus: Annotated[
        float,
        typer.Option(help="Fraction of pushes aimed at the middle of a face (0 to 1)."),
    ] = default_of(PushSampling, "focus"),
    object_file: Annotated[
        str,
        typer.Option(
            "--object",
            help="The pushed object: a mesh (OBJ/STL/PLY/GLB, metres), an object TOML, "
            "or a shipped object's name.",
        ),
    ] = "bottle",
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
    rerun: RerunOption = None,
) -> None:
    """Collect push data in PyBullet: manifest + checksummed shards, resumable after a kill.

    Examples:

      skillplan collect --out data/push-10k --pushes 10000 --json collect.json

      skillplan collect --out data/push-10k --pushes 10000 --resume   # after a crash

      skillplan collect --out data/push-kuka --pushes 2000 --pusher kuka --workers 2

      skillplan collect --out data/push-sample --pushes 300 --shard-size 25 --rerun pushes.rrd

      skillplan collect --out data/push-60k --pushes 60000 --shard-size 250 --focus 0.3333

      skillplan collect --out data/push-mug --pushes 20000 --object mug.toml

      skillplan collect --out data/push-100k --pushes 100000 --backend ray --address auto
    """
    from skillplan.skills.data.collect_spec import check_collect_options
    from skillplan.skills.objects.spec import load_object

    check_outputs({"--out": out, "--json": json_path, "--rerun": rerun}, directories=("--out",))
    obj = load_object(object_file)  # its name, file and TOML; the mesh is read below
    spec = CollectSpec(
        pushes=pushes,
        seed=seed,
        noops=noops,
        shard_size=shard_size,
        scene=SceneConfig(pusher=pusher, object=obj, sampling=PushSampling(focus=focus)),
    )
    check_collect_options(backend, address, workers)
    from skillplan.skills.data.collect import collect as run_collect
    from skillplan.skills.objects.geometry import ObjectGeometry

    seed_everything(seed)
    ObjectGeometry.load(obj)  # the mesh: one-line errors before any work
    report = run_collect(
        out,
        spec,
        workers=workers,
        resume=resume,
        progress=progress,
        backend=backend,
        address=address,
    )
    if rerun is not None:
        from skillplan.skills.data.record import record_pushes

        report["rerun"] = str(record_pushes(rerun, out))
    emit(report, json_path, summaries.collect(report))


@bench_app.command("collect")
def bench_collect(
    pushes: Annotated[int, typer.Option(help="Pushes per run.")] = 2000,
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 2,
    pusher: Annotated[str, typer.Option(help="ee or kuka.")] = default_of(SceneConfig, "pusher"),
    backend: Annotated[
        str,
        typer.Option(
            help="local: collector vs raw simulation; ray: local vs Ray backends, "
            "1 .. --workers workers, interleaved."
        ),
    ] = "local",
    repeats: Annotated[int, typer.Option(help="Interleaved rounds of the comparison.")] = 3,
    reduced: Annotated[
        bool, reduced_option("At most 100 pushes and one round (a smoke test)")
    ] = False,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Collector pushes/s against a raw simulation, or the local against the Ray backend.

    Examples:

      skillplan bench collect --pushes 10000 --workers 2 --json bench-collect.json

      skillplan bench collect --backend ray --pushes 400 --workers 2 --repeats 3
    """
    from skillplan._checks import check_positive_int
    from skillplan.backend import check_backend

    check_outputs({"--json": json_path})
    if reduced:
        pushes, repeats = min(pushes, 100), 1
    if check_backend(backend) == "ray":
        check_positive_int("repeats", repeats)
    check_positive_int("workers", workers)
    CollectSpec(pushes=pushes, seed=seed, scene=SceneConfig(pusher=pusher))  # as the runs
    from skillplan.bench.collect import bench_collect as run_bench
    from skillplan.bench.collect import bench_collect_backends as run_backends_bench

    seed_everything(seed)
    if backend == "ray":
        report = run_backends_bench(pushes, workers, repeats, pusher, seed)
    else:
        report = run_bench(pushes, workers, pusher, seed, repeats)
    emit(report, json_path, summaries.timings(report))
