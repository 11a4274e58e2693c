"""The App. E.3 comparison of skill-effect models on low, middle and high pushes.

Classes are defined relative to the **measured tipping height** ``h_tip``: the
``onset_quantile`` quantile of the push heights of training pushes that toppled an
upright bottle (where toppling sets in). For any object, "upright" is its first
resting pose (the bottle's upright; else the most probable) and "toppled" any other.
Low: ``h < h_tip``; middle: ``h_tip + middle[0] <= h < h_tip + middle[1]``; high:
``h >= h_tip + high_from``.

Two evaluations, both reported:

- **Held-out rows** (:func:`e3_comparison`): pushes of an upright bottle in the
  validation shards that touched it (its pose changed). Per class the simulator's
  topple frequency in those rows, and for the model the fraction of predicted
  samples that are physically plausible (in a resting pose at its resting height:
  :func:`skillplan.skills.objects.geometry.classify_poses`), upright and toppled, and the
  held-out NLL (MDNs) or the point errors (regressor, which has no density). The
  rows are selected on their outcome (the bottle moved), which the model's
  samples are not (they include its probability of a miss), so for the middle
  pushes the rows are also re-executed ``sim_repeats`` times each.
- **Fresh middle pushes** (:func:`fresh_middle`), the topple-frequency comparison:
  ``fresh_pushes`` pushes drawn from the data's own push distribution (seeds
  disjoint from any dataset's), kept when the bottle is upright, the height is in
  the middle class and the nominal swept pusher touches the hull (the
  simulator's own geometric test; nothing about the outcome). Each is executed
  ``sim_repeats`` times under exactly the dataset's randomisation
  (:func:`skillplan.skills.sim.sampling.sample_push` with ``execution``) and the model
  draws ``samples`` outcomes for it; both frequencies count the same event
  (final pose lying, :func:`~skillplan.skills.objects.geometry.classify_poses`) over the
  same pushes, misses included on both sides.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from skillplan.skills.data.loader import PushDataset
from skillplan.skills.model import se3
from skillplan.skills.model.networks import MixtureDensityNetwork, PointRegressor
from skillplan.skills.objects.geometry import ObjectGeometry, RestingPose, classify_poses

if TYPE_CHECKING:
    from skillplan.skills.model.train_config import TrainConfig
    from skillplan.skills.sim.scene import SceneConfig

__all__ = ["CLASSES", "e3_comparison", "fresh_middle", "fresh_pushes", "tipping_height"]

CLASSES = ("low", "middle", "high")
Tick = Callable[[], object] | None
"""Called after each simulated re-execution (a progress bar's ``update``), or nothing."""

_FRESH_STREAM = 0xE3
"""Seeds of fresh pushes come from ``SeedSequence([seed, 0xE3, j])``, a stream no
dataset uses (dataset pushes: ``SeedSequence([dataset_seed, index])``)."""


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


def _in_class(height: torch.Tensor, h_tip: float, config: TrainConfig) -> dict[str, torch.Tensor]:
    h = height.double() - h_tip
    return {
        "low": h < 0,
        "middle": (h >= config.middle[0]) & (h < config.middle[1]),
        "high": h >= config.high_from,
    }


def _resting(poses: torch.Tensor, rest: list[RestingPose]) -> np.ndarray:
    """Resting-pose index ``[...]`` of world poses ``[..., 7]`` among ``rest`` (``-1``: none)."""
    p = poses.detach().double().cpu().numpy()
    return classify_poses(p[..., 3:], rest, p[..., 2])


def _predicted(
    model: MixtureDensityNetwork | PointRegressor,
    initial: torch.Tensor,
    push: torch.Tensor,
    samples: int,
    gen: torch.Generator,
    rest: list[RestingPose],
) -> dict[str, Any]:
    """Model side of a class: sample fractions and (MDN) move probability, mode weights."""
    init = initial.unsqueeze(1).expand(-1, samples, 7)
    pred = _resting(model.sample(init, push.unsqueeze(1), gen), rest)  # [P, S]
    row: dict[str, Any] = {
        "plausible_frac": float((pred >= 0).mean()),
        "upright_frac": float((pred == 0).mean()),
        "topple_frac": float((pred > 0).mean()),
        "_topple_per_push": (pred > 0).mean(1),
    }
    if isinstance(model, MixtureDensityNetwork):
        mix = model.mixture(initial, push)
        mean_pose = se3.apply_delta(
            initial.unsqueeze(1).expand(-1, mix.loc.shape[1], 7), mix.loc, mix.rot
        )
        kind = _resting(mean_pose, rest)  # [P, K]
        w = mix.weights.double().numpy()
        row["move_prob"] = float(mix.move_logit.sigmoid().mean())
        row["mode_weights"] = {
            "upright": float((w * (kind == 0)).sum(1).mean()),
            "lying": float((w * (kind > 0)).sum(1).mean()),
            "neither": float((w * (kind < 0)).sum(1).mean()),
        }
    return row


def _execute(
    scene_config: SceneConfig, seeds: list[int], repeats: int, tick: Tick = None
) -> dict[str, np.ndarray]:
    """Final resting pose and whether it moved, ``[P, repeats]``, of each push re-executed
    (``tick()`` after each execution)."""
    from skillplan.skills.sim.sampling import sample_push
    from skillplan.skills.sim.scene import PushScene

    resting = np.zeros((len(seeds), repeats), dtype=np.int64)
    moved = np.zeros((len(seeds), repeats), dtype=bool)
    with PushScene(scene_config) as scene:
        g, s, r = scene.geometry, scene_config.sampling, scene_config.pusher_radius
        for i, seed in enumerate(seeds):
            for k in range(repeats):
                push = sample_push(seed, g, s, r, execution=k)
                result = scene.execute(push)
                resting[i, k] = result.final_resting
                moved[i, k] = bool((result.final_pose != push.initial_pose).any())
                if tick is not None:
                    tick()
    return {"final_resting": resting, "moved": moved}


def _gap(model_topple: np.ndarray, sim_toppled: np.ndarray) -> dict[str, float]:
    """Model minus simulator topple frequency over the same pushes, and its standard error.

    Args:
        model_topple: ``[P]`` fraction of each push's predicted samples that are lying.
        sim_toppled: ``[P, R]`` whether each of its ``R`` simulations left it lying.

    The standard error is that of the mean of the per-push differences (the
    pushes are the independent units; it includes the simulations' and the
    samples' own noise).
    """
    diff = model_topple - sim_toppled.mean(1)
    se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
    return {"topple_gap": float(diff.mean()), "topple_gap_se": se}


@torch.no_grad()
def e3_comparison(
    model: MixtureDensityNetwork | PointRegressor,
    heldout: PushDataset,
    h_tip: float,
    config: TrainConfig,
    scene_config: SceneConfig,
    *,
    seed: int = 0,
    tick: Tick = None,
) -> dict[str, dict[str, Any]]:
    """App. E.3 metrics per push class on held-out rows (module docstring).

    Returns:
        ``{class: {"pushes", "sim_topple_freq", "plausible_frac", "upright_frac",
        "topple_frac", "nll" (None for the regressor), "position_error_m",
        "rotation_error_rad", ...}}``; MDNs also give ``move_prob`` (mean
        probability that the object moves) and ``mode_weights`` (mean weight of the
        components whose mean pose is upright / lying / neither); ``middle`` has
        ``sim_topple_freq_fresh`` (its rows re-executed ``sim_repeats`` times) and
        ``topple_gap`` / ``topple_gap_se`` against it (:func:`_gap`). ``tick()`` is
        called after each of those re-executions.
    """
    gen = torch.Generator().manual_seed(seed)
    rest = list(ObjectGeometry.load(scene_config.object).poses)
    base = ~heldout.noop & (heldout.initial_resting == 0)
    base &= (heldout.final_pose != heldout.initial_pose).any(-1)
    out: dict[str, dict[str, Any]] = {}
    for name, mask in _in_class(heldout.push_height, h_tip, config).items():
        d = heldout.subset(base & mask)
        row: dict[str, Any] = {"pushes": len(d)}
        if len(d) == 0:
            out[name] = row
            continue
        row["sim_topple_freq"] = float((d.final_resting > 0).double().mean())
        row |= _predicted(model, d.initial_pose, d.push, config.samples, gen, rest)
        per_push = row.pop("_topple_per_push")
        if isinstance(model, MixtureDensityNetwork):
            row["nll"] = float(-model.log_prob(d.initial_pose, d.push, d.final_pose).mean())
        else:
            row["nll"] = None
            pos, rot = model.errors(d.initial_pose, d.push, d.final_pose)
            row["position_error_m"] = float(pos.mean())
            row["rotation_error_rad"] = float(rot.mean())
        if name == "middle" and config.sim_repeats > 0:
            sim = _execute(scene_config, d.seed.tolist(), config.sim_repeats, tick)
            row["sim_topple_freq_fresh"] = float((sim["final_resting"] > 0).mean())
            row |= _gap(per_push, sim["final_resting"] > 0)
            row["sim_repeats"] = config.sim_repeats
        out[name] = row
    return out


def fresh_pushes(
    scene_config: SceneConfig, h_tip: float, config: TrainConfig, seed: int
) -> tuple[list[int], torch.Tensor, torch.Tensor]:
    """``config.fresh_pushes`` fresh middle pushes of an upright bottle that touch it nominally.

    Returns:
        Their seeds, initial poses ``[P, 7]`` and object-frame pushes ``[P, 14]`` (float64).

    Raises:
        RuntimeError: if fewer turn up in ``2000`` draws per push asked for.
    """
    from skillplan.skills.sim.noop import SweptVolumeCheck
    from skillplan.skills.sim.sampling import sample_push

    g = ObjectGeometry.load(scene_config.object)
    r = scene_config.pusher_radius
    check = SweptVolumeCheck(g, r + scene_config.miss_margin)
    lo, hi = h_tip + config.middle[0], h_tip + config.middle[1]
    seeds: list[int] = []
    initial: list[np.ndarray] = []
    push: list[np.ndarray] = []
    stream = np.random.SeedSequence([seed, _FRESH_STREAM])
    for state in stream.generate_state(2000 * config.fresh_pushes, np.uint64):
        if len(seeds) == config.fresh_pushes:
            break
        s = int(state >> np.uint64(1))
        p = sample_push(s, g, scene_config.sampling, r)
        if p.resting == 0 and lo <= p.height < hi and check.hits(p.initial_pose, p.start, p.end):
            seeds.append(s)
            initial.append(p.initial_pose)
            push.append(np.concatenate(p.object_frame()))
    if len(seeds) < config.fresh_pushes:
        raise RuntimeError(f"found only {len(seeds)} of {config.fresh_pushes} fresh middle pushes")
    return seeds, torch.tensor(np.array(initial)), torch.tensor(np.array(push))


@torch.no_grad()
def fresh_middle(
    model: MixtureDensityNetwork | PointRegressor,
    h_tip: float,
    config: TrainConfig,
    scene_config: SceneConfig,
    *,
    seed: int = 0,
    tick: Tick = None,
) -> dict[str, Any]:
    """Topple frequency of fresh middle pushes: simulator vs model (module docstring).

    Returns:
        ``{"pushes", "sim_repeats", "samples", "sim_topple_freq", "sim_upright_freq",
        "sim_move_freq" (executions that moved the bottle), "topple_frac",
        "upright_frac", "plausible_frac", "topple_gap", "topple_gap_se"}`` plus
        ``move_prob`` and ``mode_weights`` for MDNs; ``{}`` when
        ``config.fresh_pushes`` or ``config.sim_repeats`` is 0. ``tick()`` is called
        after each simulated execution.
    """
    if config.fresh_pushes == 0 or config.sim_repeats == 0:
        return {}
    seeds, initial, push = fresh_pushes(scene_config, h_tip, config, seed)
    sim = _execute(scene_config, seeds, config.sim_repeats, tick)
    row: dict[str, Any] = {
        "pushes": len(seeds),
        "sim_repeats": config.sim_repeats,
        "samples": config.samples,
        "sim_topple_freq": float((sim["final_resting"] > 0).mean()),
        "sim_upright_freq": float((sim["final_resting"] == 0).mean()),
        "sim_move_freq": float(sim["moved"].mean()),
    }
    gen = torch.Generator().manual_seed(seed)
    dtype = model.input_mean.dtype
    rest = list(ObjectGeometry.load(scene_config.object).poses)
    row |= _predicted(model, initial.to(dtype), push.to(dtype), config.samples, gen, rest)
    return row | _gap(row.pop("_topple_per_push"), sim["final_resting"] > 0)
    return row
