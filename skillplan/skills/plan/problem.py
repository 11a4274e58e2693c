"""Push planning as a core :class:`~skillplan.planning.Problem` over particles (Sec. 8.5, App. E.4).

The learned skill-effect model becomes stochastic dynamics (:class:`PushDynamics`)
whose particles are chained by Monte Carlo; the push costs of App. E.4 and the
scene (:class:`PushCosts`) become the problem's running and terminal costs; the
goal is the pose mixture "object in the compartment". Any core sampling solver
(CEM, MPPI, coordinate search) then plans pushes like any other task.

The state of a particle is ``x = [pose (7), estimate (7)]``: the object's true
pose and the pose the robot believes it is at when it lays out the next push. A
push is laid out against the estimate and applied to the true pose, which is
where a pre-push pose can end up inside the object (App. E.4). The first push is
laid out against the initial belief's mean (every particle's estimate); after
each push the robot looks at the object again, so the estimate becomes the new
pose (:func:`execute_plan` does the same in simulation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import roma
import torch
from torch import Tensor

from skillplan.propagation.dynamics import Dynamics
from skillplan.skills.plan.costs import path_penetration, pose_penetration
from skillplan.skills.plan.pushes import PushGeometry

__all__ = ["PushCosts", "PushDynamics", "initial_particles", "perturb_poses"]

STATE_DIM = 14
"""Particle state: the object's pose and the robot's estimate of it (module docstring)."""


def perturb_poses(
    mean: Tensor,
    com: Tensor,
    n: int,
    position_std: float,
    yaw_std: float,
    generator: torch.Generator,
) -> Tensor:
    """``n`` poses ``[n, 7]`` about ``mean [7]``: planar Gaussian COM shift and yaw about the COM.

    The object keeps its resting tilt and height; ``com [3]`` is its centre of mass
    in the object frame.
    """
    dtype = mean.dtype
    noise = torch.randn(n, 3, generator=generator, dtype=dtype)
    yaw = noise[:, 2] * yaw_std
    turn = torch.zeros(n, 4, dtype=dtype)
    turn[:, 2], turn[:, 3] = torch.sin(yaw / 2), torch.cos(yaw / 2)
    quat = roma.quat_product(turn, mean[3:].expand(n, 4))
    center = mean[:3] + roma.unitquat_to_rotmat(mean[3:]) @ com
    center = center + torch.cat([position_std * noise[:, :2], torch.zeros(n, 1, dtype=dtype)], 1)
    origin = center - (roma.unitquat_to_rotmat(quat) @ com.unsqueeze(-1)).squeeze(-1)
    return torch.cat([origin, quat], -1)


def initial_particles(poses: Tensor, estimate: Tensor) -> Tensor:
    """Particle states ``[P, 14]``: true poses ``[P, 7]``, each with the estimate ``[7]``."""
    return torch.cat([poses, estimate.to(poses.dtype).expand_as(poses)], -1)


def _model_device(model: Any, default: torch.device) -> torch.device:
    """Where a network's parameters are (``default`` for a model without any)."""
    try:
        return next(model.parameters()).device
    except (AttributeError, StopIteration):
        return default


class PushDynamics(Dynamics):
    """A push skill-effect model as stochastic dynamics of ``[pose, estimate]`` particles.

    Args:
        model: ``sample(initial [..., 7], push [..., 14], generator) -> [..., 7]``
            (a :mod:`skillplan.skills.model.networks` network, float32), on any device: the
            particles stay on theirs (the CPU); only the network's inputs and draws
            travel to the model's device.
        pushes: the push layout (object, push ranges, pusher radius).
    """

    state_dim = STATE_DIM
    action_dim = 5

    def __init__(self, model: Any, pushes: PushGeometry) -> None:
        self.model, self.pushes = model, pushes

    def layout(self, x: Tensor, theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """World segments and model inputs of pushes ``theta [..., 5]`` on particles ``x``.

        Returns:
            ``start [..., 3]``, ``end [..., 3]`` (laid out against the estimate) and
            the object-frame push ``[..., 14]`` relative to the true pose. An
            estimate shared by all particles of a plan (the first push) is laid out
            once: ``start`` and ``end`` are then ``[..., 1, 3]``.
        """
        x = x.expand(*torch.broadcast_shapes(x.shape[:-1], theta.shape[:-1]), STATE_DIM)
        estimate = x[..., 7:]
        shared = estimate[..., :1, :]
        if bool((estimate == shared).all()):  # the first push: one layout per plan
            estimate = shared
        start, end, quat = self.pushes.segment(estimate, theta)
        push = self.pushes.object_frame(x[..., :7], start, end, quat.expand_as(x[..., 3:7]))
        return start, end, push

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        raise TypeError("PushDynamics is stochastic: use sample_step (Monte Carlo chaining)")

    def sample_step(self, x: Tensor, u: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Draw each particle's pose after push ``u [..., 5]``; the robot then observes it."""
        _, _, push = self.layout(x, u)
        device = _model_device(self.model, x.device)
        if device != x.device and generator is not None:  # a generator of the model's device,
            seed = int(torch.randint(2**62, (1,), generator=generator))  # drawn from this one
            generator = torch.Generator(device).manual_seed(seed)
        initial, push = x[..., :7].float().to(device), push.float().to(device)
        pose = self.model.sample(initial, push, generator).to(x.device, x.dtype)
        quat = pose[..., 3:] / pose[..., 3:].norm(dim=-1, keepdim=True)
        pose = torch.cat([pose[..., :3], quat], -1)
        return torch.cat([pose, pose], -1)


@dataclass(frozen=True)
class PushWeights:
    """Weights of the push costs (see :class:`PushCosts`)."""

    offset: float
    height: float
    face: float
    prepush: float
    path: float
    object: float


class PushCosts:
    """Running and terminal costs of push plans, per particle (App. E.4 and the scene).

    Running cost of push ``theta_t`` on particle ``x_t``:

    ``w_off o^2 + w_h h^2 + w_face a + w_pre d_pre + w_path d_path``

    with ``o, h`` the lateral offset and height fractions (a prior for central, low
    contacts where the push data are dense and outcomes least sensitive), ``a`` the
    misalignment of the push with the object's principal axes, ``d_pre`` the depth of
    the pre-push pose inside the object and ``d_path`` of the end effector's swept
    path in the boards or the counter. The state cost of each predicted pose is
    ``w_obj d_obj``, the depth of the object's hull in the boards. Depths in metres,
    zero when clear.

    Args:
        dynamics: gives the push layout.
        boxes: ``(centers [B, 3], half_extents [B, 3])`` of the scene's solid boxes.
        weights: :class:`PushWeights`.
    """

    def __init__(
        self, dynamics: PushDynamics, boxes: tuple[Tensor, Tensor], weights: PushWeights
    ) -> None:
        dtype = dynamics.pushes.dtype
        self.dynamics, self.weights = dynamics, weights
        self.centers, self.half_extents = (b.to(dtype) for b in boxes)

    def running(self, x: Tensor, theta: Tensor) -> Tensor:
        """``[..., T, P]`` cost of pushes ``theta [..., T, 1, 5]`` on particles ``[..., T, P, 14]``.

        Evaluated one step at a time, as the rollout is: the first push's layout is
        then shared by every particle of a plan, and each step's tensors stay small.
        """
        return torch.stack(
            [self._push_cost(x[..., t, :, :], theta[..., t, :, :]) for t in range(x.shape[-3])], -2
        )

    def _push_cost(self, x: Tensor, theta: Tensor) -> Tensor:
        w, pushes = self.weights, self.dynamics.pushes
        start, end, push = self.dynamics.layout(x, theta)
        prior = w.offset * theta[..., 2].square() + w.height * theta[..., 1].square()
        path = path_penetration(start, end, pushes.radius, self.centers, self.half_extents)
        return (
            prior
            + w.face * pushes.misalignment(push)
            + w.prepush * pushes.prepush_penetration(push)
            + w.path * path
        )

    def state(self, x: Tensor) -> Tensor:
        """``[..., T, P]`` cost of the predicted particles ``x [..., T, P, 14]``, step by step."""
        return torch.stack([self._object_cost(x[..., t, :, :]) for t in range(x.shape[-3])], -2)

    def _object_cost(self, x: Tensor) -> Tensor:
        pushes = self.dynamics.pushes
        depth = pose_penetration(
            pushes.hull, pushes.com, x[..., :7], self.centers, self.half_extents
        )
        return self.weights.object * depth
