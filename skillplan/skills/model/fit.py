"""Fitting a push skill-effect model to a dataset's train split (App. E.3).

The train/validation split is the dataset manifest's (by shard, so a push's no-op
rows stay together). The validation split is held out entirely: early stopping
watches a *monitor* subset of the training pushes (``monitor_fraction`` of the
push indices, drawn from the seed, all rows of a push together), and the
validation split only gives the reported metrics
(:func:`skillplan.skills.model.evaluate.evaluate`).

The model's clearance feature needs the object's hull: it is built from the
object recorded in the dataset's manifest (whose mesh identity must match the
shipped mesh file) inflated by the manifest's pusher radius, and stored in the
checkpoint.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from tqdm.auto import tqdm

from skillplan.skills.data.dataset import DatasetError
from skillplan.skills.data.loader import PushDataset, load_dataset
from skillplan.skills.model.networks import (
    MixtureDensityNetwork,
    ModelSpec,
    PointRegressor,
    build_model,
)
from skillplan.skills.model.train_config import TrainConfig

if TYPE_CHECKING:
    from skillplan.skills.sim.scene import SceneConfig

__all__ = ["Fit", "TrainingData", "batched_loss", "fit", "load_training_data"]


@dataclass(frozen=True)
class TrainingData:
    """A dataset as training reads it.

    Attributes:
        path: the dataset directory, as given.
        train: the manifest's train split (fitted rows and monitor rows).
        heldout: the validation split, held out from fitting and early stopping.
        scene: the scene the data were collected in (object, pusher, sampling).
        planes: the object's hull planes ``[F, 4]``, inflated by the pusher radius.
        object: the object's card entry (name, dimensions, mesh sha256).
    """

    path: str | Path
    train: PushDataset
    heldout: PushDataset
    scene: SceneConfig
    planes: torch.Tensor
    object: dict[str, Any]


@dataclass
class Fit:
    """A fitted model and how fitting went.

    Attributes:
        model: the best model (lowest monitor loss), on the CPU, in eval mode.
        monitor_loss: its monitor loss.
        best_epoch: the epoch that gave it (1-based).
        history: the monitor loss after every epoch run.
        train_rows: rows fitted; ``monitor_rows``: rows watched for early stopping.
    """

    model: MixtureDensityNetwork | PointRegressor
    monitor_loss: float
    best_epoch: int
    history: list[float]
    train_rows: int
    monitor_rows: int


def load_training_data(data_dir: str | Path) -> TrainingData:
    """The splits and object of a complete push dataset (``skillplan collect``).

    Raises:
        DatasetError: for a missing, incomplete, foreign or corrupt dataset, or one whose
            object cannot be rebuilt (its copy differs from the recorded identity, or a
            legacy bottle dataset with other dimensions).
    """
    from skillplan.skills.data.simulate import dataset_scene
    from skillplan.skills.objects.contact import hull_planes
    from skillplan.skills.objects.geometry import ObjectGeometry

    root = Path(data_dir)
    train_all = load_dataset(data_dir, "train")
    heldout = load_dataset(data_dir, "val")
    try:
        scene = dataset_scene(root, train_all.manifest)
    except ValueError as err:
        raise DatasetError(f"{root}: {err}") from err
    geometry = ObjectGeometry.load(scene.object)
    planes = torch.from_numpy(hull_planes(geometry, scene.pusher_radius)).float()
    return TrainingData(data_dir, train_all, heldout, scene, planes, geometry.identity())


def _monitor_mask(data: PushDataset, fraction: float, gen: torch.Generator) -> torch.Tensor:
    """Rows ``[N]`` (bool) of ``fraction`` of the pushes, drawn from ``gen``, whole pushes."""
    pushes = torch.unique(data.push_index)
    count = min(max(1, round(fraction * len(pushes))), len(pushes) - 1)
    if count < 1:
        raise ValueError("the training split needs at least two pushes")
    chosen = pushes[torch.randperm(len(pushes), generator=gen)[:count]]
    return torch.isin(data.push_index, chosen)


@torch.no_grad()
def batched_loss(
    model: MixtureDensityNetwork | PointRegressor,
    data: PushDataset,
    noop_weight: float = 1.0,
    batch: int = 4096,
) -> float:
    """The training loss over ``data``, its mean per row (no-op rows weighted ``noop_weight``)."""
    weight = torch.where(data.noop, noop_weight, 1.0).to(data.initial_pose.dtype)
    total = 0.0
    for i in range(0, len(data), batch):
        s = slice(i, i + batch)
        loss = model.loss(data.initial_pose[s], data.push[s], data.final_pose[s], weight[s])
        total += float(loss) * float(weight[s].sum())
    return total / float(weight.sum())


def fit(
    data: TrainingData,
    spec: ModelSpec,
    config: TrainConfig,
    *,
    seed: int = 0,
    device: str | torch.device = "cpu",
    progress: bool = False,
) -> Fit:
    """Fit a model of architecture ``spec`` to ``data``'s train split, stopping early on
    the monitor loss; ``seed`` seeds the initial weights, the monitor subset and the
    batch order, ``progress`` shows a bar over the epochs."""
    gen = torch.Generator().manual_seed(seed)
    monitor_rows = _monitor_mask(data.train, config.monitor_fraction, gen)
    rows, monitor = data.train.subset(~monitor_rows), data.train.subset(monitor_rows)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = build_model(spec, data.planes)
    model.fit_normalization(rows.initial_pose, rows.push, rows.final_pose)
    if isinstance(model, MixtureDensityNetwork):
        model.seed_components(rows.initial_pose, rows.push, rows.final_pose, gen)
    model.to(device)
    rows_d, monitor_d = rows.to(device), monitor.to(device)
    weight = torch.where(rows_d.noop, config.noop_weight, 1.0).to(rows_d.initial_pose.dtype)
    opt = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    schedule = (
        torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=config.lr_patience)
        if config.lr_patience > 0
        else None
    )
    best, best_state, best_epoch, history = math.inf, copy.deepcopy(model.state_dict()), 0, []
    bar = tqdm(range(1, config.epochs + 1), desc=f"train {spec.kind}", disable=not progress)
    for epoch in bar:
        model.train()
        order = torch.randperm(len(rows_d), generator=gen).to(device)
        for i in range(0, len(order), config.batch_size):
            idx = order[i : i + config.batch_size]
            loss = model.loss(
                rows_d.initial_pose[idx], rows_d.push[idx], rows_d.final_pose[idx], weight[idx]
            )
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
        model.eval()
        value = batched_loss(model, monitor_d, config.noop_weight)
        history.append(value)
        if schedule is not None:
            schedule.step(value)
        bar.set_postfix(monitor=f"{value:.3f}", best=f"{min(best, value):.3f}")
        if value < best:
            best, best_epoch, best_state = value, epoch, copy.deepcopy(model.state_dict())
        elif epoch - best_epoch >= config.patience:
            bar.set_description(f"train {spec.kind}: stopped early at epoch {epoch}")
            break
    bar.close()
    model.load_state_dict(best_state)
    model.to("cpu").eval()
    return Fit(model, best, best_epoch, history, len(rows), len(monitor))
