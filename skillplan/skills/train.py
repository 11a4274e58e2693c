"""Training the push skill-effect models (``skillplan train``) and the App. E.3 comparison.

The train/validation split is the dataset manifest's (by shard, so a push's no-op
rows stay together). The validation split is held out entirely: early stopping
watches a *monitor* subset of the training pushes (``monitor_fraction`` of the
push indices, drawn from the seed, all rows of a push together), and the
validation split only gives the reported metrics.

App. E.3 compares the models on low, middle and high pushes of an upright bottle.
Classes are defined relative to the **measured tipping height** ``h_tip``: the
``onset_quantile`` quantile of the push heights of training pushes that toppled an
upright bottle (where toppling sets in). Low: ``h < h_tip``; middle:
``h_tip + middle[0] <= h < h_tip + middle[1]``; high: ``h >= h_tip + high_from``.
Only pushes that touched the bottle (its pose changed) count. For each class the
report gives the simulator's topple frequency, and for the model the fraction of
predicted samples that are physically plausible (in a resting pose at its resting
height: :func:`skillplan.skills.bottle.classify_poses`), upright and toppled, and
the held-out NLL (MDNs) or the point errors (regressor, which has no density).
For middle pushes the simulator's frequency is also measured afresh: each held-out
middle push is re-executed ``sim_repeats`` times under the dataset's domain
randomisation (:func:`skillplan.skills.sampling.randomized_push`).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
import torch
from tqdm.auto import tqdm

from skillplan._validation import check_positive_int
from skillplan.skills import se3
from skillplan.skills.checkpoint import CHECKPOINT_FORMAT
from skillplan.skills.dataset import PushDataset, load_dataset, manifest_digest
from skillplan.skills.models import (
    MixtureDensityNetwork,
    ModelSpec,
    PointRegressor,
    build_model,
)

__all__ = ["CLASSES", "TrainConfig", "e3_comparison", "load_config", "tipping_height", "train"]

CLASSES = ("low", "middle", "high")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and evaluation settings (the ``[training]`` and ``[evaluation]`` tables).

    Attributes:
        epochs: maximum passes over the training rows.
        batch_size: rows per Adam step.
        learning_rate, weight_decay: Adam (decoupled weight decay, AdamW).
        patience: stop after this many epochs without a better monitor loss.
        monitor_fraction: share of the training pushes watched for early stopping.
        grad_clip: gradient norm clip.
        noop_weight: loss weight of the synthetic no-op rows (App. E.4) relative to
            the simulated ones (there are ``noops_per_push`` of them per push).
        samples: predicted samples per held-out push for the E.3 metrics.
        sim_repeats: fresh randomised simulations per held-out middle push (0: skip).
        onset_quantile, middle, high_from: the push classes (module docstring), m.
    """

    epochs: int = 300
    batch_size: int = 512
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    patience: int = 30
    monitor_fraction: float = 0.1
    grad_clip: float = 10.0
    noop_weight: float = 1.0
    samples: int = 200
    sim_repeats: int = 20
    onset_quantile: float = 0.05
    middle: tuple[float, float] = (0.01, 0.04)
    high_from: float = 0.05

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "patience", "samples"):
            check_positive_int(name, getattr(self, name))
        if self.sim_repeats < 0:
            raise ValueError(f"sim_repeats must be >= 0, got {self.sim_repeats}")
        if not 0 < self.monitor_fraction < 1:
            raise ValueError(f"monitor_fraction must lie in (0, 1), got {self.monitor_fraction}")
        if self.learning_rate <= 0 or self.weight_decay < 0 or self.grad_clip <= 0:
            raise ValueError("learning_rate and grad_clip must be > 0, weight_decay >= 0")
        if self.noop_weight < 0:
            raise ValueError(f"noop_weight must be >= 0, got {self.noop_weight}")
        if not 0 < self.onset_quantile < 1 or not 0 <= self.middle[0] < self.middle[1]:
            raise ValueError("onset_quantile must lie in (0, 1) and middle be a range")


_MODEL_KEYS = ("hidden", "min_translation_std", "min_rotation_std")


def load_config(path: str | Path | None) -> tuple[dict[str, Any], TrainConfig]:
    """Read a training TOML: ``[model]`` (architecture options), ``[training]``, ``[evaluation]``.

    Returns:
        ``(model options for ModelSpec, TrainConfig)``; defaults when ``path`` is None.

    Raises:
        ValueError: for a missing or malformed file, or an unknown table or key (named).
    """
    if path is None:
        return {}, TrainConfig()
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError as err:
        raise ValueError(f"training config {path} does not exist") from err
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ValueError(f"training config {path} is not valid TOML: {err}") from err
    unknown = sorted(set(data) - {"model", "training", "evaluation"})
    if unknown:
        raise ValueError(f"training config {path}: unknown tables {unknown}")
    model = dict(data.get("model", {}))
    bad = sorted(set(model) - set(_MODEL_KEYS))
    if bad:
        raise ValueError(f"training config {path}: unknown [model] keys {bad}")
    if "hidden" in model:
        model["hidden"] = tuple(model["hidden"])
    options = {**data.get("training", {}), **data.get("evaluation", {})}
    bad = sorted(set(options) - {f.name for f in fields(TrainConfig)})
    if bad:
        raise ValueError(f"training config {path}: unknown keys {bad}")
    if "middle" in options:
        options["middle"] = tuple(options["middle"])
    return model, TrainConfig(**options)


def _moved(data: PushDataset) -> torch.Tensor:
    return (data.final_pose != data.initial_pose).any(-1)


def tipping_height(data: PushDataset, quantile: float = 0.05) -> float:
    """Measured tipping height (m): ``quantile`` of the heights of pushes that toppled.

    Counts simulated pushes of an upright bottle (``initial_resting == 0``) that
    left it lying (``final_resting`` 1 or 2).

    Raises:
        ValueError: if no push in ``data`` toppled an upright bottle.
    """
    toppled = ~data.noop & (data.initial_resting == 0) & (data.final_resting > 0)
    if not bool(toppled.any()):
        raise ValueError("no push in the training data toppled an upright bottle")
    return float(torch.quantile(data.push_height[toppled].double(), quantile))


def _classes(data: PushDataset, h_tip: float, config: TrainConfig) -> dict[str, torch.Tensor]:
    base = ~data.noop & (data.initial_resting == 0) & _moved(data)
    h = data.push_height.double() - h_tip
    return {
        "low": base & (h < 0),
        "middle": base & (h >= config.middle[0]) & (h < config.middle[1]),
        "high": base & (h >= config.high_from),
    }


def _resting(poses: torch.Tensor) -> np.ndarray:
    from skillplan.skills.bottle import BottleGeometry, classify_poses

    p = poses.detach().double().cpu().numpy()
    return classify_poses(p[..., 3:], list(BottleGeometry.build().poses), p[..., 2])


def _simulate_topples(data: PushDataset, repeats: int, seed: int) -> float:
    """Topple frequency of the pushes in ``data`` re-executed ``repeats`` times each."""
    from skillplan.skills.sampling import randomized_push
    from skillplan.skills.scene import PushScene, SceneConfig

    config = SceneConfig.from_dict(data.manifest["scene"])
    toppled = []
    with PushScene(config) as scene:
        for i in range(len(data)):
            pose = data.initial_pose[i].double().numpy()
            start, end = data.push_start[i].double().numpy(), data.push_end[i].double().numpy()
            for r in range(repeats):
                sample = randomized_push(
                    scene.geometry,
                    config.sampling,
                    pose,
                    start,
                    end,
                    config.pusher_radius,
                    seed=int(np.random.SeedSequence([seed, i, r]).generate_state(1)[0]),
                )
                toppled.append(scene.execute(sample).final_resting > 0)
    return float(np.mean(toppled))


@torch.no_grad()
def e3_comparison(
    model: MixtureDensityNetwork | PointRegressor,
    heldout: PushDataset,
    h_tip: float,
    config: TrainConfig,
    *,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """App. E.3 metrics per push class on held-out data (see the module docstring).

    Returns:
        ``{class: {"pushes", "sim_topple_freq", "plausible_frac", "upright_frac",
        "topple_frac", "nll" (None for the regressor), "position_error_m",
        "rotation_error_rad", ...}}``; ``middle`` also has ``sim_topple_freq_fresh``
        and, for MDNs, ``move_prob`` (mean probability that the object moves) and
        ``mode_weights`` (mean weight of the components whose mean pose is
        upright / lying / neither).
    """
    gen = torch.Generator().manual_seed(seed)
    out: dict[str, dict[str, Any]] = {}
    for name, mask in _classes(heldout, h_tip, config).items():
        d = heldout.subset(mask)
        row: dict[str, Any] = {"pushes": len(d)}
        if len(d) == 0:
            out[name] = row
            continue
        row["sim_topple_freq"] = float((d.final_resting > 0).double().mean())
        init = d.initial_pose.unsqueeze(1).expand(-1, config.samples, 7)
        pred = _resting(model.sample(init, d.push.unsqueeze(1), gen))  # [P, S]
        row["plausible_frac"] = float((pred >= 0).mean())
        row["upright_frac"] = float((pred == 0).mean())
        row["topple_frac"] = float((pred > 0).mean())
        if isinstance(model, MixtureDensityNetwork):
            row["nll"] = float(-model.log_prob(d.initial_pose, d.push, d.final_pose).mean())
            mix = model.mixture(d.initial_pose, d.push)
            mean_pose = se3.apply_delta(
                d.initial_pose.unsqueeze(1).expand(-1, mix.loc.shape[1], 7), mix.loc, mix.rot
            )
            kind = _resting(mean_pose)  # [P, K]
            w = mix.weights.double().numpy()
            row["move_prob"] = float(mix.move_logit.sigmoid().mean())
            row["mode_weights"] = {
                "upright": float((w * (kind == 0)).sum(1).mean()),
                "lying": float((w * (kind > 0)).sum(1).mean()),
                "neither": float((w * (kind < 0)).sum(1).mean()),
            }
        else:
            row["nll"] = None
            pos, rot = model.errors(d.initial_pose, d.push, d.final_pose)
            row["position_error_m"] = float(pos.mean())
            row["rotation_error_rad"] = float(rot.mean())
        if name == "middle" and config.sim_repeats > 0:
            row["sim_topple_freq_fresh"] = _simulate_topples(d, config.sim_repeats, seed)
            row["sim_repeats"] = config.sim_repeats
        out[name] = row
    return out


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
    gen = torch.Generator().manual_seed(seed)
    monitor_rows = _monitor_mask(train_all, config.monitor_fraction, gen)
    fit, monitor = train_all.subset(~monitor_rows), train_all.subset(monitor_rows)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = build_model(spec)
    model.fit_normalization(fit.initial_pose, fit.push, fit.final_pose)
    if isinstance(model, MixtureDensityNetwork):
        model.seed_components(fit.initial_pose, fit.final_pose, gen)
    model.to(device)
    fit_d, monitor_d = fit.to(device), monitor.to(device)
    weight = torch.where(fit_d.noop, config.noop_weight, 1.0).to(fit_d.initial_pose.dtype)
    opt = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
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
        bar.set_postfix(monitor=f"{value:.3f}", best=f"{min(best, value):.3f}")
        if value < best:
            best, best_epoch, best_state = value, epoch, copy.deepcopy(model.state_dict())
        elif epoch - best_epoch >= config.patience:
            break
    train_time = time.perf_counter() - t0
    model.load_state_dict(best_state)
    model.to("cpu").eval()
    h_tip = tipping_height(train_all, config.onset_quantile)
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
    e3 = e3_comparison(model, heldout, h_tip, config, seed=seed)
    manifest = train_all.manifest
    report = {
        "format": CHECKPOINT_FORMAT,
        "model": spec.kind,
        "components": spec.components,
        "architecture": {
            **asdict(spec),
            "activation": "relu",
            "inputs": "initial pose (position + 6D rotation), push start and end poses in "
            "the object frame (position + 6D each): 27 features, standardised",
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
        "seed": seed,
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
        "environment": {"torch": torch.__version__, "numpy": np.__version__},
    }
    return model, report
