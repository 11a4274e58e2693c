"""The Typer apps and the options every command shares.

Nothing here imports torch or NumPy at module level: ``skillplan --help`` and an
argument error answer before the heavy libraries load (each command imports what
it needs when it runs).
"""

from __future__ import annotations

import json
import os
import random
import re
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from skillplan.io import atomic_write_json

if TYPE_CHECKING:
    import torch

app = typer.Typer(  # its help is the root callback's docstring (with an example)
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
plan_app = typer.Typer(
    help="Plan one of the paper's analytic tasks.\n\nExample: skillplan plan ball --objective kl",
    no_args_is_help=True,
)
bench_app = typer.Typer(
    help="Benchmarks (speed is measured here, never in tests).\n\n"
    "Example: skillplan bench solve --json bench-solve.json",
    no_args_is_help=True,
)

SeedOption = Annotated[int, typer.Option(help="Random seed (recorded in the report).")]
DeviceOption = Annotated[str, typer.Option(help="Torch device, e.g. cpu or cuda.")]
JsonOption = Annotated[
    Path | None, typer.Option("--json", help="Write the machine-readable report here.")
]
RerunOption = Annotated[
    Path | None, typer.Option("--rerun", help="Write a Rerun recording (.rrd) here.")
]
BackendOption = Annotated[
    str, typer.Option(help="local: this process; ray: independent units as Ray tasks.")
]
WorkersOption = Annotated[
    int | None,
    typer.Option(help="CPUs of the local Ray runtime (--backend ray; default: all cores)."),
]
AddressOption = Annotated[
    str | None,
    typer.Option(help="Ray cluster to join (host:port or auto; default: start a local one)."),
]
FigureOption = Annotated[
    Path | None, typer.Option("--figure", help="Write a PNG figure here (matplotlib).")
]


def configure_threads() -> None:
    """One intra-op torch thread unless ``OMP_NUM_THREADS`` says otherwise.

    Planning runs thousands of small batched ops per second; extra OpenMP threads
    only add synchronisation (measured: the intercept MPC loop runs 29 steps/s on
    one thread and 2.3 on two when the second core is busy). Set through the
    environment before torch is imported, so the CLI starts without importing it.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch global generators (solvers use their own)."""
    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - trimesh samples from the global RNG
    torch.manual_seed(seed)


def check_device(device: str) -> torch.device:
    """Parse ``--device`` (``cpu``, ``cuda`` or ``cuda:N``); others, and an absent GPU,
    are input errors (checked by name before torch is imported)."""
    if re.fullmatch(r"cpu|cuda(:\d+)?", device) is None:
        raise ValueError(f"unknown device {device!r}; use cpu, cuda or cuda:N")
    import torch

    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda requested but no CUDA device is available")
    return dev


def emit(report: dict[str, Any], json_path: Path | None) -> None:
    """Print the report and write it atomically to ``json_path`` if given."""
    if json_path is not None:
        atomic_write_json(json_path, report)
    typer.echo(json.dumps(report, indent=2, default=str))
