"""Where the repository's data lives (scenes, objects, furniture, models, training configs).

The package is installed from the repository (``pip install -e .``), so the data
directory is found next to the package rather than copied into it.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "DATA_DIR",
    "DEFAULT_MODEL",
    "FURNITURE_DIR",
    "MODELS_DIR",
    "OBJECTS_DIR",
    "SCENES_DIR",
    "TRAINING_DIR",
    "scene_file",
    "source_tree",
]

REPO_DIR = Path(__file__).resolve().parents[1]
DATA_DIR = REPO_DIR / "data"
SCENES_DIR = DATA_DIR / "scenes"
MODELS_DIR = DATA_DIR / "models"
OBJECTS_DIR = DATA_DIR / "objects"
FURNITURE_DIR = DATA_DIR / "furniture"
TRAINING_DIR = REPO_DIR / "training"
DEFAULT_MODEL = MODELS_DIR / "push-mdn3.safetensors"
"""The shipped push model of the bottle (``skillplan solve``'s default for its scenes)."""


def resolve_shipped(name_or_path: str | Path, directory: Path, what: str, option: str) -> Path:
    """The TOML file a ``--scene``/``--config`` value names: a shipped name or a path.

    A bare name (no ``/``, no ``.toml``) is ``directory/NAME.toml``; anything else is a
    path relative to the current directory.

    Args:
        name_or_path: the value given.
        directory: where the shipped files live.
        what: the kind of file, for messages (``"scene"``, ``"training config"``).
        option: the command-line option, for the hint (``"--scene"``).

    Raises:
        ValueError: one line: an unknown name (listing the shipped ones), a directory,
            or a missing path (with ``did you mean OPTION NAME?`` when its file name
            is a shipped one).
    """
    text = str(name_or_path)
    known = sorted(p.stem for p in directory.glob("*.toml"))
    if not isinstance(name_or_path, Path) and "/" not in text and not text.endswith(".toml"):
        path = directory / f"{text}.toml"
        if not path.is_file():
            raise ValueError(f"unknown {what} {text!r}; shipped: {', '.join(known)}")
        return path
    path = Path(name_or_path)
    if path.is_dir():
        raise ValueError(f"{what} {path} is a directory, not a TOML file")
    if not path.is_file():
        hint = f"; did you mean {option} {path.stem}?" if path.stem in known else ""
        raise ValueError(f"{what} file {path} does not exist{hint}")
    return path


def scene_file(name_or_path: str | Path) -> Path:
    """The TOML file of a ``--scene`` value: a shipped scene's name or a path
    (:func:`resolve_shipped`; its errors)."""
    return resolve_shipped(name_or_path, SCENES_DIR, "scene", "--scene")


def source_tree(path: str | Path) -> Path:
    """``path`` if it holds a ``skillplan`` package (a ``--before`` tree), else ``ValueError``."""
    root = Path(path).expanduser().resolve()
    if not (root / "skillplan" / "__init__.py").is_file():
        raise ValueError(f"--before {path} holds no skillplan package (skillplan/__init__.py)")
    return root
