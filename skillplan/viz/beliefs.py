"""Gaussian logging: belief trajectories, sigma points and goal ellipses."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from skillplan.viz._checks import (
    ArrayLike,
    as_colors,
    as_points,
    as_radii,
    as_sigmas,
    as_tensor,
    check_positive,
    check_psd,
    lift_3d,
    shape_error,
)
from skillplan.viz._geometry import sigma_ellipsoids
from skillplan.viz.recording import STEP_TIMELINE, RecordingLike, entity_path, stream_of


def _time_column(n: int) -> rr.TimeColumn:
    return rr.TimeColumn(STEP_TIMELINE, sequence=np.arange(n, dtype=np.int64))


def _repeat(color: NDArray[np.uint8] | None, n: int) -> NDArray[np.uint8] | None:
    return None if color is None else np.repeat(color[:1], n, axis=0)


def log_belief(
    rec: RecordingLike,
    path: str,
    means: ArrayLike,
    covariances: ArrayLike,
    *,
    sigma: float = 2.0,
    color: ArrayLike | None = None,
    per_step: bool = False,
    static: bool = False,
) -> str:
    """Log a Gaussian belief trajectory: the mean path and sigma-ellipses.

    Entities (``E = world/<path>``):

    * ``E/mean`` - ``LineStrips3D``, one strip through the ``T`` means;
    * ``E/ellipses`` - ``Ellipsoids3D``, ``T`` instances with half-sizes
      ``sigma * sqrt(eigvals)`` along the covariance eigenvectors (flat for d = 2);
    * with ``per_step``: ``E/per_step/mean`` (``Points3D``) and
      ``E/per_step/ellipse`` (``Ellipsoids3D``), one instance per row on the
      ``step`` timeline at ``step = 0 .. T-1``.

    Args:
        means: ``[T, d]`` with ``d`` in (2, 3).
        covariances: ``[T, d, d]`` symmetric positive semi-definite.
        sigma: ellipse scale in standard deviations.
        color: one RGB(A) color for the whole belief.
        per_step: also log each step's mean and ellipse on the ``step`` timeline.
        static: log the whole-trajectory entities as static.

    Returns:
        The entity path ``E``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    mu = as_points("means", means, "[T, d]", 2)
    t_len, d = mu.shape
    cov = as_tensor("covariances", covariances)
    if tuple(cov.shape) != (t_len, d, d):
        raise ValueError(
            f"covariances must have shape [T, d, d] = {[t_len, d, d]} to match means, "
            f"got {tuple(cov.shape)}"
        )
    check_psd("covariances", cov)
    s = check_positive("sigma", sigma)
    rgba = as_colors("color", color)
    centers, half, quats = sigma_ellipsoids(mu, cov, [s])
    stream.log(
        f"{root}/mean", rr.LineStrips3D([lift_3d(mu)], colors=rgba), static=static, strict=True
    )
    stream.log(
        f"{root}/ellipses",
        rr.Ellipsoids3D(
            centers=centers,
            half_sizes=half,
            quaternions=quats,
            colors=rgba,
            fill_mode="MajorWireframe",
        ),
        static=static,
        strict=True,
    )
    if per_step:
        stream.send_columns(
            f"{root}/per_step/mean",
            indexes=[_time_column(t_len)],
            columns=rr.Points3D.columns(positions=lift_3d(mu), colors=_repeat(rgba, t_len)),
            strict=True,
        )
        stream.send_columns(
            f"{root}/per_step/ellipse",
            indexes=[_time_column(t_len)],
            columns=rr.Ellipsoids3D.columns(
                centers=centers,
                half_sizes=half,
                quaternions=quats,
                colors=_repeat(rgba, t_len),
                fill_mode=["MajorWireframe"] * t_len,
            ),
            strict=True,
        )
    return root


def log_sigma_points(
    rec: RecordingLike,
    path: str,
    points: ArrayLike,
    *,
    color: ArrayLike | None = None,
    radii: ArrayLike | None = None,
    per_step: bool = False,
    static: bool = False,
) -> str:
    """Log sigma points ``[T, P, d]`` as one ``Points3D`` of ``T * P`` instances at ``E``.

    With ``per_step`` also ``E/per_step``: ``Points3D`` with ``P`` points per row on
    the ``step`` timeline at ``step = 0 .. T-1``.  ``radii`` is a scalar.
    Returns ``E = world/<path>``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    pts = as_points("points", points, "[T, P, d]", 3)
    t_len, p_len, _ = pts.shape
    flat = lift_3d(pts.reshape(t_len * p_len, -1))
    rgba = as_colors("color", color)
    r = as_radii("radii", radii, 1)
    stream.log(root, rr.Points3D(flat, colors=rgba, radii=r), static=static, strict=True)
    if per_step:
        stream.send_columns(
            f"{root}/per_step",
            indexes=[_time_column(t_len)],
            columns=rr.Points3D.columns(
                positions=flat,
                colors=_repeat(rgba, t_len * p_len),
                radii=None if r is None else np.repeat(r, t_len * p_len),
            ).partition([p_len] * t_len),
            strict=True,
        )
    return root


def log_gaussian(
    rec: RecordingLike,
    path: str,
    mean: ArrayLike,
    cov: ArrayLike,
    sigmas: float | Sequence[float] = (1.0, 2.0),
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log Gaussian goal ellipses: one ``Ellipsoids3D`` instance per component and sigma.

    Args:
        mean: ``[d]`` or ``[K, d]`` (e.g. GMM components).
        cov: ``[d, d]`` or ``[K, d, d]``, symmetric positive semi-definite.
        sigmas: the ellipse scales, in standard deviations.

    Logs ``K * len(sigmas)`` instances at ``E = world/<path>``, ordered
    component-major, and returns ``E``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    mu = as_tensor("mean", mean)
    if mu.dim() not in (1, 2) or mu.shape[-1] not in (2, 3):
        raise shape_error("mean", "[d] or [K, d]", mu)
    d = mu.shape[-1]
    c = as_tensor("cov", cov)
    if c.shape != (*mu.shape, d):
        raise ValueError(
            f"cov must have shape {[*mu.shape, d]} to match mean, got {tuple(c.shape)}"
        )
    mu, c = mu.reshape(-1, d), c.reshape(-1, d, d)
    check_psd("cov", c)
    centers, half, quats = sigma_ellipsoids(mu, c, as_sigmas("sigmas", sigmas))
    stream.log(
        root,
        rr.Ellipsoids3D(
            centers=centers,
            half_sizes=half,
            quaternions=quats,
            colors=as_colors("color", color),
            fill_mode="MajorWireframe",
        ),
        static=static,
        strict=True,
    )
    return root
