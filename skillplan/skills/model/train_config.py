"""Training settings: :class:`TrainConfig` and the training TOML (``training/*.toml``).

Without torch, so that ``skillplan train`` refuses a bad config before loading it;
the training itself is :mod:`skillplan.skills.model.train`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from skillplan._checks import check_nonnegative_int, check_positive_int
from skillplan._paths import TRAINING_DIR, resolve_shipped
from skillplan._schema import Field, check_number, parse_table, read_toml
from skillplan.skills.model.spec import ModelSpec

__all__ = ["TrainConfig", "load_config"]


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and evaluation settings (the ``[training]`` and ``[evaluation]`` tables).

    Attributes:
        epochs: maximum passes over the training rows.
        batch_size: rows per Adam step.
        learning_rate, weight_decay: Adam (decoupled weight decay, AdamW).
        patience: stop after this many epochs without a better monitor loss.
        lr_patience: halve the learning rate after this many epochs without a better
            monitor loss (0: constant rate); the fine structure of the outcomes (a
            push slides or slips off within a centimetre of lateral offset) is fitted
            at the lower rates.
        monitor_fraction: share of the training pushes watched for early stopping.
        grad_clip: gradient norm clip.
        noop_weight: loss weight of the synthetic no-op rows (App. E.4) relative to
            the simulated ones (there are ``noops_per_push`` of them per push).
        samples: predicted samples per push for the E.3 metrics.
        sim_repeats: randomised re-executions per middle push, held-out and
            fresh (0: skip both).
        fresh_pushes: fresh middle pushes for the topple-frequency comparison (0: skip).
        onset_quantile, middle, high_from: the push classes (:mod:`~skillplan.skills.model.e3`), m.
    """

    epochs: int = 300
    batch_size: int = 512
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    patience: int = 30
    lr_patience: int = 0
    monitor_fraction: float = 0.1
    grad_clip: float = 10.0
    noop_weight: float = 1.0
    samples: int = 200
    sim_repeats: int = 20
    fresh_pushes: int = 200
    onset_quantile: float = 0.05
    middle: tuple[float, float] = (0.01, 0.04)
    high_from: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            for v in value if isinstance(value, tuple) else (value,):
                if isinstance(v, bool) or not isinstance(v, int | float):
                    raise ValueError(f"{f.name} must be a number, got {type(v).__name__} {v!r}")
                check_number(f.name, v, None, None)
        if self.lr_patience < 0:
            raise ValueError(f"lr_patience must be >= 0, got {self.lr_patience}")
        for name in ("epochs", "batch_size", "patience", "samples"):
            check_positive_int(name, getattr(self, name))
        for name in ("sim_repeats", "fresh_pushes"):
            check_nonnegative_int(name, getattr(self, name))
        if not 0 < self.monitor_fraction < 1:
            raise ValueError(f"monitor_fraction must lie in (0, 1), got {self.monitor_fraction}")
        if self.learning_rate <= 0 or self.weight_decay < 0 or self.grad_clip <= 0:
            raise ValueError("learning_rate and grad_clip must be > 0, weight_decay >= 0")
        if self.noop_weight < 0:
            raise ValueError(f"noop_weight must be >= 0, got {self.noop_weight}")
        if not 0 < self.onset_quantile < 1 or not 0 <= self.middle[0] < self.middle[1]:
            raise ValueError("onset_quantile must lie in (0, 1) and middle be a range")


_MODEL_SCHEMA = {
    "hidden": Field(list, required=False),
    "min_translation_std": Field(float, required=False),
    "min_rotation_std": Field(float, required=False),
}
_TABLES = {name: Field(dict, required=False) for name in ("model", "training", "evaluation")}


def _options_schema() -> dict[str, Field]:
    """``[training]`` and ``[evaluation]`` keys: the TrainConfig fields, typed by their defaults."""
    kinds = {int: Field(int, False), float: Field(float, False), tuple: Field(list, False)}
    return {f.name: kinds[type(f.default)] for f in fields(TrainConfig)}


def load_config(path: str | Path | None) -> tuple[dict[str, Any], TrainConfig]:
    """Read a training TOML: ``[model]`` (architecture options), ``[training]``, ``[evaluation]``.

    ``path`` is a shipped config's name (``training/NAME.toml``, e.g. ``"mdn3"``) or a path.

    Returns:
        ``(model options for ModelSpec, TrainConfig)``; defaults when ``path`` is None.

    Raises:
        ValueError: naming the file and the key: a missing or malformed file, an unknown
            table or key, a value of the wrong type, non-finite or out of range.
    """
    if path is None:
        return {}, TrainConfig()
    path = resolve_shipped(path, TRAINING_DIR, "training config", "--config")
    try:
        data = read_toml(path, "training config")
        unknown = sorted(set(data) - set(_TABLES))
        if unknown:
            raise ValueError(f"unknown tables {unknown}")
        tables = parse_table("", data, _TABLES)
        model = parse_table("[model]", tables.get("model", {}), _MODEL_SCHEMA)
        schema = _options_schema()
        options = {
            **parse_table("[training]", tables.get("training", {}), schema),
            **parse_table("[evaluation]", tables.get("evaluation", {}), schema),
        }
        if "hidden" in model:
            model["hidden"] = tuple(int(h) if float(h).is_integer() else h for h in model["hidden"])
        if "middle" in options:
            options["middle"] = tuple(options["middle"])
        ModelSpec(**model)  # the architecture options alone, checked while the file is named
        return model, TrainConfig(**options)
    except ValueError as err:
        if str(path) in str(err):
            raise
        raise ValueError(f"training config {path}: {err}") from err
