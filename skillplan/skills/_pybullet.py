"""``import pybullet`` without its build-time banner on stderr.

PyBullet prints ``pybullet build time: ...`` to file descriptor 2 when imported,
which would break the CLI's promise of one line on stderr for bad input. The
banner is written (unbuffered) during the import, so silencing the descriptor
for the import alone removes it and nothing else.
"""

from __future__ import annotations

import os
import sys
from typing import Any


def _import_quietly() -> Any:
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet

        return pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


pb = _import_quietly()
