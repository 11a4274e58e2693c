"""Scene costs of a push plan (torch, batched): penetration of the counter and the boxes.

The skill-effect model was trained without the cabinet, so nothing in its
predictions keeps the end effector or the object out of the cabinet's boards.
The planner adds these physical facts as costs (App. E.4 adds the pre-push
collision cost for the same reason: "no amount of training data can remedy this
condition"). All costs are penetration depths in metres, zero when clear.
"""

from __future__ import annotations

import roma
import torch
from torch import Tensor

__all__ = [
    "box_penetration",
    "box_signed_distance",
    "near_boxes",
    "path_penetration",
    "pose_penetration",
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


def pose_penetration(
    hull: Tensor, center: Tensor, poses: Tensor, centers: Tensor, half_extents: Tensor
) -> Tensor:
    """Deepest penetration ``[...]`` of an object's hull ``[V, 3]`` at poses ``[..., 7]``
    into the scene: the boxes ``[B, 3]`` and the counter (vertices below ``z = 0``).

    A vertex test misses edge-on-edge overlaps of a few millimetres; that is enough
    to keep predicted poses out of the boards. The counter needs only the vertices'
    heights. The boxes are first tested against the bounding cube of the sphere
    about ``center`` (object frame, ``[3]``) that holds the hull: an object whose
    cube overlaps no box penetrates none. Only the (pose, box) pairs whose cubes
    overlap place the hull and measure its vertices in that box, so the result is
    the full vertex-by-box computation's (tested) at a fraction of its cost.
    """
    rot = roma.unitquat_to_rotmat(poses[..., 3:])  # [..., 3, 3]
    turned = rot @ hull.T  # [..., 3, V]: R v (one matrix product for all poses)
    depth = -(poses[..., 2] + turned[..., 2, :].amin(-1))
    if centers.shape[0] == 0:
        return depth.clamp_min(0)
    radius = (hull - center).norm(dim=-1).amax()
    mid = poses[..., :3] + (rot @ center.unsqueeze(-1)).squeeze(-1)  # [..., 3]
    lower, upper = mid.unsqueeze(-2) - radius, mid.unsqueeze(-2) + radius  # [..., 1, 3]
    pairs = ((lower < centers + half_extents) & (upper > centers - half_extents)).all(-1)
    index, box = pairs.reshape(-1, centers.shape[0]).nonzero(as_tuple=True)  # [n], [n]
    if index.numel() > 0:
        verts = poses.reshape(-1, 7)[index, :3, None] + turned.reshape(-1, 3, hull.shape[0])[index]
        gap = half_extents[box, :, None] - (verts - centers[box, :, None]).abs()  # [n, 3, V]
        inside = gap.amin(-2).amax(-1)
        depth = depth.reshape(-1).scatter_reduce(0, index, inside, "amax").reshape(depth.shape)
    return depth.clamp_min(0)
