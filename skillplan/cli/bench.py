"""``skillplan bench ...``."""

from __future__ import annotations

from typing import Annotated

import typer

from skillplan.cli.common import JsonOption, SeedOption, bench_app, emit, seed_everything


@bench_app.command("core")
def core(
    quick: Annotated[bool, typer.Option(help="Tiny sizes (a smoke test).")] = False,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Batched UT rollout vs a Python loop; one MPPI iteration vs pytorch_mppi.

    Example: skillplan bench core --json bench-core.json
    """
    from skillplan.bench import bench_core

    seed_everything(seed)
    emit(bench_core(quick=quick, seed=seed), json_path)
