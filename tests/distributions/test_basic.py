"""Dirac, Uniform, Gaussian, Mixture/GMM, GoalClassifier against independent references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from skillplan.distributions import GMM, Dirac, Gaussian, GoalClassifier, Mixture, Uniform

D = torch.float64


def spd(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(n, n, generator=g, dtype=D)
    return a @ a.T + 0.5 * torch.eye(n, dtype=D)


# Table of examples: every distribution checked for shapes and finite-support flags.
EXAMPLES = [
    (Dirac, {"loc": torch.tensor([[1.0, 2.0], [0.0, 0.0]], dtype=D)}, True),
    (Uniform, {"low": torch.zeros(3, 2, dtype=D), "high": torch.ones(3, 2, dtype=D)}, True),
    (Gaussian, {"loc": torch.zeros(4, 3, dtype=D), "covariance_matrix": spd(3, 0)}, False),
    (
        GMM,
        {
            "weights": torch.tensor([0.2, 0.8], dtype=D),
            "locs": torch.randn(2, 2, dtype=D),
            "covariance_matrices": torch.stack([spd(2, 1), spd(2, 2)]),
        },
        False,
    ),
]


@pytest.mark.parametrize(("cls", "params", "finite"), EXAMPLES)
def test_shapes_and_support_flag(cls, params, finite):
    d = cls(**params)
    assert d.support_is_finite is finite
    x = d.sample((5,))
    assert x.shape == (5, *d.batch_shape, *d.event_shape)
    assert d.log_prob(x).shape == (5, *d.batch_shape)
    assert d.mean.shape == (*d.batch_shape, *d.event_shape)
    n = d.event_shape[0]
    assert d.covariance_matrix.shape == (*d.batch_shape, n, n)


def test_gaussian_log_prob_matches_scipy():
    cov = spd(3, 3)
    mean = torch.tensor([0.5, -1.0, 2.0], dtype=D)
    x = torch.randn(10, 3, dtype=D)
    ref = stats.multivariate_normal(mean.numpy(), cov.numpy()).logpdf(x.numpy())
    np.testing.assert_allclose(Gaussian(mean, cov).log_prob(x).numpy(), ref, rtol=1e-10)


def test_uniform_moments_and_density():
    low = torch.tensor([0.0, -1.0], dtype=D)
    high = torch.tensor([2.0, 3.0], dtype=D)
    u = Uniform(low, high)
    x = u.sample((200_000,))
    # Monte Carlo: std error of the mean ~ sqrt(var / N) ~ 0.003; tolerance 5 sigma
    torch.testing.assert_close(x.mean(0), u.mean, atol=0.02, rtol=0)
    torch.testing.assert_close(torch.cov(x.T), u.covariance_matrix, atol=0.02, rtol=0)
    assert torch.allclose(
        u.log_prob(torch.tensor([1.0, 0.0], dtype=D)), torch.tensor(-math.log(8.0), dtype=D)
    )
    assert u.log_prob(torch.tensor([2.5, 0.0], dtype=D)) == -math.inf


def test_dirac_log_prob_and_moments():
    g = torch.tensor([1.0, 2.0], dtype=D)
    d = Dirac(g)
    assert d.log_prob(g) == math.inf
    assert d.log_prob(g + 1e-9) == -math.inf
    assert torch.equal(d.covariance_matrix, torch.zeros(2, 2, dtype=D))


def test_gmm_log_prob_matches_direct_sum():
    w = torch.tensor([0.3, 0.7], dtype=D)
    locs = torch.tensor([[0.0, 0.0], [3.0, 1.0]], dtype=D)
    covs = torch.stack([spd(2, 4), spd(2, 5)])
    x = torch.randn(50, 2, dtype=D) * 2
    direct = sum(
        w[k].item() * stats.multivariate_normal(locs[k].numpy(), covs[k].numpy()).pdf(x.numpy())
        for k in range(2)
    )
    np.testing.assert_allclose(GMM(w, locs, covs).log_prob(x).numpy(), np.log(direct), rtol=1e-10)


def test_mixture_moments_match_monte_carlo():
    m = GMM(
        torch.tensor([0.4, 0.6], dtype=D),
        torch.tensor([[-2.0, 0.0], [2.0, 1.0]], dtype=D),
        torch.stack([spd(2, 6), spd(2, 7)]),
    )
    x = m.sample((400_000,))
    # std error of each moment is below 0.01 here; tolerance 0.05
    torch.testing.assert_close(x.mean(0), m.mean, atol=0.05, rtol=0)
    torch.testing.assert_close(torch.cov(x.T), m.covariance_matrix, atol=0.05, rtol=0.02)


def test_mixture_of_boxes_is_finite_support():
    boxes = Uniform(torch.tensor([[0.0, 0.0], [5.0, 5.0]]), torch.tensor([[1.0, 1.0], [6.0, 6.0]]))
    m = Mixture(torch.tensor([0.5, 0.5]), boxes)
    assert m.support_is_finite
    assert torch.isfinite(m.log_prob(torch.tensor([5.5, 5.5])))
    assert m.log_prob(torch.tensor([3.0, 3.0])) == -math.inf


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-1e4, 1e4),
    st.floats(-1e4, 1e4),
    st.floats(0.01, 0.99),
)
def test_mixture_log_prob_finite_far_from_all_modes(x, y, w):
    m = GMM(
        torch.tensor([w, 1 - w], dtype=D),
        torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=D),
        (0.01 * torch.eye(2, dtype=D)).expand(2, 2, 2),
    )
    value = m.log_prob(torch.tensor([x, y], dtype=D))
    assert torch.isfinite(value)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (
            lambda: Gaussian(torch.zeros(2), torch.tensor([[1.0, 2.0], [2.0, 1.0]])),
            "positive definite",
        ),
        (lambda: Gaussian(torch.zeros(2), torch.tensor([[1.0, 0.5], [0.0, 1.0]])), "symmetric"),
        (lambda: Gaussian(torch.tensor([0.0, math.nan]), torch.eye(2)), "NaN"),
        (lambda: Gaussian(torch.zeros(3), torch.eye(2)), "3x3"),
        (lambda: Uniform(torch.ones(2), torch.zeros(2)), "high > low"),
        (lambda: Uniform(torch.zeros(2), torch.ones(3)), "differ"),
        (lambda: Dirac(torch.tensor([math.inf])), "inf"),
        (
            lambda: GMM(torch.tensor([-1.0, 2.0]), torch.zeros(2, 2), torch.eye(2).expand(2, 2, 2)),
            "non-negative",
        ),
        (
            lambda: GMM(
                torch.tensor([1.0, 2.0, 3.0]), torch.zeros(2, 2), torch.eye(2).expand(2, 2, 2)
            ),
            "3 weights",
        ),
    ],
)
def test_bad_parameters_raise_value_error(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_goal_classifier_learns_a_box():
    g = torch.Generator().manual_seed(0)
    pos = torch.rand(400, 2, generator=g) * 0.5 + 0.25  # inside [0.25, 0.75]^2
    neg = torch.rand(2000, 2, generator=g) * 3 - 1
    neg = neg[((neg < 0.2) | (neg > 0.8)).any(-1)]
    clf = GoalClassifier.fit(pos, neg, epochs=400, seed=0)
    assert clf.accuracy(pos, neg) > 0.97
    assert clf.log_prob(torch.tensor([0.5, 0.5])) > math.log(0.9)
    assert clf.log_prob(torch.tensor([-0.8, 1.8])) < math.log(0.1)
    assert not clf.support_is_finite
    # same seed, same classifier
    again = GoalClassifier.fit(pos, neg, epochs=400, seed=0)
    assert torch.equal(clf.logits(pos), again.logits(pos))
