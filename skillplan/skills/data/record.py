"""Rerun recording of a push dataset (``skillplan collect --rerun PATH``).

One ``step`` per push instance: the bottle at its initial pose (blue) and final
pose (orange), the executed push as an arrow (green) and its no-op pushes
(grey), over the counter; the bottle's mesh is logged once and moved by
transforms. Entity paths: ``world/counter``, ``world/bottle/initial``,
``world/bottle/final``, ``world/push``, ``world/noops``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from skillplan.skills.data.loader import load_dataset
from skillplan.skills.data.simulate import dataset_scene
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.objects.poses import quat_to_matrix
from skillplan.viz import log_arrows, log_box, log_mesh, log_transform, open_recording

__all__ = ["record_pushes"]


def _world(pose: np.ndarray, local: np.ndarray) -> np.ndarray:
    """End-effector position ``[3]`` of an object-frame pose ``local`` ``[7]``."""
    return pose[:3] + quat_to_matrix(pose[3:]) @ local[:3]


def record_pushes(path: str | Path, directory: str | Path, count: int = 30) -> Path:
    """Write the first ``count`` pushes of the dataset in ``directory`` to ``path`` (.rrd)."""
    data = load_dataset(directory, dtype=torch.float64)
    mesh = ObjectGeometry.load(dataset_scene(directory, data.manifest).object).mesh
    region = data.manifest["scene"]["sampling"]
    lo, hi = np.array(region["region_low"]) - 0.3, np.array(region["region_high"]) + 0.3
    with open_recording(path) as rec:
        log_box(
            rec,
            "counter",
            [lo[0], lo[1], -0.02],
            [hi[0], hi[1], 0.0],
            color=(200, 190, 170),
            static=True,
        )
        log_mesh(
            rec, "bottle/initial", mesh.vertices, mesh.faces, color=(70, 120, 220), static=True
        )
        log_mesh(rec, "bottle/final", mesh.vertices, mesh.faces, color=(240, 150, 40), static=True)
        for step, index in enumerate(range(min(count, int(data.push_index.max()) + 1))):
            rows = (data.push_index == index).nonzero().flatten()
            nominal = rows[~data.noop[rows]][0]
            pose0 = data.initial_pose[nominal].numpy()
            pose1 = data.final_pose[nominal].numpy()
            rec.set_step(step)
            log_transform(rec, "bottle/initial", pose0[:3], pose0[3:])
            log_transform(rec, "bottle/final", pose1[:3], pose1[3:])
            start = _world(pose0, data.push_start[nominal].numpy())
            end = _world(pose0, data.push_end[nominal].numpy())
            log_arrows(rec, "push", start[None], (end - start)[None], color=(40, 180, 60))
            noops = rows[data.noop[rows]]
            if len(noops):
                a = np.stack([_world(pose0, data.push_start[r].numpy()) for r in noops])
                b = np.stack([_world(pose0, data.push_end[r].numpy()) for r in noops])
                log_arrows(rec, "noops", a, b - a, color=(150, 150, 150))
    return Path(path)
