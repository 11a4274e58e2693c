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

__all__ = [
    "box_penetration",
    "box_signed_distance",
    "near_boxes",
    "object_penetration",
    "path_penetration",
]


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
    the counter (``z = 0``). Only paths whose bounding box, grown by ``radius``,
    overlaps a box are measured against the boxes (:func:`near_boxes`); the others
    cannot reach one, so the result is the full computation's.
    """
    start, end = torch.broadcast_tensors(start, end)
    counter = radius - torch.minimum(start[..., 2], end[..., 2])  # the lowest centre
    if centers.shape[0] == 0:
        return counter.clamp_min(0)
    lo, hi = torch.minimum(start, end) - radius, torch.maximum(start, end) + radius
    near = near_boxes(lo, hi, centers, half_extents)
    depth = counter.clone()
    if bool(near.any()):
        a, b = start[near], end[near]  # [n, 3]
        t = torch.linspace(0, 1, points, dtype=start.dtype, device=start.device)
        path = a.unsqueeze(-2) + t.unsqueeze(-1) * (b - a).unsqueeze(-2)  # [n, M, 3]
        boxes = radius - box_signed_distance(path, centers, half_extents).amin(-1)
        depth[near] = torch.maximum(depth[near], boxes.amax(-1))
    return depth.clamp_min(0)


def near_boxes(lower: Tensor, upper: Tensor, centers: Tensor, half_extents: Tensor) -> Tensor:
    """Whether the axis-aligned boxes ``[lower, upper]`` ``[..., 3]`` overlap any of the
    boxes ``[B, 3]`` (strictly: touching faces do not count), bool ``[...]``."""
    overlap = (lower.unsqueeze(-2) < centers + half_extents) & (
        upper.unsqueeze(-2) > centers - half_extents
    )
    return overlap.all(-1).any(-1)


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
    predicted poses out of the boards. Only objects whose bounding box overlaps a
    box are tested vertex by vertex (:func:`near_boxes`): a vertex outside every
    box penetrates none, so the result is the full computation's.
    """
    depth = -vertices[..., 2].amin(-1)  # the counter
    if centers.shape[0] == 0:
        return depth.clamp_min(0)
    near = near_boxes(vertices.amin(-2), vertices.amax(-2), centers, half_extents)
    depth = depth.clone()
    if bool(near.any()):
        boxes = box_penetration(vertices[near], centers, half_extents).amax(-1).amax(-1)
        depth[near] = torch.maximum(depth[near], boxes)
    return depth.clamp_min(0)
