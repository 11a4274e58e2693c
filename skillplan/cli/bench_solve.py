"""``skillplan bench solve``: the skill planner's benchmark."""

from __future__ import annotations

from typing import Annotated

import typer

from skillplan.cli.common import JsonOption, SeedOption, bench_app, emit, seed_everything


@bench_app.command("solve")
def solve(
    scene: Annotated[str, typer.Option(help="Scene name or TOML file.")] = "cabinet-tall",
    quick: Annotated[bool, typer.Option(help="Small sizes, no full solve (a smoke test).")] = False,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Skill planner: time per CEM iteration vs particles and plan length, and per full solve.

    Example: skillplan bench solve --json bench-solve.json
    """
    from skillplan.skills.solve_bench import bench_solve

    seed_everything(seed)
    if quick:
        report = bench_solve(
            scene,
            particles=(8, 16),
            steps=(1, 2),
            samples=16,
            repeats=1,
            full_solve=False,
            seed=seed,
        )
    else:
        report = bench_solve(scene, seed=seed)
    emit(report, json_path)
