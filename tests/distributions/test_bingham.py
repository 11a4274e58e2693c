"""Bingham on S^3: normaliser vs independent quadrature and closed forms, exact sampling."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from scipy.special import hyp1f1

from skillplan.distributions.bingham import (
    Bingham,
    bingham_log_normalizer,
    bingham_log_normalizer_derivatives,
    bingham_moment_derivatives,
)

AREA_S3 = 2 * math.pi**2
F64 = torch.float64


def _graded_gauss_legendre(hi: float, n_gl: int = 8, smallest: float = 3e-3):
    """Composite Gauss-Legendre on [0, hi], panels shrinking geometrically towards ``hi``."""
    offsets = smallest * 2.0 ** np.arange(40)
    offsets = offsets[offsets < hi]
    edges = np.concatenate([[0.0], hi - offsets[::-1], [hi]])
    g, w = np.polynomial.legendre.leggauss(n_gl)
    a, b = edges[:-1, None], edges[1:, None]
    return ((a + b) / 2 + (b - a) / 2 * g).ravel(), ((b - a) / 2 * w).ravel()


def reference_normalizer(Z) -> float:
    """F(Z) = int_{S^3} exp(sum_i Z_i x_i^2) by brute-force quadrature, independent of the library.

    Standard hyperspherical coordinates x = (cos psi, sin psi cos th, sin psi sin th cos ph,
    sin psi sin th sin ph), Jacobian sin^2 psi sin th. The integrand is even in every x_i,
    so one orthant (all angles in [0, pi/2]) times 16 suffices. With Z sorted ascending
    the density concentrates at psi, th, ph -> pi/2, where the panels are graded
    geometrically down to 3e-3 rad (peak widths are >= 1/sqrt(2000) ~ 0.022 rad).
    """
    z = np.sort(np.asarray(Z, dtype=float))
    x, w = _graded_gauss_legendre(np.pi / 2)
    psi, th, ph = np.meshgrid(x, x, x, indexing="ij", sparse=True)
    w_psi, w_th, w_ph = np.meshgrid(w, w, w, indexing="ij", sparse=True)
    s_psi, s_th = np.sin(psi), np.sin(th)
    x1, x2 = np.cos(psi), s_psi * np.cos(th)
    x3, x4 = s_psi * s_th * np.cos(ph), s_psi * s_th * np.sin(ph)
    f = np.exp(z[0] * x1**2 + z[1] * x2**2 + z[2] * x3**2 + z[3] * x4**2)
    return float(16 * np.sum(f * s_psi**2 * s_th * w_psi * w_th * w_ph))


def exact_cases():
    """Closed forms: F(z,0,0,0) = A 1F1(1/2;2;z); F(z,z,z,0) = A e^z 1F1(1/2;2;-z)
    = A 1F1(3/2;2;z) (Kummer); F(z,z,0,0) = A (e^z - 1)/z since x1^2 + x2^2 ~ U(0,1) on S^3."""
    cases = []
    for z in (-0.5, -10.0, -100.0, -1000.0):
        cases.append(((z, 0.0, 0.0, 0.0), AREA_S3 * hyp1f1(0.5, 2.0, z)))
        cases.append(((z, z, z, 0.0), AREA_S3 * hyp1f1(1.5, 2.0, z)))
        cases.append(((z, z, 0.0, 0.0), AREA_S3 * math.expm1(z) / z))
    return cases


def random_orthogonal(*batch: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    q, r = torch.linalg.qr(torch.randn(*batch, 4, 4, generator=g, dtype=F64))
    return q * r.diagonal(dim1=-2, dim2=-1).sign().unsqueeze(-2)


ALL_PERMUTATIONS = torch.tensor(list(itertools.permutations(range(4))))  # [24, 4]


def _all_orderings(Z) -> torch.Tensor:
    return torch.tensor(Z, dtype=F64)[ALL_PERMUTATIONS]  # [24, 4]


# ---------------------------------------------------------------------- normaliser


def test_reference_quadrature_matches_closed_forms():
    # The reference itself must be trustworthy before it judges the library.
    for Z, exact in exact_cases():
        assert reference_normalizer(Z) == pytest.approx(exact, rel=1e-8), Z


def test_uniform_normalizer_is_area_of_s3():
    assert float(bingham_log_normalizer(torch.zeros(4, dtype=F64))) == pytest.approx(
        math.log(AREA_S3), abs=1e-12
    )


@pytest.mark.parametrize(("Z", "exact"), exact_cases())
def test_normalizer_closed_forms_every_axis_order(Z, exact):
    # Every ordering of the axes, i.e. every pairing in the 1-D integral, gives F.
    log_f = bingham_log_normalizer(_all_orderings(Z))
    assert torch.allclose(log_f, torch.full_like(log_f, math.log(exact)), rtol=0, atol=1e-7)


NORMALIZER_CASES = [
    (-1000.0, -1000.0, -1000.0, 0.0),
    (-1000.0, -10.0, -1.0, 0.0),
    (-500.0, -500.0, -0.5, 0.0),
    (-1000.0, -999.0, -1.0, 0.0),
    (-1000.0, -1000.0, -0.01, 0.0),
    (-300.0, -30.0, -3.0, 0.0),
    (-1.0, -1.0, -1.0, 0.0),
    (-0.1, -0.2, -0.3, 0.0),
]


def _random_cases(n: int = 6, seed: int = 1):
    rng = np.random.default_rng(seed)
    mags = 10.0 ** rng.uniform(-1, 3, size=(n, 3))  # |Z| log-uniform in [0.1, 1000]
    return [(*(-m), 0.0) for m in mags]


@pytest.mark.parametrize("Z", NORMALIZER_CASES + _random_cases())
def test_normalizer_against_hyperspherical_quadrature(Z):
    ref = reference_normalizer(Z)
    log_f = bingham_log_normalizer(_all_orderings(Z))
    rel = (log_f - math.log(ref)).exp() - 1
    assert float(rel.abs().max()) < 1e-2  # the spec: 1 % over [-1000, 0]^3
    assert float(rel.abs().max()) < 1e-6  # what the tanh-sinh rule actually delivers


def test_normalizer_float32_and_batched():
    Z = torch.tensor(NORMALIZER_CASES, dtype=F64).reshape(2, 4, 4)
    log_f64 = bingham_log_normalizer(Z)
    log_f32 = bingham_log_normalizer(Z.float())
    assert log_f64.shape == (2, 4)
    assert log_f32.dtype == torch.float32
    assert torch.allclose(log_f32.double(), log_f64, atol=1e-5)


def test_moment_derivatives_closed_forms():
    z = torch.tensor([-0.5, -10.0, -100.0, -1000.0], dtype=F64)
    zero = torch.zeros_like(z)
    # (z, z, 0, 0): d/dz log((e^z - 1)/z) split equally between the two axes.
    g = bingham_moment_derivatives(torch.stack([z, z, zero, zero], -1))
    expected = (torch.exp(z) / torch.expm1(z) - 1 / z) / 2
    assert torch.allclose(g[:, 0], expected, rtol=1e-8, atol=1e-12)
    assert torch.allclose(g[:, 1], expected, rtol=1e-8, atol=1e-12)
    # (z, 0, 0, 0): d/dz log 1F1(1/2; 2; z) = (1/4) 1F1(3/2; 3; z) / 1F1(1/2; 2; z).
    g = bingham_moment_derivatives(torch.stack([z, zero, zero, zero], -1))
    zn = z.numpy()
    expected_np = 0.25 * hyp1f1(1.5, 3.0, zn) / hyp1f1(0.5, 2.0, zn)
    assert np.allclose(g[:, 0].numpy(), expected_np, rtol=1e-8)
    assert torch.allclose(g.sum(-1), torch.ones_like(z), atol=1e-10)


def test_normalizer_gradient_matches_finite_differences():
    Z = torch.tensor([[-7.0, -3.0, -0.5, 0.0], [-300.0, -20.0, -20.0, 0.0]], dtype=F64)
    assert torch.autograd.gradcheck(bingham_log_normalizer, (Z.requires_grad_(),))
    with torch.no_grad():  # works (and stays detached) without grad mode
        g = bingham_moment_derivatives(Z)
    assert not g.requires_grad and torch.allclose(g.sum(-1), torch.ones(2, dtype=F64))


def test_closed_form_derivatives_match_autograd():
    """The gradient and Hessian the MLE's Newton uses, against autograd of log F, from
    near-uniform to very concentrated (one axis at the fit's floor)."""
    Z = torch.tensor(
        [
            [-0.01, -0.005, -0.001, 0.0],
            [-7.0, -3.0, -0.5, 0.0],
            [-300.0, -20.0, -20.0, 0.0],
            [-1e5, -1622.0, -3.0, 0.0],
        ],
        dtype=F64,
    )
    log_f, grad, hess = bingham_log_normalizer_derivatives(Z)
    torch.testing.assert_close(log_f, bingham_log_normalizer(Z), rtol=0, atol=1e-12)
    torch.testing.assert_close(grad, bingham_moment_derivatives(Z), rtol=1e-9, atol=1e-13)
    for z, h in zip(Z, hess, strict=True):
        auto = torch.autograd.functional.hessian(bingham_log_normalizer, z)
        torch.testing.assert_close(h, auto, rtol=1e-7, atol=1e-12)


def test_moment_derivatives_differentiable_for_mle():
    Z = torch.tensor([-5.0, -2.0, -1.0, 0.0], dtype=F64, requires_grad=True)
    g = bingham_moment_derivatives(Z)
    assert g.requires_grad
    (hess_row,) = torch.autograd.grad(g[0], Z)
    eps = 1e-5
    dz = torch.tensor([eps, 0, 0, 0], dtype=F64)
    with torch.no_grad():
        fd = bingham_moment_derivatives(Z + dz) - bingham_moment_derivatives(Z - dz)
    assert torch.allclose(hess_row, fd / (2 * eps), atol=1e-7)


# ---------------------------------------------------------------------- distribution

SAMPLE_Z = [
    (-1000.0, -1000.0, -1000.0, 0.0),
    (-1000.0, -10.0, -1.0, 0.0),
    (-500.0, -500.0, -0.5, 0.0),
    (-5.0, -2.0, -1.0, 0.0),
    (0.0, 0.0, 0.0, 0.0),
    (-2.0, 0.0, -30.0, -0.3),  # zero axis not last
]


@pytest.fixture(scope="module")
def batched_samples():
    torch.manual_seed(0)
    Z = torch.tensor(SAMPLE_Z, dtype=F64)
    M = random_orthogonal(len(SAMPLE_Z), seed=3)
    dist = Bingham(M, Z)
    return dist, dist.sample((200_000,))


def test_samples_unit_norm_and_shape(batched_samples):
    _, x = batched_samples
    assert x.shape == (200_000, len(SAMPLE_Z), 4) and x.dtype == F64
    assert float((x.norm(dim=-1) - 1).abs().max()) < 1e-12


def test_sample_second_moments_match_normalizer_derivatives(batched_samples):
    dist, x = batched_samples
    y2 = (x.unsqueeze(-2) @ dist.M).squeeze(-2).square()  # (m_i^T x)^2, [S, B, 4]
    n = x.shape[0]
    stderr = y2.std(0) / math.sqrt(n)
    err = (y2.mean(0) - dist.moment_derivatives).abs()
    assert bool((err < 5 * stderr + 1e-12).all()), err / stderr
    # Full second-moment matrix E[x x^T] = M diag(g) M^T, 5 standard errors per entry.
    xx = x.unsqueeze(-1) * x.unsqueeze(-2)
    err = (xx.mean(0) - dist.covariance_matrix).abs()
    assert bool((err < 5 * xx.std(0) / math.sqrt(n) + 1e-12).all())


def test_sample_fourth_moments_match_normalizer_hessian(batched_samples):
    # E[y_i^2 y_j^2] = (1/F) d^2F/dz_i dz_j = H_ij + g_i g_j: checks the sampler's shape
    # beyond the second moments (a wrong rejection constant would bias these).
    dist, x = batched_samples
    y2 = (x.unsqueeze(-2) @ dist.M).squeeze(-2).square()
    prod = y2.unsqueeze(-1) * y2.unsqueeze(-2)  # [S, B, 4, 4]
    hess = torch.stack(
        [torch.autograd.functional.hessian(bingham_log_normalizer, z) for z in dist.Z]
    )
    g = dist.moment_derivatives
    expected = hess + g.unsqueeze(-1) * g.unsqueeze(-2)
    stderr = prod.std(0) / math.sqrt(x.shape[0])
    err = (prod.mean(0) - expected).abs()
    assert bool((err < 5 * stderr + 1e-12).all()), err / stderr


def test_log_prob_integrates_to_one():
    g = torch.Generator().manual_seed(5)
    w = torch.randn(400_000, 4, generator=g, dtype=F64)
    u = w / w.norm(dim=-1, keepdim=True)  # uniform on S^3
    Z = torch.tensor([[-3.0, -2.0, -0.5, 0.0], [-12.0, -4.0, 0.0, -1.0]], dtype=F64)
    dist = Bingham(random_orthogonal(2, seed=7), Z)
    dens = dist.log_prob(u.unsqueeze(-2)).exp() * AREA_S3  # [N, 2]
    stderr = dens.std(0) / math.sqrt(u.shape[0])
    assert bool(((dens.mean(0) - 1).abs() < 5 * stderr).all())
    assert bool((stderr < 0.01).all())


def test_entropy_matches_monte_carlo(batched_samples):
    dist, x = batched_samples
    nll = -dist.log_prob(x)
    stderr = nll.std(0) / math.sqrt(x.shape[0])
    assert bool(((nll.mean(0) - dist.entropy()).abs() < 5 * stderr + 1e-9).all())
    assert float(dist.entropy()[4]) == pytest.approx(math.log(AREA_S3))


def test_mode_is_zero_axis_and_maximiser():
    M = random_orthogonal(seed=11)
    Z = torch.tensor([-4.0, 0.0, -1.0, -9.0], dtype=F64)
    dist = Bingham(M, Z)
    assert torch.allclose(dist.mode, M[:, 1])
    assert float(dist.log_prob(dist.mode)) == pytest.approx(-float(dist.log_normalizer))
    assert torch.allclose(dist.log_prob(-dist.mode), dist.log_prob(dist.mode))
    x = torch.nn.functional.normalize(torch.randn(100, 4, dtype=F64), dim=-1)
    assert bool((dist.log_prob(x) <= dist.log_prob(dist.mode)).all())
    assert torch.equal(dist.mean, torch.zeros(4, dtype=F64))


def test_expand_broadcast_and_seeded_sampling():
    M = random_orthogonal(3, seed=2)
    Z = torch.tensor([-5.0, -2.0, -1.0, 0.0], dtype=F64)
    dist = Bingham(M, Z)  # batch broadcast from M
    assert dist.batch_shape == (3,) and dist.event_shape == (4,)
    wide = dist.expand(torch.Size((2, 3)))
    assert wide.batch_shape == (2, 3)
    x = wide.sample((5,))
    assert x.shape == (5, 2, 3, 4)
    assert wide.log_prob(x).shape == (5, 2, 3)
    a = dist.sample((7,), generator=torch.Generator().manual_seed(1))
    b = dist.sample((7,), generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert Bingham(M.float(), Z.float()).sample((4,)).dtype == torch.float32


# ---------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("M", "Z", "match"),
    [
        (torch.eye(4) * 2, torch.tensor([-1.0, -1.0, -1.0, 0.0]), "orthogonal"),
        (torch.eye(4), torch.tensor([-1.0, 2.0, -1.0, 0.0]), "<= 0"),
        (torch.eye(4), torch.tensor([-1.0, -2.0, -1.0, -0.5]), "maximum exactly 0"),
        (torch.eye(4), torch.tensor([-1.0, float("nan"), -1.0, 0.0]), "NaN"),
        (torch.eye(4).index_fill(0, torch.tensor([0]), float("inf")), torch.zeros(4), "NaN"),
        (torch.eye(3), torch.tensor([-1.0, -1.0, 0.0]), "4x4"),
        (torch.eye(4), torch.tensor([-1.0, -1.0, 0.0]), "last dimension 4"),
        (torch.eye(4).expand(2, 4, 4), torch.zeros(3, 4), "batch"),
    ],
)
def test_bad_parameters_raise(M, Z, match):
    with pytest.raises(ValueError, match=match):
        Bingham(M, Z)


def test_non_unit_quaternion_raises():
    dist = Bingham(torch.eye(4), torch.tensor([-1.0, -1.0, -1.0, 0.0]))
    with pytest.raises(ValueError, match="unit quaternions"):
        dist.log_prob(torch.tensor([1.0, 1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="last dimension 4"):
        dist.log_prob(torch.tensor([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="last dimension 4"):
        bingham_log_normalizer(torch.zeros(3))
