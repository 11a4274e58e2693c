"""The reach's joint-space dynamics and their exact unscented shortcut (eq. 35, Sec. 6.1).

``q' = clamp(q + dq, lower, upper) + w`` with ``w ~ N(0, s^2 I)``. Where no sigma
point of a belief meets a joint limit, a step is the identity plus the action, which
the unscented transform propagates exactly: the mean moves by the action and the
covariance grows by the process noise, ``Sigma_t = Sigma_0 + t s^2 I``, the same for
every action sequence from the same initial belief. :class:`ClampedUnscented`
computes those factors once, finds the sequences whose sigma points stay inside
the limits at every step, and runs the full unscented rollout only for the others:
the same beliefs as :class:`UnscentedTransform` to rounding, without its per-step
moment sums and Cholesky factorisations for most sequences.
"""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan.propagation import Dynamics, UnscentedTransform
from skillplan.tasks.arm.kinematics import NUM_JOINTS, KukaIiwa

INSIDE_MARGIN = 1e-9
"""Radians by which every sigma point must clear the limits to take the shortcut (far
above the rounding that separates the shortcut's means from the transform's)."""


class ArmDynamics(Dynamics):
    """``q' = clamp(q + dq, lower, upper) + w``, ``w ~ N(0, noise_std^2 I)`` (batched)."""

    state_dim = NUM_JOINTS
    action_dim = NUM_JOINTS
    batch_last = True  # elementwise; batch-last UT: 5.6 ms against 7.6 per 500 x 10 rollout

    def __init__(self, robot: KukaIiwa, noise_std: float) -> None:
        if not noise_std > 0:
            raise ValueError(f"process noise std must be positive, got {noise_std}")
        self.robot = robot
        self.noise = noise_std**2 * torch.eye(NUM_JOINTS, dtype=robot.dtype)

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        return self.robot.clamp(x + u)

    def process_noise(self, x: Tensor, u: Tensor) -> Tensor:
        return self.noise.expand(*x.shape, NUM_JOINTS)


class ClampedUnscented(UnscentedTransform):
    """:class:`UnscentedTransform` with the inside-the-limits shortcut for :class:`ArmDynamics`.

    Without autograd, for :class:`ArmDynamics` and one initial factor shared by the
    batch (as a problem's rollout gives): the factors ``L_t = chol(L_0 L_0^T + t R)``
    ``[T + 1, n, n]`` and the unclamped means ``m_0 + sum_{s < t} u_s`` come first;
    a sequence keeps them if at every step ``t`` each joint's mean after the action,
    plus or minus ``beta max_i |L_t[j, i]|`` (its farthest sigma point), clears the
    limits by :data:`INSIDE_MARGIN`. The other sequences take the unscented rollout
    from the first step at which one of them fails the test (their beliefs up to it
    are the shared ones); any other call takes it from the start.
    """

    def rollout_moments(
        self, mean: Tensor, scale_tril: Tensor, actions: Tensor, dynamics: Dynamics
    ) -> tuple[Tensor, Tensor]:
        """As :meth:`UnscentedTransform.rollout_moments`; means ``[..., T + 1, n]`` and
        factors ``[..., T + 1, n, n]`` (the shortcut's broadcast from ``[T + 1, n, n]``)."""
        batch, (T, n) = actions.shape[:-2], actions.shape[-2:]
        flat_tril = scale_tril.reshape(-1, n, n)
        if (
            torch.is_grad_enabled()
            or not isinstance(dynamics, ArmDynamics)
            or not bool((flat_tril == flat_tril[:1]).all())
        ):
            return super().rollout_moments(mean, scale_tril, actions, dynamics)
        m0, u = mean.reshape(-1, n), actions.reshape(-1, T, n)
        L0 = flat_tril[0]
        steps = torch.arange(1, T + 1, dtype=L0.dtype, device=L0.device)
        cov = L0 @ L0.mT + steps[:, None, None] * dynamics.noise  # [T, n, n]
        L = torch.cat((L0.unsqueeze(0), torch.linalg.cholesky(cov)))  # [T + 1, n, n]
        reach = self.beta * L[:T].abs().amax(-1) + INSIDE_MARGIN  # [T, n]
        after = m0.unsqueeze(1) + u.cumsum(1)  # [N, T, n], the means after each action
        robot = dynamics.robot
        clear = ((after - reach >= robot.lower) & (after + reach <= robot.upper)).all(-1)  # [N, T]
        means = torch.cat((m0.unsqueeze(1), after), 1)  # [N, T + 1, n]
        trils = L.expand(m0.shape[0], T + 1, n, n)
        rest = (~clear.all(-1)).nonzero().squeeze(-1)
        if rest.numel():
            # from the first step at which any of them meets a limit; exact until then
            first = int((~clear[rest]).double().argmax(-1).min())
            sub_means, sub_trils = super().rollout_moments(
                means[rest, first], L[first].expand(rest.numel(), n, n), u[rest, first:], dynamics
            )
            means[:, first:].index_copy_(0, rest, sub_means)
            trils = trils.contiguous()
            trils[:, first:].index_copy_(0, rest, sub_trils)
        return means.reshape(*batch, T + 1, n), trils.reshape(*batch, T + 1, n, n)
