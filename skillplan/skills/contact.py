"""Clearance between a push segment and the object's convex hull (batched torch).

Whether a push touches the object at all is a sharp geometric fact: the
simulator skips pushes whose swept pusher misses the hull
(:class:`skillplan.skills.noop.SweptVolumeCheck`). A network that has to find
that boundary from raw push coordinates smears it (measured: the probability
that the object moves averaged 0.85 on middle pushes that all touched it), so
the skill-effect models get it as an input feature.

The hull is ``{x : n_i . x <= d_i}``; the plane function ``f(x) = max_i (n_i . x
- d_i)`` is the signed distance of ``x`` inside the hull and a lower bound on the
distance outside (exact wherever the nearest hull point lies on a face, off by
at most a factor ``cos(theta / 2)`` at an edge of dihedral angle ``theta``).
Along a segment ``x(t) = a + t (b - a)``, ``f`` is the maximum of affine
functions of ``t``, hence convex, and its minimum over ``t in [0, 1]`` is found
by bisection (:func:`segment_clearance`). With the planes shifted out by the pusher radius
(:func:`hull_planes`), the clearance is negative where the swept pusher
overlaps the hull and positive where it passes clear.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from skillplan.skills.object_geometry import ObjectGeometry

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


def segment_clearance(planes: Tensor, start: Tensor, end: Tensor, iterations: int = 12) -> Tensor:
    """``min_{t in [0, 1]} max_i (n_i . x(t) - d_i)`` for segments ``start -> end``.

    Bisection on the sign of the slope of the active plane term brackets the
    minimiser in ``2^-iterations`` of the segment; the minimum is then the
    crossing of the bracket ends' active terms (exact when one breakpoint of
    ``f`` lies in the bracket, which at 12 steps is 0.1 mm of a 0.4 m push; in
    any case within ``length * 2^-iterations`` of the truth).

    Args:
        planes: ``[F, 4]`` hull planes (:func:`hull_planes`), object frame.
        start, end: ``[..., 3]`` segment end points in the same frame.
        iterations: bisection steps.

    Returns:
        ``[...]`` clearance (m): negative where the segment enters the (inflated) hull.
    """
    if planes.ndim != 2 or planes.shape[-1] != 4:
        raise ValueError(f"planes must be [F, 4], got {tuple(planes.shape)}")
    planes = planes.to(start.dtype)
    alpha = start @ planes[:, :3].T - planes[:, 3]  # [..., F]: term i of f at t = 0
    beta = (end - start) @ planes[:, :3].T  # [..., F]: its slope in t

    def active(t: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """f(t) and the intercept and slope of the term attaining it."""
        value, i = torch.addcmul(alpha, t.unsqueeze(-1), beta).max(-1)
        i = i.unsqueeze(-1)
        return value, alpha.gather(-1, i).squeeze(-1), beta.gather(-1, i).squeeze(-1)

    lo = torch.zeros(alpha.shape[:-1], dtype=alpha.dtype, device=alpha.device)
    hi = torch.ones_like(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        right = active(mid)[2] < 0  # f decreases at mid: the minimum lies to the right
        lo, hi = torch.where(right, mid, lo), torch.where(right, hi, mid)
    f_lo, a_lo, b_lo = active(lo)
    f_hi, a_hi, b_hi = active(hi)
    crossing = (a_lo - a_hi) / (b_hi - b_lo).clamp_min(torch.finfo(alpha.dtype).tiny)
    f_x = active(torch.minimum(torch.maximum(crossing, lo), hi))[0]
    return torch.minimum(torch.minimum(f_lo, f_hi), f_x)
