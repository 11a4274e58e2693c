"""Command line (``skillplan --help``). No logic of its own: it parses, calls, reports.

Bad input raises ``ValueError`` inside the library; :func:`main` turns it into one
line on stderr and exit code 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import torch
import typer

from skillplan import __version__
from skillplan.io import atomic_write_json

app = typer.Typer(
    help="Plan robot actions under uncertainty to goal distributions.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
bench_app = typer.Typer(help="Benchmarks (speed is measured here, never in tests).")
app.add_typer(bench_app, name="bench")

SeedOption = Annotated[int, typer.Option(help="Random seed (recorded in the report).")]
JsonOption = Annotated[
    Path | None, typer.Option("--json", help="Write the machine-readable report here.")
]


def emit(report: dict[str, Any], json_path: Path | None) -> None:
    """Print the report and write it atomically to ``json_path`` if given."""
    if json_path is not None:
        atomic_write_json(json_path, report)
    typer.echo(json.dumps(report, indent=2, default=str))


def _version(value: bool) -> None:
    if value:
        typer.echo(f"skillplan {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Show the version."),
    ] = False,
) -> None:
    """Plan robot actions under uncertainty to goal distributions.

    Example: skillplan bench core --quick
    """


@bench_app.command("core")
def bench_core_command(
    quick: Annotated[bool, typer.Option(help="Tiny sizes (a smoke test).")] = False,
    seed: SeedOption = 0,
    json_path: JsonOption = None,
) -> None:
    """Batched UT rollout vs a Python loop; one MPPI iteration vs pytorch_mppi.

    Example: skillplan bench core --json bench-core.json
    """
    from skillplan.bench import bench_core

    torch.manual_seed(seed)
    emit(bench_core(quick=quick, seed=seed), json_path)


def main() -> None:
    """Console entry point: ``ValueError`` -> one line on stderr, exit code 2."""
    try:
        app()
    except ValueError as err:
        typer.echo(f"skillplan: error: {err}", err=True)
        sys.exit(2)
