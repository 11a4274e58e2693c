"""Cross-entropy / KL: every closed form against seeded Monte Carlo, plus properties."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.distributions import Distribution

from skillplan.distributions import GMM, Dirac, Gaussian, Mixture, TruncatedGaussian, Uniform
from skillplan.losses import (
    cross_entropy,
    entropy,
    information_loss,
    kl_divergence,
)
from skillplan.propagation import ParticleBelief

D = torch.float64
N_MC = 400_000


def spd(n: int, seed: int, scale: float = 1.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(n, n, generator=g, dtype=D)
    return scale * (a @ a.T / n + 0.3 * torch.eye(n, dtype=D))


def mc_cross_entropy(a: Distribution, b: Distribution, seed: int = 1) -> tuple[float, float]:
    """Independent estimate of E_a[-log b] and its standard error."""
    torch.manual_seed(seed)
    values = -b.log_prob(a.sample((N_MC,)))
    return float(values.mean()), float(values.std() / math.sqrt(N_MC))


BELIEF = Gaussian(torch.tensor([0.3, -0.2], dtype=D), spd(2, 0))
GOALS_M = {  # goals whose M-projection against a Gaussian belief has a closed form
    "gaussian": Gaussian(torch.tensor([1.0, 0.5], dtype=D), spd(2, 1)),
    "uniform": Uniform(torch.tensor([0.0, -1.0], dtype=D), torch.tensor([2.0, 1.0], dtype=D)),
    "dirac": Dirac(torch.tensor([1.0, 0.5], dtype=D)),
    "truncated": TruncatedGaussian(
        torch.tensor([1.0, 0.5], dtype=D),
        spd(2, 1),
        torch.tensor([0.0, -1.0], dtype=D),
        torch.tensor([2.0, 1.0], dtype=D),
    ),
    "gmm": GMM(
        torch.tensor([0.3, 0.7], dtype=D),
        torch.tensor([[-1.0, 0.0], [1.5, 1.0]], dtype=D),
        torch.stack([spd(2, 2, 0.2), spd(2, 3, 0.3)]),
    ),
}


@pytest.mark.parametrize("name", sorted(GOALS_M))
def test_m_projection_closed_form_matches_monte_carlo(name):
    goal = GOALS_M[name]
    closed = float(cross_entropy(BELIEF, goal, "M", method="closed"))  # raises without one
    mc, se = mc_cross_entropy(goal, BELIEF)
    assert abs(closed - mc) <= 5 * se + 1e-12, (closed, mc, se)


def test_dirac_m_projection_is_negative_log_density():
    goal = GOALS_M["dirac"]
    expected = -BELIEF.log_prob(goal.loc)
    torch.testing.assert_close(cross_entropy(BELIEF, goal, "M"), expected)


def test_gaussian_i_projection_closed_form_matches_monte_carlo():
    goal = GOALS_M["gaussian"]
    closed = float(cross_entropy(BELIEF, goal, "I", method="closed"))
    mc, se = mc_cross_entropy(BELIEF, goal)
    assert abs(closed - mc) <= 5 * se


def test_gaussian_kl_matches_torch_both_ways():
    goal = GOALS_M["gaussian"]
    torch.testing.assert_close(
        kl_divergence(BELIEF, goal, "I"), torch.distributions.kl_divergence(BELIEF, goal)
    )
    torch.testing.assert_close(
        kl_divergence(BELIEF, goal, "M"), torch.distributions.kl_divergence(goal, BELIEF)
    )


def test_particle_belief_cross_entropy_is_exact_weighted_mean():
    torch.manual_seed(3)
    samples = torch.randn(4, 200, 2, dtype=D)
    log_w = torch.randn(4, 200, dtype=D)
    pb = ParticleBelief(samples, log_w)
    goal = GOALS_M["gmm"]
    expected = -(log_w.softmax(-1) * goal.log_prob(samples)).sum(-1)
    torch.testing.assert_close(cross_entropy(pb, goal, "I"), expected)


def test_unscented_i_projection_close_to_monte_carlo_for_gmm_goal():
    """Hershey & Olsen's approximation: within 2 % of a 400k-sample estimate here."""
    goal = GOALS_M["gmm"]
    q = Gaussian(torch.tensor([1.2, 0.8], dtype=D), spd(2, 4, 0.1))
    approx = float(cross_entropy(q, goal, "I"))  # auto -> unscented (no closed form)
    assert approx == float(cross_entropy(q, goal, "I", method="unscented"))
    mc, se = mc_cross_entropy(q, goal)
    assert abs(approx - mc) <= 0.02 * abs(mc) + 5 * se, (approx, mc)


def test_unscented_expectation_under_a_gmm_belief():
    """Sigma points of each component, weighted by the mixture weights (exact for quadratics)."""
    belief = GOALS_M["gmm"]
    target = Gaussian(torch.zeros(2, dtype=D), spd(2, 5))
    approx = cross_entropy(belief, target, "I", method="unscented")
    exact = cross_entropy(belief, target, "I", method="closed")  # via mixture moments
    torch.testing.assert_close(approx, exact)


def test_batched_beliefs_broadcast_against_one_goal():
    means = torch.randn(7, 2, dtype=D)
    q = Gaussian(means, spd(2, 6).expand(7, 2, 2))
    goal = GOALS_M["gmm"]
    batched = cross_entropy(q, goal, "I")
    single = torch.stack([cross_entropy(Gaussian(m, spd(2, 6)), goal, "I") for m in means])
    torch.testing.assert_close(batched, single)


def test_gaussian_goal_against_beliefs_sharing_one_factor():
    """An expanded belief factor (mean-only rollouts) is solved once; the values match
    the beliefs taken one at a time and torch's KL plus entropy."""
    means, goal = torch.randn(5, 3, dtype=D), Gaussian(torch.ones(3, dtype=D), spd(3, 7))
    shared = Gaussian(means, scale_tril=torch.linalg.cholesky(spd(3, 8)).expand(5, 3, 3))
    batched = cross_entropy(shared, goal, "I")
    for b in range(5):
        q = Gaussian(means[b], spd(3, 8))
        reference = torch.distributions.kl_divergence(q, goal) + q.entropy()
        torch.testing.assert_close(batched[b], reference)


def test_gmm_entropy_fallback_close_to_monte_carlo():
    goal = GOALS_M["gmm"]
    mc, se = mc_cross_entropy(goal, goal)
    assert abs(float(entropy(goal)) - mc) < 0.03 * abs(mc) + 5 * se


@pytest.mark.parametrize(
    "goal",
    [
        GOALS_M["uniform"],
        GOALS_M["dirac"],
        GOALS_M["truncated"],
        Mixture(torch.tensor([0.5, 0.5]), Uniform(torch.zeros(2, 2), torch.ones(2, 2))),
    ],
)
def test_finite_support_goal_under_i_projection_is_an_error(goal):
    q = Gaussian(torch.zeros(2), torch.eye(2))
    with pytest.raises(ValueError, match="finite support"):
        cross_entropy(q, goal, "I")


def test_unknown_names_are_errors():
    goal = GOALS_M["gaussian"]
    with pytest.raises(ValueError, match="projection"):
        cross_entropy(BELIEF, goal, "X")
    with pytest.raises(ValueError, match="method"):
        cross_entropy(BELIEF, goal, "I", method="exact")
    with pytest.raises(ValueError, match="loss"):
        information_loss("js", BELIEF, goal)
    with pytest.raises(ValueError, match="Dirac"):
        kl_divergence(BELIEF, GOALS_M["dirac"], "M")


def _gaussian(draw, n: int = 2) -> Gaussian:
    mean = torch.tensor(draw(st.lists(st.floats(-5, 5), min_size=n, max_size=n)), dtype=D)
    entries = draw(st.lists(st.floats(-2, 2), min_size=n * n, max_size=n * n))
    a = torch.tensor(entries, dtype=D).reshape(n, n)
    return Gaussian(mean, a @ a.T + 0.05 * torch.eye(n, dtype=D))


@st.composite
def gaussians(draw):
    return _gaussian(draw)


@settings(max_examples=60, deadline=None)
@given(gaussians(), gaussians(), st.sampled_from(["I", "M"]))
def test_kl_non_negative_and_cross_entropy_above_entropy(q, p, projection):
    kl = float(kl_divergence(q, p, projection))
    assert kl >= -1e-9
    expectation_under = q if projection == "I" else p
    ce = float(cross_entropy(q, p, projection))
    assert ce >= float(expectation_under.entropy()) - 1e-9


@settings(max_examples=40, deadline=None)
@given(gaussians(), st.floats(0.1, 3.0), st.floats(0.1, 3.0))
def test_uniform_goal_kl_non_negative(q, w, h):
    goal = Uniform(torch.tensor([0.0, 0.0], dtype=D), torch.tensor([w, h], dtype=D))
    assert float(kl_divergence(q, goal, "M")) >= -1e-9
