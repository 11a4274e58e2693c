"""The six goal families of the Dubins task (paper Sec. 8.1), their regions and criteria.

Every goal lives in the position space ``(p_x, p_y)`` (the problem's ``goal_map``).
Each family has a *goal region* for ``goal_probability`` (the chance that the
terminal belief ``q = N(mu, S)`` ends there) and a success criterion:

==========  ====================================  =========================================
family      goal region (``goal_probability``)    reached when
==========  ====================================  =========================================
uniform     the box (Genz, SciPy)                 ``mu`` in the box, probability >= 0.9
dirac       none (a point has no mass): ``None``  the point within 1 sigma of ``q``
gaussian    the goal's 2-sigma ellipse            ``mu`` within 2 sigma of the goal mean
truncated   the box (Genz, SciPy)                 ``mu`` in the box, within 2 sigma of the
                                                  goal's (truncated) mean
classifier  ``{x: logit(x) > 0}`` (quasi-MC)      ``mu`` classified as goal, probability
                                                  >= 0.5
gmm (I)     union of the modes' 2-sigma ellipses  ``mu`` within 1 sigma of one mode
gmm (M)     union of the modes' 2-sigma ellipses  ``mu`` nearer the mixture mean than
                                                  either mode
==========  ====================================  =========================================

"within k sigma of N(m, C)" means the Mahalanobis distance ``sqrt((x-m)^T C^-1 (x-m))``
is at most ``k``. Ellipse masses use a polar Gauss-Legendre x trapezoid quadrature
(exact to ~1e-10 for these smooth integrands).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from scipy.special import ndtri
from scipy.stats import multivariate_normal, qmc
from torch import Tensor
from torch.distributions import Distribution

from skillplan.distributions import GMM, Dirac, Gaussian, GoalClassifier, TruncatedGaussian, Uniform
from skillplan.tasks.dubins.world import DEFAULT_PROJECTION as DEFAULT_PROJECTION
from skillplan.tasks.dubins.world import FINITE_SUPPORT as FINITE_SUPPORT
from skillplan.tasks.dubins.world import GOALS as GOALS
from skillplan.tasks.dubins.world import DubinsWorld, gmm_means, goal_box

# Quasi-Monte Carlo points for the classifier region's probability.
_QMC_POINTS = 4096


def _t(value: Any) -> Tensor:
    return torch.tensor(value, dtype=torch.float64)


def box(world: DubinsWorld, center: tuple[float, float]) -> tuple[Tensor, Tensor]:
    """Goal box ``(low [2], high [2])`` about ``center`` (:func:`goal_box`)."""
    low, high = goal_box(world, center)
    return _t(low), _t(high)


def gmm_modes(world: DubinsWorld, center: tuple[float, float]) -> Tensor:
    """The two GMM means ``[2, 2]``: ``center -/+ (0, separation / 2)`` (:func:`gmm_means`)."""
    return _t(gmm_means(world, center))


def classifier_samples(
    world: DubinsWorld, center: tuple[float, float], num_positive: int, num_negative: int, seed: int
) -> tuple[Tensor, Tensor]:
    """Goal samples (uniform in the box) and negatives (uniform in the rest of the world).

    Negatives are drawn uniformly over the world bounds and those inside the box are
    dropped (rejection), as in the paper's Sec. 8.1.
    """
    gen = torch.Generator().manual_seed(seed)
    low, high = box(world, center)
    pos = low + (high - low) * torch.rand(num_positive, 2, generator=gen, dtype=torch.float64)
    (x0, x1), (y0, y1) = world.bounds
    w_low, w_high = _t([x0, y0]), _t([x1, y1])
    negatives: list[Tensor] = []
    count = 0
    while count < num_negative:
        cand = w_low + (w_high - w_low) * torch.rand(
            2 * num_negative, 2, generator=gen, dtype=torch.float64
        )
        keep = cand[~((cand >= low) & (cand <= high)).all(-1)]
        negatives.append(keep)
        count += len(keep)
    return pos, torch.cat(negatives)[:num_negative]


def make_goal(
    family: str,
    world: DubinsWorld,
    center: tuple[float, float],
    covariance: Tensor,
    *,
    classifier_data: tuple[Tensor, Tensor] | None = None,
    classifier_epochs: int = 300,
    seed: int = 0,
) -> Distribution:
    """The goal distribution of ``family`` over positions (paper Sec. 4, 8.1).

    Args:
        family: one of :data:`GOALS`.
        world: supplies the box half widths, the GMM layout.
        center: box centre / Dirac point / Gaussian mean / GMM centre.
        covariance: ``[2, 2]`` Gaussian (and truncated-Gaussian base) covariance.
        classifier_data: ``(positives, negatives)`` for the classifier family.
        classifier_epochs: Adam epochs for :meth:`GoalClassifier.fit`.
        seed: classifier initialisation seed.
    """
    low, high = box(world, center)
    if family == "uniform":
        return Uniform(low, high)
    if family == "dirac":
        return Dirac(_t(center))
    if family == "gaussian":
        return Gaussian(_t(center), covariance)
    if family == "truncated":
        return TruncatedGaussian(_t(center), covariance, low, high)
    if family == "classifier":
        if classifier_data is None:
            raise ValueError("the classifier goal needs (positives, negatives) samples")
        pos, neg = classifier_data
        return GoalClassifier.fit(pos, neg, hidden=(32, 32), epochs=classifier_epochs, seed=seed)
    if family == "gmm":
        covs = _t(world.gmm_covariance).expand(2, 2, 2)
        return GMM(_t([0.5, 0.5]), gmm_modes(world, center), covs)
    raise ValueError(f"unknown goal {family!r}; expected one of {', '.join(GOALS)}")


def mahalanobis(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> float:
    """``sqrt((x - mean)^T cov^-1 (x - mean))``."""
    d = np.asarray(x, dtype=np.float64) - mean
    return float(np.sqrt(d @ np.linalg.solve(cov, d)))


def box_probability(mean: np.ndarray, cov: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """``P(low <= X <= high)`` for ``X ~ N(mean, cov)`` in 2-D (Genz's algorithm, SciPy)."""
    value = multivariate_normal.cdf(high, mean, cov, lower_limit=low)
    return float(np.clip(value, 0.0, 1.0))


def ellipse_union_probability(
    mean: np.ndarray,
    cov: np.ndarray,
    centers: np.ndarray,
    covs: np.ndarray,
    radius: float = 2.0,
    nodes: int = 64,
) -> float:
    """``P(X in union_k {x: |x - c_k|_{C_k} <= radius})`` for ``X ~ N(mean, cov)`` in 2-D.

    Each ellipse is mapped to the unit disc (``x = c + radius L z``); ``int q(x) dx``
    over it is a Gauss-Legendre rule in the radius times the trapezoid rule in the
    angle (spectrally accurate for periodic integrands). Points covered by several
    ellipses are divided by their coverage count, so the union is counted once.
    """
    r_nodes, r_weights = np.polynomial.legendre.leggauss(nodes)
    rho = (r_nodes + 1) / 2  # [R] on (0, 1)
    angles = np.linspace(0.0, 2 * np.pi, 2 * nodes, endpoint=False)
    unit = np.stack([np.cos(angles), np.sin(angles)], -1)  # [A, 2]
    z = rho[:, None, None] * unit[None]  # [R, A, 2]
    dz = (r_weights / 2 * rho)[:, None] * (2 * np.pi / len(angles))  # polar area element
    q = multivariate_normal(mean, cov)
    inv = np.linalg.inv(covs)
    total = 0.0
    for c, cov_k in zip(centers, covs, strict=True):  # K ellipses (two at most here)
        chol = np.linalg.cholesky(cov_k)
        x = c + radius * z @ chol.T  # [R, A, 2]
        d = x[:, :, None, :] - centers  # [R, A, K, 2]
        m2 = np.einsum("raki,kij,rakj->rak", d, inv, d)
        coverage = (m2 <= radius**2 + 1e-12).sum(-1).clip(min=1)
        jac = radius**2 * abs(np.linalg.det(chol))
        total += float((q.pdf(x) / coverage * dz).sum() * jac)
    return float(np.clip(total, 0.0, 1.0))


def classifier_probability(goal: GoalClassifier, mean: np.ndarray, cov: np.ndarray) -> float:
    """Fraction of ``N(mean, cov)`` classified as goal (scrambled Sobol points, seed 0)."""
    u = qmc.Sobol(2, scramble=True, rng=np.random.default_rng(0)).random(_QMC_POINTS)
    u = np.clip(u, 1e-12, 1 - 1e-12)
    x = mean + ndtri(u) @ np.linalg.cholesky(cov).T
    with torch.no_grad():
        logits = goal.logits(torch.as_tensor(x, dtype=torch.float64))
    return float((logits > 0).double().mean())


def assess(
    family: str,
    projection: str,
    goal: Distribution,
    mean: np.ndarray,
    cov: np.ndarray,
) -> dict[str, Any]:
    """``goal_probability``, ``goal_reached`` and the measures behind it for one family.

    Args:
        mean: terminal position mean ``[2]``.
        cov: terminal position covariance ``[2, 2]``.
    """
    out: dict[str, Any] = {}
    if isinstance(goal, Uniform | TruncatedGaussian):
        low, high = goal.low.numpy(), goal.high.numpy()
        prob = box_probability(mean, cov, low, high)
        inside = bool(((mean >= low) & (mean <= high)).all())
        out.update(goal_probability=prob, mean_in_box=inside)
        if isinstance(goal, Uniform):
            out["goal_reached"] = inside and prob >= 0.9
            out["goal_criterion"] = "terminal mean in the box and goal_probability >= 0.9"
        else:
            dist = mahalanobis(mean, goal.mean.numpy(), goal.covariance_matrix.numpy())
            out.update(goal_mahalanobis=dist, goal_reached=inside and dist <= 2.0)
            out["goal_criterion"] = "terminal mean in the box and within 2 sigma of the goal mean"
    elif isinstance(goal, Dirac):
        point = goal.loc.numpy()
        dist = mahalanobis(point, mean, cov)
        out.update(goal_probability=None, goal_distance=float(np.linalg.norm(mean - point)))
        out.update(goal_mahalanobis=dist, goal_reached=dist <= 1.0)
        out["goal_criterion"] = "goal point within 1 sigma of the terminal belief"
    elif isinstance(goal, GMM):
        modes, covs = goal.locs.numpy(), goal.covariance_matrices.numpy()
        prob = ellipse_union_probability(mean, cov, modes, covs)
        to_modes = [mahalanobis(mean, m, c) for m, c in zip(modes, covs, strict=True)]
        mix = goal.mean.numpy()
        dists = np.linalg.norm(modes - mean, axis=-1)
        out.update(goal_probability=prob, mode_mahalanobis=to_modes)
        out.update(mixture_mean_distance=float(np.linalg.norm(mean - mix)))
        out["mode_distances"] = dists.tolist()
        if projection == "I":
            out["goal_reached"] = min(to_modes) <= 1.0
            out["goal_criterion"] = "terminal mean within 1 sigma of one mode"
        else:
            out["goal_reached"] = bool(np.linalg.norm(mean - mix) < dists.min())
            out["goal_criterion"] = "terminal mean nearer the mixture mean than either mode"
    elif isinstance(goal, Gaussian):
        g_mean, g_cov = goal.loc.numpy(), goal.covariance_matrix.numpy()
        prob = ellipse_union_probability(mean, cov, g_mean[None], g_cov[None])
        dist = mahalanobis(mean, g_mean, g_cov)
        out.update(goal_probability=prob, goal_mahalanobis=dist, goal_reached=dist <= 2.0)
        out["goal_criterion"] = "terminal mean within 2 sigma of the goal mean"
    elif isinstance(goal, GoalClassifier):
        prob = classifier_probability(goal, mean, cov)
        with torch.no_grad():
            logit = float(goal.logits(torch.as_tensor(mean, dtype=torch.float64)))
        out.update(goal_probability=prob, mean_logit=logit)
        out["goal_reached"] = logit > 0 and prob >= 0.5
        out["goal_criterion"] = "terminal mean classified as goal and goal_probability >= 0.5"
    else:
        raise ValueError(f"no goal assessment for {type(goal).__name__}")
    out["goal_family"] = family
    return out


__all__ = [
    "DEFAULT_PROJECTION",
    "FINITE_SUPPORT",
    "GOALS",
    "assess",
    "box",
    "box_probability",
    "classifier_probability",
    "classifier_samples",
    "ellipse_union_probability",
    "gmm_modes",
    "mahalanobis",
    "make_goal",
]
