"""The tutorials in ``notebooks/`` execute without error (nbclient) and are stored executed.

Each notebook runs in a fresh scratch directory on a kernel that is this
interpreter (the venv's python), registered in a temporary ``JUPYTER_PATH``; the
notebooks assert what their markdown says the reader should see. Running this file
as a script re-executes every notebook and stores its outputs:
``.venv/bin/python tests/test_notebooks.py``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
KERNEL = "skillplan-venv"


def install_kernel(share: Path) -> None:
    """Write a kernelspec ``KERNEL`` running ``sys.executable`` under ``share/kernels``."""
    spec = share / "kernels" / KERNEL
    spec.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    spec_json = {"argv": argv, "display_name": "skillplan (venv)", "language": "python"}
    (spec / "kernel.json").write_text(json.dumps(spec_json))


def execute(path: Path, workdir: Path) -> nbformat.NotebookNode:
    """Run the notebook at ``path`` with ``workdir`` as its working directory."""
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb,
        timeout=300,
        kernel_name=KERNEL,
        record_timing=False,
        resources={"metadata": {"path": str(workdir)}},
    )
    client.execute()
    return nb


def images(nb: nbformat.NotebookNode) -> int:
    return sum(
        "image/png" in out.get("data", {})
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
    )


@pytest.fixture
def jupyter_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Kernelspec, runtime and IPython dirs in tmp; the kernel's own inline backend."""
    install_kernel(tmp_path / "share")
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "share"))
    monkeypatch.setenv("JUPYTER_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "runtime"))
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # Agg (conftest) would hide the figures
    spec = KernelSpecManager().get_kernel_spec(KERNEL)
    assert spec.argv[0] == sys.executable
    work = tmp_path / "work"
    work.mkdir()
    return work


def test_there_are_three_tutorials():
    names = [p.name for p in NOTEBOOKS]
    assert names[:3] == [
        "01-goal-distributions.ipynb",
        "02-uncertainty-as-a-resource.ipynb",
        "03-skill-planning.ipynb",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes_and_is_stored_executed(path: Path, jupyter_env: Path):
    stored = nbformat.read(path, as_version=4)
    nbformat.validate(stored)
    assert "What you should see" in stored.cells[0].source
    code = [c for c in stored.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code), "store the notebook executed"
    assert images(stored) >= 1 and path.stat().st_size < 600_000
    stored.cells.append(nbformat.v4.new_code_cell("import sys; print(sys.executable)"))
    nbformat.write(stored, jupyter_env / path.name)
    nb = execute(jupyter_env / path.name, jupyter_env)  # raises CellExecutionError on errors
    assert images(nb) == images(stored)
    assert nb.cells[-1].outputs[0]["text"].strip() == sys.executable


if __name__ == "__main__":  # re-execute the notebooks and store their outputs
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["JUPYTER_PATH"] = str(Path(tmp) / "share")
        os.environ.pop("MPLBACKEND", None)
        install_kernel(Path(tmp) / "share")
        for nb_path in sys.argv[1:] or NOTEBOOKS:
            executed = execute(Path(nb_path), Path(tmp))
            executed.metadata["kernelspec"] = {
                "name": "python3",
                "display_name": "Python 3",
                "language": "python",
            }
            nbformat.write(executed, nb_path)
            print(f"{nb_path}: {images(executed)} figures")
