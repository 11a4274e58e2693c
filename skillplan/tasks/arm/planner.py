"""Planning the reach: MPPI to the grasp pose mixture through a joint-space belief (Sec. 8.4).

State: joint angles ``q [7]``; action: joint deltas ``dq [7]``, bounded per step;
dynamics ``q_{t+1} = clamp(q_t + dq_t) + w_t`` (paper eq. 35 with the URDF joint
limits and small process noise ``w_t ~ N(0, s^2 I)``). Instead of the paper's
fixed end-effector covariance, a joint-space Gaussian belief is propagated with
the unscented transform, its terminal sigma points are mapped through FK to
palm poses (``goal_map``), and the loss is the sigma-point cross-entropy
``-sum_i w_i log p_goal(FK(q_i))`` (``Problem(loss_method="sigma_points")``, the
approximation of the paper's Sec. 6.3). The palm must end above the table top
(a terminal constraint on the mean).

Multi-start (beyond the paper, which blames its 3.6 % misses on local optima):
IK from the start configuration (then random restarts) to a component's mode
gives a seed, the straight joint-space line ``dq_t = (q_k - q_0) / H``; the
seeds and the all-zero sequence are scored by the objective and MPPI at the
paper's settings refines the ``starts_kept`` best. Which modes seed is the
``seeding`` setting: ``"reachable"`` (the components the IK study found
reachable), ``"modes"`` (every component; no reachability labels, the objective
alone decides) or ``"none"`` (the paper's single start from zero actions).
"""

from __future__ import annotations

import torch
from torch import Tensor

from skillplan.devices import seeded_generator
from skillplan.distributions import PoseMixture
from skillplan.planning import Problem, StateConstraint
from skillplan.propagation import GaussianBelief, UnscentedTransform
from skillplan.solvers import MPPI, Plan
from skillplan.tasks.arm.chain import BatchLastFK
from skillplan.tasks.arm.config import SEEDINGS as SEEDINGS
from skillplan.tasks.arm.config import ArmPlannerConfig, Table
from skillplan.tasks.arm.density import PalmGoalDensity
from skillplan.tasks.arm.dynamics import ArmDynamics, ClampedUnscented
from skillplan.tasks.arm.ik import solve_ik
from skillplan.tasks.arm.kinematics import NUM_JOINTS, KukaIiwa


def reach_problem(
    robot: KukaIiwa,
    goal: PoseMixture,
    q0: Tensor,
    table: Table,
    config: ArmPlannerConfig,
    fast: bool = True,
) -> Problem:
    """The reach as a :class:`Problem` (sigma-point cross-entropy to ``goal``).

    Args:
        fast: propagate with :class:`ClampedUnscented`, score the sigma points with
            :class:`PalmGoalDensity` and the palm height with :class:`BatchLastFK`
            (``False``: :class:`UnscentedTransform`, ``goal.log_prob`` of
            ``robot.palm_pose`` and ``robot.palm_transform``, the plain path; the same
            values to rounding).
    """
    eye = torch.eye(NUM_JOINTS, dtype=robot.dtype)
    belief = GaussianBelief.from_covariance(q0, config.initial_joint_std**2 * eye)
    bound = torch.full((NUM_JOINTS,), config.max_joint_step, dtype=robot.dtype)

    fk = BatchLastFK(robot).positions if fast else lambda q: robot.palm_transform(q)[..., :3, 3]

    def palm_below_table(q: Tensor) -> Tensor:
        return (table.height - fk(q)[..., 2]).unsqueeze(-1)

    return Problem(
        ArmDynamics(robot, config.process_noise_std),
        belief,
        goal,
        config.horizon,
        goal_map=robot.palm_pose,
        constraints=(StateConstraint(palm_below_table, on="mean", steps="terminal"),),
        action_bounds=(-bound, bound),
        propagator=(ClampedUnscented if fast else UnscentedTransform)(config.sigma_beta),
        loss_method="sigma_points",
        goal_log_prob=PalmGoalDensity(robot, goal) if fast else None,
    )


def seed_sequences(
    robot: KukaIiwa,
    goal: PoseMixture,
    q0: Tensor,
    config: ArmPlannerConfig,
    components: Tensor,
    generator: torch.Generator,
    fast: bool = True,
) -> Tensor:
    """Zero sequence plus a straight-line sequence per chosen mode, ``[1 + k, T, 7]``.

    Args:
        components: ``[K]`` bool, the components whose modes seed.
        fast: IK by :func:`~skillplan.tasks.arm.ik.levenberg_marquardt_fast`.
    """
    zero = torch.zeros(1, config.horizon, NUM_JOINTS, dtype=robot.dtype)
    if not bool(components.any()):
        return zero
    modes = goal.components.mode[components]  # [k, 7]
    restarts = config.seed_ik_restarts
    ik = solve_ik(robot, modes, generator, restarts=restarts, first_seed=q0, fast=fast)
    step = ((ik.q - q0) / config.horizon).clamp(
        -config.max_joint_step, config.max_joint_step
    )  # [K, 7]
    lines = step.unsqueeze(1).expand(-1, config.horizon, -1)
    return torch.cat((zero, lines))


def plan_reach(
    robot: KukaIiwa,
    goal: PoseMixture,
    q0: Tensor,
    table: Table,
    config: ArmPlannerConfig,
    seed: int,
    components: Tensor | None = None,
    fast: bool = True,
) -> tuple[Plan, int]:
    """Plan a reach to ``goal`` from ``q0 [7]``.

    Args:
        components: ``[K]`` bool, the components the study found reachable:
            their modes seed MPPI under ``seeding="reachable"`` (``None``: all);
            ``"modes"`` seeds from every mode, ``"none"`` from none.
        fast: the fused goal density and the fast IK (``False``: the plain paths, the
            reference they match to rounding; :func:`reach_problem`, :func:`seed_sequences`).

    Returns:
        The best :class:`Plan` over the MPPI runs, and the component whose mode
        seeded it (``-1``: the zero sequence).
    """
    problem = reach_problem(robot, goal, q0, table, config, fast)
    solver = MPPI(
        num_samples=config.num_samples,
        iterations=config.iterations,
        init_variance=config.init_variance,
        final_variance=config.final_variance,
        temperature=config.temperature,
        penalty=1e4,
    )
    k = goal.num_components
    if config.seeding == "none":
        components = torch.zeros(k, dtype=torch.bool)
    elif config.seeding == "modes" or components is None:
        components = torch.ones(k, dtype=torch.bool)
    generator = seeded_generator(seed)
    starts = seed_sequences(robot, goal, q0, config, components, generator, fast)
    with torch.no_grad():
        ev = problem.evaluate(problem.clip(starts))
    scores = ev.cost + solver.penalty * ev.constraints.clamp_min(0).sum(-1)
    order = scores.argsort()[: config.starts_kept].tolist()
    plans = [solver.solve(problem, init=starts[i], seed=seed + j) for j, i in enumerate(order)]
    merits = [p.cost + solver.penalty * p.max_violation for p in plans]
    best = min(range(len(plans)), key=merits.__getitem__)
    seeded = [-1, *components.nonzero().squeeze(-1).tolist()]
    return plans[best], seeded[order[best]]


def execute(robot: KukaIiwa, q0: Tensor, actions: Tensor) -> Tensor:
    """Noise-free execution of ``actions [T, 7]`` from ``q0``: joint angles ``[T + 1, 7]``."""
    qs = [q0]
    for u in actions:
        qs.append(robot.clamp(qs[-1] + u))
    return torch.stack(qs)


def component_distances(goal: PoseMixture, pose: Tensor) -> Tensor:
    """Squared 6-D Mahalanobis distance of ``pose [..., 7]`` to each component, ``[..., K]``.

    Position: ``(p - mu)^T Sigma^-1 (p - mu)``; orientation: ``-2 sum_i Z_i (m_i^T q)^2``,
    which for small rotations ``theta`` about the palm axes is ``sum_i theta_i^2 /
    sigma_i^2`` with ``sigma_i^2 = -2 / Z_i``. The sum is ~chi^2 with 6 degrees of
    freedom for the component's own samples.
    """
    comps = goal.components
    pos, quat = pose[..., None, :3], pose[..., None, 3:]
    diff = pos - comps.position.loc
    prec = torch.linalg.inv(comps.position.covariance_matrix)
    d_pos = (diff.unsqueeze(-2) @ prec @ diff.unsqueeze(-1)).squeeze(-1).squeeze(-1)
    proj = (quat.unsqueeze(-2) @ comps.orientation.M).squeeze(-2)  # [..., K, 4]
    d_rot = -2 * (comps.orientation.Z * proj.square()).sum(-1)
    return d_pos + d_rot
