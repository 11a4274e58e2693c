"""Clearance between a push segment and the object's convex hull (batched torch).

Whether a push touches the object at all is a sharp geometric fact: the
simulator skips pushes whose swept pusher misses the hull
(:class:`skillplan.skills.sim.noop.SweptVolumeCheck`). A network that has to find
that boundary from raw push coordinates smears it (measured: the probability
that the object moves averaged 0.85 on middle pushes that all touched it), so
the skill-effect models get it as an input feature.

The hull is ``{x : n_i . x <= d_i}``; the plane function ``f(x) = max_i (n_i . x
- d_i)`` is the signed distance of ``x`` inside the hull and a lower bound on the
distance outside (exact wherever the nearest hull point lies on a face, off by
at most a factor ``cos(theta / 2)`` at an edge of dihedral angle ``theta``).
Along a segment ``x(t) = a + t (b - a)``, ``f`` is the maximum of affine
functions of ``t``, hence convex, and its minimum over ``t in [0, 1]`` is found
by cutting planes (:func:`segment_clearance`). With the planes shifted out by the pusher radius
(:func:`hull_planes`), the clearance is negative where the swept pusher
overlaps the hull and positive where it passes clear.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from skillplan.skills.objects.geometry import ObjectGeometry

__all__ = ["hull_planes", "segment_clearance"]


def hull_planes(geometry: ObjectGeometry, inflate: float = 0.0) -> NDArray[np.float64]:
    """The hull's distinct facet planes ``[F, 4]`` = ``(n, d)`` with ``n . x <= d`` inside.

    Args:
        geometry: the object (its convex hull in the object frame).
        inflate: shift every plane outwards by this distance (m), e.g. the pusher radius.
    """
    if inflate < 0:
        raise ValueError(f"inflate must be >= 0, got {inflate}")
    verts, faces = geometry.hull_vertices, geometry.hull_faces
    a, b, c = (verts[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    offset = np.einsum("ij,ij->i", normal, a)
    planes = np.unique(np.round(np.c_[normal, offset], 12), axis=0).astype(np.float64)
    planes[:, 3] += inflate
    return planes


def segment_clearance(planes: Tensor, start: Tensor, end: Tensor) -> Tensor:
    """``min_{t in [0, 1]} max_i (n_i . x(t) - d_i)`` for segments ``start -> end``.

    ``f(t) = max_i (alpha_i + beta_i t)`` is convex and piecewise linear. The search
    keeps a bracket ``[lo, hi]`` around the minimiser with the active line at each
    end (the left one falling, the right one rising) and evaluates ``f`` where those
    two lines cross: if ``f`` is no higher there, that is the minimum (the two
    lines bound ``f`` from below on the bracket); otherwise the line active there
    replaces the end on its side. Every step adds a line of ``f``'s upper envelope
    to the bracket, so the search ends after at most ``F`` steps, and in practice
    after a few; the result is the exact minimum up to rounding (Kelley's cutting
    planes in one dimension).

    Args:
        planes: ``[F, 4]`` hull planes (:func:`hull_planes`), object frame.
        start, end: ``[..., 3]`` segment end points in the same frame.

    Returns:
        ``[...]`` clearance (m): negative where the segment enters the (inflated) hull.
    """
    if planes.ndim != 2 or planes.shape[-1] != 4:
        raise ValueError(f"planes must be [F, 4], got {tuple(planes.shape)}")
    planes = planes.to(start.dtype)
    alpha = start @ planes[:, :3].T - planes[:, 3]  # [..., F]: term i of f at t = 0
    beta = (end - start) @ planes[:, :3].T  # [..., F]: its slope in t

    def attaining(values: Tensor, a: Tensor, b: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The largest of ``values [n, F]`` and the intercept and slope of its term."""
        value, i = values.max(-1, keepdim=True)
        return value.squeeze(-1), a.gather(-1, i).squeeze(-1), b.gather(-1, i).squeeze(-1)

    shape = alpha.shape[:-1]
    alpha, beta = alpha.reshape(-1, alpha.shape[-1]), beta.reshape(-1, beta.shape[-1])
    f_lo, a_lo, b_lo = attaining(alpha, alpha, beta)  # t = 0
    _, a_hi, b_hi = attaining(alpha + beta, alpha, beta)  # t = 1
    result = torch.where(b_hi <= 0, a_hi + b_hi, f_lo)  # f(1) if f falls throughout
    rows = ((b_lo < 0) & (b_hi > 0)).nonzero().squeeze(-1)  # the minimum lies inside
    a_lo, b_lo, a_hi, b_hi = a_lo[rows], b_lo[rows], a_hi[rows], b_hi[rows]
    alpha, beta = alpha[rows], beta[rows]
    tol = 8 * torch.finfo(alpha.dtype).eps * (alpha.abs() + beta.abs()).amax(-1)
    open_ = torch.ones_like(rows, dtype=torch.bool)  # rows of ``rows`` still searched
    for _ in range(alpha.shape[-1] + 1):
        if 2 * int(open_.sum()) < len(rows):  # drop the finished rows once half are
            keep, open_ = open_, open_[open_]
            rows, alpha, beta, tol = rows[keep], alpha[keep], beta[keep], tol[keep]
            a_lo, b_lo, a_hi, b_hi = a_lo[keep], b_lo[keep], a_hi[keep], b_hi[keep]
        if len(rows) == 0:
            break
        t = ((a_lo - a_hi) / (b_hi - b_lo).clamp_min(torch.finfo(alpha.dtype).tiny)).clamp(0, 1)
        f_t, a_t, b_t = attaining(torch.addcmul(alpha, t.unsqueeze(-1), beta), alpha, beta)
        done = open_ & (f_t <= a_lo + b_lo * t + tol)
        result[rows[done]] = f_t[done]
        open_ = open_ & ~done
        rising = open_ & (b_t > 0)
        falling = open_ & ~(b_t > 0)
        a_hi, b_hi = torch.where(rising, a_t, a_hi), torch.where(rising, b_t, b_hi)
        a_lo, b_lo = torch.where(falling, a_t, a_lo), torch.where(falling, b_t, b_lo)
    return result.reshape(shape)
