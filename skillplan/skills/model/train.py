"""Training the push skill-effect models (``skillplan train``) and the App. E.3 comparison.

The train/validation split is the dataset manifest's (by shard, so a push's no-op
rows stay together). The validation split is held out entirely: early stopping
watches a *monitor* subset of the training pushes (``monitor_fraction`` of the
push indices, drawn from the seed, all rows of a push together), and the
validation split only gives the reported metrics.

The App. E.3 comparison (low, middle and high pushes; held-out rows and fresh
middle pushes re-executed in the simulator) is :mod:`skillplan.skills.model.e3`.

The model's clearance feature needs the object's hull: it is built from the
bottle recorded in the dataset's manifest (whose mesh identity must match the
shipped mesh file) inflated by the manifest's pusher radius, stored in the
checkpoint, and the card names the object (``"object"``: name, dimensions,
mesh sha256) so that a planner can refuse a model made for another object.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm.auto import tqdm

from skillplan.skills.data.dataset import DatasetError, PushDataset, load_dataset, manifest_digest
from skillplan.skills.model.checkpoint import CHECKPOINT_FORMAT
from skillplan.skills.model.e3 import CLASSES, e3_comparison, fresh_middle, tipping_height
from skillplan.skills.model.features import NUM_FEATURES
from skillplan.skills.model.networks import (
    MixtureDensityNetwork,
    ModelSpec,
    PointRegressor,
    build_model,
)
from skillplan.skills.model.train_config import TrainConfig, load_config

if TYPE_CHECKING:
    from skillplan.skills.sim.scene import SceneConfig

__all__ = ["CLASSES", "TrainConfig", "e3_comparison", "load_config", "tipping_height", "train"]


def _monitor_mask(data: PushDataset, fraction: float, gen: torch.Generator) -> torch.Tensor:
    pushes = torch.unique(data.push_index)
    count = min(max(1, round(fraction * len(pushes))), len(pushes) - 1)
    if count < 1:
        raise ValueError("the training split needs at least two pushes")
    chosen = pushes[torch.randperm(len(pushes), generator=gen)[:count]]
    return torch.isin(data.push_index, chosen)


@torch.no_grad()
def _batched_loss(
    model: MixtureDensityNetwork | PointRegressor,
    data: PushDataset,
    noop_weight: float = 1.0,
    batch: int = 4096,
) -> float:
    """The training loss over ``data`` (no-op rows weighted ``noop_weight``)."""
    weight = torch.where(data.noop, noop_weight, 1.0).to(data.initial_pose.dtype)
    total = 0.0
    for i in range(0, len(data), batch):
        s = slice(i, i + batch)
        loss = model.loss(data.initial_pose[s], data.push[s], data.final_pose[s], weight[s])
        total += float(loss) * float(weight[s].sum())
    return total / float(weight.sum())


def _object(
    root: Path, manifest: dict[str, Any]
) -> tuple[SceneConfig, torch.Tensor, dict[str, Any]]:
    """The data's scene, its object's hull planes ``[F, 4]`` (inflated by the pusher radius)
    and the object's card entry.

    Raises:
        DatasetError: if the dataset's object cannot be rebuilt (its copy differs from
            the recorded identity, or a legacy bottle dataset with other dimensions).
    """
    from skillplan.skills.data.simulate import dataset_scene
    from skillplan.skills.objects.contact import hull_planes
    from skillplan.skills.objects.geometry import ObjectGeometry

    try:
        scene = dataset_scene(root, manifest)
    except ValueError as err:
        raise DatasetError(f"{root}: {err}") from err
    geometry = ObjectGeometry.load(scene.object)
    planes = torch.from_numpy(hull_planes(geometry, scene.pusher_radius)).float()
    return scene, planes, geometry.identity()


def train(
    data_dir: str | Path,
    spec: ModelSpec,
    config: TrainConfig,
    *,
    seed: int = 0,
    device: str | torch.device = "cpu",
    progress: bool = False,
) -> tuple[MixtureDensityNetwork | PointRegressor, dict[str, Any]]:
    """Train one skill-effect model on a dataset's train split (App. E.3).

    Args:
        data_dir: a complete push dataset (``skillplan collect``).
        spec: the architecture.
        config: optimisation and evaluation settings.
        seed: seeds the initial weights, the monitor subset and the batch order.
        device: torch device for training.
        progress: show a progress bar over epochs.

    Returns:
        The best model (lowest monitor loss, on the CPU, eval mode) and the report
        (the model card's body: dataset, training, metrics, E.3 comparison).

    Raises:
        DatasetError: for a missing, incomplete, foreign or corrupt dataset.
    """
    t0 = time.perf_counter()
    train_all = load_dataset(data_dir, "train")
    heldout = load_dataset(data_dir, "val")
    scene, planes, obj = _object(Path(data_dir), train_all.manifest)
    gen = torch.Generator().manual_seed(seed)
    monitor_rows = _monitor_mask(train_all, config.monitor_fraction, gen)
    fit, monitor = train_all.subset(~monitor_rows), train_all.subset(monitor_rows)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = build_model(spec, planes)
    model.fit_normalization(fit.initial_pose, fit.push, fit.final_pose)
    if isinstance(model, MixtureDensityNetwork):
        model.seed_components(fit.initial_pose, fit.push, fit.final_pose, gen)
    model.to(device)
    fit_d, monitor_d = fit.to(device), monitor.to(device)
    weight = torch.where(fit_d.noop, config.noop_weight, 1.0).to(fit_d.initial_pose.dtype)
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
        order = torch.randperm(len(fit_d), generator=gen).to(device)
        for i in range(0, len(order), config.batch_size):
            idx = order[i : i + config.batch_size]
            loss = model.loss(
                fit_d.initial_pose[idx], fit_d.push[idx], fit_d.final_pose[idx], weight[idx]
            )
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
        model.eval()
        value = _batched_loss(model, monitor_d, config.noop_weight)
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
    train_time = time.perf_counter() - t0
    model.load_state_dict(best_state)
    model.to("cpu").eval()
    h_tip: float | None
    try:
        h_tip = tipping_height(train_all, config.onset_quantile)
    except ValueError:  # no push toppled the object: the E.3 classes do not exist
        h_tip = None
    nominal = heldout.subset(~heldout.noop)
    metrics: dict[str, Any] = {
        "val_loss": _batched_loss(model, heldout),
        "val_loss_nominal": _batched_loss(model, nominal),
        "monitor_loss": best,
        "val_loss_weighted": _batched_loss(model, heldout, config.noop_weight),
    }
    if isinstance(model, MixtureDensityNetwork):
        metrics["val_nll"], metrics["val_nll_nominal"] = (
            metrics["val_loss"],
            metrics["val_loss_nominal"],
        )
    else:
        metrics["val_nll"] = None
    manifest = train_all.manifest
    if h_tip is None:  # e.g. a flat object that no push toppled: no classes to compare
        skipped = {"skipped": "no training push toppled the object from its first resting pose"}
        e3: dict[str, Any] = {"middle": skipped}
        fresh: dict[str, Any] = skipped
    else:
        evaluated = "{desc}{n} simulated pushes [{elapsed}]"
        with tqdm(desc="evaluate: ", bar_format=evaluated, disable=not progress) as evaluation:
            evaluation.set_description("evaluate E.3 classes (re-executing middle pushes)")
            e3 = e3_comparison(
                model, heldout, h_tip, config, scene, seed=seed, tick=evaluation.update
            )
            evaluation.set_description("evaluate fresh middle pushes (PyBullet)")
            fresh = fresh_middle(model, h_tip, config, scene, seed=seed, tick=evaluation.update)
    report = {
        "format": CHECKPOINT_FORMAT,
        "model": spec.kind,
        "components": spec.components,
        "architecture": {
            **asdict(spec),
            "activation": "relu",
            "inputs": "initial pose through its height z and the gravity direction in the "
            "object frame (R^T e_z) only (SE(2)-invariant), push start and end poses in the "
            "object frame (position + 6D each), clearance of the push segment from the "
            f"object's hull inflated by the pusher radius: {NUM_FEATURES} features, standardised"
            + (
                "; taken in the canonical half of the object's mirror symmetry y -> -y, "
                "the prediction mirrored back"
                if model.mirror
                else ""
            ),
            "mirror_equivariant": model.mirror,
            "outputs": "mixture over the pose change in the initial object frame, "
            "components Gaussian in the SE(3) tangent space at their mean"
            if spec.kind == "mdn"
            else "point estimate of the pose change in the initial object frame",
        },
        "dataset": {
            "path": str(data_dir),
            "manifest_sha256": manifest_digest(data_dir),
            "fingerprint": manifest["fingerprint"],
            "pushes": manifest["pushes"],
            "rows": manifest["rows"],
            "train_rows": len(fit),
            "monitor_rows": len(monitor),
            "val_rows": len(heldout),
        },
        "object": obj,
        "seed": seed,
        "device": str(torch.device(device)),
        "training": asdict(config),
        "epochs_run": len(history),
        "best_epoch": best_epoch,
        "monitor_history": history,
        "train_time_s": train_time,
        "tipping_height_m": h_tip,
        "metrics": metrics,
        "val_nll": metrics["val_nll"],
        "e3": e3,
        "middle_push": e3["middle"],
        "middle_fresh": fresh,
        "environment": {"torch": torch.__version__, "numpy": np.__version__},
    }
    return model, report
