"""Maximum-likelihood fits: Gaussian, Gaussian mixture (EM), Bingham, pose mixtures.

All fits are batched torch over leading dimensions of the data; weights allow
fitting to weighted particles (e.g. importance-weighted beliefs).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from skillplan._validation import check_event_vector, check_positive_int, check_unit_quaternion
from skillplan.distributions import (
    GMM,
    Bingham,
    Gaussian,
    PoseGaussianBingham,
    PoseMixture,
    bingham_log_normalizer,
    bingham_log_normalizer_derivatives,
)


def _normalised_weights(x: Tensor, weights: Tensor | None) -> Tensor:
    """``[..., N]`` weights summing to one over the sample axis."""
    if weights is None:
        return x.new_full(x.shape[:-1], 1.0 / x.shape[-2])
    check_event_vector("weights", weights)
    if weights.shape != x.shape[:-1]:
        raise ValueError(f"weights {tuple(weights.shape)} do not match samples {tuple(x.shape)}")
    if bool((weights < 0).any()) or bool((weights.sum(-1) <= 0).any()):
        raise ValueError("weights must be non-negative with a positive sum")
    return weights / weights.sum(-1, keepdim=True)


def weighted_moments(x: Tensor, weights: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """MLE mean ``[..., n]`` and covariance ``[..., n, n]`` of samples ``x [..., N, n]``."""
    w = _normalised_weights(x, weights)
    mean = (w.unsqueeze(-1) * x).sum(-2)
    d = x - mean.unsqueeze(-2)
    cov = (w[..., None, None] * d.unsqueeze(-1) * d.unsqueeze(-2)).sum(-3)
    return mean, cov


def fit_gaussian(x: Tensor, weights: Tensor | None = None, reg: float = 0.0) -> Gaussian:
    """Maximum-likelihood Gaussian of ``x [..., N, n]`` (biased covariance, + ``reg * I``).

    This is the fit the paper uses to score plans from stochastic rollouts (Sec. 8.2).
    """
    check_event_vector("x", x)
    if x.dim() < 2 or x.shape[-2] < 2:
        raise ValueError(f"need at least two samples [..., N, n], got {tuple(x.shape)}")
    mean, cov = weighted_moments(x, weights)
    eye = torch.eye(x.shape[-1], dtype=x.dtype, device=x.device)
    return Gaussian(mean, covariance_matrix=cov + reg * eye)


def _kmeans_plus_plus(x: Tensor, k: int, generator: torch.Generator) -> Tensor:
    """k-means++ seeding (Arthur & Vassilvitskii 2007): ``[..., k, n]`` initial means."""
    batch = x.shape[:-2]
    flat = x.reshape(-1, *x.shape[-2:])  # [B, N, n]
    b, n_pts, _ = flat.shape
    rows = torch.arange(b)
    first = torch.randint(n_pts, (b,), generator=generator)
    centres = [flat[rows, first]]  # each [B, n]
    d2 = (flat - centres[0].unsqueeze(1)).pow(2).sum(-1)  # [B, N]
    for _ in range(1, k):
        probs = d2 / d2.sum(-1, keepdim=True).clamp_min(1e-300)
        pick = torch.multinomial(probs, 1, generator=generator).squeeze(-1)
        centres.append(flat[rows, pick])
        d2 = torch.minimum(d2, (flat - centres[-1].unsqueeze(1)).pow(2).sum(-1))
    return torch.stack(centres, -2).reshape(*batch, k, x.shape[-1])


def gmm_log_likelihood(x: Tensor, gmm: GMM) -> Tensor:
    """Mean log-likelihood per sample ``[...]`` of ``x [..., N, n]`` under ``gmm``."""
    return gmm.log_prob(x.movedim(-2, 0)).mean(0)


def fit_gmm(
    x: Tensor,
    k: int,
    *,
    iters: int = 200,
    seed: int = 0,
    tol: float = 1e-6,
    reg_covar: float = 1e-6,
    init: tuple[Tensor, Tensor, Tensor] | None = None,
) -> GMM:
    """Batched expectation-maximisation for a ``k``-component GMM.

    Same algorithm as scikit-learn's ``GaussianMixture(covariance_type="full")``:
    E-step responsibilities in log space, M-step weighted moments with
    ``reg_covar`` added to each covariance diagonal, stopping when the mean
    log-likelihood changes by less than ``tol`` (every batch element).

    Args:
        x: samples ``[..., N, n]``.
        k: number of components.
        iters: maximum EM iterations.
        seed: seeds the k-means++ initialisation of the means.
        init: optional ``(weights [..., k], means [..., k, n], covariances [..., k, n, n])``.

    Returns:
        The fitted :class:`~skillplan.distributions.GMM` with batch shape ``[...]``.
    """
    check_event_vector("x", x)
    check_positive_int("k", k)
    check_positive_int("iters", iters)
    if x.dim() < 2 or x.shape[-2] < k:
        raise ValueError(f"need [..., N, n] samples with N >= k={k}, got {tuple(x.shape)}")
    n = x.shape[-1]
    eye = torch.eye(n, dtype=x.dtype, device=x.device)
    if init is None:
        means = _kmeans_plus_plus(x, k, torch.Generator().manual_seed(seed))
        _, cov = weighted_moments(x)
        covs = (cov + reg_covar * eye).unsqueeze(-3).expand(*means.shape, n).clone()
        weights = x.new_full((*x.shape[:-2], k), 1.0 / k)
    else:
        weights, means, covs = init
    points = x.unsqueeze(-3)  # [..., 1, N, n]
    previous = torch.full(x.shape[:-2], -math.inf, dtype=x.dtype, device=x.device)
    for _ in range(iters):
        # E-step: log w_k + log N(x_i | mu_k, S_k), [..., k, N]
        comp = Gaussian(means.unsqueeze(-2), covs.unsqueeze(-3), validate_args=False)
        log_joint = comp.log_prob(points) + weights.log().unsqueeze(-1)
        log_norm = log_joint.logsumexp(-2, keepdim=True)  # [..., 1, N]
        resp = (log_joint - log_norm).exp()  # [..., k, N]
        current = log_norm.squeeze(-2).mean(-1)
        # M-step
        nk = resp.sum(-1).clamp_min(10 * torch.finfo(x.dtype).eps)  # [..., k]
        means = resp @ x / nk.unsqueeze(-1)  # [..., k, n]
        d = points - means.unsqueeze(-2)  # [..., k, N, n]
        covs = (resp.unsqueeze(-1) * d).mT @ d / nk[..., None, None] + reg_covar * eye
        weights = nk / nk.sum(-1, keepdim=True)
        if bool(((current - previous).abs() < tol).all()):
            break
        previous = current
    return GMM(weights, means, covs)


# Concentrations are kept within [-_Z_FLOOR, 0]: identical samples would send the MLE to
# -inf; 1e5 is a standard deviation of ~0.1 degrees and is still normalised to 1e-6.
_Z_FLOOR = 1e5


def _bingham_concentrations(s: Tensor, iters: int = 50) -> Tensor:
    """Solve d log F / d Z_i = s_i (i = 1..3, Z_4 = 0) by damped Newton, ``[..., 4]``.

    ``s [..., 4]`` are scatter eigenvalues in ascending order. The log-likelihood
    ``sum_i s_i Z_i - log F(Z)`` is concave (an exponential family), its Hessian
    is minus the covariance of the sufficient statistics. Each accepted full step
    keeps the derivatives it was checked with for the next iteration.
    """
    s = s.to(torch.float64).clamp_min(1e-12)
    # Gaussian approximation of a concentrated Bingham: E[(m_i^T x)^2] ~ -1 / (2 Z_i).
    z = (-0.5 / s[..., :3] + 0.5 / s[..., 3:]).clamp(-_Z_FLOOR, -1e-6)
    zero = z.new_zeros(*z.shape[:-1], 1)

    def objective(z3: Tensor) -> Tensor:
        full = torch.cat([z3, zero], -1)
        return (s[..., :3] * z3).sum(-1) - bingham_log_normalizer(full)

    def derivatives(z3: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Objective, its ascent gradient and the (negated) Hessian at ``z3``."""
        log_f, grad_full, hess_full = bingham_log_normalizer_derivatives(torch.cat([z3, zero], -1))
        value = (s[..., :3] * z3).sum(-1) - log_f
        return value, s[..., :3] - grad_full[..., :3], hess_full[..., :3, :3]

    current, grad, hess = derivatives(z)
    active = torch.ones(current.shape, dtype=torch.bool)  # elements still improving
    eye = torch.eye(3, dtype=z.dtype)
    for _ in range(iters):
        # converged where the gradient vanishes, or points out of the box [-floor, 0]
        outward = ((z <= -_Z_FLOOR) & (grad < 0)) | ((z >= 0) & (grad > 0))
        active &= torch.where(outward, 0.0, grad).abs().amax(-1) >= 1e-9
        if not bool(active.any()):
            break
        step = torch.linalg.solve(hess + 1e-12 * eye, grad.unsqueeze(-1)).squeeze(-1)
        step = torch.where(active.unsqueeze(-1), step, 0.0)
        # the full Newton step, with derivatives for the next iteration where it is taken
        trial = (z + step).clamp(-_Z_FLOOR, 0.0)
        value, trial_grad, trial_hess = derivatives(trial)
        ok = (value >= current - 1e-12) | ~active
        full_step = bool(ok.all())
        scale = torch.ones_like(current)
        for _ in range(30 if not full_step else 0):  # backtracking where the likelihood drops
            scale = torch.where(ok, scale, scale / 2)
            trial = torch.where(
                ok.unsqueeze(-1), trial, (z + scale.unsqueeze(-1) * step).clamp(-_Z_FLOOR, 0.0)
            )
            value = torch.where(ok, value, objective(trial))
            ok = (value >= current - 1e-12) | ~active
            if bool(ok.all()):
                break
        # an element whose line search found no better point is at the optimum to the
        # quadrature's accuracy (~1e-10 relative), even if its gradient is above 1e-9
        active &= ok & (value - current > 1e-12 * (1 + current.abs()))
        z = torch.where(ok.unsqueeze(-1), trial, z)
        if full_step:
            current, grad, hess = value, trial_grad, trial_hess
        else:
            current, grad, hess = derivatives(z)
    return torch.cat([z, zero], -1)


def fit_bingham(q: Tensor, weights: Tensor | None = None) -> Bingham:
    """Maximum-likelihood Bingham of unit quaternions ``q [..., N, 4]``.

    The axes ``M`` are the eigenvectors of the scatter matrix ``sum_i w_i q_i q_i^T``
    (ascending eigenvalues, so the last axis is the mode) and the concentrations
    solve ``d log F / d Z_i = eigenvalue_i`` (Bingham 1974).
    """
    check_unit_quaternion("q", q)
    if q.dim() < 2:
        raise ValueError(f"q must be [..., N, 4], got {tuple(q.shape)}")
    w = _normalised_weights(q, weights)
    scatter = (w[..., None, None] * q.unsqueeze(-1) * q.unsqueeze(-2)).sum(-3)
    eigvals, eigvecs = torch.linalg.eigh(scatter.to(torch.float64))
    Z = _bingham_concentrations(eigvals)
    return Bingham(eigvecs.to(q.dtype), Z.to(q.dtype))


def fit_pose_mixture(
    positions: Tensor,
    quaternions: Tensor,
    k: int,
    *,
    weights: Tensor | None = None,
    init: Tensor | None = None,
    iters: int = 100,
    tol: float = 1e-6,
    seed: int = 0,
    reg: float = 1e-6,
) -> PoseMixture:
    """EM for a ``k``-component mixture of Gaussian x Bingham pose densities, batched.

    Every batch element is fitted on its own (one EM per element, run together);
    this is the terminal fit of Monte Carlo chaining over a batch of plans (Sec. 8.5).

    Args:
        positions: ``[..., N, 3]``.
        quaternions: ``[..., N, 4]`` unit, xyzw.
        k: number of components.
        weights: optional non-negative sample weights ``[..., N]`` (uniform by default).
        init: optional initial labels ``[..., N]`` in ``0..k-1`` (default: k-means++ on
            positions and quaternion axes, made sign-invariant by ``q q^T``).
        iters: maximum EM iterations.
        tol: stop when every element's mean log-likelihood changes less than this.
        seed: seeds the initialisation.
        reg: added to position covariance diagonals.

    Returns:
        :class:`~skillplan.distributions.PoseMixture` with batch shape ``[...]``.
    """
    check_event_vector("positions", positions, 3)
    check_unit_quaternion("quaternions", quaternions)
    check_positive_int("k", k)
    n_pts = positions.shape[-2] if positions.dim() >= 2 else 0
    if positions.dim() < 2 or quaternions.shape != (*positions.shape[:-1], 4) or n_pts < k:
        raise ValueError("need positions [..., N, 3] and quaternions [..., N, 4] with N >= k")
    w = None if weights is None else _normalised_weights(positions, weights)  # [..., N]
    if init is None:
        outer = (quaternions.unsqueeze(-1) * quaternions.unsqueeze(-2)).flatten(-2)
        scale = positions.std(-2, keepdim=True).clamp_min(1e-9).mean(-1, keepdim=True)
        features = torch.cat([positions / scale, outer], -1)
        centres = _kmeans_plus_plus(features, k, torch.Generator().manual_seed(seed))
        init = torch.cdist(features, centres).argmin(-1)
    if init.shape != positions.shape[:-1] or bool((init < 0).any() | (init >= k).any()):
        raise ValueError(f"init must hold [..., N] labels in 0..{k - 1}")
    resp = torch.nn.functional.one_hot(init.long(), k).mT.to(positions.dtype)  # [..., k, N]
    pos_k = positions.unsqueeze(-3).expand(*positions.shape[:-2], k, *positions.shape[-2:])
    quat_k = quaternions.unsqueeze(-3).expand(*quaternions.shape[:-2], k, *quaternions.shape[-2:])
    pose = torch.cat([positions, quaternions], -1).movedim(-2, 0)  # [N, ..., 7]
    previous = torch.full(positions.shape[:-2], -math.inf, dtype=positions.dtype)
    mixture: PoseMixture | None = None
    for _ in range(iters):
        mass = resp + 1e-12  # keeps empty components fittable
        if w is not None:
            mass = mass * w.unsqueeze(-2)
        components = PoseGaussianBingham(
            fit_gaussian(pos_k, mass, reg=reg), fit_bingham(quat_k, mass), validate_args=False
        )
        mixture = PoseMixture(mass.sum(-1), components)
        log_joint = mixture.component_log_prob(pose).movedim(0, -2)  # [..., N, k]
        log_lik = log_joint.logsumexp(-1)  # [..., N]
        current = log_lik.mean(-1) if w is None else (w * log_lik).sum(-1)
        resp = log_joint.softmax(-1).mT
        if bool(((current - previous).abs() < tol).all()):
            break
        previous = current
    assert mixture is not None
    return mixture
