"""Information-theoretic goal losses: cross-entropy and KL in I- and M-projection.

``cross_entropy(q, p, "I")`` is ``H(q, p) = E_q[-log p]`` (paper eq. 16, the
planning-as-inference term T3) and ``cross_entropy(q, p, "M")`` is
``H(p, q) = E_p[-log q]`` (Sec. 5.2.4), where ``q`` is the robot's predicted
belief and ``p`` the goal. ``kl_divergence`` subtracts the entropy of the
distribution the expectation is taken under.

Dispatch follows ``torch.distributions.kl``: closed forms are registered for
ordered pairs ``(A, B)`` meaning ``H(a, b) = E_a[-log b]`` with
:func:`register_cross_entropy`; the most specific registered pair wins. A closed
form may return ``NotImplemented`` (e.g. a goal without known moments), in which
case the fallbacks run: the unscented sigma-point expectation when ``a`` is a
Gaussian or Gaussian mixture (Hershey & Olsen 2007; paper eq. 21), else Monte
Carlo.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any

import torch
from torch import Tensor
from torch.distributions import Distribution

from skillplan._options import LOSSES as LOSSES
from skillplan._options import PROJECTIONS as PROJECTIONS
from skillplan._validation import check_choice, check_positive_int
from skillplan.distributions import Dirac, Gaussian, Mixture

METHODS = ("auto", "closed", "unscented", "monte_carlo")

CrossEntropyFn = Callable[[Any, Any], Any]
_REGISTRY: dict[tuple[type, type], CrossEntropyFn] = {}


def register_cross_entropy(
    type_a: type[Distribution], type_b: type[Distribution]
) -> Callable[[CrossEntropyFn], CrossEntropyFn]:
    """Decorator registering a closed form for ``H(a, b) = E_a[-log b]``.

    The function takes ``(a, b)`` and returns a ``[...]`` tensor, or
    ``NotImplemented`` to defer to the approximations.
    """

    def decorator(fn: CrossEntropyFn) -> CrossEntropyFn:
        _REGISTRY[type_a, type_b] = fn
        _dispatch_names.cache_clear()
        return fn

    return decorator


def _dispatch(type_a: type, type_b: type) -> CrossEntropyFn | None:
    """Most specific registered pair: smallest MRO distance, ``a`` before ``b``."""
    return _dispatch_names(type_a, type_b)


@cache
def _dispatch_names(type_a: Any, type_b: Any) -> CrossEntropyFn | None:
    best: tuple[int, int] | None = None
    found = None
    for (reg_a, reg_b), fn in _REGISTRY.items():
        if issubclass(type_a, reg_a) and issubclass(type_b, reg_b):
            rank = (type_a.__mro__.index(reg_a), type_b.__mro__.index(reg_b))
            if best is None or rank < best:
                best, found = rank, fn
    return found


def _is_gaussian_like(d: Distribution) -> bool:
    """Gaussians and Gaussian mixtures have sigma points."""
    if isinstance(d, Mixture):
        return isinstance(d.components, Gaussian)
    return isinstance(d, Gaussian)


def sigma_point_expectation(
    a: Distribution, fn: Callable[[Tensor], Tensor], beta: float | None = None
) -> Tensor:
    """Unscented estimate of ``E_a[fn(x)]`` for Gaussian or Gaussian-mixture ``a``.

    For a mixture, each component's sigma points are weighted by the component
    weight (Hershey & Olsen 2007, Sec. 6). Exact for polynomials of degree <= 3.

    Args:
        a: :class:`Gaussian` or :class:`Mixture` of Gaussians, batch ``[...]``.
        fn: maps points ``[P, ..., n]`` to values ``[P, ...]``.
        beta: sigma-point spread (default ``sqrt(n)``, equal weights).
    """
    if isinstance(a, Mixture):
        comp = a.components
        assert isinstance(comp, Gaussian)
        points, w = comp.sigma_points(beta)  # [..., K, P, n], [P]
        weights = a.log_weights.exp().unsqueeze(-1) * w  # [..., K, P]
        points = points.flatten(-3, -2)  # [..., K*P, n]
        weights = weights.flatten(-2)
    else:
        assert isinstance(a, Gaussian)
        points, weights = a.sigma_points(beta)
    values = fn(points.movedim(-2, 0)).movedim(0, -1)  # [..., P]
    return (values * weights).sum(-1)


def _negative_log_density(a: Distribution, b: Distribution) -> Callable[[Tensor], Tensor]:
    """``x [P, *a.batch, *event] -> -log b(x) [P, *batch]`` for points drawn from ``a``.

    When ``b`` has more batch dimensions than ``a`` (one goal, a batch of fitted
    beliefs), the points are given singleton dimensions so they broadcast.
    """
    extra = len(b.batch_shape) - len(a.batch_shape)

    def fn(x: Tensor) -> Tensor:
        if extra > 0:
            x = x.reshape(x.shape[0], *([1] * extra), *x.shape[1:])
        return -b.log_prob(x)

    return fn


def _monte_carlo(a: Distribution, b: Distribution, num_samples: int, seed: int) -> Tensor:
    check_positive_int("num_samples", num_samples)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            x = a.rsample((num_samples,)) if a.has_rsample else a.sample((num_samples,))
    except NotImplementedError:
        raise ValueError(
            f"cannot take an expectation under {type(a).__name__}: it cannot be sampled; "
            "swap the projection"
        ) from None
    return _negative_log_density(a, b)(x).mean(0)


def _cross_entropy(
    a: Distribution, b: Distribution, method: str, num_samples: int, seed: int, beta: float | None
) -> Tensor:
    """``E_a[-log b]`` by the requested method."""
    if getattr(b, "support_is_finite", False):
        raise ValueError(
            f"{type(b).__name__} has finite support, so E[-log {type(b).__name__}] is infinite: "
            "a finite-support goal needs projection='M' (paper Sec. 5.2.4)"
        )
    if method in ("auto", "closed"):
        fn = _dispatch(type(a), type(b))
        result = fn(a, b) if fn is not None else NotImplemented
        if result is not NotImplemented:
            return result
        if method == "closed":
            raise ValueError(
                f"no closed-form cross-entropy for ({type(a).__name__}, {type(b).__name__})"
            )
    if method in ("auto", "unscented") and _is_gaussian_like(a):
        return sigma_point_expectation(a, _negative_log_density(a, b), beta)
    if method == "unscented":
        raise ValueError(f"the unscented approximation needs a Gaussian, not {type(a).__name__}")
    return _monte_carlo(a, b, num_samples, seed)


def _ordered(
    q: Distribution, p: Distribution, projection: str
) -> tuple[Distribution, Distribution]:
    """(expectation distribution, log-density distribution) for the projection."""
    check_choice("projection", projection, PROJECTIONS)
    for name, d in (("q", q), ("p", p)):
        if not isinstance(d, Distribution):
            raise TypeError(f"{name} must be a torch Distribution, got {type(d).__name__}")
    if q.event_shape != p.event_shape:
        raise ValueError(
            f"q and p have different event shapes {tuple(q.event_shape)} and {tuple(p.event_shape)}"
        )
    try:
        torch.broadcast_shapes(q.batch_shape, p.batch_shape)
    except RuntimeError:
        raise ValueError(
            f"q and p have batch shapes {tuple(q.batch_shape)} and {tuple(p.batch_shape)}, "
            "which do not broadcast"
        ) from None
    return (q, p) if projection == "I" else (p, q)


def cross_entropy(
    q: Distribution,
    p: Distribution,
    projection: str = "I",
    method: str = "auto",
    *,
    num_samples: int = 4096,
    seed: int = 0,
    beta: float | None = None,
) -> Tensor:
    """Cross-entropy between belief ``q`` and goal ``p``.

    ``projection="I"``: ``H(q, p) = E_q[-log p]`` (mode seeking);
    ``projection="M"``: ``H(p, q) = E_p[-log q]`` (moment matching; needed when the
    goal has finite support: uniform, Dirac, truncated Gaussian).

    Args:
        q: belief, batch ``[...]``.
        p: goal, batch broadcastable with ``q``.
        projection: ``"I"`` or ``"M"``.
        method: ``"auto"`` (closed form, else unscented, else Monte Carlo),
            ``"closed"``, ``"unscented"`` or ``"monte_carlo"``.
        num_samples: Monte Carlo sample count.
        seed: Monte Carlo seed (the global RNG is left untouched).
        beta: sigma-point spread for the unscented method.

    Returns:
        ``[...]`` tensor, differentiable in the parameters of ``q``.
    """
    check_choice("method", method, METHODS)
    a, b = _ordered(q, p, projection)
    return _cross_entropy(a, b, method, num_samples, seed, beta)


def entropy(d: Distribution, *, num_samples: int = 4096, seed: int = 0) -> Tensor:
    """Differential entropy ``H(d)``: closed form when ``d`` has one, else ``H(d, d)``
    by sigma points (Gaussian mixtures) or Monte Carlo."""
    try:
        return d.entropy()
    except NotImplementedError:
        pass
    if _is_gaussian_like(d):
        return sigma_point_expectation(d, lambda x: -d.log_prob(x))
    return _monte_carlo(d, d, num_samples, seed)


def kl_divergence(
    q: Distribution,
    p: Distribution,
    projection: str = "I",
    method: str = "auto",
    *,
    num_samples: int = 4096,
    seed: int = 0,
    beta: float | None = None,
) -> Tensor:
    """KL divergence ``KL(q || p)`` (I-projection) or ``KL(p || q)`` (M-projection).

    Computed as cross-entropy minus the entropy of the distribution the
    expectation is under (paper eq. 18). Arguments as :func:`cross_entropy`.
    """
    check_choice("method", method, METHODS)
    a, b = _ordered(q, p, projection)
    if isinstance(a, Dirac):
        raise ValueError("KL from a Dirac goal is infinite; use the cross-entropy loss")
    h_ab = _cross_entropy(a, b, method, num_samples, seed, beta)
    return h_ab - entropy(a, num_samples=num_samples, seed=seed)


def information_loss(
    name: str,
    q: Distribution,
    p: Distribution,
    projection: str = "I",
    method: str = "auto",
    **kwargs: Any,
) -> Tensor:
    """Loss by name: ``"ce"`` (:func:`cross_entropy`) or ``"kl"`` (:func:`kl_divergence`)."""
    check_choice("loss", name, LOSSES)
    fn = cross_entropy if name == "ce" else kl_divergence
    return fn(q, p, projection, method, **kwargs)


# --- closed forms -------------------------------------------------------------


def _solve_rows(L: Tensor, rows: Tensor) -> Tensor:
    """``rows L^-T`` (each row ``r`` becomes ``(L^-1 r)^T``) for lower-triangular
    ``L [..., n, n]`` and ``rows [..., k, n]``.

    An unbatched ``L`` (one goal, many beliefs) is solved once against all rows
    stacked, instead of being broadcast into one small solve per batch element.
    """
    if L.dim() > 2:
        return torch.linalg.solve_triangular(L.mT, rows, upper=True, left=False)
    flat = rows.reshape(-1, rows.shape[-1])
    return torch.linalg.solve_triangular(L.mT, flat, upper=True, left=False).view(rows.shape)


def _compact(x: Tensor, event_dims: int) -> Tensor:
    """``x`` with every expanded (stride-0) batch dimension cut to size 1, so work on
    identical entries is done once; broadcasting restores the shape."""
    return x[tuple(slice(0, 1) if s == 0 else slice(None) for s in x.stride()[:-event_dims])]


@register_cross_entropy(Distribution, Gaussian)
def _ce_moments_gaussian(a: Distribution, b: Gaussian) -> Tensor | Any:
    """E_a[-log N(x | m, S)] needs only the first two moments of ``a``:

    0.5 [n log 2 pi + log|S| + tr(S^-1 C_a) + (mu_a - m)^T S^-1 (mu_a - m)].

    Covers Gaussian, uniform box, Dirac (C_a = 0, giving -log N(g)), truncated
    Gaussian and mixtures; returns ``NotImplemented`` when ``a`` lacks moments.
    """
    try:
        mean_a = a.mean
        cov_a = None if isinstance(a, Gaussian) else a.covariance_matrix  # type: ignore[attr-defined]
    except (NotImplementedError, AttributeError):
        return NotImplemented
    n = b.event_shape[0]
    if mean_a.shape[-1] != n:
        raise ValueError(f"event sizes differ: {mean_a.shape[-1]} vs {n}")
    L = b.factor  # broadcasts in the solves; never expanded
    maha = _solve_rows(L, (mean_a - b.loc).unsqueeze(-2))
    if isinstance(a, Gaussian):  # tr(S^-1 A A^T) = ||L^-1 A||_F^2 = ||A^T L^-T||_F^2
        root = _solve_rows(L, _compact(a.factor, 2).mT)
        trace = root.pow(2).sum((-2, -1))
    else:  # tr(L^-T L^-1 C) without a square root of C (C may be singular: Dirac)
        assert cov_a is not None
        inv_l_c = torch.linalg.solve_triangular(L, cov_a, upper=False)
        trace = (
            torch.linalg.solve_triangular(L, inv_l_c.mT, upper=False)
            .diagonal(dim1=-2, dim2=-1)
            .sum(-1)
        )
    half_log_det = L.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    value = 0.5 * (n * math.log(2 * math.pi) + trace + maha.pow(2).sum((-2, -1))) + half_log_det
    shape_a, shape_b = a.batch_shape, b.batch_shape
    same = shape_a == shape_b or not shape_b  # the common cases skip the Python broadcast
    return value.expand(shape_a if same else torch.broadcast_shapes(shape_a, shape_b))
