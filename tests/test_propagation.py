"""Unscented transform, rollouts and Monte Carlo chaining against independent references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from filterpy.kalman import JulierSigmaPoints, unscented_transform

from skillplan.propagation import (
    DragPointMass,
    Dynamics,
    GaussianBelief,
    LinearDynamics,
    MeanOnly,
    MonteCarloChain,
    ParticleBelief,
    UnscentedTransform,
    chain_samples,
    rollout,
)

D = torch.float64


def spd(n: int, seed: int, scale: float = 1.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(n, n, generator=g, dtype=D)
    return scale * (a @ a.T / n + 0.2 * torch.eye(n, dtype=D))


class Polar(Dynamics):
    """A nonlinear map: (r, theta) -> (r cos theta, r sin theta), plus the action."""

    state_dim, action_dim = 2, 2

    def __call__(self, x, u):
        return (
            torch.stack([x[..., 0] * torch.cos(x[..., 1]), x[..., 0] * torch.sin(x[..., 1])], -1)
            + u
        )


class StateNoise(LinearDynamics):
    """Identity dynamics with noise variance growing with |x|^2 (state-dependent)."""

    def process_noise(self, x, u):
        var = 0.01 + 0.1 * x.pow(2).sum(-1)
        return var[..., None, None] * torch.eye(2, dtype=x.dtype)


@pytest.mark.parametrize("beta", [0.2, 1.0, 2.0, 3.0])
def test_unscented_transform_is_exact_for_linear_dynamics(beta):
    n, m, T = 4, 2, 6
    g = torch.Generator().manual_seed(1)
    A = torch.eye(n, dtype=D) + 0.2 * torch.randn(n, n, generator=g, dtype=D)
    B = torch.randn(n, m, generator=g, dtype=D)
    R = spd(n, 2, 0.05)
    dyn = LinearDynamics(A, B, R)
    mean0 = torch.randn(n, generator=g, dtype=D)
    S0 = spd(n, 3, 0.1)
    actions = torch.randn(5, T, m, generator=g, dtype=D)
    traj = rollout(
        GaussianBelief.from_covariance(mean0, S0), actions, dyn, UnscentedTransform(beta)
    )
    mean, S = mean0.expand(5, n), S0
    for t in range(T):
        mean = mean @ A.T + actions[:, t] @ B.T
        S = A @ S @ A.T + R  # A S A^T + R
        torch.testing.assert_close(traj.means[:, t + 1], mean, rtol=1e-10, atol=1e-10)
        torch.testing.assert_close(
            traj.covariances[:, t + 1], S.expand(5, n, n), rtol=1e-9, atol=1e-10
        )


def test_unscented_step_matches_filterpy_on_a_nonlinear_map():
    """Julier sigma points with kappa = beta^2 - n are ours: the means agree exactly, and the
    covariances differ exactly by the centring term: filterpy centres on the weighted mean
    m, ours on the moved centre point y0 (PSD for any beta): ours = theirs + (m - y0)(m - y0)^T."""
    beta, n = 2.0, 2
    mean = torch.tensor([1.0, 0.4], dtype=D)
    cov = torch.tensor([[0.02, 0.005], [0.005, 0.05]], dtype=D)
    ut = UnscentedTransform(beta)
    out = ut.step(GaussianBelief.from_covariance(mean, cov), torch.zeros(2, dtype=D), Polar())
    pts = JulierSigmaPoints(n, kappa=beta**2 - n)
    sigmas = pts.sigma_points(mean.numpy(), cov.numpy())
    moved = np.stack([Polar()(torch.tensor(s), torch.zeros(2, dtype=D)).numpy() for s in sigmas])
    ref_mean, ref_cov = unscented_transform(moved, pts.Wm, pts.Wc)
    np.testing.assert_allclose(out.mean.numpy(), ref_mean, rtol=1e-12, atol=1e-12)
    shift = ref_mean - moved[0]
    np.testing.assert_allclose(
        out.covariance_matrix.numpy(), ref_cov + np.outer(shift, shift), rtol=1e-10, atol=1e-14
    )
    assert np.abs(out.covariance_matrix.numpy() - ref_cov).max() < 1e-3  # second order


def test_unscented_step_close_to_monte_carlo_on_a_nonlinear_map():
    mean = torch.tensor([1.0, 0.4], dtype=D)
    cov = torch.tensor([[0.02, 0.005], [0.005, 0.05]], dtype=D)
    out = UnscentedTransform(2.0).step(
        GaussianBelief.from_covariance(mean, cov), torch.zeros(2, dtype=D), Polar()
    )
    torch.manual_seed(0)
    x = torch.distributions.MultivariateNormal(mean, cov).sample((400_000,))
    y = Polar()(x, torch.zeros(2, dtype=D))
    # MC standard error of the mean ~ 4e-4; the UT is exact to second order here
    torch.testing.assert_close(out.mean, y.mean(0), atol=3e-3, rtol=0)
    torch.testing.assert_close(out.covariance_matrix, torch.cov(y.T), atol=3e-3, rtol=0.05)


def test_small_beta_keeps_covariance_positive_definite():
    """w_0 = 1 - n / beta^2 = -49 at beta = 0.2: the centred form stays PSD."""
    belief = GaussianBelief.from_covariance(torch.tensor([1.0, 0.4], dtype=D), spd(2, 4, 0.3))
    out = UnscentedTransform(0.2).step(belief, torch.zeros(2, dtype=D), Polar())
    assert bool((torch.linalg.eigvalsh(out.covariance_matrix) > 0).all())


def test_state_dependent_noise_is_evaluated_at_the_mean():
    dyn = StateNoise(torch.eye(2, dtype=D), torch.eye(2, dtype=D))
    mean = torch.tensor([1.0, 2.0], dtype=D)
    S = 0.01 * torch.eye(2, dtype=D)
    out = UnscentedTransform(2.0).step(
        GaussianBelief.from_covariance(mean, S), torch.zeros(2, dtype=D), dyn
    )
    expected = S + (0.01 + 0.1 * 5.0) * torch.eye(2, dtype=D)
    torch.testing.assert_close(out.covariance_matrix, expected)


def test_batched_rollout_equals_one_sequence_at_a_time():
    dyn = Polar()
    belief = GaussianBelief.from_covariance(torch.tensor([1.0, 0.2], dtype=D), spd(2, 5, 0.01))
    actions = 0.1 * torch.randn(6, 8, 2, dtype=D)
    batched = rollout(belief, actions, dyn)
    for b in range(6):
        single = rollout(belief, actions[b], dyn)
        torch.testing.assert_close(batched.means[b], single.means)
        torch.testing.assert_close(batched.sigma_points[b], single.sigma_points)
    assert batched.sigma_points.shape == (6, 9, 5, 2)


class Hold(Dynamics):
    """``x' = x`` returned as the very tensor it was given (aliases the sigma points)."""

    state_dim, action_dim = 2, 2

    def __init__(self, noise: torch.Tensor) -> None:
        self.noise = noise

    def __call__(self, x, u):
        return x

    def process_noise(self, x, u):
        return self.noise


def test_rollout_of_held_state_adds_the_noise_each_step():
    """Closed form S_t = S_0 + t R, even when the dynamics hand back their input tensor."""
    S0, R = spd(2, 8, 0.1), spd(2, 9, 0.01)
    belief = GaussianBelief.from_covariance(torch.tensor([0.5, -1.0], dtype=D), S0)
    with torch.no_grad():
        traj = rollout(belief, torch.zeros(3, 5, 2, dtype=D), Hold(R), UnscentedTransform(1.5))
    for t in range(6):
        torch.testing.assert_close(traj.means[:, t], belief.mean.expand(3, 2))
        torch.testing.assert_close(traj.covariances[:, t], (S0 + t * R).expand(3, 2, 2))


@pytest.mark.parametrize("beta", [0.5, 2.0])
@pytest.mark.parametrize("batch", [(), (4,), (2, 3)])
def test_buffered_rollout_matches_the_stepwise_autograd_path(beta, batch):
    """Without autograd the rollout writes into buffers; with it, it steps through
    ``propagate``: both give the same beliefs and sigma points."""
    ut, dyn = UnscentedTransform(beta), StateNoise(torch.eye(2, dtype=D), torch.eye(2, dtype=D))
    belief = GaussianBelief.from_covariance(torch.tensor([1.0, 0.2], dtype=D), spd(2, 5, 0.01))
    actions = 0.1 * torch.randn(*batch, 7, 2, dtype=D, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        fast = rollout(belief, actions, dyn, ut)
    slow = rollout(belief, actions.clone().requires_grad_(), dyn, ut)
    mean, tril = belief.loc.expand(*batch, 2), belief.scale_tril.expand(*batch, 2, 2)
    for t in range(7):  # one step at a time through the public single-step API
        mean, tril = ut.propagate(mean, tril, actions[..., t, :], dyn)
        torch.testing.assert_close(fast.means[..., t + 1, :], mean, rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(fast.scale_trils[..., t + 1, :, :], tril, rtol=1e-12, atol=1e-14)
    for name in ("means", "scale_trils", "sigma_points"):
        expected = getattr(slow, name).detach()
        torch.testing.assert_close(getattr(fast, name), expected, rtol=1e-12, atol=1e-14)


def test_buffered_rollout_falls_back_to_jitter_on_a_singular_covariance():
    """Noise-free dynamics that drop a state dimension make the covariance singular:
    the buffered path notices after the last step and reruns with jitter."""
    dyn = LinearDynamics(torch.diag(torch.tensor([1.0, 0.0], dtype=D)), torch.eye(2, dtype=D))
    belief = GaussianBelief.from_covariance(torch.zeros(2, dtype=D), 0.1 * torch.eye(2, dtype=D))
    actions = torch.randn(3, 4, 2, dtype=D, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        fast = rollout(belief, actions, dyn)
    slow = rollout(belief, actions.clone().requires_grad_(), dyn)
    torch.testing.assert_close(fast.scale_trils, slow.scale_trils.detach())
    variance = fast.covariances[:, 1:, 1, 1]
    assert bool((variance > 0).all()) and bool((variance < 1e-8).all())  # jitter only


def test_mean_only_propagates_noise_free_mean():
    dyn = Polar()
    belief = GaussianBelief.from_covariance(torch.tensor([1.0, 0.2], dtype=D), spd(2, 5, 0.01))
    actions = 0.1 * torch.randn(3, 2, dtype=D)
    traj = rollout(belief, actions, dyn, MeanOnly())
    x = belief.mean
    for t in range(3):
        x = dyn(x, actions[t])
    torch.testing.assert_close(traj.means[-1], x)
    torch.testing.assert_close(traj.covariances[-1], belief.covariance_matrix)


def test_chained_particles_match_the_propagated_belief():
    """Linear-Gaussian: empirical mean/cov of chained particles -> the exact belief (MC)."""
    A = torch.tensor([[1.0, 0.1], [0.0, 1.0]], dtype=D)
    B = torch.tensor([[0.0], [0.1]], dtype=D)
    dyn = LinearDynamics(A, B, 0.01 * torch.eye(2, dtype=D))
    belief = GaussianBelief.from_covariance(torch.zeros(2, dtype=D), 0.05 * torch.eye(2, dtype=D))
    actions = torch.ones(10, 1, dtype=D)
    traj = rollout(belief, actions, dyn)
    gen = torch.Generator().manual_seed(1)  # not the global seed: x0 and noise independent
    x0 = belief.sample((100_000,))
    chained = MonteCarloChain().rollout(ParticleBelief(x0), actions, dyn, gen)
    assert chained.particles.shape == (11, 100_000, 2)
    final = chained.terminal
    # sd of the mean ~ sqrt(0.08 / 1e5) ~ 1e-3; of a covariance entry ~ 0.08 * sqrt(2e-5)
    torch.testing.assert_close(final.mean, traj.means[-1], atol=5e-3, rtol=0)
    torch.testing.assert_close(final.covariance_matrix, traj.covariances[-1], atol=5e-3, rtol=0.03)
    torch.testing.assert_close(chained.means, traj.means, atol=5e-3, rtol=0)


class NoisyShift(LinearDynamics):
    """A 'learned model' stand-in: x' = x + params + 0.1 eps."""

    def __init__(self) -> None:
        super().__init__(torch.eye(2, dtype=D), torch.eye(2, dtype=D))

    def sample_step(self, x, u, generator=None):
        eps = torch.randn(torch.broadcast_shapes(x.shape, u.shape), generator=generator, dtype=D)
        return x + u + 0.1 * eps


def test_monte_carlo_chain_matches_direct_two_step_sampling():
    x0 = torch.zeros(50, 2, dtype=D)  # 50 particles, shared by 3 plans
    params = torch.randn(3, 2, 2, dtype=D)
    out = chain_samples(x0, params, NoisyShift(), torch.Generator().manual_seed(7))
    gen = torch.Generator().manual_seed(7)
    step1 = x0 + params[:, 0:1] + 0.1 * torch.randn(3, 50, 2, generator=gen, dtype=D)
    step2 = step1 + params[:, 1:2] + 0.1 * torch.randn(3, 50, 2, generator=gen, dtype=D)
    assert out.shape == (3, 3, 50, 2)
    torch.testing.assert_close(out[:, 1], step1)
    torch.testing.assert_close(out[:, 2], step2)


def test_particle_belief_moments_and_resampling():
    samples = torch.tensor([[0.0, 0.0], [2.0, 0.0]], dtype=D)
    pb = ParticleBelief(samples, torch.tensor([math.log(3.0), 0.0], dtype=D))
    torch.testing.assert_close(pb.mean, torch.tensor([0.5, 0.0], dtype=D))
    torch.manual_seed(0)
    draws = pb.sample((40_000,))
    frac = (draws[:, 0] > 1).double().mean()
    assert abs(float(frac) - 0.25) < 0.01  # binomial sd ~ 0.002


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="beta"):
        UnscentedTransform(0.0)
    with pytest.raises(ValueError, match="actions"):
        rollout(GaussianBelief(torch.zeros(2), torch.eye(2)), torch.zeros(3), Polar())
    with pytest.raises(ValueError, match="NaN"):
        rollout(GaussianBelief(torch.zeros(2), torch.eye(2)), torch.full((3, 2), math.nan), Polar())
    with pytest.raises(ValueError, match="positive diagonal"):
        GaussianBelief(torch.zeros(2), -torch.eye(2))


class NoisyPolar(Polar):
    """Polar with state- and action-dependent process noise, marked ``batch_last``."""

    batch_last = True

    def process_noise(self, x, u):
        var = 1e-3 + 1e-2 * x.pow(2).sum(-1) + 1e-3 * u.pow(2).sum(-1)
        off = 0.3 * var * torch.tanh(x[..., 0])
        return torch.stack([torch.stack([var, off], -1), torch.stack([off, 2 * var], -1)], -2)


def _spy_batch_last(monkeypatch):
    import skillplan.propagation.unscented as propagators

    calls = []
    kernel = propagators._batch_last_rollout

    def spy(*args):
        out = kernel(*args)
        calls.append(out is not None)
        return out

    monkeypatch.setattr(propagators, "_batch_last_rollout", spy)
    return calls


@pytest.mark.parametrize("beta", [0.5, 2.0])
@pytest.mark.parametrize("batch", [(64,), (8, 9)])
def test_batch_last_kernel_matches_the_stepwise_path(beta, batch, monkeypatch):
    """Large batches of ``batch_last`` dynamics run the batch-last kernel: same beliefs
    as ``propagate`` one step at a time (LAPACK Cholesky), within 1e-10 relative."""
    calls = _spy_batch_last(monkeypatch)
    ut, dyn = UnscentedTransform(beta), NoisyPolar()
    g = torch.Generator().manual_seed(11)
    belief = GaussianBelief.from_covariance(torch.tensor([1.0, 0.3], dtype=D), spd(2, 6, 0.02))
    actions = 0.2 * torch.randn(*batch, 9, 2, dtype=D, generator=g)
    with torch.no_grad():
        fast = rollout(belief, actions, dyn, ut)
    assert calls == [True]
    slow = rollout(belief, actions.clone().requires_grad_(), dyn, ut)
    assert fast.means.shape == (*batch, 10, 2) and fast.scale_trils.shape == (*batch, 10, 2, 2)
    for name in ("means", "scale_trils", "sigma_points"):
        expected = getattr(slow, name).detach()
        torch.testing.assert_close(getattr(fast, name), expected, rtol=1e-10, atol=1e-13)
    assert bool((fast.scale_trils.triu(1) == 0).all())


def test_batch_last_kernel_matches_filterpy_on_one_step(monkeypatch):
    """One batch-last step against filterpy's unscented transform, sample by sample
    (the centring term as in the single-step filterpy test above)."""
    calls = _spy_batch_last(monkeypatch)
    beta, n = 2.0, 2
    g = torch.Generator().manual_seed(12)
    mean = torch.tensor([1.0, 0.4], dtype=D)
    cov = torch.tensor([[0.02, 0.005], [0.005, 0.05]], dtype=D)
    actions = 0.3 * torch.randn(70, 1, 2, dtype=D, generator=g)
    dyn = NoisyPolar()
    with torch.no_grad():
        out = rollout(
            GaussianBelief.from_covariance(mean, cov), actions, dyn, UnscentedTransform(2)
        )
    assert calls == [True]
    pts = JulierSigmaPoints(n, kappa=beta**2 - n)
    sigmas = torch.tensor(pts.sigma_points(mean.numpy(), cov.numpy()))
    for b in range(0, 70, 7):
        u = actions[b, 0]
        moved = dyn(sigmas, u).numpy()
        noise = dyn.process_noise(mean, u).numpy()
        ref_mean, ref_cov = unscented_transform(moved, pts.Wm, pts.Wc, noise)
        shift = ref_mean - moved[0]
        got = out.covariances[b, 1].numpy()
        np.testing.assert_allclose(out.means[b, 1].numpy(), ref_mean, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(got, ref_cov + np.outer(shift, shift), rtol=1e-10, atol=1e-15)


class BatchLastHold(Hold):
    batch_last = True


def test_batch_last_kernel_on_held_state_adds_the_noise_each_step(monkeypatch):
    """``S_t = S_0 + t R`` with dynamics that return the very sigma-point view they got
    and an unbatched ``R`` (broadcast by the kernel)."""
    calls = _spy_batch_last(monkeypatch)
    S0, R = spd(2, 8, 0.1), spd(2, 9, 0.01)
    belief = GaussianBelief.from_covariance(torch.tensor([0.5, -1.0], dtype=D), S0)
    with torch.no_grad():
        traj = rollout(belief, torch.zeros(80, 5, 2, dtype=D), BatchLastHold(R))
    assert calls == [True]
    for t in range(6):
        torch.testing.assert_close(traj.means[:, t], belief.mean.expand(80, 2))
        torch.testing.assert_close(traj.covariances[:, t], (S0 + t * R).expand(80, 2, 2))


class BatchLastLinear(LinearDynamics):
    batch_last = True


def test_batch_last_kernel_falls_back_to_jitter_on_a_singular_covariance(monkeypatch):
    """A dropped state dimension makes a pivot zero: the kernel reports it and the
    rollout reruns step by step with jitter, as the LAPACK path does."""
    calls = _spy_batch_last(monkeypatch)
    A = torch.diag(torch.tensor([1.0, 0.0], dtype=D))
    dyn = BatchLastLinear(A, torch.eye(2, dtype=D))
    belief = GaussianBelief.from_covariance(torch.zeros(2, dtype=D), 0.1 * torch.eye(2, dtype=D))
    actions = torch.randn(70, 4, 2, dtype=D, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        fast = rollout(belief, actions, dyn)
    assert calls == [False]  # the kernel ran and found the singular pivot
    slow = rollout(belief, actions.clone().requires_grad_(), dyn)
    torch.testing.assert_close(fast.scale_trils, slow.scale_trils.detach())
    variance = fast.covariances[:, 1:, 1, 1]
    assert bool((variance > 0).all()) and bool((variance < 1e-8).all())  # jitter only


def test_batch_last_needs_the_flag_and_a_large_batch(monkeypatch):
    calls = _spy_batch_last(monkeypatch)
    belief = GaussianBelief.from_covariance(torch.tensor([1.0, 0.3], dtype=D), spd(2, 6, 0.02))
    with torch.no_grad():
        rollout(belief, torch.zeros(100, 3, 2, dtype=D), Polar())  # not batch_last
        rollout(belief, torch.zeros(10, 3, 2, dtype=D), NoisyPolar())  # small batch
    assert calls == []


def test_drag_point_mass_matches_its_equations_in_either_layout():
    """The example nonlinear system (per-component arithmetic) against ``a' = u - c |v| v``,
    ``v' = v + dt a'``, ``p' = p + dt v`` written with ``norm``, on contiguous and
    batch-last inputs."""
    dyn = DragPointMass()
    g = torch.Generator().manual_seed(5)
    x = torch.randn(6, 13, 40, dtype=D, generator=g).permute(2, 1, 0)  # batch-last view
    u = torch.randn(40, 1, 2, dtype=D, generator=g)
    p, v = x[..., 0:2], x[..., 2:4]
    a = u - dyn.drag * v * v.norm(dim=-1, keepdim=True)
    expected = torch.cat([p + dyn.dt * v, v + dyn.dt * a, a], -1)
    for inp in (x, x.contiguous()):
        out = dyn(inp, u)
        assert out.stride() == inp.stride()
        torch.testing.assert_close(out, expected, rtol=1e-14, atol=1e-15)
    noise = dyn.process_noise(x[:, 0], u[:, 0])
    torch.testing.assert_close(noise, 1e-4 * torch.eye(6, dtype=D).expand(40, 6, 6))


class NaNAfterTwo(NoisyPolar):
    """NoisyPolar whose next state is NaN where ``x_0 > 2`` and ``u_0 > 0.9``."""

    def __call__(self, x, u):
        y = super().__call__(x, u)
        return torch.where((x[..., :1] > 2) & (u[..., :1] > 0.9), torch.nan, y)


def test_batch_last_kernel_reports_nan_dynamics(monkeypatch):
    """A NaN in one sample's dynamics fails its pivot; the stepwise rerun names it."""
    calls = _spy_batch_last(monkeypatch)
    belief = GaussianBelief.from_covariance(torch.tensor([2.5, 0.0], dtype=D), spd(2, 6, 0.01))
    actions = torch.zeros(70, 3, 2, dtype=D)
    actions[40, 1, 0] = 1.0
    with torch.no_grad(), pytest.raises(ValueError, match="NaN"):
        rollout(belief, actions, NaNAfterTwo())
    assert calls == [False]


def test_a_fast_path_belief_keeps_its_factor_and_log_density():
    """A belief built without validation (the rollout's hot path) against SciPy's density
    and against the same belief built through the checked constructor."""
    from scipy.stats import multivariate_normal

    gen = torch.Generator().manual_seed(4)
    a = torch.randn(3, 3, generator=gen, dtype=D)
    tril = torch.linalg.cholesky(a @ a.T + 0.5 * torch.eye(3, dtype=D)).expand(4, 3, 3)
    mean, x = torch.randn(2, 4, 3, generator=gen, dtype=D)
    fast = GaussianBelief(mean, tril, validate_args=False)
    checked = GaussianBelief(mean, tril.contiguous())
    assert fast.factor is tril
    cov = (tril @ tril.mT).numpy()
    expected = [multivariate_normal(mean[i].numpy(), cov[i]).logpdf(x[i].numpy()) for i in range(4)]
    np.testing.assert_allclose(fast.log_prob(x).numpy(), expected, rtol=1e-12)
    torch.testing.assert_close(fast.log_prob(x), checked.log_prob(x), rtol=1e-14, atol=0)
