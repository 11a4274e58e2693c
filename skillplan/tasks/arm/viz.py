"""Rerun recording of the arm-reaching study (entity paths under ``world/``).

- ``world/table``: the table top (static box).
- ``world/arm/link_0 .. link_7``: the iiwa's visual meshes (``pybullet_data``
  ``.obj`` files, logged once, statically) moved by a ``Transform3D`` per step;
  ``world/arm/palm``: a plate standing in for the hand at the palm frame.
- ``world/object``: the box, moved to each object pose.
- ``world/goal/samples``: the mixture's samples, green reachable, red unreachable.
- ``world/goal/chosen``: the component the plan reached (2-sigma position
  ellipsoid); ``world/goal/palm_path``: the planned palm path.

Object pose ``i`` occupies steps ``i (H + 1) .. i (H + 1) + H`` of the ``step`` timeline.
"""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np
import trimesh
from torch import Tensor

from skillplan import viz
from skillplan.distributions import PoseMixture
from skillplan.tasks.arm.goal import Table
from skillplan.tasks.arm.kinematics import KukaIiwa, urdf_path

LINK_COLORS = ((60, 60, 60), (128, 178, 255), (128, 178, 255), (255, 108, 10))
REACHABLE = (40, 200, 80)
UNREACHABLE = (220, 50, 50)


@lru_cache(maxsize=1)
def link_meshes() -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(vertices, faces) of ``link_0 .. link_7`` from the URDF's visual ``.obj`` meshes."""
    folder = os.path.join(os.path.dirname(urdf_path()), "meshes")
    meshes = []
    for i in range(8):
        mesh = trimesh.load(os.path.join(folder, f"link_{i}.obj"), force="mesh")
        assert isinstance(mesh, trimesh.Trimesh)
        meshes.append((np.asarray(mesh.vertices), np.asarray(mesh.faces)))
    return tuple(meshes)


def log_scene(rec: viz.Recording, table: Table, dims: tuple[float, float, float]) -> None:
    """Static geometry: table, link meshes, palm plate and the object's box mesh."""
    lo = (table.x_range[0] - 0.1, table.y_range[0] - 0.1, table.height - 0.02)
    hi = (table.x_range[1] + 0.1, table.y_range[1] + 0.1, table.height)
    viz.log_box(rec, "table", lo, hi, color=(150, 110, 70), static=True)
    for i, (verts, faces) in enumerate(link_meshes()):
        color = LINK_COLORS[0] if i in (0, 7) else LINK_COLORS[1 + i % 3]
        viz.log_mesh(rec, f"arm/link_{i}", verts, faces, color=color, static=True)
    plate = trimesh.creation.box(extents=(0.09, 0.09, 0.02))
    viz.log_mesh(rec, "arm/palm", plate.vertices, plate.faces, color=(230, 230, 230), static=True)
    box = trimesh.creation.box(extents=dims)
    viz.log_mesh(rec, "object", box.vertices, box.faces, color=(240, 200, 40), static=True)


def log_reach(
    rec: viz.Recording,
    robot: KukaIiwa,
    start_step: int,
    object_pose: Tensor,
    goal: PoseMixture,
    samples: Tensor,
    reachable: Tensor,
    qs: Tensor,
    chosen: int,
) -> None:
    """One object pose: object, coloured samples, chosen component and the arm's motion.

    Args:
        object_pose: ``[7]``; samples: ``[S, 7]``; reachable: ``[S]`` bool;
        qs: executed joint angles ``[T + 1, 7]``; chosen: component index.
    """
    rec.set_step(start_step)
    viz.log_transform(rec, "object", object_pose[:3], object_pose[3:])
    colors = np.where(reachable.numpy()[:, None], REACHABLE, UNREACHABLE).astype(np.uint8)
    viz.log_points(rec, "goal/samples", samples[:, :3], colors, radii=0.004)
    comps = goal.components.position
    viz.log_gaussian(
        rec,
        "goal/chosen",
        comps.loc[chosen],
        comps.covariance_matrix[chosen],
        sigmas=(2.0,),
        color=(60, 120, 255),
    )
    poses = robot.link_poses(qs)  # [T + 1, 9, 7]
    viz.log_path(rec, "goal/palm_path", poses[:, -1, :3], color=(255, 255, 255), radii=0.002)
    names = [f"arm/link_{i}" for i in range(8)] + ["arm/palm"]
    for t in range(qs.shape[0]):
        rec.set_step(start_step + t)
        for j, name in enumerate(names):
            viz.log_transform(rec, name, poses[t, j, :3], poses[t, j, 3:])
