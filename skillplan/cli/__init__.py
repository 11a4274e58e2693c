"""Command line (``skillplan --help``). No logic of its own: it parses, calls, reports.

One submodule per command group registers its commands on the apps defined
here. Bad input raises ``ValueError`` inside the library; :func:`main` turns it
into one line on stderr and exit code 2.
"""

from __future__ import annotations

import sys
import warnings
from typing import Any

import typer

from skillplan import __version__
from skillplan.cli.common import app, bench_app, configure_threads, plan_app


def _version(value: bool) -> None:
    if value:
        typer.echo(f"skillplan {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Show the version."
    ),
) -> None:
    """Plan robot actions under uncertainty to goal distributions.

    Example: skillplan solve --scene cabinet-dense --execute 50 --rerun solve.rrd
    """


# Command modules register themselves on import (keep this list to working commands).
from skillplan.cli import bench as _bench  # noqa: E402, F401
from skillplan.cli import collect as _collect  # noqa: E402, F401
from skillplan.cli import plan_arm as _plan_arm  # noqa: E402, F401
from skillplan.cli import plan_ball as _plan_ball  # noqa: E402, F401
from skillplan.cli import plan_dubins as _plan_dubins  # noqa: E402, F401
from skillplan.cli import plan_intercept as _plan_intercept  # noqa: E402, F401
from skillplan.cli import reproduce as _reproduce  # noqa: E402, F401
from skillplan.cli import solve as _solve  # noqa: E402, F401
from skillplan.cli import train as _train  # noqa: E402, F401

for _name, _group in (("plan", plan_app), ("bench", bench_app)):
    if _group.registered_commands:
        app.add_typer(_group, name=_name)


def _one_line_warning(message: Warning | str, *args: Any, **kwargs: Any) -> None:
    typer.echo(f"skillplan: warning: {message}", err=True)


def main() -> None:
    """Console entry point: ``ValueError`` -> one line on stderr, exit code 2; workers
    that kept dying (:class:`~skillplan.backend.WorkerLostError`) -> one line, exit code 1;
    a warning (e.g. a mesh that is not watertight) -> one line on stderr."""
    from skillplan.backend import WorkerLostError

    configure_threads()
    warnings.showwarning = _one_line_warning
    try:
        app()
    except ValueError as err:
        typer.echo(f"skillplan: error: {err}", err=True)
        sys.exit(2)
    except WorkerLostError as err:
        typer.echo(f"skillplan: error: {err}", err=True)
        sys.exit(1)
