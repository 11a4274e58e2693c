"""Logging of plain geometry: paths, points, spheres, boxes, arrows and scalars."""

from __future__ import annotations

import numpy as np
import rerun as rr

from skillplan.viz._checks import (
    ArrayLike,
    as_colors,
    as_points,
    as_radii,
    as_tensor,
    lift_3d,
    shape_error,
)
from skillplan.viz.recording import RecordingLike, entity_path, stream_of


def log_path(
    rec: RecordingLike,
    path: str,
    points: ArrayLike,
    color: ArrayLike | None = None,
    *,
    radii: float | None = None,
    static: bool = False,
) -> str:
    """Log a path ``[T, d]`` (one strip) or rollouts ``[N, T, d]`` (``N`` strips).

    Logs a ``LineStrips3D`` at ``E = world/<path>`` and returns ``E``; ``radii`` is the
    line radius.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    pts = as_tensor("points", points)
    if pts.dim() == 2:
        pts = pts.unsqueeze(0)
    if pts.dim() != 3 or pts.shape[-1] not in (2, 3):
        raise shape_error("points", "[T, d] or [N, T, d]", pts)
    stream.log(
        root,
        rr.LineStrips3D(
            list(lift_3d(pts)), colors=as_colors("color", color), radii=as_radii("radii", radii, 1)
        ),
        static=static,
        strict=True,
    )
    return root


def log_points(
    rec: RecordingLike,
    path: str,
    points: ArrayLike,
    colors: ArrayLike | None = None,
    radii: ArrayLike | None = None,
    *,
    static: bool = False,
) -> str:
    """Log ``points [N, d]`` as ``Points3D`` at ``E = world/<path>``; returns ``E``.

    ``colors`` is one color or ``[N, 3|4]``; ``radii`` a scalar or ``[N]``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    pts = as_points("points", points, "[N, d]", 2)
    n = pts.shape[0]
    stream.log(
        root,
        rr.Points3D(
            lift_3d(pts), colors=as_colors("colors", colors, n), radii=as_radii("radii", radii, n)
        ),
        static=static,
        strict=True,
    )
    return root


def log_spheres(
    rec: RecordingLike,
    path: str,
    centers: ArrayLike,
    radii: ArrayLike,
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log spherical obstacles as solid ``Ellipsoids3D`` (``N`` instances) at ``E``.

    Args:
        centers: ``[N, d]``; 2-D discs become spheres centred in the ``z = 0`` plane.
        radii: ``[N]`` or a scalar shared by all.

    Returns ``E = world/<path>``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    c = as_points("centers", centers, "[N, d]", 2)
    n = c.shape[0]
    r = as_radii("radii", radii, n)
    assert r is not None
    half = np.repeat(np.broadcast_to(r, (n,))[:, None], 3, axis=1)
    stream.log(
        root,
        rr.Ellipsoids3D(
            centers=lift_3d(c), half_sizes=half, colors=as_colors("color", color), fill_mode="Solid"
        ),
        static=static,
        strict=True,
    )
    return root


def log_box(
    rec: RecordingLike,
    path: str,
    low: ArrayLike,
    high: ArrayLike,
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log axis-aligned boxes (goal regions) ``[low, high]`` as ``Boxes3D`` at ``E``.

    ``low`` and ``high`` are ``[d]`` (one box) or ``[K, d]`` (``K`` boxes) with
    ``low <= high``; 2-D boxes are flat rectangles at ``z = 0``.
    Returns ``E = world/<path>``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    lo = as_tensor("low", low)
    hi = as_tensor("high", high)
    if lo.dim() not in (1, 2) or lo.shape[-1] not in (2, 3):
        raise shape_error("low", "[d] or [K, d]", lo)
    if hi.shape != lo.shape:
        raise ValueError(
            f"high must have the same shape as low {tuple(lo.shape)}, got {tuple(hi.shape)}"
        )
    lo, hi = lo.reshape(-1, lo.shape[-1]), hi.reshape(-1, lo.shape[-1])
    if bool((hi < lo).any()):
        raise ValueError("box bounds must satisfy low <= high")
    mins = lift_3d(lo)
    stream.log(
        root,
        rr.Boxes3D(mins=mins, sizes=lift_3d(hi) - mins, colors=as_colors("color", color)),
        static=static,
        strict=True,
    )
    return root


def log_arrows(
    rec: RecordingLike,
    path: str,
    origins: ArrayLike,
    vectors: ArrayLike,
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log arrows (e.g. pushes) ``origins [N, d] -> origins + vectors`` as ``Arrows3D``.

    Returns ``E = world/<path>``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    o = as_points("origins", origins, "[N, d]", 2)
    v = as_tensor("vectors", vectors)
    if v.shape != o.shape:
        raise ValueError(
            f"vectors must have the same shape as origins {tuple(o.shape)}, got {tuple(v.shape)}"
        )
    stream.log(
        root,
        rr.Arrows3D(origins=lift_3d(o), vectors=lift_3d(v), colors=as_colors("color", color)),
        static=static,
        strict=True,
    )
    return root


def log_scalar(rec: RecordingLike, path: str, value: float | ArrayLike) -> str:
    """Log one finite number (a 0-d or 1-element tensor is fine) as ``Scalars`` at ``E``.

    It is logged at the recording's current ``step``; returns ``E = world/<path>``.
    """
    stream = stream_of(rec)
    root = entity_path(path)
    v = as_tensor("value", value)
    if v.numel() != 1:
        raise ValueError(f"value must be a single number, got shape {tuple(v.shape)}")
    stream.log(root, rr.Scalars(float(v.reshape(()))), strict=True)
    return root
