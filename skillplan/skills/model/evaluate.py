"""Evaluating a fitted push model: held-out losses and the App. E.3 comparison.

The losses are those of training (:func:`skillplan.skills.model.fit.batched_loss`) on
the validation split; the E.3 comparison (low, middle and high pushes; held-out rows and
fresh middle pushes re-executed in the simulator) is :mod:`skillplan.skills.model.e3`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from tqdm.auto import tqdm

from skillplan.skills.model.e3 import e3_comparison, fresh_middle, tipping_height
from skillplan.skills.model.fit import Fit, TrainingData, batched_loss
from skillplan.skills.model.networks import MixtureDensityNetwork
from skillplan.skills.model.train_config import TrainConfig

__all__ = ["Evaluation", "evaluate"]

NO_TOPPLE = {"skipped": "no training push toppled the object from its first resting pose"}
"""The E.3 entries of a dataset in which no push toppled the object (e.g. a flat one)."""


@dataclass
class Evaluation:
    """What the model card reports about a fitted model.

    Attributes:
        metrics: held-out losses (``val_loss``, ``val_loss_nominal``, ``monitor_loss``,
            ``val_loss_weighted``; ``val_nll`` and ``val_nll_nominal`` for a mixture,
            ``val_nll = None`` for a point regressor).
        tipping_height_m: the E.3 onset height, ``None`` where no push toppled the object.
        e3: the E.3 classes (``middle`` among them), or :data:`NO_TOPPLE`'s entry.
        fresh: fresh middle pushes re-executed in PyBullet, or :data:`NO_TOPPLE`.
    """

    metrics: dict[str, Any]
    tipping_height_m: float | None
    e3: dict[str, Any]
    fresh: dict[str, Any]


def evaluate(
    fitted: Fit, data: TrainingData, config: TrainConfig, *, seed: int = 0, progress: bool = False
) -> Evaluation:
    """Losses on ``data``'s held-out split and the E.3 comparison (App. E.3) of
    ``fitted.model``; ``seed`` seeds the simulated pushes, ``progress`` shows a counter."""
    model, heldout = fitted.model, data.heldout
    h_tip: float | None
    try:
        h_tip = tipping_height(data.train, config.onset_quantile)
    except ValueError:  # no push toppled the object: the E.3 classes do not exist
        h_tip = None
    nominal = heldout.subset(~heldout.noop)
    metrics: dict[str, Any] = {
        "val_loss": batched_loss(model, heldout),
        "val_loss_nominal": batched_loss(model, nominal),
        "monitor_loss": fitted.monitor_loss,
        "val_loss_weighted": batched_loss(model, heldout, config.noop_weight),
    }
    if isinstance(model, MixtureDensityNetwork):
        metrics["val_nll"], metrics["val_nll_nominal"] = (
            metrics["val_loss"],
            metrics["val_loss_nominal"],
        )
    else:
        metrics["val_nll"] = None
    if h_tip is None:
        return Evaluation(metrics, None, {"middle": dict(NO_TOPPLE)}, dict(NO_TOPPLE))
    evaluated = "{desc}{n} simulated pushes [{elapsed}]"
    with tqdm(desc="evaluate: ", bar_format=evaluated, disable=not progress) as evaluation:
        evaluation.set_description("evaluate E.3 classes (re-executing middle pushes)")
        e3 = e3_comparison(
            model, heldout, h_tip, config, data.scene, seed=seed, tick=evaluation.update
        )
        evaluation.set_description("evaluate fresh middle pushes (PyBullet)")
        fresh = fresh_middle(model, h_tip, config, data.scene, seed=seed, tick=evaluation.update)
    return Evaluation(metrics, h_tip, e3, fresh)
