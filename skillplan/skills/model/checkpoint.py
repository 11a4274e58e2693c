"""Skill-effect model checkpoints: safetensors weights, the architecture in the metadata.

Loading reads the safetensors header and tensors only (no ``torch.load``, nothing
unpickled), rebuilds the architecture recorded in the metadata and checks the
tensors against it. The JSON model card beside the checkpoint (:func:`card_path`)
carries the sha256 of the weights file (``weights_sha256``), checked on every
load: flipped bytes inside the tensor data leave the safetensors header valid, and
only the checksum notices them. A card without the key (written before it
existed) is refused, not warned about: such a checkpoint cannot be told apart from
a corrupted one; retraining with the card's command writes a new card.

:func:`save_model` writes the card first and the weights second (each atomically),
so a checkpoint never exists without its card; a kill between the two leaves a
card whose checksum the old (or missing) weights fail, which loading reports. The
header is written with its keys sorted (:func:`canonical_header`): safetensors lays the
metadata out in a per-process hash order, which would give one model two checksums.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from skillplan.io import atomic_write_bytes, atomic_write_json
from skillplan.skills.model.card import CHECKPOINT_FORMAT, card_path, checkpoint_file, read_card
from skillplan.skills.model.networks import (
    MixtureDensityNetwork,
    ModelSpec,
    PointRegressor,
    SkillEffectModel,
    build_model,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "canonical_header",
    "card_path",
    "load_model",
    "read_card",
    "save_model",
]


def canonical_header(data: bytes) -> bytes:
    """The same safetensors file with its JSON header's keys sorted (metadata included).

    The header (8-byte little-endian length, JSON, space padding to 8 bytes) is re-written
    compact with sorted keys; the tensor bytes and their offsets are untouched, so the file
    loads to the same tensors and metadata and its bytes depend on the contents only.
    """
    size = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + size])
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return len(text).to_bytes(8, "little") + text + data[8 + size :]


def save_model(
    model: SkillEffectModel, path: str | Path, card: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Write the card, then the weights and normalisation as safetensors.

    Args:
        model: the trained model.
        path: the ``.safetensors`` file; the card goes to :func:`card_path`.
        card: the card's body (default: the format and the architecture only).

    Returns:
        The card as written: ``card`` with ``weights_sha256`` added.
    """
    from safetensors.torch import save

    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    metadata = {"format": CHECKPOINT_FORMAT, "spec": json.dumps(asdict(model.spec))}
    data = canonical_header(save(tensors, metadata=metadata))
    body = (
        card
        if card is not None
        else {"format": CHECKPOINT_FORMAT, "architecture": asdict(model.spec)}
    )
    written = {**body, "weights_sha256": hashlib.sha256(data).hexdigest()}
    atomic_write_json(card_path(path), written)
    try:
        atomic_write_bytes(path, data)
    except BaseException:  # interrupted or failed: no card without its weights
        card_path(path).unlink(missing_ok=True)
        raise
    return written


def _check_finite(path: Path, tensors: dict[str, torch.Tensor]) -> None:
    """Refuse NaN/inf anywhere and a non-positive standardisation scale (it divides)."""
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise ValueError(f"{path}: tensor {name} holds NaN or inf")
    for name in ("input_std", "delta_scale"):
        if name in tensors and not bool((tensors[name] > 0).all()):
            raise ValueError(f"{path}: tensor {name} must be positive (it divides the data)")


def load_model(path: str | Path, kind: str | None = None) -> MixtureDensityNetwork | PointRegressor:
    """Load a checkpoint written by :func:`save_model` (safetensors only; nothing unpickled).

    Args:
        path: the ``.safetensors`` file.
        kind: if given, the architecture expected (``"mdn"`` or ``"regressor"``).

    Raises:
        ValueError: naming the file, if it is missing, not a skillplan model
            checkpoint, its card is missing or its sha256 differs from the card's,
            it holds another architecture than ``kind``, its tensors do not match
            its declared architecture or hold NaN/inf (or a scale that is not positive).
    """
    from safetensors import safe_open
    from safetensors.torch import load

    path = checkpoint_file(path)
    try:
        data = path.read_bytes()
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
        tensors = load(data)
    except Exception as err:  # safetensors raises its own error types on bad headers
        raise ValueError(f"{path} is not a readable safetensors checkpoint: {err}") from err
    if metadata.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a {CHECKPOINT_FORMAT} checkpoint")
    expected = read_card(path)["weights_sha256"]
    if hashlib.sha256(data).hexdigest() != expected:
        raise ValueError(
            f"{path} is corrupt or was replaced: its sha256 differs from weights_sha256 in "
            f"its card {card_path(path)}"
        )
    try:
        spec = ModelSpec.from_dict(json.loads(metadata["spec"]))
    except (KeyError, json.JSONDecodeError, ValueError) as err:
        raise ValueError(f"{path} has an unreadable architecture: {err}") from err
    if kind is not None and spec.kind != kind:
        raise ValueError(f"{path} holds a {spec.kind} model (architecture {spec}), not {kind}")
    _check_finite(path, tensors)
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
