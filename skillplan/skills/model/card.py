"""A checkpoint's files before its tensors: the path, the JSON model card beside it.

Apart from :mod:`skillplan.skills.model.checkpoint` (which loads the weights with torch),
so that a command refuses a missing checkpoint or a bad card before loading torch.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from skillplan._schema import read_json

__all__ = ["CHECKPOINT_FORMAT", "card_path", "checkpoint_file", "read_card"]

CHECKPOINT_FORMAT = "skillplan-push-model/2"
"""Version 2: SE(2)-invariant features with the contact clearance (hull planes stored)."""


def card_path(checkpoint: str | Path) -> Path:
    """The JSON model card beside a checkpoint (``X.safetensors`` -> ``X.json``)."""
    return Path(checkpoint).with_suffix(".json")


_SHA256 = re.compile(r"[0-9a-f]{64}")


def checkpoint_file(path: str | Path) -> Path:
    """``path`` if it is a file: a missing checkpoint or a directory is refused by name."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"model checkpoint {path} is a directory")
    if not path.exists():
        raise ValueError(f"model checkpoint {path} does not exist")
    return path


def read_card(checkpoint: str | Path) -> dict[str, Any]:
    """The model card beside ``checkpoint``, checked to be a JSON object with a weights sha256.

    Raises:
        ValueError: naming the card: missing, not UTF-8, not JSON, not an object, or
            without a well-formed ``weights_sha256``.
    """
    path = card_path(checkpoint)
    card = read_json(path, "model card")
    if not isinstance(card, dict):
        raise ValueError(f"model card {path} must hold a JSON object, got {type(card).__name__}")
    digest = card.get("weights_sha256")
    if digest is None:
        raise ValueError(
            f"model card {path} has no weights_sha256 (written before skillplan checked "
            "weights): retrain the model with the command in its card"
        )
    if not isinstance(digest, str) or _SHA256.fullmatch(digest) is None:
        raise ValueError(f"model card {path}: weights_sha256 must be 64 hex digits, got {digest!r}")
    return card
