"""Training the push skill-effect models (``skillplan train``, Sec. 8.5, App. E.3).

:func:`train` composes the three steps: :func:`~skillplan.skills.model.fit.fit` (the
train split, early stopping on a monitor subset of it), :func:`~skillplan.skills.model.
evaluate.evaluate` (held-out losses and the App. E.3 comparison) and :func:`model_card`
(the JSON card's body). The card names the object (``"object"``: name, dimensions, mesh
sha256) so that a planner can refuse a model made for another object.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from skillplan.skills.data.dataset import manifest_digest
from skillplan.skills.model.checkpoint import CHECKPOINT_FORMAT
from skillplan.skills.model.e3 import CLASSES, e3_comparison, tipping_height
from skillplan.skills.model.evaluate import Evaluation, evaluate
from skillplan.skills.model.features import NUM_FEATURES
from skillplan.skills.model.fit import Fit, TrainingData, fit, load_training_data
from skillplan.skills.model.networks import MixtureDensityNetwork, ModelSpec, PointRegressor
from skillplan.skills.model.train_config import TrainConfig, load_config

__all__ = [
    "CLASSES",
    "TrainConfig",
    "e3_comparison",
    "load_config",
    "model_card",
    "tipping_height",
    "train",
]


def _architecture(spec: ModelSpec, mirror: bool) -> dict[str, Any]:
    """The card's ``architecture`` entry: ``spec`` and the model's inputs and outputs."""
    return {
        **asdict(spec),
        "activation": "relu",
        "inputs": "initial pose through its height z and the gravity direction in the "
        "object frame (R^T e_z) only (SE(2)-invariant), push start and end poses in the "
        "object frame (position + 6D each), clearance of the push segment from the "
        f"object's hull inflated by the pusher radius: {NUM_FEATURES} features, standardised"
        + (
            "; taken in the canonical half of the object's mirror symmetry y -> -y, "
            "the prediction mirrored back"
            if mirror
            else ""
        ),
        "mirror_equivariant": mirror,
        "outputs": "mixture over the pose change in the initial object frame, "
        "components Gaussian in the SE(3) tangent space at their mean"
        if spec.kind == "mdn"
        else "point estimate of the pose change in the initial object frame",
    }


def model_card(
    data: TrainingData,
    spec: ModelSpec,
    config: TrainConfig,
    fitted: Fit,
    evaluation: Evaluation,
    *,
    seed: int,
    device: str | torch.device,
    train_time_s: float,
) -> dict[str, Any]:
    """The model card's body: architecture, dataset, object, training and metrics."""
    manifest = data.train.manifest
    return {
        "format": CHECKPOINT_FORMAT,
        "model": spec.kind,
        "components": spec.components,
        "architecture": _architecture(spec, fitted.model.mirror),
        "dataset": {
            "path": str(data.path),
            "manifest_sha256": manifest_digest(data.path),
            "fingerprint": manifest["fingerprint"],
            "pushes": manifest["pushes"],
            "rows": manifest["rows"],
            "train_rows": fitted.train_rows,
            "monitor_rows": fitted.monitor_rows,
            "val_rows": len(data.heldout),
        },
        "object": data.object,
        "seed": seed,
        "device": str(torch.device(device)),
        "training": asdict(config),
        "epochs_run": len(fitted.history),
        "best_epoch": fitted.best_epoch,
        "monitor_history": fitted.history,
        "train_time_s": train_time_s,
        "tipping_height_m": evaluation.tipping_height_m,
        "metrics": evaluation.metrics,
        "val_nll": evaluation.metrics["val_nll"],
        "e3": evaluation.e3,
        "middle_push": evaluation.e3["middle"],
        "middle_fresh": evaluation.fresh,
        "environment": {"torch": torch.__version__, "numpy": np.__version__},
    }


def train(
    data_dir: str | Path,
    spec: ModelSpec,
    config: TrainConfig,
    *,
    seed: int = 0,
    device: str | torch.device = "cpu",
    progress: bool = False,
) -> tuple[MixtureDensityNetwork | PointRegressor, dict[str, Any]]:
    """Train one skill-effect model on a dataset's train split and evaluate it (App. E.3).

    Args:
        data_dir: a complete push dataset (``skillplan collect``).
        spec: the architecture.
        config: optimisation and evaluation settings.
        seed: seeds the initial weights, the monitor subset, the batch order and the
            evaluation's simulated pushes.
        device: torch device for training.
        progress: show a progress bar over epochs and a counter over the evaluation.

    Returns:
        The best model (lowest monitor loss, on the CPU, eval mode) and the report
        (the model card's body: dataset, training, metrics, E.3 comparison);
        ``train_time_s`` covers loading the data and fitting.

    Raises:
        DatasetError: for a missing, incomplete, foreign or corrupt dataset.
    """
    t0 = time.perf_counter()
    data = load_training_data(data_dir)
    fitted = fit(data, spec, config, seed=seed, device=device, progress=progress)
    train_time_s = time.perf_counter() - t0
    evaluation = evaluate(fitted, data, config, seed=seed, progress=progress)
    card = model_card(
        data, spec, config, fitted, evaluation, seed=seed, device=device, train_time_s=train_time_s
    )
    return fitted.model, card
