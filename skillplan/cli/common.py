"""The Typer apps and the options every command shares.

Nothing here imports torch or NumPy at module level: ``skillplan --help`` and an
argument error answer before the heavy libraries load (each command imports what
it needs when it runs).
"""

from __future__ import annotations

import glob
import os
import random
import re
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from skillplan.report import Report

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

MAX_SEED = 2**63 - 1
"""Seeds are 63-bit: torch takes signed 64-bit seeds, and every command accepts the same range."""


def _check_seed(seed: int) -> int:
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"--seed must be an integer in [0, 2^63 - 1], got {seed}")
    return seed


def parse_numbers(option: str, text: str | None, size: int) -> tuple[float, ...] | None:
    """Parse ``--option 'a,b,c'`` into ``size`` floats (``None``, not given, passes through).

    Every command spells a vector the same way: one argument, comma-separated.
    """
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{option} must be {size} comma-separated numbers, got {text!r}") from None
    if len(values) != size:
        raise ValueError(f"{option} must be {size} comma-separated numbers, got {text!r}")
    return values


SeedOption = Annotated[
    int,
    typer.Option(
        help="Random seed (recorded in the report).", callback=_check_seed, metavar="SEED"
    ),
]
DeviceOption = Annotated[
    str, typer.Option(help="Torch device: cpu, cuda or cuda:N.", metavar="cpu|cuda[:N]")
]


def reduced_option(help: str) -> Any:
    """``--reduced`` (every command's name for its fast settings), also spelled ``--quick``."""
    return typer.Option("--reduced", "--quick", help=f"{help} (--quick: the same).")


ProgressOption = Annotated[bool, typer.Option(help="Show progress bars.")]
GoalCenterOption = Annotated[
    str | None, typer.Option(help="Goal centre 'x,y' (default: the scene's).", metavar="X,Y")
]
GoalCovOption = Annotated[
    str | None,
    typer.Option(
        help="Goal covariance 'a,b,c,d', row-major 2x2 (default: the scene's).",
        metavar="A,B,C,D",
    ),
]
STDOUT = Path("-")
"""``--json -``: the full report on stdout, in place of the summary."""
JsonOption = Annotated[
    Path | None,
    typer.Option(
        "--json",
        help="Write the full report (JSON) to this file; - prints it instead of the summary.",
        metavar="PATH",
    ),
]
RerunOption = Annotated[
    Path | None,
    typer.Option("--rerun", help="Write a Rerun recording (.rrd) here.", metavar="PATH.rrd"),
]
BackendOption = Annotated[
    str,
    typer.Option(
        help="local: this process; ray: independent units as Ray tasks.", metavar="local|ray"
    ),
]
WorkersOption = Annotated[
    int | None,
    typer.Option(
        help="CPUs of the local Ray runtime (--backend ray; default: all cores).", metavar="N"
    ),
]
AddressOption = Annotated[
    str | None,
    typer.Option(
        help="Ray cluster to join (host:port or auto; default: start a local one).",
        metavar="HOST:PORT|auto",
    ),
]
FigureOption = Annotated[
    Path | None,
    typer.Option("--figure", help="Write a PNG figure here (matplotlib).", metavar="PATH.png"),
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


def check_device_name(device: str) -> str:
    """Refuse a ``--device`` other than ``cpu``, ``cuda`` or ``cuda:N`` (by name, no torch)."""
    if re.fullmatch(r"cpu|cuda(:\d+)?", device) is None:
        raise ValueError(f"unknown device {device!r}; use cpu, cuda or cuda:N")
    return device


def check_device(device: str) -> torch.device:
    """Parse ``--device`` (``cpu``, ``cuda`` or ``cuda:N``); others, and an absent GPU,
    are input errors (the name is checked before torch is imported)."""
    check_device_name(device)
    import torch

    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda requested but no CUDA device is available")
    return dev


_TEMP_SUFFIX = re.compile(r"\.[A-Za-z0-9_]{8}(?:[0-9a-f]{24})?\.tmp")
"""Name tail of our temp files: mkstemp's 8 characters (:mod:`skillplan.io`) or the
recording's 32 hex digits (:mod:`skillplan.viz.recording`)."""


def _writable(option: str, path: Path, directory: bool) -> None:
    """Raise ``ValueError`` unless ``path`` can be (re)written by an atomic rename."""
    if path.exists() and not (path.is_dir() if directory else path.is_file()):
        kind = "not a directory" if directory else "a directory" if path.is_dir() else "not a file"
        raise ValueError(f"{option} {path} is {kind}")
    parent = (path if directory else path.parent).absolute()
    while not parent.exists():  # created by the writer (atomic writes make parents)
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: {parent} is not a directory")
    try:  # a real file, as the atomic write will make (permission bits do not bind root)
        fd, probe = tempfile.mkstemp(prefix=".skillplan-probe.", dir=parent)
    except OSError as err:
        raise ValueError(f"{option} {path}: cannot write in {parent}: {err.strerror}") from None
    os.close(fd)
    os.unlink(probe)


def check_outputs(outputs: dict[str, Path | None], directories: tuple[str, ...] = ()) -> None:
    """Check every output of a command before its work starts, and clean our stale temp files.

    Refuses two outputs on one path (``--json`` equal to ``--out`` would replace
    the checkpoint by the report), a file output that is a directory (or a
    directory output that is a file), and a target whose nearest existing parent
    is not a writable directory. Missing parent directories are fine: every
    writer creates them. Temp files left beside an output by a killed run
    (``.NAME.XXXXXXXX.tmp``) are removed.

    Args:
        outputs: option (as the user typed it, e.g. ``"--json"``) -> path; ``None``: not asked for.
        directories: the options in ``outputs`` that name directories (``collect --out``).
    """
    given = {option: p for option, p in outputs.items() if p is not None and p != STDOUT}
    seen: dict[Path, str] = {}
    for option, path in given.items():
        key = path.expanduser().resolve()
        if key in seen:
            raise ValueError(f"{seen[key]} and {option} name the same file {path}: give two paths")
        seen[key] = option
    for folder in (d for d in directories if d in given):
        root = given[folder].expanduser().resolve()
        for option, path in given.items():
            if root in path.expanduser().resolve().parents:
                raise ValueError(f"{option} {path} is inside {folder} {given[folder]}")
    for option, path in given.items():
        directory = option in directories
        _writable(option, path, directory)
        if not directory and path.parent.is_dir():
            prefix = f".{path.name}"
            for stale in path.parent.glob(f"{glob.escape(prefix)}.*.tmp"):
                if _TEMP_SUFFIX.fullmatch(stale.name[len(prefix) :]):
                    stale.unlink(missing_ok=True)


def emit(report: dict[str, Any], json_path: Path | None, summary: list[str]) -> None:
    """Print ``summary`` (or, with ``--json -``, the report) and write the report
    atomically to ``json_path`` if it names a file (:class:`~skillplan.report.Report`)."""
    report = report if isinstance(report, Report) else Report(report)
    if json_path == STDOUT:
        typer.echo(report.to_json(), nl=False)
        return
    if json_path is not None:
        report.write(json_path)
    typer.echo("\n".join(summary))
