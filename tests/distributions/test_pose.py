"""Pose distributions: Gaussian x Bingham products, pose mixtures and rigid transforms."""

from __future__ import annotations

import numpy as np
import pytest
import roma
import torch
from scipy.stats import multivariate_normal

from skillplan.distributions.bingham import Bingham, bingham_log_normalizer
from skillplan.distributions.gaussian import Gaussian
from skillplan.distributions.pose import (
    PoseGaussianBingham,
    PoseMixture,
    join_pose,
    quaternion_left_matrix,
    split_pose,
)

F64 = torch.float64
K = 3


def _random_orthogonal(*batch: int, g: torch.Generator) -> torch.Tensor:
    q, _ = torch.linalg.qr(torch.randn(*batch, 4, 4, generator=g, dtype=F64))
    return q


def _random_unit_quaternions(*batch: int, g: torch.Generator) -> torch.Tensor:
    q = torch.randn(*batch, 4, generator=g, dtype=F64)
    return q / q.norm(dim=-1, keepdim=True)


def _components(g: torch.Generator, batch: tuple[int, ...] = (K,)):
    loc = torch.randn(*batch, 3, generator=g, dtype=F64)
    a = torch.randn(*batch, 3, 3, generator=g, dtype=F64)
    cov = a @ a.mT * 0.1 + 0.05 * torch.eye(3, dtype=F64)
    M = _random_orthogonal(*batch, g=g)
    Z = -torch.rand(*batch, 4, generator=g, dtype=F64) * torch.tensor([30.0, 10.0, 3.0, 0.0])
    return loc, cov, M, Z


@pytest.fixture
def mixture():
    g = torch.Generator().manual_seed(0)
    loc, cov, M, Z = _components(g)
    weights = torch.tensor([0.2, 0.5, 0.3], dtype=F64)
    comps = PoseGaussianBingham(Gaussian(loc, cov), Bingham(M, Z))
    return PoseMixture(weights, comps), (weights, loc, cov, M, Z)


def _test_poses(n: int, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    p = torch.randn(n, 3, generator=g, dtype=F64)
    return join_pose(p, _random_unit_quaternions(n, g=g))


def test_join_split_roundtrip_and_broadcast():
    p = torch.randn(2, 1, 3, dtype=F64)
    q = _random_unit_quaternions(5, g=torch.Generator().manual_seed(0))
    pose = join_pose(p, q)
    assert pose.shape == (2, 5, 7)
    p2, q2 = split_pose(pose)
    assert torch.equal(p2, p.expand(2, 5, 3)) and torch.equal(q2, q.expand(2, 5, 4))
    with pytest.raises(ValueError, match="last dimension 7"):
        split_pose(torch.zeros(6))
    with pytest.raises(ValueError, match="last dimension 4"):
        join_pose(torch.zeros(3), torch.zeros(3))


def test_quaternion_helpers_agree_with_roma():
    g = torch.Generator().manual_seed(3)
    r = _random_unit_quaternions(20, g=g)
    q = _random_unit_quaternions(20, g=g)
    left = (quaternion_left_matrix(r) @ q.unsqueeze(-1)).squeeze(-1)
    assert torch.allclose(left, roma.quat_product(r, q), atol=1e-12)


def test_mixture_log_prob_matches_scipy(mixture):
    dist, (weights, loc, cov, M, Z) = mixture
    poses = _test_poses(500)
    p, q = poses[:, :3].numpy(), poses[:, 3:].numpy()
    log_n = np.stack(
        [multivariate_normal(loc[k].numpy(), cov[k].numpy()).logpdf(p) for k in range(K)], -1
    )  # [N, K]; loop over the K components only
    proj = np.einsum("ni,kij->nkj", q, M.numpy())  # m_kj^T q
    log_b = (Z.numpy()[None] * proj**2).sum(-1) - bingham_log_normalizer(Z).numpy()[None]
    joint = np.log(weights.numpy())[None] + log_n + log_b
    top = joint.max(-1, keepdims=True)
    expected = (top + np.log(np.exp(joint - top).sum(-1, keepdims=True)))[:, 0]
    assert np.allclose(dist.log_prob(poses).numpy(), expected, atol=1e-10)


def test_product_log_prob_and_batch_broadcast():
    g = torch.Generator().manual_seed(4)
    loc, cov, M, Z = _components(g, batch=(3,))
    gauss = Gaussian(loc.reshape(3, 1, 3), cov.reshape(3, 1, 3, 3))  # batch (3, 1)
    bing = Bingham(M[:2], Z[:2])  # batch (2,)
    dist = PoseGaussianBingham(gauss, bing)
    assert dist.batch_shape == (3, 2) and dist.event_shape == (7,)
    poses = _test_poses(10).reshape(10, 1, 1, 7)
    lp = dist.log_prob(poses)
    assert lp.shape == (10, 3, 2)
    expected = gauss.log_prob(poses[..., :3]) + bing.log_prob(poses[..., 3:])
    assert torch.allclose(lp, expected)
    x = dist.sample((4,))
    assert x.shape == (4, 3, 2, 7)
    assert torch.allclose(x[..., 3:].norm(dim=-1), torch.ones((), dtype=F64))
    assert dist.expand(torch.Size((5, 3, 2))).sample((2,)).shape == (2, 5, 3, 2, 7)
    ent = dist.entropy()
    assert torch.allclose(ent, gauss.entropy() + bing.entropy())


def test_transformed_log_density_equals_original_at_inverse_pose(mixture):
    dist, _ = mixture
    g = torch.Generator().manual_seed(7)
    t = torch.randn(3, generator=g, dtype=F64)
    r = _random_unit_quaternions(g=g)
    moved = dist.transformed(t, r)
    assert isinstance(moved, PoseMixture)
    world = _test_poses(300, seed=2)
    p_w, q_w = split_pose(world)
    rot = roma.unitquat_to_rotmat(r)
    p_obj = (p_w - t) @ rot  # R^T (p - t)
    q_obj = roma.quat_product(roma.quat_conjugation(r).expand(300, 4), q_w)
    assert torch.allclose(moved.log_prob(world), dist.log_prob(join_pose(p_obj, q_obj)), atol=1e-10)
    # The transformed means are where the object-frame means land.
    assert torch.allclose(
        moved.components.position.mean, dist.components.position.mean @ rot.mT + t
    )


def test_transformed_batched_object_poses(mixture):
    dist, _ = mixture
    g = torch.Generator().manual_seed(8)
    t = torch.randn(5, 3, generator=g, dtype=F64)
    r = _random_unit_quaternions(5, g=g)
    moved = dist.transformed(t, r)
    assert moved.batch_shape == (5,) and moved.components.batch_shape == (5, K)
    world = _test_poses(5, seed=3)
    single = torch.stack([dist.transformed(t[i], r[i]).log_prob(world[i]) for i in range(5)])
    assert torch.allclose(moved.log_prob(world), single)


def test_mixture_sample_shapes_and_position_mean(mixture):
    dist, (weights, loc, *_) = mixture
    torch.manual_seed(0)
    x = dist.sample((20_000,))
    assert x.shape == (20_000, 7)
    assert torch.allclose(x[:, 3:].norm(dim=-1), torch.ones((), dtype=F64))
    expected = (weights[:, None] * loc).sum(0)
    stderr = x[:, :3].std(0) / np.sqrt(x.shape[0])
    assert bool(((x[:, :3].mean(0) - expected).abs() < 5 * stderr).all())
    assert torch.allclose(dist.mean[:3], expected)
    assert dist.expand(torch.Size((2,))).sample((3,)).shape == (3, 2, 7)
    assert dist.mode.shape == (7,)
    assert torch.allclose(dist.mode, dist.components.mode[1])  # heaviest component
    cov = dist.covariance_matrix
    assert cov.shape == (7, 7) and torch.allclose(cov[3:, 3:].trace(), torch.tensor(1.0, dtype=F64))


def test_seeded_component_sampling_is_reproducible(mixture):
    dist, _ = mixture
    comps = dist.components
    a = comps.sample((6,), generator=torch.Generator().manual_seed(5))
    b = comps.sample((6,), generator=torch.Generator().manual_seed(5))
    assert torch.equal(a, b) and a.shape == (6, K, 7)


def test_non_unit_quaternion_raises(mixture):
    dist, _ = mixture
    bad = join_pose(torch.zeros(3, dtype=F64), torch.tensor([1.0, 1.0, 0.0, 0.0], dtype=F64))
    with pytest.raises(ValueError, match="unit quaternions"):
        dist.log_prob(bad)
    with pytest.raises(ValueError, match="unit quaternions"):
        dist.components.log_prob(bad.unsqueeze(0))
    with pytest.raises(ValueError, match="unit quaternions"):
        dist.transformed(torch.zeros(3, dtype=F64), torch.tensor([0.0, 0.0, 0.0, 2.0]))
    with pytest.raises(ValueError, match="last dimension 7"):
        dist.log_prob(torch.zeros(6, dtype=F64))


def test_bad_components_raise():
    g = torch.Generator().manual_seed(0)
    loc, cov, M, Z = _components(g)
    with pytest.raises(ValueError, match="PoseGaussianBingham"):
        PoseMixture(torch.ones(K), Gaussian(loc, cov))
    with pytest.raises(ValueError, match="position must be a Gaussian"):
        PoseGaussianBingham(
            Gaussian(torch.zeros(K, 2), torch.eye(2).expand(K, 2, 2)), Bingham(M, Z)
        )
    with pytest.raises(ValueError, match="orientation must be a Bingham"):
        PoseGaussianBingham(Gaussian(loc, cov), Gaussian(loc, cov))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="broadcast"):
        PoseGaussianBingham(Gaussian(loc, cov), Bingham(M[:2], Z[:2]))
