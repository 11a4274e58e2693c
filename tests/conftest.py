"""Shared fixtures: keep tools that write to the home directory inside a temp dir."""

from __future__ import annotations

import os

# As the CLI does: one thread for every OpenMP/BLAS library, set before any loads (a
# library loaded later, such as SciPy's own OpenBLAS, reads it then), so in-process
# runs do exactly the arithmetic of a CLI process.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest
import torch


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("MPLCONFIGDIR", str(home / "mpl"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(home / "cache"))
    monkeypatch.setenv("XDG_DATA_HOME", str(home / "data"))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(home / "config"))
    monkeypatch.setenv("JUPYTER_CONFIG_DIR", str(home / "jupyter"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    yield


@pytest.fixture(autouse=True)
def _seeded() -> None:
    torch.manual_seed(0)


_BLAS_LIMIT = pytest.StashKey[object]()


def pytest_configure(config: pytest.Config) -> None:
    """One intra-op thread and a one-thread BLAS, as the CLI uses (small ops; threads
    only add sync cost), also for libraries loaded before this file."""
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    config.stash[_BLAS_LIMIT] = threadpool_limits(1)  # held for the whole session
