"""Where the repository's data lives (scenes, meshes, the shipped model).

The package is installed from the repository (``pip install -e .``), so the data
directory is found next to the package rather than copied into it.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DATA_DIR", "MODELS_DIR", "SCENES_DIR"]

DATA_DIR = Path(__file__).resolve().parents[1] / "data"
SCENES_DIR = DATA_DIR / "scenes"
MODELS_DIR = DATA_DIR / "models"
