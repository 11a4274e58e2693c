"""Skill-effect model checkpoints: safetensors weights, the architecture in the metadata.

Loading reads the safetensors header and tensors only (no ``torch.load``, nothing
unpickled), rebuilds the architecture recorded in the metadata and checks the
tensors against it. The JSON model card is written beside the checkpoint by
``skillplan train`` (:func:`card_path`).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from skillplan.io import atomic_write_bytes
from skillplan.skills.models import (
    MixtureDensityNetwork,
    ModelSpec,
    PointRegressor,
    SkillEffectModel,
    build_model,
)

__all__ = ["CHECKPOINT_FORMAT", "card_path", "load_model", "save_model"]

CHECKPOINT_FORMAT = "skillplan-push-model/2"
"""Version 2: SE(2)-invariant features with the contact clearance (hull planes stored)."""


def card_path(checkpoint: str | Path) -> Path:
    """The JSON model card beside a checkpoint (``X.safetensors`` -> ``X.json``)."""
    return Path(checkpoint).with_suffix(".json")


def save_model(model: SkillEffectModel, path: str | Path) -> Path:
    """Write the weights and normalisation as safetensors, architecture in its metadata."""
    from safetensors.torch import save

    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    metadata = {"format": CHECKPOINT_FORMAT, "spec": json.dumps(asdict(model.spec))}
    return atomic_write_bytes(path, save(tensors, metadata=metadata))


def load_model(path: str | Path, kind: str | None = None) -> MixtureDensityNetwork | PointRegressor:
    """Load a checkpoint written by :func:`save_model` (safetensors only; nothing unpickled).

    Args:
        path: the ``.safetensors`` file.
        kind: if given, the architecture expected (``"mdn"`` or ``"regressor"``).

    Raises:
        ValueError: naming the file, if it is missing, not a skillplan model
            checkpoint, holds another architecture than ``kind``, or its tensors
            do not match its declared architecture.
    """
    from safetensors import safe_open
    from safetensors.torch import load

    path = Path(path)
    try:
        data = path.read_bytes()
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
        tensors = load(data)
    except FileNotFoundError as err:
        raise ValueError(f"model checkpoint {path} does not exist") from err
    except Exception as err:  # safetensors raises its own error types on bad headers
        raise ValueError(f"{path} is not a readable safetensors checkpoint: {err}") from err
    if metadata.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a {CHECKPOINT_FORMAT} checkpoint")
    try:
        spec = ModelSpec.from_dict(json.loads(metadata["spec"]))
    except (KeyError, json.JSONDecodeError, ValueError) as err:
        raise ValueError(f"{path} has an unreadable architecture: {err}") from err
    if kind is not None and spec.kind != kind:
        raise ValueError(f"{path} holds a {spec.kind} model (architecture {spec}), not {kind}")
    planes = tensors.get("hull_planes")
    if planes is None:
        raise ValueError(f"{path} does not match its architecture {spec}: no hull_planes tensor")
    try:
        model = build_model(spec, planes)
        model.load_state_dict(tensors, strict=True)
    except (RuntimeError, ValueError) as err:
        first = str(err).splitlines()[1].strip() if "\n" in str(err) else str(err)
        raise ValueError(f"{path} does not match its architecture {spec}: {first}") from err
    return model.eval()
