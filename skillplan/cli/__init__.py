"""Command line (``skillplan --help``). No logic of its own: it parses, calls, reports.

One submodule per command group registers its commands on the apps defined
here. Bad input raises ``ValueError`` inside the library; :func:`main` turns it
into one line on stderr and exit code 2. A command checks its arguments with the
library's light settings modules (no torch, no NumPy) before it imports what it
runs on, so ``--help`` and an argument error answer at once (``bench cli``).
"""

from __future__ import annotations

import signal
import sys
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import typer

from skillplan import __version__
from skillplan.cli.common import app, bench_app, configure_threads, plan_app

try:  # Typer 0.2x ships its own copy of Click
    from typer._click import exceptions as click_errors
except ImportError:  # older Typer runs on Click itself
    from click import exceptions as click_errors  # type: ignore[no-redef]

INTERRUPTED = 130
"""Exit code of a command stopped by SIGINT or SIGTERM (128 + SIGINT, as shells report)."""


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


@contextmanager
def _interrupt_on_sigterm() -> Iterator[None]:
    """Within the block SIGTERM ends a command as Ctrl-C (SIGINT) does: a
    ``KeyboardInterrupt``, so the ``finally`` blocks that remove temp files and stop
    workers run; a second signal during that clean-up is ignored. The previous
    handlers come back afterwards (``main`` may run inside another program's process)."""
    if threading.current_thread() is not threading.main_thread():  # handlers: main thread only
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        for sig in previous:
            signal.signal(sig, signal.SIG_IGN)
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _usage_error(err: click_errors.UsageError) -> int:
    """A Click usage error (bad value, missing option) as one line; returns its exit code."""
    if type(err).__name__ == "NoArgsIsHelpError":  # bare ``skillplan plan``: the help
        if err.format_message().strip():  # Rich has printed it already
            err.show()
        return err.exit_code
    where = f" (see {err.ctx.command_path} --help)" if err.ctx is not None else ""
    typer.echo(f"skillplan: error: {' '.join(err.format_message().split())}{where}", err=True)
    return err.exit_code


def _close_progress_bars() -> None:
    """Close the bars an interrupt left open, so the last line is not glued to one."""
    std = sys.modules.get("tqdm.std")
    for bar in list(getattr(std.tqdm, "_instances", ())) if std is not None else ():
        bar.close()


def main() -> None:
    """Console entry point: ``ValueError`` or a usage error (bad flag value, missing
    option) -> one line on stderr, exit code 2; workers that kept dying
    (:class:`~skillplan.backend.WorkerLostError`) -> one line, exit code 1; Ctrl-C or
    SIGTERM -> one line, exit code 130 (atomic writes leave no partial output); a
    warning (e.g. a mesh that is not watertight) -> one line on stderr."""
    from skillplan.backend import WorkerLostError

    configure_threads()
    warnings.showwarning = _one_line_warning
    try:
        with _interrupt_on_sigterm():
            code = app(standalone_mode=False)  # Typer: KeyboardInterrupt -> exit code 130
    except click_errors.UsageError as err:
        code = _usage_error(err)
    except typer.Abort:  # end of input at a prompt
        code = 1
    except ValueError as err:
        typer.echo(f"skillplan: error: {err}", err=True)
        code = 2
    except WorkerLostError as err:
        typer.echo(f"skillplan: error: {err}", err=True)
        code = 1
    if code == INTERRUPTED:
        _close_progress_bars()
        typer.echo("skillplan: interrupted; unfinished outputs were not written", err=True)
    sys.exit(code if isinstance(code, int) else 0)
