"""Skill-effect models for the push skill: an SE(3) mixture density network and baselines.

Sec. 8.5 and App. E.3: given the initial object pose and the push parameters (the
end effector's start and end poses in the object frame), predict the change in
object pose. All models share the input and the body (two hidden layers of 256
with ReLU); they differ in the output:

- :class:`MixtureDensityNetwork` (``kind="mdn"``): a ``K``-component mixture over
  the pose change, each component a Gaussian in the 6-D tangent space at its mean
  pose (:mod:`skillplan.skills.model.se3`), trained by the mixture NLL (eq. L_MDN).
  ``K = 1`` is the unimodal baseline.
- :class:`PointRegressor` (``kind="regressor"``): a point estimate, trained with
  position L2 plus rotation geodesic error (eq. L_reg).

Input features (28, :mod:`skillplan.skills.model.features`): the initial pose only
through its height and the gravity direction in the object frame (the outcome of
a push on the flat counter cannot depend on the object's planar position or
world yaw), the push start and end poses in the object frame, the push
segment's clearance from the object's hull (negative where the pusher touches
it) and where the push line passes the object (offset, lead, length),
standardised with train-set statistics stored in the checkpoint together
with the hull planes. The pose change is expressed in the initial object frame
(:func:`se3.pose_delta`).

Checkpoints: :mod:`skillplan.skills.model.checkpoint` (safetensors, never unpickled).
"""

from __future__ import annotations

from typing import NamedTuple

import roma
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from skillplan._validation import check_event_vector
from skillplan.skills.model import se3
from skillplan.skills.model.base import (
    IDENTITY_6D,
    MDN_PER_COMPONENT,
    MODEL_KINDS,
    ModelSpec,
    SkillEffectModel,
    default_planes,
    flatten_batch,
    mirror_signs,
    weighted_mean,
)

__all__ = [
    "MODEL_KINDS",
    "MixtureDensityNetwork",
    "MixtureOutput",
    "ModelSpec",
    "PointRegressor",
    "SkillEffectModel",
    "build_model",
    "default_planes",
]


class MixtureOutput(NamedTuple):
    """Mixture parameters over the object-frame pose change, for a batch ``[...]``.

    Attributes:
        logits: ``[..., K]`` unnormalised log mixture weights.
        loc: ``[..., K, 3]`` mean translations (m).
        rot: ``[..., K, 3, 3]`` mean rotations.
        scale_tril: ``[..., K, 6, 6]`` tangent-space Cholesky factors (m, rad).
        move_logit: ``[...]`` logit of the probability that the object moves at all.
    """

    logits: Tensor
    loc: Tensor
    rot: Tensor
    scale_tril: Tensor
    move_logit: Tensor

    @property
    def weights(self) -> Tensor:
        """``[..., K]`` mixture weights."""
        return self.logits.softmax(-1)


class MixtureDensityNetwork(SkillEffectModel):
    """SE(3) mixture density network (Sec. 8.5, App. E.3; Bishop 1994).

    Per component the network outputs a logit, a mean translation (in units of
    ``delta_scale``), a 6D mean rotation (Gram-Schmidt) and a 6x6 Cholesky factor
    (softplus diagonal above the floors of :class:`ModelSpec`); the components'
    initial means are spread over the training outcomes (:meth:`seed_components`).

    A push that misses leaves the object exactly where it was (the missed
    pushes and the no-op rows of App. E.4), an outcome no Gaussian can hold:
    given enough data one component collapses onto it at the floor scales and
    the remaining one has to cover sliding and toppling at once (measured: with
    K = 2 the middle pushes then got a single tilted component). The model
    therefore has one more output, the probability ``pi`` that the object moves,
    and the mixture describes the change given that it moved::

        p(x' | x, u) = (1 - pi) delta_x(x') + pi sum_k alpha_k N_SE3(x' - x; mu_k, Sigma_k)

    :meth:`log_prob` is ``log(1 - pi)`` for an unchanged pose (a point mass) and
    ``log pi`` plus the mixture's log density w.r.t. Lebesgue x Haar measure
    otherwise (see :mod:`skillplan.skills.model.se3` for the measure and its caveat);
    the loss is its negative mean, the NLL of eq. L_MDN under this measure.

    Its ``sample`` is the step that Monte Carlo chaining takes
    (:mod:`skillplan.propagation.chaining`).
    """

    def __init__(self, spec: ModelSpec, planes: Tensor | None = None) -> None:
        if spec.kind != "mdn":
            raise ValueError(f"MixtureDensityNetwork needs kind 'mdn', got {spec.kind!r}")
        super().__init__(spec, spec.out_features, planes)
        rows, cols = torch.tril_indices(6, 6, -1)
        self._rows, self._cols = rows, cols

    def forward(self, initial: Tensor, push: Tensor) -> MixtureOutput:
        """Mixture parameters for initial poses ``[N, 7]`` and pushes ``[N, 14]``."""
        body, s = self._body(initial, push)
        out = body[..., :-1].unflatten(-1, (self.spec.components, -1))
        loc, rot, scale_tril = self._components(out[..., 1:], s)
        return MixtureOutput(out[..., 0], loc, rot, scale_tril, move_logit=body[..., -1])

    def _components(self, out: Tensor, s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Means and Cholesky factors of components from their outputs ``[N, k, 30]``
        (translation, 6D rotation, diagonal, off-diagonal), mirrored back where the
        input was (signs ``s [N, 3]``): ``loc [N, k, 3]``, ``rot``, ``scale_tril``."""
        loc, r6, diag, off = out.split([3, 6, 6, 15], dim=-1)
        identity = torch.tensor(IDENTITY_6D, dtype=out.dtype, device=out.device)
        scale = torch.cat([self.delta_scale, torch.ones_like(self.delta_scale)])  # [6]
        floor = torch.tensor(
            [self.spec.min_translation_std] * 3 + [self.spec.min_rotation_std] * 3,
            dtype=out.dtype,
            device=out.device,
        )
        tril = torch.zeros(*out.shape[:-1], 6, 6, dtype=out.dtype, device=out.device)
        tril[..., self._rows, self._cols] = off
        tril = tril + torch.diag_embed(F.softplus(diag) + floor / scale)
        t = torch.cat([s, s[..., 1:2] * s], -1).unsqueeze(-2)  # [N, 1, 6]: [s, det(S) s]
        s = s.unsqueeze(-2)  # [N, 1, 3]
        return (
            s * loc * self.delta_scale,
            s.unsqueeze(-1) * se3.from_6d(r6 + identity) * s.unsqueeze(-2),
            t.unsqueeze(-1) * (scale.unsqueeze(-1) * tril) * t.unsqueeze(-2),
        )

    @torch.no_grad()
    def seed_components(
        self,
        initial: Tensor,
        push: Tensor,
        final: Tensor,
        generator: torch.Generator | None = None,
    ) -> None:
        """Spread the initial component means over the training outcomes (k-means++ seeding).

        Component 0 starts at no change; each further component at a training pose
        change drawn with probability proportional to its squared geodesic angle
        to the nearest mean chosen so far (Arthur & Vassilvitskii 2007), by setting
        the output biases of its mean translation and rotation. Without it all
        components start at the identity, and one broad component ends up covering
        the upright and the toppled outcomes alike (the unimodal failure of App. E.3).

        The outcomes are taken in the canonical half of the mirror symmetry, where
        the network's outputs live.

        Args:
            initial, final: ``[N, 7]`` training poses.
            push: ``[N, 14]`` their pushes.
            generator: for the draws.
        """
        dp, dr = se3.pose_delta(initial, final)
        s = mirror_signs(self.features(initial, push)[1], dp.dtype)
        dp, dr = s * dp, s.unsqueeze(-1) * dr * s.unsqueeze(-2)
        eye = torch.eye(3, dtype=dr.dtype, device=dr.device)
        centers_dp, centers_dr = [torch.zeros_like(dp[0])], [eye]
        for _ in range(1, self.spec.components):
            c = torch.stack(centers_dr)  # [C, 3, 3]
            angle = roma.rotmat_geodesic_distance(c.unsqueeze(0), dr.unsqueeze(1)).amin(1)
            i = int(torch.multinomial(angle.square() + 1e-12, 1, generator=generator))
            centers_dp.append(dp[i])
            centers_dr.append(dr[i])
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        bias = last.bias[:-1].view(self.spec.components, MDN_PER_COMPONENT)
        identity = torch.tensor(IDENTITY_6D, dtype=bias.dtype, device=bias.device)
        for k, (t, r) in enumerate(zip(centers_dp, centers_dr, strict=True)):
            bias[k, 1:4] = (t / self.delta_scale).to(bias.dtype)
            bias[k, 4:10] = se3.to_6d(r).to(bias.dtype) - identity

    def mixture(self, initial: Tensor, push: Tensor) -> MixtureOutput:
        """Broadcasting :meth:`forward`: ``[..., 7]``, ``[..., 14]`` -> parameters ``[...]``."""
        x, u, batch = flatten_batch(initial, push)
        out = self(x, u)
        return MixtureOutput(*(t.reshape(*batch, *t.shape[1:]) for t in out))

    def log_prob(self, initial: Tensor, push: Tensor, final: Tensor) -> Tensor:
        """``log p(final | initial, push)`` ``[...]`` (broadcast over leading dims).

        ``log(1 - pi)`` where ``final == initial`` exactly, else ``log pi + log sum_k
        alpha_k N_SE3(delta; mu_k, Sigma_k)`` in log space (logsumexp).
        """
        check_event_vector("final_pose", final, 7)
        mix = self.mixture(initial, push)
        dt = mix.loc.dtype
        init = initial.to(dt).expand_as(final)
        dp, dr = se3.pose_delta(init, final.to(dt))
        dp, dr = dp.unsqueeze(-2), dr.unsqueeze(-3)  # against every component
        comp = se3.tangent_gaussian_log_prob(dp, dr, mix.loc, mix.rot, mix.scale_tril)  # [..., K]
        moved_lp = F.logsigmoid(mix.move_logit) + torch.logsumexp(
            mix.logits.log_softmax(-1) + comp, dim=-1
        )
        moved = (final.to(dt) != init).any(-1)
        return torch.where(moved, moved_lp, F.logsigmoid(-mix.move_logit))

    def loss(
        self, initial: Tensor, push: Tensor, final: Tensor, weight: Tensor | None = None
    ) -> Tensor:
        """Mean negative log-likelihood (App. E.3, eq. L_MDN), optionally row-weighted ``[N]``."""
        return weighted_mean(-self.log_prob(initial, push, final), weight)

    @torch.no_grad()
    def sample(self, initial: Tensor, push: Tensor, generator: torch.Generator | None) -> Tensor:
        """One final pose ``[..., 7]`` per broadcast element of ``initial`` and ``push``.

        Draws whether the object moves (probability ``pi``); if it does, a
        component by its weight, then ``(dp, dR)`` from its tangent Gaussian,
        composed with the initial pose; if not, the initial pose itself.
        """
        x, u, batch = flatten_batch(initial, push)
        body, s = self._body(x, u)
        out = body[..., :-1].unflatten(-1, (self.spec.components, -1))  # [N, K, 31]
        k = torch.multinomial(out[..., 0].softmax(-1), 1, generator=generator)  # [N, 1]
        picked = out.gather(1, k.unsqueeze(-1).expand(-1, 1, out.shape[-1]))  # [N, 1, 31]
        loc, rot, scale_tril = (p.squeeze(1) for p in self._components(picked[..., 1:], s))
        dp, dr = se3.sample_tangent_gaussian(loc, rot, scale_tril, generator)
        dp, dr = dp.reshape(*batch, 3), dr.reshape(*batch, 3, 3)
        move_logit = body[..., -1].reshape(batch)
        init = initial.to(dp.dtype).expand(*batch, 7)
        moves = torch.rand(batch, generator=generator, dtype=dp.dtype, device=dp.device)
        moves = moves < move_logit.sigmoid()
        final = torch.where(moves.unsqueeze(-1), se3.apply_delta(init, dp, dr), init)
        return final.to(initial.dtype)


class PointRegressor(SkillEffectModel):
    """Point-estimate baseline (App. E.3): predicts one pose change.

    Loss (eq. L_reg): ``||dp - dp_hat||^2 + theta_R``, with the position error
    measured in units of ``delta_scale`` (so that metres and radians weigh
    alike) and ``theta_R = ||log(R_hat^T R)||`` the geodesic rotation error.
    It has no density; :meth:`sample` returns the point prediction.
    """

    def __init__(self, spec: ModelSpec, planes: Tensor | None = None) -> None:
        if spec.kind != "regressor":
            raise ValueError(f"PointRegressor needs kind 'regressor', got {spec.kind!r}")
        super().__init__(spec, spec.out_features, planes)

    def forward(self, initial: Tensor, push: Tensor) -> tuple[Tensor, Tensor]:
        """Predicted ``(dp [N, 3], dR [N, 3, 3])`` for ``[N, 7]``, ``[N, 14]``."""
        out, s = self._body(initial, push)
        identity = torch.tensor(IDENTITY_6D, dtype=out.dtype, device=out.device)
        dr = se3.from_6d(out[..., 3:] + identity)
        return s * out[..., :3] * self.delta_scale, s.unsqueeze(-1) * dr * s.unsqueeze(-2)

    def errors(self, initial: Tensor, push: Tensor, final: Tensor) -> tuple[Tensor, Tensor]:
        """Position error (m) and geodesic rotation error (rad), each ``[N]``."""
        dp_hat, dr_hat = self(initial, push)
        dp, dr = se3.pose_delta(initial.to(dp_hat.dtype), final.to(dp_hat.dtype))
        w = roma.rotmat_to_rotvec(dr_hat.transpose(-1, -2) @ dr)
        return (dp - dp_hat).norm(dim=-1), w.norm(dim=-1)

    def loss(
        self, initial: Tensor, push: Tensor, final: Tensor, weight: Tensor | None = None
    ) -> Tensor:
        """Mean of ``||(dp - dp_hat) / scale||^2 + theta_R`` (App. E.3, eq. L_reg)."""
        dp_hat, dr_hat = self(initial, push)
        dp, dr = se3.pose_delta(initial.to(dp_hat.dtype), final.to(dp_hat.dtype))
        pos = (((dp - dp_hat) / self.delta_scale) ** 2).sum(-1)
        theta = roma.rotmat_to_rotvec(dr_hat.transpose(-1, -2) @ dr).norm(dim=-1)
        return weighted_mean(pos + theta, weight)

    @torch.no_grad()
    def sample(self, initial: Tensor, push: Tensor, generator: torch.Generator | None) -> Tensor:
        """The point prediction ``[..., 7]`` (``generator`` is unused: a Dirac)."""
        x, u, batch = flatten_batch(initial, push)
        dp, dr = self(x, u)
        final = se3.apply_delta(x.to(dp.dtype), dp, dr)
        return final.reshape(*batch, 7).to(initial.dtype)


def build_model(
    spec: ModelSpec, planes: Tensor | None = None
) -> MixtureDensityNetwork | PointRegressor:
    """A fresh (untrained) model for ``spec`` and the hull ``planes`` ``[F, 4]`` of its object."""
    if spec.kind == "mdn":
        return MixtureDensityNetwork(spec, planes)
    return PointRegressor(spec, planes)
