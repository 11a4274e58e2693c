"""Distributions over SE(3) poses: Gaussian position x Bingham orientation (paper Sec. 8.3).

A pose is a 7-vector ``[..., 7]`` = (position xyz, unit quaternion **xyzw**), the
roma / PyBullet convention; :func:`join_pose` and :func:`split_pose` convert. The
density is w.r.t. Lebesgue measure on R^3 times the surface measure on S^3, which
rigid transformations preserve, so a transformed density needs no Jacobian.
"""

from __future__ import annotations

import roma
import torch
from torch import Tensor
from torch.distributions import Distribution, constraints

from skillplan._validation import check_event_vector, check_unit_quaternion
from skillplan.distributions.bingham import Bingham
from skillplan.distributions.gaussian import Gaussian
from skillplan.distributions.mixture import Mixture


def split_pose(pose: Tensor) -> tuple[Tensor, Tensor]:
    """``pose [..., 7]`` -> (position ``[..., 3]``, quaternion xyzw ``[..., 4]``)."""
    check_event_vector("pose", pose, 7)
    return pose[..., :3], pose[..., 3:]


def join_pose(position: Tensor, quaternion: Tensor) -> Tensor:
    """(position ``[..., 3]``, quaternion xyzw ``[..., 4]``) -> pose ``[..., 7]``.

    Leading dimensions broadcast.
    """
    check_event_vector("position", position, 3)
    check_event_vector("quaternion", quaternion, 4)
    batch = torch.broadcast_shapes(position.shape[:-1], quaternion.shape[:-1])
    return torch.cat((position.expand(*batch, 3), quaternion.expand(*batch, 4)), -1)


def quaternion_left_matrix(r: Tensor) -> Tensor:
    """L(r) ``[..., 4, 4]`` with ``r ⊗ q = L(r) q`` (Hamilton product, xyzw order).

    Orthogonal for unit ``r``, so ``Bingham(M, Z)`` over ``q`` becomes
    ``Bingham(L(r) M, Z)`` over ``r ⊗ q``.
    """
    x, y, z, w = r.unbind(-1)
    rows = (
        (w, -z, y, x),
        (z, w, -x, y),
        (-y, x, w, z),
        (-x, -y, -z, w),
    )
    return torch.stack([torch.stack(row, -1) for row in rows], -2)


def quaternion_outer(R: Tensor) -> Tensor:
    """``4 q q^T [..., 4, 4]`` (xyzw) of the unit quaternion ``q`` of rotations ``R [..., 3, 3]``.

    Affine in ``R``: the diagonal is ``1 +/- R_00 +/- R_11 +/- R_22``, the rest sums
    and differences of opposite off-diagonal entries (Markley 2008, eq. 8).
    """
    r = R.unbind(-2)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = (row.unbind(-1) for row in r)
    one = torch.ones_like(r00)
    xy, xz, xw = r01 + r10, r02 + r20, r21 - r12
    yz, yw, zw = r12 + r21, r02 - r20, r10 - r01
    rows = (
        (one + r00 - r11 - r22, xy, xz, xw),
        (xy, one - r00 + r11 - r22, yz, yw),
        (xz, yz, one - r00 - r11 + r22, zw),
        (xw, yw, zw, one + r00 + r11 + r22),
    )
    return torch.stack([torch.stack(row, -1) for row in rows], -2)


class PoseGaussianBingham(Distribution):
    """N(p | mu, Sigma) * B(q | M, Z) over poses ``[..., 7]`` = (p xyz, q xyzw).

    Position and orientation are independent; their batch shapes broadcast.

    Args:
        position: :class:`Gaussian` with event shape ``(3,)``.
        orientation: :class:`Bingham` over xyzw quaternions.
        validate_args: check that ``log_prob`` gets unit quaternions (default ``True``).

    Attributes:
        position: the Gaussian, expanded to this batch shape.
        orientation: the Bingham, expanded to this batch shape.
    """

    arg_constraints: dict[str, constraints.Constraint] = {}
    support = constraints.real_vector
    has_rsample = False
    support_is_finite = False

    def __init__(
        self, position: Gaussian, orientation: Bingham, validate_args: bool | None = None
    ) -> None:
        if not isinstance(position, Gaussian) or position.event_shape != (3,):
            raise ValueError("position must be a Gaussian with event_shape (3,)")
        if not isinstance(orientation, Bingham):
            raise ValueError("orientation must be a Bingham distribution")
        try:
            batch = torch.broadcast_shapes(position.batch_shape, orientation.batch_shape)
        except RuntimeError as err:
            raise ValueError(
                f"position batch {tuple(position.batch_shape)} and orientation batch "
                f"{tuple(orientation.batch_shape)} do not broadcast"
            ) from err
        self._check_values = validate_args is not False
        self.position = position if position.batch_shape == batch else position.expand(batch)
        self.orientation = (
            orientation if orientation.batch_shape == batch else orientation.expand(batch)
        )
        super().__init__(batch, torch.Size((7,)), validate_args=False)

    def expand(
        self,
        batch_shape: torch.Size | list[int] | tuple[int, ...],
        _instance: Distribution | None = None,
    ) -> PoseGaussianBingham:
        shape = torch.Size(batch_shape)
        return PoseGaussianBingham(
            self.position.expand(shape),
            self.orientation.expand(shape),
            validate_args=self._check_values,
        )

    def log_prob(self, value: Tensor) -> Tensor:
        """log N(p) + log B(q) for poses ``value [..., 7]``, ``[...]``."""
        position, quaternion = split_pose(value)
        if self._check_values:
            check_unit_quaternion("pose quaternion", quaternion)
        return self.position.log_prob(position) + self.orientation.log_prob(quaternion)

    def sample(
        self,
        sample_shape: torch.Size | list[int] | tuple[int, ...] = torch.Size(),
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Poses ``[*sample_shape, *batch_shape, 7]``."""
        shape = torch.Size(sample_shape)
        with torch.no_grad():
            loc = self.position.loc
            eps = torch.randn(
                (*shape, *loc.shape), dtype=loc.dtype, device=loc.device, generator=generator
            )
            p = loc + (self.position.scale_tril @ eps.unsqueeze(-1)).squeeze(-1)
            q = self.orientation.sample(shape, generator=generator)
            return torch.cat((p, q), -1)

    @property
    def mode(self) -> Tensor:
        """(position mean, Bingham mode), ``[..., 7]``."""
        return torch.cat((self.position.mean, self.orientation.mode), -1)

    @property
    def mean(self) -> Tensor:
        """Mean of the 7-vector, ``[..., 7]``; its quaternion part is 0 (antipodal symmetry).

        Use :attr:`mode` for a representative pose.
        """
        return torch.cat((self.position.mean, self.orientation.mean), -1)

    @property
    def covariance_matrix(self) -> Tensor:
        """Covariance of the 7-vector: blockdiag(Sigma, E[q q^T]), ``[..., 7, 7]``."""
        return torch.cat(
            (
                torch.nn.functional.pad(self.position.covariance_matrix, (0, 4)),
                torch.nn.functional.pad(self.orientation.covariance_matrix, (3, 0)),
            ),
            -2,
        )

    @property
    def variance(self) -> Tensor:
        return self.covariance_matrix.diagonal(dim1=-2, dim2=-1)

    def entropy(self) -> Tensor:
        """H(N) + H(B), ``[...]``."""
        return self.position.entropy() + self.orientation.entropy()

    def transformed(self, position: Tensor, quaternion: Tensor) -> PoseGaussianBingham:
        """Push through the rigid map ``(p, q) -> (t + R p, r ⊗ q)``.

        ``(t, r)`` is a world-from-object pose: a density over poses in the
        object frame becomes the density over the same poses in the world frame.

        Args:
            position: translation ``t``, ``[..., 3]`` (broadcasts with the batch).
            quaternion: unit rotation ``r`` (xyzw), ``[..., 4]``.
        """
        check_event_vector("position", position, 3)
        check_unit_quaternion("quaternion", quaternion)
        rot = roma.unitquat_to_rotmat(quaternion)
        loc = (rot @ self.position.loc.unsqueeze(-1)).squeeze(-1) + position
        cov = rot @ self.position.covariance_matrix @ rot.mT
        gaussian = Gaussian(loc, (cov + cov.mT) / 2, validate_args=False)
        axes = quaternion_left_matrix(quaternion) @ self.orientation.M
        bingham = Bingham(axes, self.orientation.Z, validate_args=False)
        return PoseGaussianBingham(gaussian, bingham, validate_args=self._check_values)


class PoseMixture(Mixture):
    """sum_k w_k N(p | mu_k, Sigma_k) B(q | M_k, Z_k): a pose mixture goal (paper Sec. 8.3).

    Args:
        weights: non-negative ``[..., K]`` (normalised here).
        components: :class:`PoseGaussianBingham` with ``batch_shape [..., K]``.
    """

    components: PoseGaussianBingham

    def _init(self, log_weights: Tensor, components: Distribution) -> None:
        if not isinstance(components, PoseGaussianBingham):
            raise ValueError("PoseMixture components must be a PoseGaussianBingham")
        super()._init(log_weights, components)

    @property
    def mode(self) -> Tensor:
        """Mode of the heaviest component, ``[..., 7]`` (not the mixture's global mode)."""
        k = self.log_weights.argmax(-1)
        modes = self.components.mode.expand(*self.batch_shape, self.num_components, 7)
        index = k.expand(self.batch_shape)[..., None, None].expand(*self.batch_shape, 1, 7)
        return modes.gather(-2, index).squeeze(-2)

    def transformed(self, position: Tensor, quaternion: Tensor) -> PoseMixture:
        """The mixture moved by the world-from-object pose ``(position, quaternion)``.

        Each component is moved by :meth:`PoseGaussianBingham.transformed`; the
        weights are unchanged. This places a grasp goal defined in an object's
        frame at the object's pose.
        """
        check_event_vector("position", position, 3)
        check_event_vector("quaternion", quaternion, 4)
        moved = self.components.transformed(position.unsqueeze(-2), quaternion.unsqueeze(-2))
        # Not from_logits: that rejects the -inf log-weights of zero-weight components.
        mixture = type(self).__new__(type(self))
        mixture._init(self.log_weights, moved)
        return mixture
