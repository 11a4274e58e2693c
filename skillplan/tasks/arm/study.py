"""Reachability study of the grasp pose mixture (paper Sec. 8.4 and App. C).

For every object pose: draw ``S`` samples of the mixture and ``S`` samples of each
component, and solve IK for each (:func:`~skillplan.tasks.arm.ik.solve_ik`: up
to ``restarts`` attempts seeded uniformly within the joint limits). A sample is
*reachable* when IK finds joint angles within the limits whose palm pose is
within tolerance of it **and** the palm lies above the table top (a palm inside
the table is no pre-grasp; the bottom face's component sits below the table
whenever the box rests on that face). A component is *unreachable* when at least
half of its ``S`` samples are (paper: >= 50 of 100).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor
from tqdm import tqdm

from skillplan.distributions import PoseMixture
from skillplan.tasks.arm.config import IKConfig as IKConfig
from skillplan.tasks.arm.config import Table
from skillplan.tasks.arm.ik import solve_ik
from skillplan.tasks.arm.kinematics import KukaIiwa


@dataclass
class Reachability:
    """Result of the study over ``P`` object poses, ``S`` samples each.

    Attributes:
        mixture_samples: ``[P, S, 7]`` palm poses drawn from the mixture.
        mixture_reachable: ``[P, S]``.
        component_samples: ``[P, 6, S, 7]``.
        component_reachable: ``[P, 6, S]``.
    """

    mixture_samples: Tensor
    mixture_reachable: Tensor
    component_samples: Tensor
    component_reachable: Tensor

    @property
    def unreachable_samples(self) -> Tensor:
        """Unreachable mixture samples per pose, ``[P]``."""
        return (~self.mixture_reachable).sum(-1)

    @property
    def unreachable_fraction(self) -> Tensor:
        """Unreachable fraction of each component's samples, ``[P, 6]``."""
        return (~self.component_reachable).double().mean(-1)

    @property
    def reachable_components(self) -> Tensor:
        """``[P, 6]``: fewer than half of the component's samples are unreachable."""
        return self.unreachable_fraction < 0.5


def reachable(
    robot: KukaIiwa,
    poses: Tensor,
    table: Table,
    ik: IKConfig,
    generator: torch.Generator,
) -> Tensor:
    """Reachability of palm poses ``[N, 7]`` (IK success and palm above the table), ``[N]``."""
    result = solve_ik(
        robot,
        poses,
        generator,
        restarts=ik.restarts,
        iterations=ik.iterations,
        position_tol=ik.position_tol,
        angle_tol=ik.angle_tol,
    )
    return result.success & (poses[:, 2] >= table.height)


def sample_mixture(goals: PoseMixture, num: int, generator: torch.Generator) -> Tensor:
    """``num`` seeded draws of each goal (batch ``[P]``): component, then pose; ``[P, S, 7]``."""
    weights = goals.weights.expand(*goals.batch_shape, goals.num_components)  # [P, K]
    index = torch.multinomial(weights, num, replacement=True, generator=generator)  # [P, S]
    draws = goals.components.sample((num,), generator=generator).movedim(0, 1)  # [P, S, K, 7]
    picked = index[..., None, None].expand(*index.shape, 1, 7)
    return draws.gather(-2, picked).squeeze(-2)


def reachability_study(
    robot: KukaIiwa,
    goals: PoseMixture,
    table: Table,
    num_samples: int,
    generator: torch.Generator,
    ik: IKConfig | None = None,
    chunk: int = 10,
    progress: bool = False,
) -> Reachability:
    """Run the study for goals batched over object poses (``goals.batch_shape == [P]``).

    Poses are processed ``chunk`` at a time (one batched IK per chunk).
    """
    ik = ik or IKConfig()
    num_poses = goals.batch_shape[0]
    k = goals.num_components
    mix = sample_mixture(goals, num_samples, generator)  # [P, S, 7]
    comp = goals.components.sample((num_samples,), generator=generator)
    comp = comp.permute(1, 2, 0, 3)  # [P, K, S, 7]
    mix_ok = torch.zeros(num_poses, num_samples, dtype=torch.bool)
    comp_ok = torch.zeros(num_poses, k, num_samples, dtype=torch.bool)
    starts = range(0, num_poses, chunk)
    for start in tqdm(starts, desc="reachability (IK)", disable=not progress):
        sl = slice(start, min(start + chunk, num_poses))
        n = sl.stop - sl.start
        targets = torch.cat((mix[sl].reshape(-1, 7), comp[sl].reshape(-1, 7)))
        ok = reachable(robot, targets, table, ik, generator)
        mix_ok[sl] = ok[: n * num_samples].reshape(n, num_samples)
        comp_ok[sl] = ok[n * num_samples :].reshape(n, k, num_samples)
    return Reachability(mix, mix_ok, comp, comp_ok)
