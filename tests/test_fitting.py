"""MLE fits against NumPy, scikit-learn and their defining equations."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.mixture import GaussianMixture

from skillplan.distributions import Bingham, Gaussian, PoseGaussianBingham, PoseMixture
from skillplan.fitting import (
    fit_bingham,
    fit_gaussian,
    fit_gmm,
    fit_pose_mixture,
    gmm_log_likelihood,
)

D = torch.float64


def test_fit_gaussian_matches_numpy_mle():
    x = torch.randn(500, 3, dtype=D) @ torch.tensor(
        [[1.0, 0.3, 0], [0, 2, 0.5], [0, 0, 0.5]], dtype=D
    )
    g = fit_gaussian(x)
    np.testing.assert_allclose(g.mean.numpy(), x.numpy().mean(0), rtol=1e-12)
    np.testing.assert_allclose(
        g.covariance_matrix.numpy(), np.cov(x.numpy().T, bias=True), rtol=1e-10
    )


def test_fit_gaussian_weighted_equals_repeated_samples():
    x = torch.randn(20, 2, dtype=D)
    w = torch.randint(1, 4, (20,)).to(D)
    repeated = x.repeat_interleave(w.long(), 0)
    a, b = fit_gaussian(x, w), fit_gaussian(repeated)
    torch.testing.assert_close(a.mean, b.mean)
    torch.testing.assert_close(a.covariance_matrix, b.covariance_matrix)


def _blobs(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    centres = torch.tensor([[0.0, 0.0], [4.0, 1.0], [1.0, 5.0]], dtype=D)
    parts = [
        c
        + torch.randn(300, 2, generator=g, dtype=D)
        @ (0.3 + 0.5 * torch.rand(2, 2, generator=g, dtype=D))
        for c in centres
    ]
    return torch.cat(parts)


def test_fit_gmm_log_likelihood_matches_sklearn_from_the_same_init():
    x = torch.stack([_blobs(0), _blobs(1)])  # a batch of two data sets, fitted together
    k = 3
    init_means = x[:, [0, 300, 600]] + 0.5
    init_covs = torch.eye(2, dtype=D).expand(2, k, 2, 2).clone()
    init_w = torch.full((2, k), 1.0 / k, dtype=D)
    ours = fit_gmm(x, k, iters=200, init=(init_w, init_means, init_covs), tol=1e-6)
    ll = gmm_log_likelihood(x, ours)
    for b in range(2):
        sk = GaussianMixture(
            k,
            covariance_type="full",
            weights_init=init_w[b].numpy(),
            means_init=init_means[b].numpy(),
            precisions_init=np.linalg.inv(init_covs[b].numpy()),
            reg_covar=1e-6,
            tol=1e-6,
            max_iter=200,
        ).fit(x[b].numpy())
        sk_ll = sk.score(x[b].numpy())
        assert abs(float(ll[b]) - sk_ll) <= 0.01 * abs(sk_ll), (float(ll[b]), sk_ll)


def test_fit_gmm_is_seeded_and_finds_the_blobs():
    x = _blobs(2)
    a, b = fit_gmm(x, 3, seed=5), fit_gmm(x, 3, seed=5)
    torch.testing.assert_close(a.locs, b.locs)
    found = a.locs[a.locs[:, 0].argsort()]
    assert torch.allclose(
        found[:, 0].sort().values, torch.tensor([0.0, 1.0, 4.0], dtype=D), atol=0.3
    )


def _random_rotation4(seed: int) -> torch.Tensor:
    q, _ = torch.linalg.qr(
        torch.randn(4, 4, generator=torch.Generator().manual_seed(seed), dtype=D)
    )
    return q


def test_fit_bingham_recovers_parameters_and_satisfies_the_mle_equations():
    M = _random_rotation4(0)
    Z = torch.tensor([-400.0, -60.0, -8.0, 0.0], dtype=D)
    torch.manual_seed(1)
    q = Bingham(M, Z).sample((40_000,))
    fit = fit_bingham(q)
    # MLE condition: dlogF/dZ equals the scatter eigenvalues
    scatter = (q.unsqueeze(-1) * q.unsqueeze(-2)).mean(0)
    eig = torch.linalg.eigvalsh(scatter)
    torch.testing.assert_close(fit.moment_derivatives, eig, atol=1e-7, rtol=1e-6)
    # parameter recovery (MC: relative sd of Z_i is ~ sqrt(2 / N) ~ 0.7 %; tolerance 5 %)
    torch.testing.assert_close(fit.Z, Z, rtol=0.05, atol=0.5)
    assert float((fit.mode @ M[:, 3]).abs()) > 0.999


def test_fit_bingham_rejects_non_unit_quaternions():
    with pytest.raises(ValueError, match="unit quaternions"):
        fit_bingham(torch.ones(10, 4))


def test_fit_pose_mixture_recovers_well_separated_components():
    k = 3
    positions = torch.tensor([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.2]], dtype=D)
    Ms = torch.stack([_random_rotation4(s) for s in (1, 2, 3)])
    Zs = torch.tensor([-300.0, -200.0, -100.0, 0.0], dtype=D).expand(k, 4)
    truth = PoseMixture(
        torch.tensor([0.2, 0.3, 0.5], dtype=D),
        PoseGaussianBingham(
            Gaussian(positions, 1e-3 * torch.eye(3, dtype=D).expand(k, 3, 3)), Bingham(Ms, Zs)
        ),
    )
    torch.manual_seed(2)
    x = truth.sample((3000,))
    fit = fit_pose_mixture(x[:, :3], x[:, 3:], k, seed=0)
    dist = torch.cdist(fit.components.position.mean, positions)  # [fitted, true]
    match = dist.argmin(-1)
    assert sorted(match.tolist()) == [0, 1, 2]  # each true component found once
    assert float(dist.min(-1).values.max()) < 0.01
    torch.testing.assert_close(fit.weights, truth.weights[match], atol=0.03, rtol=0)
    assert float(fit.log_prob(x).mean()) >= float(truth.log_prob(x).mean()) - 0.02
