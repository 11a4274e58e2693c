"""The skill-effect models' shared parts: architecture spec (re-exported from
:mod:`skillplan.skills.model.spec`), feature map and body.

:class:`SkillEffectModel` holds what the MDN and the point regressor of
:mod:`skillplan.skills.model.networks` have in common (Sec. 8.5, App. E.3): the input
features (:mod:`skillplan.skills.model.features`: SE(2)-invariant, with the push's
hull clearance, in the canonical half of the bottle's mirror symmetry), their
standardisation and the MLP (two hidden layers of 256, ReLU).
"""

from __future__ import annotations

import itertools

import torch
from torch import Tensor, nn

from skillplan._validation import check_event_vector
from skillplan.skills.model import se3
from skillplan.skills.model.features import (
    FEATURE_FLOORS,
    NUM_FEATURES,
    mirror_symmetric,
    push_features,
)
from skillplan.skills.model.spec import (
    MAX_PARAMETERS,
    MDN_PER_COMPONENT,
    MODEL_KINDS,
    REGRESSOR_OUTPUTS,
    ModelSpec,
)

__all__ = [
    "IDENTITY_6D",
    "MAX_PARAMETERS",
    "MDN_PER_COMPONENT",
    "MODEL_KINDS",
    "REGRESSOR_OUTPUTS",
    "ModelSpec",
    "SkillEffectModel",
    "default_planes",
    "flatten_batch",
    "mirror_signs",
    "mlp",
    "weighted_mean",
]

IDENTITY_6D = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def weighted_mean(values: Tensor, weight: Tensor | None) -> Tensor:
    if weight is None:
        return values.mean()
    return (values * weight).sum() / weight.sum()


def flatten_batch(initial: Tensor, push: Tensor) -> tuple[Tensor, Tensor, tuple[int, ...]]:
    check_event_vector("initial_pose", initial, 7)
    check_event_vector("push", push, 14)
    batch = torch.broadcast_shapes(initial.shape[:-1], push.shape[:-1])
    return initial.expand(*batch, 7).reshape(-1, 7), push.expand(*batch, 14).reshape(-1, 14), batch


def default_planes() -> Tensor:
    """Hull planes ``[F, 4]`` of the default bottle inflated by the default pusher radius."""
    from skillplan.skills.objects.contact import hull_planes
    from skillplan.skills.objects.geometry import ObjectGeometry
    from skillplan.skills.sim.scene import SceneConfig

    config = SceneConfig()
    geometry = ObjectGeometry.load(config.object)
    return torch.from_numpy(hull_planes(geometry, config.pusher_radius)).float()


def mirror_signs(flip: Tensor, dtype: torch.dtype) -> Tensor:
    """``[..., 3]``: ``(1, -1, 1)`` where ``flip`` (the reflection ``S``), else ones.

    A pose change mirrors as ``dp -> s * dp``, ``dR -> s s^T * dR`` (``S dR S``),
    and a tangent vector ``[dp, w]`` as ``[s, s_y s] *`` (the rotation vector is a
    pseudovector: ``log(S A S) = det(S) S log(A)`` with ``det(S) = s_y = -1``).
    """
    s = torch.ones(*flip.shape, 3, dtype=dtype, device=flip.device)
    s[..., 1] = torch.where(flip, -1.0, 1.0)
    return s


class SkillEffectModel(nn.Module):
    """Shared body: feature map, input standardisation and the MLP.

    Buffers (saved in the checkpoint): ``hull_planes`` ``[F, 4]`` (the object's
    hull inflated by the pusher radius, for the clearance feature),
    ``input_mean``/``input_std`` ``[28]`` and ``delta_scale`` ``[3]`` (train-set
    std of the object-frame translation change), set by :meth:`fit_normalization`.

    The network works in the canonical half of the object's mirror symmetry
    (:mod:`skillplan.skills.model.features`): its outputs are mirrored back for the
    inputs that were mirrored (:func:`mirror_signs`), which makes every model
    exactly equivariant under ``y -> -y`` when the hull is symmetric
    (``self.mirror``).

    Args:
        spec: the architecture.
        out_features: width of the last layer.
        planes: ``[F, 4]`` hull planes (default: :func:`default_planes`).
    """

    hull_planes: Tensor
    input_mean: Tensor
    input_std: Tensor
    delta_scale: Tensor

    def __init__(self, spec: ModelSpec, out_features: int, planes: Tensor | None = None) -> None:
        super().__init__()
        self.spec = spec
        self.net = mlp([NUM_FEATURES, *spec.hidden, out_features])
        planes = default_planes() if planes is None else planes.detach().float()
        if planes.ndim != 2 or planes.shape[-1] != 4 or len(planes) < 4:
            raise ValueError(f"hull planes must be [F >= 4, 4], got {tuple(planes.shape)}")
        self.register_buffer("hull_planes", planes.clone())
        self.mirror = mirror_symmetric(planes)
        self.register_buffer("input_mean", torch.zeros(NUM_FEATURES))
        self.register_buffer("input_std", torch.ones(NUM_FEATURES))
        self.register_buffer("delta_scale", torch.ones(3))

    def features(self, initial: Tensor, push: Tensor) -> tuple[Tensor, Tensor]:
        """Canonical input features ``[..., 28]`` and where they were mirrored ``[...]``.

        From poses ``[..., 7]`` and pushes ``[..., 14]`` (:func:`push_features`).
        """
        return push_features(initial, push, self.hull_planes, self.mirror)

    @torch.no_grad()
    def fit_normalization(self, initial: Tensor, push: Tensor, final: Tensor) -> None:
        """Set input and output scales from training data ``[N, 7]``, ``[N, 14]``, ``[N, 7]``."""
        x, _ = self.features(initial, push)
        self.input_mean.copy_(x.mean(0))
        self.input_std.copy_(torch.maximum(x.std(0), x.new_tensor(FEATURE_FLOORS)))
        dp, _ = se3.pose_delta(initial, final)
        self.delta_scale.copy_(dp.std(0).clamp_min(self.spec.min_translation_std))

    def _body(self, initial: Tensor, push: Tensor) -> tuple[Tensor, Tensor]:
        """Network output ``[N, out]`` and the mirror signs ``[N, 3]`` of its inputs."""
        dtype = self.input_mean.dtype
        x, flip = self.features(initial.to(dtype), push.to(dtype))
        return self.net((x - self.input_mean) / self.input_std), mirror_signs(flip, dtype)
