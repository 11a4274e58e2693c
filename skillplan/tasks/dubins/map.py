"""Dubins car dynamics in the obstacle worlds of the planar navigation task (paper Sec. 8.1).

The car's state is ``x = (p_x, p_y, phi)`` in SE(2); an action ``u = (v, r)`` is held
for ``dt`` (Kobilarov 2012's arc primitives): a straight segment of length ``v dt``
when ``r = 0``, otherwise an arc of radius ``v / r`` turning by ``r dt``. The worlds
(:class:`~skillplan.tasks.dubins.world.DubinsWorld`, re-exported here) are plain numbers.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from skillplan._validation import check_positive_int
from skillplan.propagation import Dynamics
from skillplan.tasks.dubins.world import DEFAULT_WORLD as DEFAULT_WORLD
from skillplan.tasks.dubins.world import REDUCED_WORLD as REDUCED_WORLD
from skillplan.tasks.dubins.world import DubinsWorld as DubinsWorld
from skillplan.tasks.dubins.world import Point

# Below this half turn angle |r dt / 2| the sinc is evaluated by its Taylor series.
_SERIES_BELOW = 1e-2


def _sinc(a: Tensor) -> Tensor:
    """``sin(a) / a`` with ``sinc(0) = 1``, smooth (finite gradients) through ``a = 0``.

    Uses ``1 - a^2/6 + a^4/120`` for ``|a| < 1e-2`` (truncation error below
    ``a^6 / 5040 < 2e-16``) and a guarded division elsewhere, so neither branch of
    ``torch.where`` produces a NaN gradient. Without autograd, ``torch.sinc`` gives
    the same values in two operations instead of eight (its own gradient loses
    accuracy near 0, so autograd takes the series).
    """
    if not torch.is_grad_enabled():
        return torch.sinc(a * (1 / math.pi))
    small = a.abs() < _SERIES_BELOW
    safe = torch.where(small, torch.ones_like(a), a)
    a2 = a * a
    return torch.where(small, 1 - a2 / 6 * (1 - a2 / 20), torch.sin(safe) / safe)


class DubinsCar(Dynamics):
    """Arc-primitive Dubins car ``x' = f(x, u) + w``, ``w ~ N(0, alpha I)`` (paper Sec. 8.1).

    Integrating ``p_x' = v cos(phi)``, ``p_y' = v sin(phi)``, ``phi' = r`` exactly over
    ``dt`` with ``(v, r)`` held gives the chord of the arc::

        p'   = p + v dt sinc(r dt / 2) [cos(phi + r dt / 2), sin(phi + r dt / 2)]
        phi' = phi + r dt

    (``sinc(a) = sin(a) / a``): the straight step ``v dt (cos phi, sin phi)`` at
    ``r = 0`` and the arc of radius ``v / r`` otherwise, in a handful of tensor
    operations per step, batched over leading dimensions.

    Args:
        dt: step duration (paper: 0.3).
        noise_variance: isotropic process-noise variance ``alpha`` (paper: 0.002).
    """

    state_dim = 3
    action_dim = 2
    batch_last = True  # measured: the batch-last UT kernel runs large batches 1.5-1.8x faster

    def __init__(self, dt: float = 0.3, noise_variance: float = 0.002) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        if not noise_variance >= 0:
            raise ValueError(f"noise_variance must be non-negative, got {noise_variance}")
        self.dt = float(dt)
        self.noise_variance = float(noise_variance)
        self._noise: dict[tuple[torch.dtype, torch.device], Tensor] = {}

    def __call__(self, x: Tensor, u: Tensor) -> Tensor:
        """``x [..., 3]``, ``u [..., 2]`` (broadcast) -> ``[..., 3]``.

        Per-action terms are computed on ``u``'s shape, before broadcasting to ``x``.
        """
        half = u[..., 1:] * (0.5 * self.dt)  # [..., 1]
        chord = _sinc(half) * u[..., :1] * self.dt
        heading = x[..., 2:] + half
        move = torch.cat([torch.cos(heading), torch.sin(heading)], -1) * chord  # [..., 2]
        return torch.cat([x[..., :2] + move, heading + half], -1)

    def process_noise(self, x: Tensor, u: Tensor) -> Tensor | None:
        """``alpha I``, ``[..., 3, 3]`` (``None`` when ``alpha = 0``): a broadcast view of
        one ``3 x 3`` tensor per dtype and device, made on first use."""
        if self.noise_variance == 0:
            return None
        key = (x.dtype, x.device)
        if key not in self._noise:
            self._noise[key] = self.noise_variance * torch.eye(3, dtype=x.dtype, device=x.device)
        batch = x.shape[:-1]
        if batch != u.shape[:-1]:
            batch = torch.broadcast_shapes(batch, u.shape[:-1])
        return self._noise[key].expand(*batch, 3, 3)


def signed_distance(xy: Tensor, centers: Tensor, radii: Tensor) -> Tensor:
    """Signed distance of points ``[..., 2]`` to each circle ``[K]``: ``[..., K]``, < 0 inside."""
    x, y = xy[..., 0, None], xy[..., 1, None]  # [..., 1]: one hypot over [..., K]
    return torch.hypot(x - centers[:, 0], y - centers[:, 1]) - radii


def follow_route(
    dynamics: DubinsCar,
    start: Tensor,
    via: tuple[Point, ...],
    target: Point,
    horizon: int,
    v_max: float,
    r_max: float,
    switch_radius: float = 0.3,
) -> Tensor:
    """Seed actions ``[T, 2]``: steer the noise-free car through ``via`` to ``target``.

    Pure pursuit: turn towards the current waypoint at up to ``r_max``, drive at
    ``v_max cos(heading error)`` (never backwards, slowing so as not to overshoot the
    target), switch to the next waypoint within ``switch_radius``, and stand still
    once at the target, so the car travels early and gathers only process noise
    while standing. Deterministic; a loop over the time steps of one trajectory.
    """
    check_positive_int("horizon", horizon)
    dt = dynamics.dt
    x = start.detach().to(torch.float64).clone()
    waypoints = [*via, target]
    k = 0
    actions = torch.zeros(horizon, 2, dtype=torch.float64)
    for t in range(horizon):
        delta = torch.tensor(waypoints[k], dtype=torch.float64) - x[:2]
        while k < len(waypoints) - 1 and float(delta.norm()) < switch_radius:
            k += 1
            delta = torch.tensor(waypoints[k], dtype=torch.float64) - x[:2]
        dist = float(delta.norm())
        error = math.atan2(float(delta[1]), float(delta[0])) - float(x[2])
        error = (error + math.pi) % (2 * math.pi) - math.pi
        r = max(-r_max, min(r_max, error / dt))
        v = v_max * max(0.0, math.cos(error))
        if k == len(waypoints) - 1:
            v = min(v, dist / dt)
            if dist < 1e-3:
                v, r = 0.0, 0.0
        actions[t, 0], actions[t, 1] = v, r
        x = dynamics(x, actions[t])
    return actions
