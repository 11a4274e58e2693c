"""The skill-effect models' input features: what the physics of a push depends on.

The counter is flat and isotropic, and the models predict the pose change in the
initial object frame from pushes given in that frame (Sec. 8.5), so the outcome
cannot depend on where on the counter the object stands or on its world yaw: a
planar translation and a rotation about the world ``z`` axis of the initial pose
change nothing the simulator sees. The initial pose therefore enters only
through what is invariant under them: the object frame's height ``z`` above the
counter and the direction of gravity in the object frame, ``R^T e_z`` (the
third row of ``R``). The features are exactly SE(2)-invariant, so a planner may
chain pushes from poses anywhere on the counter, outside the region where the
data were collected.

Features ``[..., 28]`` (:data:`NUM_FEATURES`):

- ``z`` (1) and ``R^T e_z`` (3) of the initial pose;
- push start position (3) and the 6D of its orientation (6), push end position
  (3) and the 6D of its orientation (6), all in the initial object frame (the
  push's quaternions have an arbitrary sign, so they enter as 6D);
- the clearance (1) of the push segment from the object's hull inflated by the
  pusher radius (:func:`skillplan.skills.objects.contact.segment_clearance`): negative
  where the swept pusher overlaps the object, so the sharp boundary between a
  push that moves the object and one that misses it is one number's sign;
- where the push line passes the object-frame origin (:func:`push_line`): offset (3),
  lead (1) and length (1).

**Mirror symmetry.** The bottle's collision hull, centre of mass and inertia are
symmetric under the reflection ``y -> -y`` of its object frame (``S = diag(1, -1,
1)``; the flat faces are ``+y`` and ``-y``), and so is the pusher, so a push and
its mirror image have mirrored outcomes: ``(dp, dR) -> (S dp, S dR S)``. The
features are therefore taken in a canonical half: where ``g = up_y + u_y < 0``
(``u`` the unit push direction in the object frame) the configuration is
mirrored (:data:`MIRROR_SIGNS`) and the model mirrors its prediction back. For an
upright bottle ``g`` is the push's ``y`` direction, whose sign decides which
flat face it topples onto (measured: 99 % front for ``u_y > 0.5``, 1 % for
``u_y < -0.5``), so in the canonical half a toppled bottle always lies on the same
face and one mixture component can hold it; a K = 2 model without it had to
bend one component between lying front and lying back across the push
directions, and put 1 % of its samples on front where the simulator put 26 %.
A bottle lying on its front (``up_y = -1``) is mapped onto one lying on its back.
The mirror is used only where the hull planes are symmetric
(:func:`mirror_symmetric`).
"""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan.skills.model import se3
from skillplan.skills.model.feature_names import FEATURE_NAMES, NUM_FEATURES
from skillplan.skills.objects.contact import segment_clearance

__all__ = [
    "FEATURE_FLOORS",
    "FEATURE_NAMES",
    "MIRROR_SIGNS",
    "NUM_FEATURES",
    "mirror_symmetric",
    "push_features",
    "push_line",
]

_POSE_FLOORS = (0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1)
FEATURE_FLOORS = (0.01, 0.1, 0.1, 0.1, *_POSE_FLOORS, *_POSE_FLOORS, 0.01, *(0.01,) * 5)
"""Smallest standardisation scale of each feature: 1 cm for lengths, 0.1 for unit-vector
and rotation entries. The collected initial poses rest exactly, so features such as the
sideways tilt ``up_x`` have (numerically) zero spread in the data; scaled by that spread,
the 0.3 degree tilt of a bottle that has just toppled in the simulator, or the tilt noise
of a predicted pose a planner chains from, would enter the network as a 5- to 20-sigma
input."""


_MIRROR_POSE = (1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0)  # y, and 6D of S R S
MIRROR_SIGNS = (1.0, 1.0, -1.0, 1.0, *_MIRROR_POSE, *_MIRROR_POSE, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0)
"""Sign of each feature under the object-frame reflection ``y -> -y``."""


def mirror_symmetric(planes: Tensor, tol: float = 1e-6) -> bool:
    """Whether hull planes ``[F, 4]`` map onto themselves under ``y -> -y``."""
    mirrored = planes * planes.new_tensor([1.0, -1.0, 1.0, 1.0])
    gap = (mirrored.unsqueeze(1) - planes.unsqueeze(0)).norm(dim=-1).amin(1)  # [F]
    return bool(gap.max() <= tol)


def push_line(push: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Where the push line passes the object-frame origin (the bottom centre).

    ``offset [..., 3]``: from the origin to the line's nearest point (for an upright
    bottle pushed sideways, the push's lateral offset and height; for a lying one
    pushed end-on, its offsets from the long axis); ``lead [..., 1]``: distance from
    the start to that point along the push; ``length [..., 1]``. Whether a push
    slides the object or slips off it turns on a centimetre of lateral offset, a
    narrow feature to carve out of raw start and end coordinates.
    """
    a = push[..., :3]
    d = push[..., 7:10] - a
    length = d.norm(dim=-1, keepdim=True)
    u = d / length.clamp_min(1e-9)
    lead = -(a * u).sum(-1, keepdim=True)
    return a + lead * u, lead, length


def push_features(
    initial: Tensor, push: Tensor, planes: Tensor, mirror: bool = True
) -> tuple[Tensor, Tensor]:
    """Input features ``[..., 28]`` in the canonical half, and where they were mirrored.

    Args:
        initial: ``[..., 7]`` initial world pose of the object (position + xyzw).
        push: ``[..., 14]`` end-effector start and end poses in the initial object frame.
        planes: ``[F, 4]`` the object's hull planes inflated by the pusher radius
            (:func:`skillplan.skills.objects.contact.hull_planes`).
        mirror: canonicalise by the reflection ``y -> -y`` (module docstring).

    Returns:
        ``(features [..., 28], mirrored [...] bool)``.
    """
    pos, rot = se3.pose_to_matrix(initial)
    parts = [pos[..., 2:3], rot[..., 2, :]]
    for pose in (push[..., :7], push[..., 7:]):
        p, r = se3.pose_to_matrix(pose)
        parts += [p, se3.to_6d(r)]
    clearance = segment_clearance(planes, push[..., :3], push[..., 7:10])
    x = torch.cat([*parts, clearance.unsqueeze(-1), *push_line(push)], dim=-1)
    if not mirror:
        return x, torch.zeros(x.shape[:-1], dtype=torch.bool, device=x.device)
    u = push[..., 7:10] - push[..., :3]
    u_y = u[..., 1] / u.norm(dim=-1).clamp_min(1e-9)
    flip = rot[..., 2, 1] + u_y < 0
    signs = x.new_tensor(MIRROR_SIGNS)
    return torch.where(flip.unsqueeze(-1), x * signs, x), flip
