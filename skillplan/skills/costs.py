"""Scene costs of a push plan (torch, batched): penetration of the counter and the boxes.

The skill-effect model was trained without the cabinet, so nothing in its
predictions keeps the end effector or the object out of the cabinet's boards.
The planner adds these physical facts as costs (App. E.4 adds the pre-push
collision cost for the same reason: "no amount of training data can remedy this
condition"). All costs are penetration depths in metres, zero when clear.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["box_penetration", "box_signed_distance", "object_penetration", "path_penetration"]


def box_signed_distance(points: Tensor, centers: Tensor, half_extents: Tensor) -> Tensor:
    """Exact signed distance ``[..., B]`` of points ``[..., 3]`` to axis-aligned boxes ``[B, 3]``.

    Negative inside (minus the depth to the nearest face), positive outside.
    """
    q = (points.unsqueeze(-2) - centers).abs() - half_extents  # [..., B, 3]
    outside = q.clamp_min(0).norm(dim=-1)
    inside = q.amax(-1).clamp_max(0)
    return outside + inside


def path_penetration(
    start: Tensor,
    end: Tensor,
    radius: float,
    centers: Tensor,
    half_extents: Tensor,
    points: int = 16,
) -> Tensor:
    """Deepest overlap ``[...]`` of a sphere swept from ``start`` to ``end`` ``[..., 3]``.

    Checked at ``points`` evenly spaced centres against the boxes ``[B, 3]`` and
    the counter (``z = 0``).
    """
    t = torch.linspace(0, 1, points, dtype=start.dtype, device=start.device)
    path = start.unsqueeze(-2) + t.unsqueeze(-1) * (end - start).unsqueeze(-2)  # [..., M, 3]
    depth = radius - path[..., 2]
    if centers.shape[0] > 0:
        boxes = radius - box_signed_distance(path, centers, half_extents).amin(-1)
        depth = torch.maximum(depth, boxes)
    return depth.amax(-1).clamp_min(0)


def box_penetration(points: Tensor, centers: Tensor, half_extents: Tensor) -> Tensor:
    """Depth ``[..., B]`` of points ``[..., 3]`` inside axis-aligned boxes ``[B, 3]`` (0 outside).

    Equal to ``relu(-box_signed_distance)`` at a fraction of its cost: the distance
    to the nearest face, without the outside distance.
    """
    return (half_extents - (points.unsqueeze(-2) - centers).abs()).amin(-1).clamp_min(0)


def object_penetration(vertices: Tensor, centers: Tensor, half_extents: Tensor) -> Tensor:
    """Deepest penetration ``[...]`` of an object's hull vertices ``[..., V, 3]`` into the scene.

    Counts the boxes ``[B, 3]`` and the counter (vertices below ``z = 0``). A vertex
    test misses edge-on-edge overlaps of a few millimetres; that is enough to keep
    predicted poses out of the boards.
    """
    depth = -vertices[..., 2]
    if centers.shape[0] > 0:
        depth = torch.maximum(depth, box_penetration(vertices, centers, half_extents).amax(-1))
    return depth.amax(-1).clamp_min(0)
