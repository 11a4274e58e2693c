"""``import pybullet`` without its build-time banner on stderr; PyBullet calls without its prints.

PyBullet prints ``pybullet build time: ...`` to file descriptor 2 when imported,
which would break the CLI's promise of one line on stderr for bad input. The
banner is written (unbuffered) during the import, so silencing the descriptor
for the import alone removes it and nothing else. Loading a URDF prints its
warnings and errors (``b3Warning``, ``b3Error``) to descriptor 1 as well, which
would break ``--json -``: :func:`quiet` silences both around such a call.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["pb", "quiet"]


@contextmanager
def quiet() -> Iterator[None]:
    """Send file descriptors 1 and 2 to the null device for the ``with`` block."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, ValueError):  # no real descriptors (an embedding host): nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _import_quietly() -> Any:
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with quiet():
        import pybullet

        return pybullet


pb = _import_quietly()
