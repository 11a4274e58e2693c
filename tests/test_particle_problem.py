"""Problems over particle beliefs: Monte Carlo chaining, terminal fits, every loss.

Independent references: closed-form Gaussian cross-entropies and KL, the optimum of
a linear-Gaussian plan, scikit-learn's GaussianMixture on the same chained
particles, and seeded Monte Carlo estimates with stated tolerances.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from sklearn.mixture import GaussianMixture

from skillplan.distributions import Bingham, Gaussian, PoseGaussianBingham, PoseMixture
from skillplan.fitting import fit_gmm, fit_pose_mixture
from skillplan.planning import Problem
from skillplan.propagation import Dynamics, GaussianBelief, LinearDynamics, ParticleBelief
from skillplan.solvers import CEM

D = torch.float64


def shift_dynamics(noise: float) -> LinearDynamics:
    """``x' = x + u + w``, ``w ~ N(0, noise^2 I)`` in the plane."""
    eye = torch.eye(2, dtype=D)
    return LinearDynamics(eye, eye, noise**2 * eye)


def particles(n: int, std: float, seed: int = 0) -> ParticleBelief:
    return ParticleBelief(
        std * torch.randn(n, 2, generator=torch.Generator().manual_seed(seed), dtype=D)
    )


def gaussian_ce(a_mean, a_cov, b_mean, b_cov) -> torch.Tensor:
    """E_a[-log b] for Gaussians, in closed form."""
    n = a_mean.shape[-1]
    inv = torch.linalg.inv(b_cov)
    d = a_mean - b_mean
    quad = torch.einsum("...i,ij,...j->...", d, inv, d)
    trace = torch.einsum("ij,...ji->...", inv, a_cov)
    return 0.5 * (n * math.log(2 * math.pi) + torch.logdet(b_cov) + trace + quad)


GOAL = Gaussian(torch.tensor([1.0, -0.5], dtype=D), covariance_matrix=0.04 * torch.eye(2, dtype=D))


def test_particle_cross_entropy_is_the_mean_negative_log_density():
    problem = Problem(shift_dynamics(0.1), particles(256, 0.05), GOAL, horizon=2)
    actions = torch.tensor([[[0.3, 0.0], [0.2, -0.1]], [[0.5, -0.25], [0.5, -0.25]]], dtype=D)
    ev = problem.evaluate(actions, torch.Generator().manual_seed(3))
    final = ev.trajectory.sigma_points[:, -1]  # [B, S, 2] particles
    expected = -GOAL.log_prob(final.movedim(1, 0)).mean(0)
    torch.testing.assert_close(ev.goal_loss, expected)
    # the second plan ends on the goal mean: its loss is near the closed form for
    # q = N(goal mean, (0.05^2 + 2 * 0.1^2) I), within Monte Carlo error
    cov = (0.05**2 + 2 * 0.1**2) * torch.eye(2, dtype=D)
    closed = gaussian_ce(GOAL.loc, cov, GOAL.loc, GOAL.covariance_matrix)
    assert abs(float(ev.goal_loss[1] - closed)) < 0.15


def test_cem_on_particles_finds_the_linear_gaussian_optimum():
    """Closed form: the CE-optimal one-step plan moves the particle mean onto the goal mean."""
    belief = particles(512, 0.05)
    problem = Problem(
        shift_dynamics(0.05),
        belief,
        GOAL,
        horizon=1,
        action_bounds=(torch.full((2,), -2.0, dtype=D), torch.full((2,), 2.0, dtype=D)),
    )
    plan = CEM(num_samples=200, num_elites=20, iterations=15, init_variance=0.5).solve(
        problem, seed=0
    )
    optimum = GOAL.loc - belief.mean
    torch.testing.assert_close(plan.actions[0], optimum, atol=0.03, rtol=0)
    again = CEM(num_samples=200, num_elites=20, iterations=15, init_variance=0.5).solve(
        problem, seed=0
    )
    assert torch.equal(plan.actions, again.actions)  # same seed, same plan


@pytest.mark.parametrize(
    ("loss", "projection"), [("ce", "I"), ("ce", "M"), ("kl", "I"), ("kl", "M")]
)
def test_fitted_terminal_gives_every_loss_in_closed_form(loss, projection):
    """terminal='fit' (MLE Gaussian of the particles): each loss equals its closed form."""
    problem = Problem(
        shift_dynamics(0.1),
        particles(400, 0.05),
        GOAL,
        horizon=1,
        loss=loss,
        projection=projection,
        terminal="fit",
    )
    actions = torch.tensor([[[0.8, -0.3]], [[0.0, 0.0]]], dtype=D)
    ev = problem.evaluate(actions, torch.Generator().manual_seed(1))
    x = ev.trajectory.sigma_points[:, -1]  # [B, S, 2]
    mean = x.mean(1)
    cov = torch.einsum("bsi,bsj->bij", x - mean[:, None], x - mean[:, None]) / x.shape[1]
    g_mean, g_cov = GOAL.loc, GOAL.covariance_matrix
    if projection == "I":
        expected = gaussian_ce(mean, cov, g_mean, g_cov)
        entropy = 0.5 * (2 * math.log(2 * math.pi * math.e) + torch.logdet(cov))
    else:
        expected = torch.stack(
            [gaussian_ce(g_mean, g_cov, m, c) for m, c in zip(mean, cov, strict=True)]
        )
        entropy = 0.5 * (2 * math.log(2 * math.pi * math.e) + torch.logdet(g_cov))
    if loss == "kl":
        expected = expected - entropy
    torch.testing.assert_close(ev.goal_loss, expected, atol=1e-6, rtol=1e-6)


def test_m_projection_of_a_fitted_mixture_matches_monte_carlo():
    """CE(goal, fitted GMM) by the registry equals a fresh seeded Monte Carlo estimate."""
    goal = Gaussian(
        torch.tensor([0.0, 1.0], dtype=D), covariance_matrix=0.1 * torch.eye(2, dtype=D)
    )
    problem = Problem(
        Bimodal(),
        particles(600, 0.05),
        goal,
        horizon=1,
        projection="M",
        terminal="fit",
        terminal_fit=lambda x, w: fit_gmm(x, 2, seed=0),
        loss_method="monte_carlo",
    )
    actions = torch.tensor([[[0.0, 1.0]], [[0.5, 0.5]]], dtype=D)
    ev = problem.evaluate(actions, torch.Generator().manual_seed(2))
    fitted = fit_gmm(ev.trajectory.sigma_points[:, -1], 2, seed=0)
    torch.manual_seed(9)
    values = -fitted.log_prob(goal.sample((200_000,)).unsqueeze(1))  # [200000, B]
    # the registry's estimate uses 4096 goal samples: 4 of its standard deviations
    tolerance = 4 * values.std(0) / math.sqrt(4096)
    assert bool(((ev.goal_loss - values.mean(0)).abs() < tolerance).all())


class Bimodal(Dynamics):
    """``x' = x + u + (+-0.5, 0) + 0.05 eps``: every step splits the particles in two."""

    state_dim = action_dim = 2

    def sample_step(self, x, u, generator=None):
        shape = torch.broadcast_shapes(x.shape, u.shape)
        side = torch.randint(0, 2, shape[:-1], generator=generator).to(D) * 2 - 1
        eps = torch.randn(shape, generator=generator, dtype=D)
        split = torch.stack([0.5 * side, torch.zeros_like(side)], -1)
        return x + u + split + 0.05 * eps


def test_batched_gmm_terminal_fit_matches_scikit_learn_on_chained_particles():
    fits = []  # what the Problem fitted, to compare with scikit-learn

    def fit(x, w):
        fits.append(fit_gmm(x, 2, seed=0, tol=1e-10))
        return fits[-1]

    problem = Problem(
        Bimodal(), particles(500, 0.05), GOAL, horizon=1, terminal="fit", terminal_fit=fit
    )
    actions = torch.tensor([[[0.0, 0.0]], [[1.0, -1.0]], [[-0.3, 0.4]]], dtype=D)
    ev = problem.evaluate(actions, torch.Generator().manual_seed(5))
    ours = fits[-1]
    x = ev.trajectory.sigma_points[:, -1]
    for b in range(len(actions)):
        sk = GaussianMixture(2, covariance_type="full", tol=1e-10, reg_covar=1e-6, random_state=0)
        sk.fit(x[b].numpy())
        order = np.argsort(sk.means_[:, 0])
        mine = torch.argsort(ours.locs[b, :, 0])
        np.testing.assert_allclose(ours.locs[b, mine].numpy(), sk.means_[order], atol=1e-4)
        np.testing.assert_allclose(ours.weights[b, mine].numpy(), sk.weights_[order], atol=1e-4)
        np.testing.assert_allclose(
            ours.covariance_matrices[b, mine].numpy(), sk.covariances_[order], atol=1e-5
        )


def test_batched_pose_mixture_fit_equals_fits_one_by_one():
    comps = PoseGaussianBingham(
        Gaussian(
            torch.tensor([[0.0, 0, 0], [0.5, 0, 0]], dtype=D),
            covariance_matrix=1e-3 * torch.eye(3, dtype=D),
        ),
        Bingham(
            torch.eye(4, dtype=D).expand(2, 4, 4),
            torch.tensor([-300.0, -300, -300, 0], dtype=D).expand(2, 4),
        ),
    )
    truth = PoseMixture(torch.tensor([0.3, 0.7], dtype=D), comps)
    torch.manual_seed(1)
    x = truth.sample((2, 300))  # [2, 300, 7]: two data sets
    batched = fit_pose_mixture(x[..., :3], x[..., 3:], 2, seed=0, tol=1e-9)
    for b in range(2):
        single = fit_pose_mixture(x[b, :, :3], x[b, :, 3:], 2, seed=0, tol=1e-9)
        ll_single = single.log_prob(x[b]).mean()
        ll_batched = batched.log_prob(x[b].unsqueeze(1)).mean(0)[b]
        assert float(ll_batched) == pytest.approx(float(ll_single), abs=1e-6)
    # weights: a weight of 2 is a repeated sample
    w = torch.ones(300, dtype=D)
    w[:100] = 2.0
    weighted = fit_pose_mixture(x[0, :, :3], x[0, :, 3:], 2, weights=w, seed=0, tol=1e-9)
    rep = torch.cat([x[0, :100], x[0]])
    repeated = fit_pose_mixture(rep[:, :3], rep[:, 3:], 2, seed=0, tol=1e-9)
    assert float(weighted.log_prob(rep).mean()) == pytest.approx(
        float(repeated.log_prob(rep).mean()), abs=1e-5
    )


def test_bad_particle_problems_are_refused():
    belief = particles(10, 0.1)
    with pytest.raises(ValueError, match="terminal='fit'"):
        Problem(shift_dynamics(0.1), belief, GOAL, horizon=1, projection="M")
    with pytest.raises(ValueError, match="terminal='fit'"):
        Problem(shift_dynamics(0.1), belief, GOAL, horizon=1, loss="kl")
    with pytest.raises(ValueError, match="particle beliefs only"):
        Problem(
            shift_dynamics(0.1),
            GaussianBelief(torch.zeros(2, dtype=D), torch.eye(2, dtype=D)),
            GOAL,
            horizon=1,
            terminal="fit",
        )
    with pytest.raises(ValueError, match="unbatched"):
        Problem(shift_dynamics(0.1), ParticleBelief(torch.zeros(3, 10, 2, dtype=D)), GOAL, 1)
    with pytest.raises(TypeError, match="ParticleBelief"):
        Problem(shift_dynamics(0.1), torch.zeros(2), GOAL, 1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="terminal"):
        Problem(shift_dynamics(0.1), belief, GOAL, horizon=1, terminal="mean")
