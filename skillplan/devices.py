"""Running a task's tensor code on a torch device (``--device``).

Inside :func:`on_device`, torch's factory functions (``zeros``, ``randn``,
``tensor``, ``as_tensor``, ...) create their tensors on that device, and
:func:`seeded_generator` makes generators there, so code written once runs on
the CPU or a GPU. On the CPU nothing changes: the same seed gives the same
numbers as without it. A seed's numbers on a GPU differ from the CPU's (another
random stream), not their distribution.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["check_recording", "on_device", "seeded_generator"]


@contextmanager
def on_device(device: str | torch.device) -> Iterator[torch.device]:
    """Make ``device`` torch's default device for the block; yields it."""
    dev = torch.device(device)
    if dev.type == "cpu":
        yield dev
        return
    with dev:
        yield dev


def seeded_generator(seed: int) -> torch.Generator:
    """A generator seeded with ``seed`` on the default device (the CPU outside
    :func:`on_device`)."""
    return torch.Generator(torch.get_default_device()).manual_seed(int(seed))


def check_recording(device: str | torch.device, *paths: object) -> None:
    """Recordings (``--rerun``, ``--figure``) are drawn from a CPU run's tensors."""
    if torch.device(device).type != "cpu" and any(p is not None for p in paths):
        raise ValueError("--rerun and --figure record a CPU run: leave out --device or them")
