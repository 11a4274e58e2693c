"""The reach's goal density read off palm frames: the planner's fast sigma-point loss (Sec. 8.4).

The loss scores ``log p_goal(FK(q))`` at 500 x 15 sigma points per MPPI iteration.
The plain path converts each palm rotation to a quaternion and evaluates the pose
mixture component by component; this one reads the density off the rotation
matrix ``R`` and position ``p`` in two matrix products:

    log p = logsumexp_k [ log w_k + log N(p | mu_k, Sigma_k) + q^T A_k q - log F(Z_k) ],

with ``A_k = M_k diag(Z_k) M_k^T``. For a unit quaternion ``q`` of ``R``, ``4 q q^T``
is affine in the entries of ``R`` (Markley 2008, eq. 7-8, the matrix whose
largest row ``roma.rotmat_to_unitquat`` normalises), so the Bingham exponent is
``c_k + <C_k, R>`` and no quaternion is formed; the Gaussian exponent is
``-|L_k^-1 p - L_k^-1 mu_k|^2 / 2``. Same values as ``goal.log_prob(robot.palm_pose(q))``
to rounding (``tests/tasks/test_arm_fast.py``).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from skillplan._validation import check_event_vector
from skillplan.distributions import PoseMixture
from skillplan.distributions.pose import quaternion_outer
from skillplan.tasks.arm.chain import BatchLastFK
from skillplan.tasks.arm.kinematics import NUM_JOINTS, KukaIiwa


class PalmGoalDensity:
    """``q [..., 7] -> log goal(palm pose of q) [...]`` for a :class:`PoseMixture` goal.

    The goal's constants are folded once, here: per component ``k``, the rows of
    ``L_k^-1`` (``[3K, 3]``) with ``L_k^-1 mu_k``, the Bingham exponent's coefficients
    ``C [K, 9]`` on the row-major entries of ``R`` and every constant term ``b [K]``;
    FK is :class:`~skillplan.tasks.arm.chain.BatchLastFK`, so every product and
    reduction runs over contiguous rows of the ``N`` configurations.

    Args:
        robot: the arm (its serial-chain FK and palm offset).
        goal: a pose mixture with batch shape ``[]`` (``K`` components).
    """

    def __init__(self, robot: KukaIiwa, goal: PoseMixture) -> None:
        if not isinstance(goal, PoseMixture) or goal.batch_shape != ():
            raise ValueError("PalmGoalDensity needs an unbatched PoseMixture goal")
        self.robot, self.fk = robot, BatchLastFK(robot)
        comps, dtype, device = goal.components, robot.dtype, robot.device
        gauss, bingham = comps.position, comps.orientation
        L = gauss.factor.expand(goal.num_components, 3, 3)
        eye = torch.eye(3, dtype=L.dtype, device=L.device).expand_as(L)
        L_inv = torch.linalg.solve_triangular(L, eye, upper=False)  # [K, 3, 3]
        self.whiten = L_inv.reshape(-1, 3).to(dtype)  # [3K, 3]
        self.whitened_mean = (L_inv @ gauss.loc.unsqueeze(-1)).reshape(-1, 1).to(dtype)  # [3K, 1]
        A = (bingham.M * bingham.Z.unsqueeze(-2)) @ bingham.M.mT  # [K, 4, 4]
        basis = torch.eye(9, dtype=A.dtype, device=A.device).reshape(9, 3, 3)
        outer0 = quaternion_outer(torch.zeros(3, 3, dtype=A.dtype, device=A.device))
        slopes = quaternion_outer(basis) - outer0  # d(4 q q^T) / dR_ij, [9, 4, 4]
        self.rotation_coefficients = torch.einsum("kab,jab->kj", A, slopes).to(dtype) / 4  # [K, 9]
        log_det = L.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        constant = (
            goal.log_weights
            - log_det
            - 1.5 * math.log(2 * math.pi)
            + (A * outer0).sum((-2, -1)) / 4
            - bingham.log_normalizer
        )
        self.constant = constant.expand(goal.num_components).unsqueeze(-1).to(dtype, copy=True)
        self.num_components = goal.num_components
        for name in ("whiten", "whitened_mean", "rotation_coefficients", "constant"):
            setattr(self, name, getattr(self, name).to(device))

    def __call__(self, q: Tensor) -> Tensor:
        """Log goal density at the palm poses of joint angles ``q [..., 7]``, ``[...]``."""
        check_event_vector("joint angles", q, NUM_JOINTS)
        R, p = self.fk(q.reshape(-1, NUM_JOINTS).to(self.robot.dtype))  # [3, 3, N], [3, N]
        z = torch.addmm(self.whitened_mean, self.whiten, p, beta=-1)  # [3K, N]
        maha = z.square_().view(self.num_components, 3, -1).sum(1)  # [K, N]
        logits = torch.addmm(self.constant, self.rotation_coefficients, R.view(9, -1))  # [K, N]
        return logits.sub_(maha, alpha=0.5).logsumexp(0).reshape(q.shape[:-1])
