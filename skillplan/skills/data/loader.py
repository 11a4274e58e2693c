"""Push datasets as torch tensors: the input of the skill-effect models (Sec. 8.5).

The files are read by :mod:`skillplan.skills.data.dataset`; this module only turns their
columns into a :class:`PushDataset`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from skillplan.skills.data.dataset import load_columns

__all__ = ["PushDataset", "load_dataset"]


@dataclass(frozen=True)
class PushDataset:
    """Push transitions as torch tensors (the input of the skill-effect models, Sec. 8.5).

    Poses are ``[N, 7]`` = position + quaternion xyzw. ``push`` concatenates the
    end-effector start and end poses in the initial object frame, ``[N, 14]``.

    Attributes:
        initial_pose: ``[N, 7]`` object pose before the push (world).
        push: ``[N, 14]`` push parameters (start pose, end pose; object frame).
        final_pose: ``[N, 7]`` object pose after the push (world).
        noop: ``[N]`` bool, synthetic no-op rows (App. E.4).
        push_height: ``[N]`` nominal push height above the counter (m).
        initial_resting, final_resting: ``[N]`` int64 resting-pose indices
            (0 upright, 1 front, 2 back; ``-1`` none).
        settled: ``[N]`` bool.
        seed, push_index, variant: ``[N]`` int64 provenance of each row.
        manifest: the dataset manifest (dict).
    """

    initial_pose: torch.Tensor
    push: torch.Tensor
    final_pose: torch.Tensor
    noop: torch.Tensor
    push_height: torch.Tensor
    initial_resting: torch.Tensor
    final_resting: torch.Tensor
    settled: torch.Tensor
    seed: torch.Tensor
    push_index: torch.Tensor
    variant: torch.Tensor
    manifest: dict[str, Any]

    def __len__(self) -> int:
        return int(self.initial_pose.shape[0])

    @property
    def push_start(self) -> torch.Tensor:
        """``[N, 7]`` end-effector start pose in the object frame."""
        return self.push[:, :7]

    @property
    def push_end(self) -> torch.Tensor:
        """``[N, 7]`` end-effector end pose in the object frame."""
        return self.push[:, 7:]

    def subset(self, index: torch.Tensor) -> PushDataset:
        """Rows selected by a boolean mask or an index tensor."""
        parts = {f.name: getattr(self, f.name)[index] for f in fields(self) if f.name != "manifest"}
        return PushDataset(**parts, manifest=self.manifest)

    def to(self, device: torch.device | str) -> PushDataset:
        """Move every tensor to ``device``."""
        parts = {
            f.name: getattr(self, f.name).to(device) for f in fields(self) if f.name != "manifest"
        }
        return PushDataset(**parts, manifest=self.manifest)


def load_dataset(
    directory: str | Path,
    split: str = "all",
    *,
    dtype: torch.dtype | None = None,
    include_noops: bool = True,
    verify: bool = True,
) -> PushDataset:
    """Load a complete dataset (or its ``train`` / ``val`` split) as torch tensors.

    Args:
        directory: the dataset directory.
        split: ``"all"``, ``"train"`` or ``"val"`` (by the manifest's shard split).
        dtype: floating dtype of poses and heights (default ``torch.float32``).
        include_noops: keep the synthetic no-op rows.
        verify: check every shard's sha256 against the manifest.

    Raises:
        DatasetError: for an incomplete dataset or a corrupt/foreign shard (named).
        ValueError: for an unknown split.
    """
    cols, manifest = load_columns(directory, split, verify=verify)
    if not include_noops:
        keep = ~cols["noop"]
        cols = {k: v[keep] for k, v in cols.items()}
    fdt = torch.float32 if dtype is None else dtype

    def f(name: str) -> torch.Tensor:
        return torch.from_numpy(cols[name]).to(fdt)

    def i(name: str) -> torch.Tensor:
        return torch.from_numpy(cols[name].astype(np.int64))

    return PushDataset(
        initial_pose=f("initial_pose"),
        push=torch.cat([f("push_start"), f("push_end")], dim=1),
        final_pose=f("final_pose"),
        noop=torch.from_numpy(cols["noop"].copy()),
        push_height=f("push_height"),
        initial_resting=i("initial_resting"),
        final_resting=i("final_resting"),
        settled=torch.from_numpy(cols["settled"].copy()),
        seed=i("seed"),
        push_index=i("push_index"),
        variant=i("variant"),
        manifest=manifest,
    )
