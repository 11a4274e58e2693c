"""TruncatedGaussian: normaliser, moments, density, entropy and sampling.

References: ``scipy.stats.truncnorm`` in 1-D (exact), adaptive quadrature in 2-D, and
seeded Monte Carlo (untruncated draws filtered to the box) in 2-D and 3-D with
tolerances of ``Z_SCORE`` Monte Carlo standard errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, special, stats

from skillplan.distributions.truncated import MIN_REJECTION_MASS, TruncatedGaussian

INF = math.inf
Z_SCORE = 5.0  # Monte Carlo tolerance: 5 standard errors (two-sided p ~ 6e-7 per check)
F64 = torch.float64


def t64(x: object) -> torch.Tensor:
    return torch.tensor(x, dtype=F64)


def one_d(mu: float, sd: float, a: float, b: float) -> TruncatedGaussian:
    """1-D truncated Gaussian with standardised bounds ``a, b``."""
    return TruncatedGaussian(t64([mu]), t64([[sd * sd]]), t64([mu + a * sd]), t64([mu + b * sd]))


# Standardised 1-D boxes: centred, one-sided, open, far in both tails.
BOXES_1D = [
    (-1.0, 2.0),
    (0.5, INF),
    (-INF, -3.0),
    (-INF, INF),
    (5.0, 6.0),
    (8.0, INF),
    (-INF, -10.0),
    (10.0, 10.5),
    (-30.0, -29.0),
    (20.0, INF),
]


# ---------------------------------------------------------------------------------------
# 1-D against scipy.stats.truncnorm
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("a", "b"), BOXES_1D)
def test_1d_moments_normaliser_log_prob_vs_scipy(a: float, b: float) -> None:
    mu, sd = 0.3, 1.7
    dist = one_d(mu, sd, a, b)
    ref = stats.truncnorm(a, b, loc=mu, scale=sd)
    mean, var = ref.stats("mv")
    assert float(dist.mean[0]) == pytest.approx(float(mean), rel=1e-12, abs=1e-12)
    # scipy's variance cancels in the far tails (1e-8 off at 30 sd); mpmath checks below.
    far = min(abs(a), abs(b)) > 15
    assert float(dist.variance[0]) == pytest.approx(float(var), rel=1e-7 if far else 1e-10)
    assert dist.covariance_matrix.shape == (1, 1)
    x = ref.rvs(size=7, random_state=np.random.default_rng(0))
    log_prob = dist.log_prob(t64(x).unsqueeze(-1)).numpy()
    np.testing.assert_allclose(log_prob, ref.logpdf(x), rtol=1e-12, atol=1e-12)
    # log Z from scipy's own density: log N(x | mu, sd) - log truncnorm(x).
    log_z = stats.norm(mu, sd).logpdf(x[0]) - ref.logpdf(x[0])
    assert float(dist.log_normalizer) == pytest.approx(log_z, rel=1e-12, abs=1e-12)
    mp_log_z, mp_mean, mp_var = _mp_standard_moments(a, b)
    assert float(dist.log_normalizer) == pytest.approx(mp_log_z, rel=1e-12, abs=1e-12)
    assert float(dist.mean[0]) == pytest.approx(mu + sd * mp_mean, rel=1e-12, abs=1e-12)
    assert float(dist.variance[0]) == pytest.approx(sd * sd * mp_var, rel=1e-11)


@pytest.mark.parametrize(("a", "b"), BOXES_1D)
def test_1d_entropy_vs_quadrature(a: float, b: float) -> None:
    mu, sd = -0.4, 0.6
    dist = one_d(mu, sd, a, b)
    ref = stats.truncnorm(a, b, loc=mu, scale=sd)
    # -int p log p over the box, integrated in the standardised coordinate around the mean.
    m, s = float(dist.mean[0]), float(dist.variance[0]) ** 0.5
    lo, hi = max(mu + a * sd, m - 40 * s), min(mu + b * sd, m + 40 * s)
    ent, _ = integrate.quad(
        lambda x: -ref.pdf(x) * ref.logpdf(x), lo, hi, points=[m], epsabs=1e-13, epsrel=1e-11
    )
    assert float(dist.entropy()) == pytest.approx(ent, rel=1e-8, abs=1e-9)
    if math.isfinite(a) and math.isfinite(b) and max(abs(a), abs(b)) < 4:
        assert float(dist.entropy()) == pytest.approx(float(ref.entropy()), rel=1e-10)


def _mp_standard_moments(a: float, b: float) -> tuple[float, float, float]:
    """(log Z, mean, variance) of N(0, 1) on [a, b] in 60-digit arithmetic (mpmath)."""
    mp = pytest.importorskip("mpmath")
    with mp.workdps(60):
        a_, b_ = mp.mpf(a), mp.mpf(b)
        z = mp.ncdf(-a_) - mp.ncdf(-b_) if a > 0 else mp.ncdf(b_) - mp.ncdf(a_)
        pa, pb = mp.npdf(a_), mp.npdf(b_)
        apa = a_ * pa if mp.isfinite(a_) else 0  # x phi(x) -> 0 at +/-inf
        bpb = b_ * pb if mp.isfinite(b_) else 0
        mean = (pa - pb) / z
        var = 1 + (apa - bpb) / z - mean**2
        return float(mp.log(z)), float(mean), float(var)


@settings(max_examples=60, deadline=None)
@given(
    mu=st.floats(-3, 3),
    sd=st.floats(0.05, 5),
    a=st.floats(-12, 12),
    width=st.floats(1e-3, 8),
)
def test_1d_random_boxes_vs_high_precision(mu: float, sd: float, a: float, width: float) -> None:
    # Narrow and tail boxes included, where the textbook formula (and scipy) cancel.
    b = a + width
    dist = one_d(mu, sd, a, b)
    a_std = (float(dist.low[0]) - mu) / sd  # the bounds the distribution actually holds
    b_std = (float(dist.high[0]) - mu) / sd
    log_z, mean, var = _mp_standard_moments(a_std, b_std)
    assert float(dist.log_normalizer) == pytest.approx(log_z, rel=1e-10, abs=1e-10)
    assert float(dist.mean[0]) == pytest.approx(mu + sd * mean, rel=1e-10, abs=1e-12 * sd)
    # Variance ~ width^2 / 12 for narrow boxes: the bounds' own round-off sets the floor.
    rounding = 1e-15 * (abs(a) + abs(b) + 1) / width
    assert float(dist.variance[0]) == pytest.approx(sd * sd * var, rel=1e-10 + 10 * rounding)


@pytest.mark.parametrize(
    ("a", "b"), [(-1.0, 2.0), (0.5, INF), (-INF, -3.0), (8.0, INF), (5.0, 5.01)]
)
def test_1d_samples_follow_truncnorm_cdf(a: float, b: float) -> None:
    mu, sd = 0.3, 1.7
    dist = one_d(mu, sd, a, b)
    torch.manual_seed(1)
    x = dist.sample((20_000,))[:, 0].numpy()
    assert ((x >= mu + a * sd) & (x <= mu + b * sd)).all()
    # Kolmogorov-Smirnov against scipy's CDF; seeded, so p is fixed (threshold 1e-3).
    assert stats.kstest(x, stats.truncnorm(a, b, loc=mu, scale=sd).cdf).pvalue > 1e-3


def test_1d_log_normaliser_far_tail_closed_form() -> None:
    # Far beyond float64 Phi: log P(X > 40) by the Mills-ratio series, 1e-12 relative.
    dist = one_d(0.0, 1.0, 40.0, INF)
    x = 40.0
    series = 1 - 1 / x**2 + 3 / x**4 - 15 / x**6 + 105 / x**8
    expected = -0.5 * x * x - math.log(x) - 0.5 * math.log(2 * math.pi) + math.log(series)
    assert float(dist.log_normalizer) == pytest.approx(expected, rel=1e-12)
    assert float(dist.mean[0]) == pytest.approx(x + 1 / x - 2 / x**3 + 10 / x**5, rel=1e-10)
    samples = dist.sample((1000,))
    assert bool(dist.contains(samples).all())
    assert float(samples.mean()) == pytest.approx(float(dist.mean[0]), abs=5 * 0.025 / 30)


def test_float32_and_batched_1d() -> None:
    a = torch.tensor([[-1.0], [0.0], [2.0]])
    b = torch.tensor([[1.0], [INF], [3.0]])
    dist = TruncatedGaussian(torch.zeros(3, 1), torch.ones(3, 1, 1), a, b)
    assert dist.batch_shape == (3,) and dist.event_shape == (1,)
    assert dist.mean.dtype == torch.float32 and dist.log_normalizer.dtype == torch.float32
    for i in range(3):
        mean, var = stats.truncnorm(float(a[i, 0]), float(b[i, 0])).stats("mv")
        assert float(dist.mean[i, 0]) == pytest.approx(float(mean), rel=1e-6, abs=1e-6)
        assert float(dist.variance[i, 0]) == pytest.approx(float(var), rel=1e-5)
    samples = dist.sample((4, 5))
    assert samples.shape == (4, 5, 3, 1) and samples.dtype == torch.float32
    assert bool(dist.contains(samples).all())


# ---------------------------------------------------------------------------------------
# Diagonal n-D: factorised closed forms, reparameterised sampling
# ---------------------------------------------------------------------------------------


def test_diagonal_is_product_of_1d_and_rsample_is_differentiable() -> None:
    sds = [0.5, 1.0, 2.0]
    lows, highs = [-0.2, -INF, 1.0], [0.8, 0.5, INF]
    loc = t64([0.1, 0.0, -1.0]).requires_grad_()
    dist = TruncatedGaussian(loc, torch.diag(t64(sds) ** 2), t64(lows), t64(highs))
    assert dist.has_rsample
    log_z = 0.0
    centre, inside = loc.detach().tolist(), [0.3, 0.0, 1.5]
    for i in range(3):
        a, b = (lows[i] - centre[i]) / sds[i], (highs[i] - centre[i]) / sds[i]
        ref = stats.truncnorm(a, b, loc=centre[i], scale=sds[i])
        mean, var = ref.stats("mv")
        assert float(dist.mean[i].detach()) == pytest.approx(float(mean), rel=1e-12)
        assert float(dist.covariance_matrix[i, i].detach()) == pytest.approx(float(var), rel=1e-10)
        log_z += stats.norm(centre[i], sds[i]).logpdf(inside[i]) - ref.logpdf(inside[i])
    assert float(dist.log_normalizer.detach()) == pytest.approx(log_z, rel=1e-12)
    off = dist.covariance_matrix - torch.diag_embed(dist.variance)
    assert bool((off == 0).all())

    torch.manual_seed(0)
    samples = dist.rsample((200_000,))
    assert bool(dist.contains(samples).all())
    # d E[x] / d loc: pathwise Monte Carlo gradient vs autograd of the closed-form mean.
    (mc_grad,) = torch.autograd.grad(samples.mean(0).sum(), loc)
    (exact_grad,) = torch.autograd.grad(dist.mean.sum(), loc)
    np.testing.assert_allclose(mc_grad.numpy(), exact_grad.numpy(), atol=0.01)
    se = samples.detach().std(0) / math.sqrt(len(samples))
    assert bool(((samples.detach().mean(0) - dist.mean.detach()).abs() <= Z_SCORE * se).all())


# ---------------------------------------------------------------------------------------
# Correlated n-D against quadrature and Monte Carlo
# ---------------------------------------------------------------------------------------

COV_2 = [[1.0, 0.8], [0.8, 2.0]]
LOC_2 = [0.3, -0.2]
COV_3 = [[1.0, 0.6, 0.3], [0.6, 2.0, -0.5], [0.3, -0.5, 1.5]]
LOC_3 = [0.3, -0.2, 0.1]

# (loc, covariance, low, high): off-centre boxes, some sides open.
CASES_ND = {
    "2d-closed": (LOC_2, COV_2, [0.5, -0.5], [2.0, 2.5]),
    "2d-open": (LOC_2, COV_2, [0.5, -INF], [INF, 0.5]),
    "3d-mixed": (LOC_3, COV_3, [-0.5, -INF, 0.2], [1.5, 1.0, INF]),
    "3d-offcentre": (LOC_3, COV_3, [0.8, -2.0, -1.0], [2.5, 0.5, 0.0]),
}


def _mc_reference(
    loc: list[float], cov: list[list[float]], low: list[float], high: list[float], draws: int
) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Seeded Monte Carlo: (Z, se(Z), mean, se(mean), cov, se(cov)) from filtered draws."""
    rng = np.random.default_rng(1234)
    x = rng.multivariate_normal(loc, cov, size=draws)
    kept = x[((x >= low) & (x <= high)).all(-1)]
    z = len(kept) / draws
    m = kept.mean(0)
    centred = kept - m
    prods = centred[:, :, None] * centred[:, None, :]
    c = prods.mean(0) * len(kept) / (len(kept) - 1)
    return (
        z,
        math.sqrt(z * (1 - z) / draws),
        m,
        kept.std(0) / math.sqrt(len(kept)),
        c,
        prods.std(0) / math.sqrt(len(kept)),
    )


@pytest.mark.parametrize("case", list(CASES_ND))
def test_nd_moments_and_normaliser_vs_monte_carlo(case: str) -> None:
    loc, cov, low, high = CASES_ND[case]
    dist = TruncatedGaussian(t64(loc), t64(cov), t64(low), t64(high))
    assert not dist.factorised and not dist.has_rsample
    z, z_se, m, m_se, c, c_se = _mc_reference(loc, cov, low, high, draws=1_000_000)
    assert abs(float(dist.log_normalizer.exp()) - z) <= Z_SCORE * z_se
    np.testing.assert_array_less(np.abs(dist.mean.numpy() - m), Z_SCORE * m_se)
    np.testing.assert_array_less(np.abs(dist.covariance_matrix.numpy() - c), Z_SCORE * c_se)
    np.testing.assert_allclose(dist.variance.numpy(), np.diag(dist.covariance_matrix.numpy()))
    torch.testing.assert_close(dist.covariance_matrix, dist.covariance_matrix.mT)


def test_2d_moments_vs_quadrature() -> None:
    # The Tallis formulas are exact: match adaptive 2-D quadrature to ~1e-10.
    loc, cov, low, high = np.array(LOC_2), np.array(COV_2), [0.5, -0.5], [2.0, 2.5]
    dist = TruncatedGaussian(t64(loc), t64(cov), t64(low), t64(high))
    pdf = stats.multivariate_normal(loc, cov).pdf

    def integral(f: object) -> float:
        value, _ = integrate.dblquad(
            lambda y, x: f(x, y) * pdf([x, y]),  # type: ignore[operator]
            low[0],
            high[0],
            low[1],
            high[1],
            epsabs=1e-13,
            epsrel=1e-11,
        )
        return value

    z = integral(lambda x, y: 1.0)
    mean = np.array([integral(lambda x, y: x), integral(lambda x, y: y)]) / z
    second = (
        np.array(
            [
                [integral(lambda x, y: x * x), integral(lambda x, y: x * y)],
                [integral(lambda x, y: x * y), integral(lambda x, y: y * y)],
            ]
        )
        / z
    )
    assert float(dist.log_normalizer) == pytest.approx(math.log(z), abs=1e-10)
    np.testing.assert_allclose(dist.mean.numpy(), mean, atol=1e-10)
    np.testing.assert_allclose(
        dist.covariance_matrix.numpy(), second - np.outer(mean, mean), atol=1e-10
    )


def test_2d_far_tail_log_normaliser() -> None:
    # Mass ~1e-13: compare with a 1-D integral of conditional masses (independent of Genz).
    rho, low, high = 0.5, [-7.0, -6.5], [-6.0, -5.0]
    cov = [[1.0, rho], [rho, 1.0]]
    dist = TruncatedGaussian(t64([0.0, 0.0]), t64(cov), t64(low), t64(high))
    s = math.sqrt(1 - rho * rho)
    z, _ = integrate.quad(
        lambda x: (
            stats.norm.pdf(x)
            * (special.ndtr((high[1] - rho * x) / s) - special.ndtr((low[1] - rho * x) / s))
        ),
        low[0],
        high[0],
        epsabs=0,
        epsrel=1e-13,
    )
    assert float(dist.log_normalizer) == pytest.approx(math.log(z), abs=1e-7)
    # Too little mass for rejection sampling: refused with a message, moments still fine.
    assert z < MIN_REJECTION_MASS
    with pytest.raises(ValueError, match="mass"):
        dist.sample((10,))
    assert bool(dist.contains(dist.mean).all())


def test_nd_samples_inside_and_match_moments() -> None:
    loc, cov, low, high = CASES_ND["3d-offcentre"]
    dist = TruncatedGaussian(t64(loc), t64(cov), t64(low), t64(high))
    torch.manual_seed(0)
    samples = dist.sample((100_000,))
    assert samples.shape == (100_000, 3)
    assert bool(dist.contains(samples).all())
    x = samples.numpy()
    m_se = x.std(0) / math.sqrt(len(x))
    np.testing.assert_array_less(np.abs(x.mean(0) - dist.mean.numpy()), Z_SCORE * m_se)
    centred = x - x.mean(0)
    prods = centred[:, :, None] * centred[:, None, :]
    c_se = prods.std(0) / math.sqrt(len(x))
    c = np.cov(x.T)
    np.testing.assert_array_less(np.abs(c - dist.covariance_matrix.numpy()), Z_SCORE * c_se)
    # Entropy = -E[log p]: Monte Carlo over the samples.
    log_p = dist.log_prob(samples).numpy()
    assert np.isfinite(log_p).all()
    ent_se = log_p.std() / math.sqrt(len(log_p))
    assert abs(float(dist.entropy()) + log_p.mean()) <= Z_SCORE * ent_se
    torch.manual_seed(0)
    torch.testing.assert_close(dist.sample((100_000,)), samples)


def test_batched_nd_matches_individual_and_expand() -> None:
    # A repeated element exercises the solve-each-distinct-goal-once path.
    cases = [CASES_ND["3d-mixed"], CASES_ND["3d-offcentre"], CASES_ND["3d-mixed"]]
    loc = t64([c[0] for c in cases])
    cov = t64(COV_3)  # shared, broadcast over the batch
    low, high = t64([c[2] for c in cases]), t64([c[3] for c in cases])
    dist = TruncatedGaussian(loc, cov, low, high)
    assert dist.batch_shape == (3,) and dist.event_shape == (3,)
    for i, (lc, cv, lo, hi) in enumerate(cases):
        single = TruncatedGaussian(t64(lc), t64(cv), t64(lo), t64(hi))
        torch.testing.assert_close(dist.mean[i], single.mean)
        torch.testing.assert_close(dist.covariance_matrix[i], single.covariance_matrix)
        torch.testing.assert_close(dist.log_normalizer[i], single.log_normalizer)
        torch.testing.assert_close(dist.entropy()[i], single.entropy())
    samples = dist.sample((1000,))
    assert samples.shape == (1000, 3, 3) and bool(dist.contains(samples).all())

    big = dist.expand(torch.Size([4, 3]))
    assert big.batch_shape == (4, 3)
    torch.testing.assert_close(big.mean[3], dist.mean)
    torch.testing.assert_close(big.log_prob(samples[:1]), dist.log_prob(samples[:1]).expand(4, 3))
    assert big.sample((2,)).shape == (2, 4, 3, 3)
    assert "TruncatedGaussian" in repr(big)


def test_log_prob_inside_outside_and_support() -> None:
    loc, cov, low, high = CASES_ND["2d-open"]
    dist = TruncatedGaussian(t64(loc), t64(cov), t64(low), t64(high))
    assert TruncatedGaussian.support_is_finite and dist.support_is_finite
    base = torch.distributions.MultivariateNormal(t64(loc), t64(cov))
    x = t64([[1.0, 0.0], [0.4, 0.0], [3.0, 0.6], [0.5, 0.5], [50.0, -50.0]])
    inside = t64([True, False, False, True, True]).bool()
    assert torch.equal(dist.contains(x), inside)
    assert torch.equal(dist.support.check(x), inside)
    lp = dist.log_prob(x)
    assert bool(torch.isneginf(lp[~inside]).all())
    torch.testing.assert_close(lp[inside], base.log_prob(x[inside]) - dist.log_normalizer)


def test_float32_general() -> None:
    loc, cov, low, high = CASES_ND["2d-closed"]
    d32 = TruncatedGaussian(
        torch.tensor(loc), torch.tensor(cov), torch.tensor(low), torch.tensor(high)
    )
    d64 = TruncatedGaussian(t64(loc), t64(cov), t64(low), t64(high))
    assert d32.mean.dtype == torch.float32 and d32.covariance_matrix.dtype == torch.float32
    torch.testing.assert_close(d32.mean.double(), d64.mean)
    torch.testing.assert_close(d32.entropy().double(), d64.entropy(), rtol=1e-5, atol=1e-5)
    assert d32.sample((10,)).dtype == torch.float32


# ---------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------


def _args() -> dict[str, torch.Tensor]:
    return {
        "loc": t64([0.0, 0.0]),
        "covariance_matrix": t64(COV_2),
        "low": t64([-1.0, -1.0]),
        "high": t64([1.0, INF]),
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"high": t64([-1.0, 2.0])}, "high > low"),
        ({"low": t64([2.0, -1.0])}, "high > low"),
        ({"low": t64([INF, -1.0])}, "high > low"),
        ({"covariance_matrix": t64([[1.0, 2.0], [2.0, 1.0]])}, "positive definite"),
        ({"covariance_matrix": t64([[1.0, 0.5], [0.1, 1.0]])}, "symmetric"),
        ({"loc": t64([0.0, math.nan])}, "loc contains NaN"),
        ({"low": t64([math.nan, -1.0])}, "low contains NaN"),
        ({"high": t64([1.0, math.nan])}, "high contains NaN"),
        ({"covariance_matrix": t64([[1.0, math.nan], [math.nan, 1.0]])}, "NaN"),
        ({"loc": t64([0.0, INF])}, "loc contains NaN or inf"),
        ({"low": t64([-1.0, -1.0, -1.0])}, "low must have last dimension 2"),
        ({"high": t64(1.0)}, "high must have shape"),
        ({"covariance_matrix": torch.eye(3, dtype=F64)}, "covariance_matrix must be 2x2"),
        ({"low": t64([[-1.0, -1.0]] * 3), "high": t64([[1.0, 1.0]] * 2)}, "broadcast"),
        ({"low": torch.tensor([-1, -1]), "high": torch.tensor([1, 1])}, "floating-point"),
    ],
)
def test_bad_input_raises(change: dict[str, torch.Tensor], message: str) -> None:
    args = _args() | change
    with pytest.raises(ValueError, match=message):
        TruncatedGaussian(**args)
